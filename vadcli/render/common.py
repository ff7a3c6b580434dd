"""Pieces every robot's renderer shares: the font, frame-size checks, the state at a time, and the
captioned PNG strip of frames."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from vadcli.atomic import replacing
from vadcli.errors import InvalidInputError, OutputError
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


def output_path(path: str | Path) -> Path:
    """``path`` with its folder created; a one-line error when that is impossible."""
    target = Path(path)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"{target}: cannot create its folder ({error.strerror or error})") from None
    return target


def strip_times(duration_s: float, frames: int) -> FloatArray:
    """``frames`` times evenly spaced over the motion, first and last included."""
    count = int(frames)
    if count < 1:
        raise InvalidInputError(f"a strip needs at least 1 frame, got {frames}")
    return np.linspace(0.0, duration_s, count) if count > 1 else np.array([0.0])


def shared_palette(images: list[Image.Image], samples: int = 8) -> Image.Image:
    """One adaptive palette for all frames (built from up to ``samples`` of them): colours do not flicker."""
    picks = sorted({round(i) for i in np.linspace(0, len(images) - 1, min(samples, len(images)))})
    width, height = images[0].size
    montage = Image.new("RGB", (width, height * len(picks)))
    for row, index in enumerate(picks):
        montage.paste(images[index], (0, row * height))
    return montage.quantize(colors=255, method=Image.Quantize.MEDIANCUT)


def save_image(image: Image.Image, path: str | Path, *, format: str, **options: object) -> Path:
    """``image.save`` to ``path`` (folder created) through a temporary file that replaces it at the end:
    an interrupted or failed write leaves any earlier file whole. ``format``: "PNG" or "GIF"."""
    target = output_path(path)
    with replacing(target) as temporary:
        image.save(temporary, format=format, **options)
    return target


def save_gif(images: list[Image.Image], path: str | Path, *, fps: float, hold_s: float) -> Path:
    """A looping GIF of ``images`` at ``fps`` with one shared palette; the last frame held ``hold_s`` s."""
    frame_ms = max(10, round(1000.0 / fps))
    durations = [frame_ms] * len(images)
    durations[-1] = max(frame_ms, round(1000.0 * hold_s))
    palette = shared_palette(images)
    indexed = [image.quantize(palette=palette, dither=Image.Dither.NONE) for image in images]
    return save_image(
        indexed[0],
        path,
        format="GIF",
        save_all=True,
        append_images=indexed[1:],
        duration=durations,
        loop=0,
        optimize=False,
    )
