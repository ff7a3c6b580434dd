"""Motions as terminal pictures: Pillow frames turned into rows of half-block cells.

Each terminal cell shows two pixels stacked: the character ``▀`` in the colour of the upper pixel on
a background of the lower one, so a widget of C columns and R rows shows a C x 2R image. Frames come
from the Pillow renderer the robot's registry entry names (VacuumBot: ``vadcli.render.vacuumbot``,
Cassie: ``vadcli.render.cassie``), drawn at terminal size and cut below its caption band (time and
progress are shown by the app instead); a robot without a renderer is drawn as its state channels over
time with a moving cursor.

An ``AnimationPreparer`` draws every frame of a query (and converts it to cells) in a background
thread, so the next query is ready while the person answers the current one.
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw
from rich.color import Color
from rich.segment import Segment
from rich.style import Style

from vadcli.errors import InvalidInputError
from vadcli.types import FloatArray, Trajectory

FrameDrawer = Callable[[Trajectory, float, tuple[int, int]], Image.Image]
"""(trajectory, time in s, (width, height) in px) -> an RGB image of exactly that size."""

HALF_BLOCK = "▀"
DEFAULT_FPS = 30.0
"""Frames per second of animation time that are precomputed (playback at speed 1 redraws this often)."""
MIN_RENDER_SIZE = (64, 48)
"""The Pillow renderers' smallest frame; smaller terminal areas are drawn at this size and shrunk."""

BACKGROUND_RGB = (247, 244, 237)
INK_RGB = (43, 45, 66)
CHANNEL_RGBS = (
    (231, 111, 81),
    (42, 157, 143),
    (69, 123, 157),
    (233, 196, 106),
    (156, 61, 42),
    (106, 76, 147),
    (38, 70, 83),
    (244, 162, 97),
)


# ------------------------------------------------------------------------------------ drawers
def _without_band(
    draw_frame: Callable[..., Image.Image], band_rgb: tuple[int, int, int], band_share: float
) -> FrameDrawer:
    """A drawer from a renderer whose frames start with a caption band of ``band_rgb`` (about
    ``band_share`` of the height, at least 16 px): draw taller by the band, then cut it off (the app
    shows the time and progress itself)."""

    def drawer(trajectory: Trajectory, time_s: float, size: tuple[int, int]) -> Image.Image:
        width, height = size
        render_width = max(width, MIN_RENDER_SIZE[0])
        render_height = max(height, MIN_RENDER_SIZE[1] - 16)
        band_guess = max(16, round(render_height * band_share * 1.15)) + 1
        full = draw_frame(trajectory, time_s, size=(render_width, render_height + band_guess)).convert("RGB")
        column = np.asarray(full)[:, 0, :]
        band = 0
        while band < column.shape[0] and tuple(int(v) for v in column[band]) == band_rgb:
            band += 1
        # The band's lower edge is antialiased: drop one more row.
        body = full.crop((0, min(band + 1, full.height - 1), full.width, full.height))
        if body.size != (width, height):
            body = body.resize((width, height), Image.Resampling.BOX)
        return body

    return drawer


def _channels_frame(trajectory: Trajectory, time_s: float, size: tuple[int, int]) -> Image.Image:
    """Any robot: every state channel, min-max scaled over the motion, against time, with a cursor."""
    width, height = size
    scale = 3
    big = (width * scale, height * scale)
    image = Image.new("RGB", big, BACKGROUND_RGB)
    draw = ImageDraw.Draw(image)
    times = trajectory.times
    span_t = max(float(times[-1]), 1e-9)
    t = float(np.clip(time_s, 0.0, times[-1]))
    pad = 2 * scale
    xs = pad + times / span_t * (big[0] - 2 * pad)
    for j in range(trajectory.states.shape[1]):
        values = trajectory.states[:, j]
        low, high = float(values.min()), float(values.max())
        scaled = np.full_like(values, 0.5) if high - low < 1e-12 else (values - low) / (high - low)
        ys = big[1] - pad - scaled * (big[1] - 2 * pad)
        draw.line(
            list(zip(xs.tolist(), ys.tolist(), strict=True)),
            fill=CHANNEL_RGBS[j % len(CHANNEL_RGBS)],
            width=max(1, scale),
        )
    cursor = pad + t / span_t * (big[0] - 2 * pad)
    draw.line((cursor, 0, cursor, big[1]), fill=INK_RGB, width=scale)
    return image.resize(size, Image.Resampling.BOX)


def drawer_for(robot: str) -> FrameDrawer:
    """The frame drawer of a robot: its registry entry's renderer without the caption band, or its
    state channels over time for a robot without a renderer."""
    from vadcli.registry import entry_for

    renderer = entry_for(robot).renderer_module()
    if renderer is None:
        return _channels_frame
    return _without_band(renderer.draw_frame, tuple(renderer.BAND_RGB), float(renderer.BAND_SHARE))


def preferred_rows(robot: str, columns: int) -> int | None:
    """How many rows the robot's picture needs at ``columns`` wide (None: as many as there are).

    The registry entry gives rows per column (VacuumBot's side view is 1280 px wide and about 350 px
    tall with the ground, so at two pixels per row it needs about 0.14 rows per column; more rows would
    only add sky).
    """
    from vadcli.registry import entry_for

    share = entry_for(robot).terminal_rows_per_column
    return None if share is None else max(6, math.ceil(columns * share) + 1)


