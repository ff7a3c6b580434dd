"""Draw VacuumBot trajectories with Pillow: single frames, animated GIFs and PNG strips (no display).

Side view of the 1280 px wide world: a caption band on top (caption on the left, time on the right),
the floor near the bottom, the dust as a brown blob on the floor, a faint trace of the cart's path so
far, the cart (rounded body, two wheels, a shadow when it jumps) and its telescoping arm drawn from the
pivot to the tip given by the model's ``tip_position``. States are interpolated linearly in time
between waypoints. Frames are drawn at twice the size and box-filtered down, so edges are smooth while
the inside of every shape keeps its exact colour (``DUST_RGB``, ``CART_RGB``).
"""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw

from robots.vacuumbot.model import ARM_PIVOT_HEIGHT, CART_HEIGHT, CART_WIDTH, WORLD_WIDTH, tip_position
from vadcli.render.common import BACKGROUND_RGB, SceneRenderer, draw_caption_band, state_at
from vadcli.render.common import BAND_RGB as BAND_RGB  # part of this renderer's interface
from vadcli.render.common import frame_times as frame_times  # part of this renderer's interface
from vadcli.types import Trajectory

DEFAULT_SIZE = (640, 200)
VIEW_HEIGHT = 320.0
"""World height (px above the floor) that fits in the drawing area."""
SUPERSAMPLE = 2
BAND_SHARE = 0.12
"""The caption band's share of a frame's height (it is at least 16 px); the terminal drawer cuts
the band off."""

GROUND_RGB = (233, 226, 211)
FLOOR_RGB = (92, 84, 112)
TRACE_RGB = (168, 218, 220)
SHADOW_RGB = (214, 206, 190)
DUST_RGB = (127, 85, 57)
CART_RGB = (42, 157, 143)
CART_EDGE_RGB = (29, 111, 101)
STRIPE_RGB = (233, 196, 106)
WHEEL_RGB = (38, 70, 83)
HUB_RGB = (222, 226, 230)
ARM_RGB = (231, 111, 81)
ARM_INNER_RGB = (244, 162, 97)
JOINT_RGB = (156, 61, 42)

WHEEL_RADIUS = 14.0
WHEEL_OFFSET = 55.0
BODY_CLEARANCE = 10.0
"""The body is drawn from this height (px) above the cart's base, so a crouch stays above the floor."""
SLEEVE_LENGTH = 56.0
DUST_RADIUS = 9.0
VIEW_MARGIN = 12.0
"""World px kept beyond the cart, arm or dust where they widen the view past the world's edges."""


def view_range(trajectory: Trajectory) -> tuple[float, float]:
    """World x range (px) a frame shows: the 1280 px world, widened where the cart, its arm or the dust
    would leave it at any time (a cart may start anywhere in [-72, 1352] px, and its arm reaches
    126 px beyond its centre). One range per trajectory, so an animation does not zoom."""
    states = trajectory.states
    times = trajectory.times
    # Knots and three points inside each interval: the arm tip is not linear in the interpolated state.
    fine = np.interp(
        np.linspace(0.0, len(times) - 1.0, 4 * (len(times) - 1) + 1), np.arange(len(times)), times
    )
    x = np.interp(fine, times, states[:, 0])
    theta = np.interp(fine, times, states[:, 1])
    y = np.interp(fine, times, states[:, 2])
    tips = np.array(
        [tip_position(float(a), float(b), float(c))[0] for a, b, c in zip(x, theta, y, strict=True)]
    )
    dust_x = float(trajectory.task.params["dust_x"])
    dust_reach = 2.0 * DUST_RADIUS
    low = min(0.0, float(x.min()) - CART_WIDTH / 2.0, float(tips.min()), dust_x - dust_reach)
    high = max(WORLD_WIDTH, float(x.max()) + CART_WIDTH / 2.0, float(tips.max()), dust_x + dust_reach)
    margin = VIEW_MARGIN
    return (low - margin if low < 0.0 else low), (high + margin if high > WORLD_WIDTH else high)


class _Layout:
    """World (px, y up) to image (px, y down) mapping for one frame size and world x range
    (``view_range``), at the supersampled scale."""

    def __init__(self, size: tuple[int, int], x_range: tuple[float, float] = (0.0, WORLD_WIDTH)) -> None:
        width, height = size
        self.width, self.height = width * SUPERSAMPLE, height * SUPERSAMPLE
        self.band = max(16, round(height * BAND_SHARE)) * SUPERSAMPLE
        ground = max(8, round(height * 0.08)) * SUPERSAMPLE
        self.floor = self.height - ground
        x0, x1 = x_range
        self.scale = min(self.width / (x1 - x0), (self.floor - self.band) / VIEW_HEIGHT)
        self.left = (self.width - (x1 - x0) * self.scale) / 2.0 - x0 * self.scale

    def point(self, x: float, y: float) -> tuple[float, float]:
        return self.left + self.scale * x, self.floor - self.scale * y

    def length(self, value: float) -> float:
        return value * self.scale


