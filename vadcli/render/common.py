"""Pieces every robot's renderer shares: the font, frame-size checks, the state at a time, and the
captioned PNG strip of frames."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from vadcli.errors import InvalidInputError
from vadcli.types import FloatArray, Trajectory

STRIP_GAP = 4
"""Pixels between the frames of a strip."""


def check_size(size: tuple[int, int]) -> tuple[int, int]:
    """(width, height) as ints; a one-line error below 64 x 48 px."""
    width, height = int(size[0]), int(size[1])
    if width < 64 or height < 48:
        raise InvalidInputError(f"frame size must be at least 64 x 48 px, got {width} x {height}")
    return width, height


def state_at(trajectory: Trajectory, time_s: float) -> FloatArray:
    """The state at ``time_s``, linearly interpolated between waypoints (clamped to the plan)."""
    times = trajectory.times
    t = float(np.clip(time_s, 0.0, times[-1]))
    return np.array([np.interp(t, times, trajectory.states[:, j]) for j in range(trajectory.states.shape[1])])


@lru_cache(maxsize=16)
def font(size: int) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size)
    except (TypeError, OSError):  # Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def stack_frames(
    images: list[Image.Image],
    size: tuple[int, int],
    caption: str | None,
    *,
    header_fraction: float,
    header_rgb: tuple[int, int, int],
    text_rgb: tuple[int, int, int],
) -> Image.Image:
    """Frames of ``size`` stacked top to bottom under a caption header (none when caption is empty)."""
    width, height = size
    count = len(images)
    header = max(18, round(height * header_fraction)) if caption else 0
    strip = Image.new("RGB", (width, header + count * height + (count - 1) * STRIP_GAP), (255, 255, 255))
    if caption:
        draw = ImageDraw.Draw(strip)
        draw.rectangle((0, 0, width, header), fill=header_rgb)
        draw.text(
            (8, header / 2), caption, fill=text_rgb, font=font(max(8, round(header * 0.55))), anchor="lm"
        )
    for index, image in enumerate(images):
        strip.paste(image, (0, header + index * (height + STRIP_GAP)))
    return strip
