"""Motions as terminal pictures: Pillow frames turned into rows of half-block cells.

Each terminal cell shows two pixels stacked: the character ``▀`` in the colour of the upper pixel on
a background of the lower one, so a widget of C columns and R rows shows a C x 2R image. Frames come
from the robot's Pillow renderer (VacuumBot: ``vadcli.render.vacuumbot``, drawn at terminal size and
cut below its caption band; time and progress are shown by the app instead), from
``vadcli.render.cassie`` when it exists, else from the drawings below (Cassie: top view with cones,
goal and path beside a side view of pelvis height and pitch; any other robot: its state channels over
time with a moving cursor).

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
from typing import Any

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
FAINT_RGB = (205, 200, 190)
TRACE_RGB = (69, 123, 157)
CONE_RGB = (244, 140, 6)
KEEPOUT_RGB = (250, 215, 160)
GOAL_RGB = (42, 157, 143)
PELVIS_RGB = (231, 111, 81)
LEG_RGB = (38, 70, 83)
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


def _vacuumbot_frame(trajectory: Trajectory, time_s: float, size: tuple[int, int]) -> Image.Image:
    """VacuumBot's side view (``vadcli.render.vacuumbot``) without its caption band."""
    from vadcli.render.vacuumbot import BAND_RGB, draw_frame

    return _without_band(draw_frame, BAND_RGB, 0.12)(trajectory, time_s, size)


