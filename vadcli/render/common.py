"""Pieces every robot's renderer shares: the font, frame-size checks, the state at a time, the caption
band, the captioned PNG strip of frames, the looping GIF, and ``SceneRenderer``, which turns a robot's
one drawing function into its module's ``draw_frame``, ``frames``, ``write_gif`` and ``write_strip``."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from vadcli.atomic import replacing
from vadcli.errors import InvalidInputError, OutputError
from vadcli.types import FloatArray, Trajectory

RGB = tuple[int, int, int]
Scene = Callable[[Trajectory, float, str | None, tuple[int, int]], Image.Image]
"""A robot's drawing: (trajectory, time in s, caption or None, checked (width, height)) -> RGB frame."""

BACKGROUND_RGB = (247, 244, 237)
"""The paper every renderer draws on; also the strip's header."""
BAND_RGB = (43, 45, 66)
"""The caption band across the top of every frame (the terminal drawer finds the band by this colour);
also the strip's caption."""
BAND_TEXT_RGB = (237, 242, 244)
"""The caption and the time in the band."""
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


def draw_caption_band(
    draw: ImageDraw.ImageDraw,
    width: float,
    band: float,
    time_s: float,
    caption: str | None,
) -> None:
    """The band (``BAND_RGB``) across the top ``band`` px of a ``width`` px image: ``t = 1.23 s`` on the
    right and ``caption`` on the left, shortened by ``fit_text`` where it would run into the time."""
    draw.rectangle((0, 0, width, band), fill=BAND_RGB)
    text_font = font(max(8, round(band * 0.55)))
    pad = band * 0.35
    label = f"t = {time_s:5.2f} s"
    label_width = draw.textlength(label, font=text_font)
    draw.text((width - pad - label_width, band / 2), label, fill=BAND_TEXT_RGB, font=text_font, anchor="lm")
    if caption:
        text = fit_text(draw, caption, width - 3 * pad - label_width, text_font)
        draw.text((pad, band / 2), text, fill=BAND_TEXT_RGB, font=text_font, anchor="lm")


CAPTION_PARTS = " · "
"""Separates the parts of a caption ("joy: target ... · simulated human reads ..."); a caption too wide
for its band loses whole parts from the end before it is cut inside a part."""


def fit_text(
    draw: ImageDraw.ImageDraw,
    text: str,
    room: float,
    text_font: ImageFont.FreeTypeFont | ImageFont.ImageFont,
) -> str:
    """``text`` as it fits in ``room`` px: whole; else its leading `` · ``-separated parts that fit;
    else its first part cut with "…"."""
    if draw.textlength(text, font=text_font) <= room:
        return text
    parts = text.split(CAPTION_PARTS)
    for count in range(len(parts) - 1, 0, -1):
        shorter = CAPTION_PARTS.join(parts[:count])
        if draw.textlength(shorter, font=text_font) <= room:
            return shorter
    kept = parts[0]
    cut = kept
    while kept and draw.textlength(cut, font=text_font) > room:
        kept = kept[:-1]
        cut = kept + "…"
    return cut


def stack_frames(
    images: list[Image.Image],
    size: tuple[int, int],
    caption: str | None,
    *,
    header_fraction: float,
    header_rgb: tuple[int, int, int],
    text_rgb: tuple[int, int, int],
) -> Image.Image:
    """Frames of ``size`` stacked top to bottom under a caption header (none when caption is empty; the
    caption shortened by ``fit_text`` to the strip's width)."""
    width, height = size
    count = len(images)
    header = max(18, round(height * header_fraction)) if caption else 0
    strip = Image.new("RGB", (width, header + count * height + (count - 1) * STRIP_GAP), (255, 255, 255))
    if caption:
        draw = ImageDraw.Draw(strip)
        draw.rectangle((0, 0, width, header), fill=header_rgb)
        header_font = font(max(8, round(header * 0.55)))
        text = fit_text(draw, caption, width - 16, header_font)
        draw.text((8, header / 2), text, fill=text_rgb, font=header_font, anchor="lm")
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


def frame_times(trajectory: Trajectory, fps: float) -> FloatArray:
    """Times of the animation frames: every 1/fps s from 0, then the final time."""
    if not (math.isfinite(fps) and 0.0 < fps <= 100.0):
        raise InvalidInputError(f"fps must lie in (0, 100], got {fps!r}")
    count = math.ceil(trajectory.duration_s * fps - 1e-9)
    return np.append(np.arange(count) / fps, trajectory.duration_s)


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


@dataclass(frozen=True)
class SceneRenderer:
    """A robot's renderer from its one drawing (``scene``): single frames, frames in real time, a
    looping GIF and a PNG strip. A renderer module exposes the bound methods as its functions
    (``draw_frame = RENDERER.draw_frame``); ``size=None`` means ``default_size``."""

    scene: Scene
    default_size: tuple[int, int]
    strip_header_fraction: float
    """The strip's caption header, as a share of one frame's height (at least 18 px)."""
    strip_header_rgb: RGB = BACKGROUND_RGB
    strip_text_rgb: RGB = BAND_RGB

    def _size(self, size: tuple[int, int] | None) -> tuple[int, int]:
        return check_size(self.default_size if size is None else size)

    def draw_frame(
        self,
        trajectory: Trajectory,
        time_s: float,
        *,
        caption: str | None = None,
        size: tuple[int, int] | None = None,
    ) -> Image.Image:
        """One RGB frame of ``trajectory`` at ``time_s`` seconds (clamped to [0, duration])."""
        if not math.isfinite(time_s):
            raise InvalidInputError(f"time must be a finite number of seconds, got {time_s!r}")
        return self.scene(trajectory, float(time_s), caption, self._size(size))

    def frames(
        self,
        trajectory: Trajectory,
        fps: float = 20.0,
        size: tuple[int, int] | None = None,
        *,
        caption: str | None = None,
    ) -> list[Image.Image]:
        """Frames at ``fps`` in real time (see ``frame_times``)."""
        checked = self._size(size)
        return [self.scene(trajectory, float(t), caption, checked) for t in frame_times(trajectory, fps)]

    def write_gif(
        self,
        trajectory: Trajectory,
        path: str | Path,
        caption: str | None = None,
        *,
        fps: float = 20.0,
        size: tuple[int, int] | None = None,
        hold_s: float = 1.0,
    ) -> Path:
        """An animated, looping GIF in real time; the last frame is held ``hold_s`` seconds."""
        return save_gif(self.frames(trajectory, fps, size, caption=caption), path, fps=fps, hold_s=hold_s)

    def write_strip(
        self,
        trajectory: Trajectory,
        path: str | Path,
        frames: int = 6,
        caption: str | None = None,
        *,
        size: tuple[int, int] | None = None,
    ) -> Path:
        """A PNG of ``frames`` frames evenly spaced in time, stacked top to bottom, each labelled with
        its time, under a header with ``caption`` (none when the caption is empty)."""
        times = strip_times(trajectory.duration_s, frames)
        checked = self._size(size)
        images = [self.scene(trajectory, float(t), None, checked) for t in times]
        strip = stack_frames(
            images,
            checked,
            caption,
            header_fraction=self.strip_header_fraction,
            header_rgb=self.strip_header_rgb,
            text_rgb=self.strip_text_rgb,
        )
        return save_image(strip, path, format="PNG")