def picture_description(robot: str) -> str:
    """What the animation of ``robot`` shows, in one line (for help screens)."""
    from vadcli.registry import entry_for

    return entry_for(robot).picture


# ------------------------------------------------------------------------------------ to cells
_STYLES: dict[int, Style] = {}
_STYLES_LOCK = threading.Lock()


def _style(key: int) -> Style:
    style = _STYLES.get(key)
    if style is None:
        upper, lower = key >> 24, key & 0xFFFFFF
        style = Style(
            color=Color.from_rgb(upper >> 16, (upper >> 8) & 0xFF, upper & 0xFF),
            bgcolor=Color.from_rgb(lower >> 16, (lower >> 8) & 0xFF, lower & 0xFF),
        )
        with _STYLES_LOCK:
            _STYLES[key] = style
    return style


CellRow = tuple[Segment, ...]


def image_to_cells(image: Image.Image) -> tuple[CellRow, ...]:
    """Rows of half-block segments for an RGB image of even height (runs of equal cells merged)."""
    array = np.asarray(image.convert("RGB"), dtype=np.int64)
    if array.shape[0] % 2:
        array = np.concatenate([array, array[-1:]], axis=0)
    packed = (array[..., 0] << 16) | (array[..., 1] << 8) | array[..., 2]
    keys = (packed[0::2] << 24) | packed[1::2]
    rows: list[CellRow] = []
    for row in keys:
        starts = np.flatnonzero(np.diff(row)) + 1
        bounds = [0, *starts.tolist(), row.shape[0]]
        rows.append(
            tuple(
                Segment(HALF_BLOCK * (end - start), _style(int(row[start])))
                for start, end in itertools.pairwise(bounds)
            )
        )
    return tuple(rows)


# ------------------------------------------------------------------------------------ animations
@dataclass(frozen=True)
class TerminalAnimation:
    """Every frame of one motion at one terminal size.

    frames: one tuple of cell rows (``rows`` of them, each ``columns`` cells wide) per time in ``times``.
    """

    key: str
    columns: int
    rows: int
    times: FloatArray
    frames: tuple[tuple[CellRow, ...], ...]
    build_s: float
    """Seconds it took to draw and convert every frame."""

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    def index_at(self, time_s: float) -> int:
        """The last frame whose time is <= ``time_s`` (clamped)."""
        index = int(np.searchsorted(self.times, time_s + 1e-9, side="right")) - 1
        return min(max(index, 0), len(self.frames) - 1)


def animation_times(duration_s: float, fps: float) -> FloatArray:
    count = max(1, math.ceil(duration_s * fps - 1e-9))
    return np.append(np.arange(count) / fps, duration_s)


def build_animation(
    key: str, trajectory: Trajectory, drawer: FrameDrawer, columns: int, rows: int, fps: float = DEFAULT_FPS
) -> TerminalAnimation:
    """Draw and convert every frame of ``trajectory`` for a ``columns`` x ``rows`` cell area."""
    if columns < 4 or rows < 2:
        raise InvalidInputError(f"an animation needs at least 4 x 2 cells, got {columns} x {rows}")
    start = time.perf_counter()
    times = animation_times(trajectory.duration_s, fps)
    size = (columns, rows * 2)
    frames = tuple(image_to_cells(drawer(trajectory, float(t), size)) for t in times)
    return TerminalAnimation(
        key=key,
        columns=columns,
        rows=rows,
        times=times,
        frames=frames,
        build_s=time.perf_counter() - start,
    )


class AnimationPreparer:
    """Builds animations in one background thread and keeps the last few (keyed by uid and size)."""

    def __init__(self, robot: str, *, fps: float = DEFAULT_FPS, keep: int = 8) -> None:
        self.drawer = drawer_for(robot)
        self.fps = fps
        self.keep = keep
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="vad-frames")
        self._futures: OrderedDict[tuple[str, int, int], Future[TerminalAnimation]] = OrderedDict()
        self._lock = threading.Lock()

    def request(self, key: str, trajectory: Trajectory, columns: int, rows: int) -> Future[TerminalAnimation]:
        """Start (or reuse) the build of an animation; returns its future at once."""
        cache_key = (key, columns, rows)
        with self._lock:
            future = self._futures.get(cache_key)
            if future is not None:
                self._futures.move_to_end(cache_key)
                return future
            future = self._pool.submit(build_animation, key, trajectory, self.drawer, columns, rows, self.fps)
            self._futures[cache_key] = future
            while len(self._futures) > self.keep:
                self._futures.popitem(last=False)
            return future

    def ready(self, key: str, columns: int, rows: int) -> bool:
        with self._lock:
            future = self._futures.get((key, columns, rows))
        return future is not None and future.done()

    def get(self, key: str, trajectory: Trajectory, columns: int, rows: int) -> TerminalAnimation:
        """The animation, waiting for its build if it is not ready yet."""
        return self.request(key, trajectory, columns, rows).result()

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