def _cassie_frame(trajectory: Trajectory, time_s: float, size: tuple[int, int]) -> Image.Image:
    """Cassie: a top view (cones, keep-out circles, goal, path, pelvis with heading) on the left, and
    on the right a side view of the pelvis at its height and pitch above the floor, over traces of
    height and pitch in time with a cursor."""
    width, height = size
    scale = 3
    big = (width * scale, height * scale)
    image = Image.new("RGB", big, BACKGROUND_RGB)
    draw = ImageDraw.Draw(image)
    states = trajectory.states
    times = trajectory.times
    t = float(np.clip(time_s, 0.0, times[-1]))
    state = np.array([np.interp(t, times, states[:, j]) for j in range(states.shape[1])])
    params = trajectory.task.params
    goal = np.asarray(params.get("goal", states[-1, :2]), dtype=np.float64).reshape(-1)[:2]
    cones = np.asarray(params.get("cones", []), dtype=np.float64).reshape(-1, 2)
    keepout = 0.5384

    # Top view: fit start, goal, cones (with keep-out) and the path, keeping metres square.
    top_w = int(big[0] * 0.62)
    points = np.vstack([states[:, :2], goal[None], cones + keepout, cones - keepout, [[0.0, 0.0]]])
    low, high = points.min(axis=0) - 0.3, points.max(axis=0) + 0.3
    span = high - low
    pad = 2 * scale
    unit = min((top_w - 2 * pad) / span[0], (big[1] - 2 * pad) / span[1])
    origin_x = pad + ((top_w - 2 * pad) - unit * span[0]) / 2
    origin_y = pad + ((big[1] - 2 * pad) - unit * span[1]) / 2

    def top(p: Any) -> tuple[float, float]:
        return origin_x + (p[0] - low[0]) * unit, origin_y + (high[1] - p[1]) * unit

    for cone in cones:
        cx, cy = top(cone)
        r = keepout * unit
        draw.ellipse((cx - r, cy - r, cx + r, cy + r), fill=KEEPOUT_RGB)
        c = max(2.0 * scale, 0.15 * unit)
        draw.polygon([(cx, cy - c), (cx - c, cy + c * 0.8), (cx + c, cy + c * 0.8)], fill=CONE_RGB)
    gx, gy = top(goal)
    g = max(2.5 * scale, 0.12 * unit)
    draw.ellipse((gx - g, gy - g, gx + g, gy + g), outline=GOAL_RGB, width=max(2, scale))
    draw.ellipse((gx - g / 3, gy - g / 3, gx + g / 3, gy + g / 3), fill=GOAL_RGB)
    draw.line([top(p) for p in states[:, :2]], fill=FAINT_RGB, width=max(1, scale))
    past = [top(p) for p in states[times <= t, :2]] + [top(state[:2])]
    if len(past) >= 2:
        draw.line(past, fill=TRACE_RGB, width=max(2, scale))
    px, py = top(state[:2])
    yaw = float(state[8]) if state.shape[0] > 8 else 0.0
    r = max(2.5 * scale, 0.12 * unit)
    draw.ellipse((px - r, py - r, px + r, py + r), fill=PELVIS_RGB)
    draw.line((px, py, px + 2.2 * r * math.cos(yaw), py - 2.2 * r * math.sin(yaw)), fill=INK_RGB, width=scale)

    # Side view: floor, legs and a pelvis bar tilted by pitch at height z (0.65..1.0 m shown large).
    left = top_w + 2 * scale
    draw.line((left - scale, 0, left - scale, big[1]), fill=FAINT_RGB, width=1)
    side_h = int(big[1] * 0.55)
    floor_y = side_h - 2 * scale
    z = float(state[2]) if state.shape[0] > 2 else 0.9
    pitch = float(state[7]) if state.shape[0] > 7 else 0.0
    metre = (floor_y - 3 * scale) / 1.1
    cx = left + (big[0] - left) / 2
    hip_y = floor_y - z * metre
    draw.line((left, floor_y, big[0], floor_y), fill=INK_RGB, width=max(1, scale))
    half = 0.18 * metre
    dx, dy = half * math.cos(pitch), half * math.sin(pitch)
    for foot in (-0.12, 0.12):
        knee = (cx + foot * metre * 0.5 + 0.12 * metre, hip_y + z * metre * 0.5)
        draw.line([(cx, hip_y), knee, (cx + foot * metre, floor_y)], fill=LEG_RGB, width=max(2, scale))
    draw.line((cx - dx, hip_y + dy, cx + dx, hip_y - dy), fill=PELVIS_RGB, width=max(3, 2 * scale))

    # Traces of height (0.65..1.0 m) and pitch (+-15 deg) over the whole motion, with a cursor.
    plot_top, plot_bottom = side_h + scale, big[1] - scale
    span_t = max(times[-1], 1e-9)

    def trace(values: FloatArray, low_v: float, high_v: float, colour: tuple[int, int, int]) -> None:
        xs = left + (times / span_t) * (big[0] - left - scale)
        ys = plot_bottom - (np.clip(values, low_v, high_v) - low_v) / (high_v - low_v) * (
            plot_bottom - plot_top
        )
        draw.line(list(zip(xs.tolist(), ys.tolist(), strict=True)), fill=colour, width=max(1, scale))

    if states.shape[1] > 7:
        trace(states[:, 2], 0.65, 1.0, TRACE_RGB)
        trace(states[:, 7], -math.radians(15), math.radians(15), PELVIS_RGB)
    cursor = left + (t / span_t) * (big[0] - left - scale)
    draw.line((cursor, plot_top, cursor, plot_bottom), fill=INK_RGB, width=max(1, scale // 2))
    return image.resize(size, Image.Resampling.BOX)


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


def _external_cassie_drawer() -> FrameDrawer | None:
    """``vadcli.render.cassie`` (stick figure, top and side views) without its band, if it exists."""
    try:
        from vadcli.render import cassie as cassie_render
    except ImportError:
        return None
    draw_frame = getattr(cassie_render, "draw_frame", None)
    band_rgb = getattr(cassie_render, "BAND_RGB", None)
    if draw_frame is None or band_rgb is None:
        return None
    return _without_band(draw_frame, tuple(band_rgb), 0.1)


def drawer_for(robot: str) -> FrameDrawer:
    """The frame drawer of a robot (VacuumBot, Cassie; state channels for any other robot)."""
    if robot == "vacuumbot":
        return _vacuumbot_frame
    if robot == "cassie":
        return _external_cassie_drawer() or _cassie_frame
    return _channels_frame


def preferred_rows(robot: str, columns: int) -> int | None:
    """How many rows the robot's picture needs at ``columns`` wide (None: as many as there are).

    VacuumBot's side view is 1280 px wide and about 350 px tall with the ground, so at two pixels per
    row it needs about 0.14 rows per column; more rows would only add sky.
    """
    if robot == "vacuumbot":
        return max(6, math.ceil(columns * 0.14) + 1)
    return None


def picture_description(robot: str) -> str:
    """What the animation of ``robot`` shows, in one line (for help screens)."""
    if robot == "vacuumbot":
        return "side view: floor, cart, telescoping arm and the dust it must reach"
    if robot == "cassie":
        return "left: top view with cones, goal and path; right: side view of pelvis height and pitch"
    return "each state channel (scaled to its range) against time; the bar is now"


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