def _draw_scene(
    trajectory: Trajectory, time_s: float, caption: str | None, size: tuple[int, int]
) -> Image.Image:
    layout = _Layout(size, _view_range(trajectory))
    image = Image.new("RGB", (layout.width, layout.height), BACKGROUND_RGB)
    draw = ImageDraw.Draw(image)
    s = layout.scale

    # Ground and floor line.
    draw.rectangle((0, layout.floor, layout.width, layout.height), fill=GROUND_RGB)
    draw.line((0, layout.floor, layout.width, layout.floor), fill=FLOOR_RGB, width=max(2, round(2.5 * s)))

    # Dust: a blob sitting on the floor with two specks beside it.
    dust_x = float(trajectory.task.params["dust_x"])
    cx, cy = layout.point(dust_x, DUST_RADIUS * 0.8)
    r = max(3.0 * SUPERSAMPLE, layout.length(DUST_RADIUS))
    draw.ellipse((cx - r, cy - r * 0.8, cx + r, cy + r * 0.8), fill=DUST_RGB)
    for dx, dy, rr in ((-1.6, -0.1, 0.35), (1.5, -0.3, 0.28)):
        draw.ellipse(
            (cx + dx * r - rr * r, cy - dy * r - rr * r, cx + dx * r + rr * r, cy - dy * r + rr * r),
            fill=DUST_RGB,
        )

    # Trace of the cart's centre so far.
    times = trajectory.times
    t = float(np.clip(time_s, 0.0, times[-1]))
    state = state_at(trajectory, t)
    past = trajectory.states[times < t]
    path = [layout.point(float(p[0]), float(p[2]) + CART_HEIGHT / 2.0) for p in past]
    path.append(layout.point(float(state[0]), float(state[2]) + CART_HEIGHT / 2.0))
    if len(path) >= 2:
        draw.line(path, fill=TRACE_RGB, width=max(2, round(3 * s)), joint="curve")

    x, theta, y = float(state[0]), float(state[1]), float(state[2])
    wheel_base = max(y, 0.0)

    # Shadow on the floor while airborne.
    if y > 1.0:
        spread = max(0.3, 1.0 - y / 300.0)
        half = CART_WIDTH / 2.0 * spread
        sx0, sy0 = layout.point(x - half, 0.0)
        sx1, _ = layout.point(x + half, 0.0)
        thick = max(2.0, layout.length(6.0 * spread))
        draw.ellipse((sx0, sy0 - thick, sx1, sy0 + thick), fill=SHADOW_RGB)

    # Body.
    bx0, by0 = layout.point(x - CART_WIDTH / 2.0, y + CART_HEIGHT)
    bx1, by1 = layout.point(x + CART_WIDTH / 2.0, y + BODY_CLEARANCE)
    edge = max(2, round(2.5 * s))
    draw.rounded_rectangle((bx0, by0, bx1, by1), radius=layout.length(18.0), fill=CART_EDGE_RGB)
    draw.rounded_rectangle(
        (bx0 + edge, by0 + edge, bx1 - edge, by1 - edge),
        radius=max(1.0, layout.length(18.0) - edge),
        fill=CART_RGB,
    )
    _, stripe_top = layout.point(0.0, y + 58.0)
    _, stripe_bottom = layout.point(0.0, y + 48.0)
    draw.rectangle((bx0 + edge, stripe_top, bx1 - edge, stripe_bottom), fill=STRIPE_RGB)

    # Wheels in front of the body.
    wr = layout.length(WHEEL_RADIUS)
    for side in (-1.0, 1.0):
        wx, wy = layout.point(x + side * WHEEL_OFFSET, wheel_base + WHEEL_RADIUS)
        draw.ellipse((wx - wr, wy - wr, wx + wr, wy + wr), fill=WHEEL_RGB)
        hub = wr * 0.38
        draw.ellipse((wx - hub, wy - hub, wx + hub, wy + hub), fill=HUB_RGB)

    # Telescoping arm: a thick sleeve from the pivot, a thinner rod out to the tip, a nozzle.
    pivot = layout.point(x, y + ARM_PIVOT_HEIGHT)
    tip_x, tip_y = tip_position(x, theta, y)
    tip = layout.point(tip_x, tip_y)
    extension = math.hypot(tip_x - x, tip_y - (y + ARM_PIVOT_HEIGHT))
    sleeve = min(SLEEVE_LENGTH, extension)
    sleeve_end = layout.point(x + sleeve * math.cos(theta), y + ARM_PIVOT_HEIGHT - sleeve * math.sin(theta))
    draw.line((pivot, tip), fill=ARM_INNER_RGB, width=max(2, round(7 * s)))
    draw.line((pivot, sleeve_end), fill=ARM_RGB, width=max(3, round(13 * s)))
    nozzle = max(2.0, layout.length(7.0))
    draw.ellipse((tip[0] - nozzle, tip[1] - nozzle, tip[0] + nozzle, tip[1] + nozzle), fill=ARM_RGB)
    joint = max(2.0, layout.length(9.0))
    draw.ellipse((pivot[0] - joint, pivot[1] - joint, pivot[0] + joint, pivot[1] + joint), fill=JOINT_RGB)

    draw_caption_band(draw, layout.width, layout.band, t, caption)
    return image.reduce(SUPERSAMPLE) if SUPERSAMPLE > 1 else image


_RANGES: dict[int, tuple[Trajectory, tuple[float, float]]] = {}


def _view_range(trajectory: Trajectory) -> tuple[float, float]:
    """``view_range``, memoised for the frames of one animation."""
    cached = _RANGES.get(id(trajectory))
    if cached is not None and cached[0] is trajectory:
        return cached[1]
    found = view_range(trajectory)
    _RANGES.clear()
    _RANGES[id(trajectory)] = (trajectory, found)
    return found


# The module's interface (``draw_frame``, ``frames``, ``write_gif``, ``write_strip``), shared with every
# renderer; only the drawing and the strip's header are VacuumBot's.
RENDERER = SceneRenderer(_draw_scene, DEFAULT_SIZE, strip_header_fraction=0.14)
draw_frame = RENDERER.draw_frame
frames = RENDERER.frames
write_gif = RENDERER.write_gif
write_strip = RENDERER.write_strip
