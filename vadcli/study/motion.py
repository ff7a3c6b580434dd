"""The motions a participant's page animates: each trajectory drawn by its robot's renderer as a sprite
sheet (``MOTION_COLUMNS`` frames a row, ``MOTION_SIZE`` each, at ``MOTION_FPS``), one PNG per motion,
kept in the study's ``cache/motion-UID.png``.

The server draws a motion when a page asks for one that is not there yet; the background pool draws a
new round's motions ahead (``worker.render_motion``), so that the server, which answers everyone,
mostly sends files it already has.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Any

MOTION_FPS = 15.0
MOTION_SIZE = (640, 200)
MOTION_COLUMNS = 8
PNG_LEVEL = 1
"""zlib level of the sheets: level 1 encodes about twice as fast as the default for about twice the
bytes (some 200 kB a motion), and encoding was most of a motion's drawing time."""
CACHE = "cache"


def cached_path(study: Path, uid: str) -> Path:
    """Where motion ``uid`` (16 hex digits, checked by the caller) is kept."""
    return study / CACHE / f"motion-{uid}.png"


def sprite_sheet(renderer: Any, trajectory: Any) -> bytes:
    """The PNG sprite sheet of ``trajectory``'s frames drawn by ``renderer`` (a robot's renderer module)."""
    from PIL import Image

    frames = renderer.frames(trajectory, MOTION_FPS, MOTION_SIZE)
    width, height = MOTION_SIZE
    rows = math.ceil(len(frames) / MOTION_COLUMNS)
    sheet = Image.new("RGB", (width * MOTION_COLUMNS, height * rows), (255, 255, 255))
    for index, frame in enumerate(frames):
        sheet.paste(frame, ((index % MOTION_COLUMNS) * width, (index // MOTION_COLUMNS) * height))
    buffer = io.BytesIO()
    sheet.save(buffer, format="PNG", compress_level=PNG_LEVEL)
    return buffer.getvalue()


def render_to_cache(study: Path, renderer: Any, uid: str, trajectory: Any) -> bytes:
    """Draw motion ``uid`` and keep it (written atomically: a reader sees the old file or the new)."""
    from vadcli.atomic import replace_with_bytes

    data = sprite_sheet(renderer, trajectory)
    replace_with_bytes(cached_path(study, uid), data, create_folder=True)
    return data
