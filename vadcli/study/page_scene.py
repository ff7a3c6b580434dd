"""What a participant's page needs to draw a motion itself, for the robots whose drawing the page's
script knows (``PAGE_SCENES``, keyed by the registry's renderer module): the frame times, the state
interpolated at each (``vadcli.render.common.state_at``), and the task, view and geometry the Python
drawer uses, so that the page's frames look like the server's. The page then never waits for a PNG
sheet (whose drawing, under load, took seconds); robots not listed keep the sheet.

The page's drawer (``drawVacuumBot`` in ``static/study.js``) mirrors ``vadcli.render.vacuumbot``'s
``_draw_scene``: change one, change the other.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from vadcli.study.motion import MOTION_FPS, MOTION_SIZE
from vadcli.types import Trajectory


def vacuumbot_scene(trajectory: Trajectory) -> dict[str, Any]:
    """VacuumBot's scene: per frame its time (s), state (as ``state_at``: x, theta, y, ...) and arm tip
    (px, ``tip_position``); the waypoints (times, states) the trace follows; the dust's x; the view's
    world x range; the drawer's sizes (px) and colours (RGB)."""
    from robots.vacuumbot import model
    from vadcli.render import common
    from vadcli.render import vacuumbot as drawer

    times = common.frame_times(trajectory, MOTION_FPS)
    states = [common.state_at(trajectory, float(t)) for t in times]
    tips = [model.tip_position(float(s[0]), float(s[1]), float(s[2])) for s in states]
    low, high = drawer.view_range(trajectory)
    colours = {
        "background": common.BACKGROUND_RGB,
        "band": common.BAND_RGB,
        "band_text": common.BAND_TEXT_RGB,
        "ground": drawer.GROUND_RGB,
        "floor": drawer.FLOOR_RGB,
        "trace": drawer.TRACE_RGB,
        "shadow": drawer.SHADOW_RGB,
        "dust": drawer.DUST_RGB,
        "cart": drawer.CART_RGB,
        "cart_edge": drawer.CART_EDGE_RGB,
        "stripe": drawer.STRIPE_RGB,
        "wheel": drawer.WHEEL_RGB,
        "hub": drawer.HUB_RGB,
        "arm": drawer.ARM_RGB,
        "arm_inner": drawer.ARM_INNER_RGB,
        "joint": drawer.JOINT_RGB,
    }
    geometry = {
        "supersample": drawer.SUPERSAMPLE,
        "band_share": drawer.BAND_SHARE,
        "view_height": drawer.VIEW_HEIGHT,
        "cart_width": model.CART_WIDTH,
        "cart_height": model.CART_HEIGHT,
        "arm_pivot_height": model.ARM_PIVOT_HEIGHT,
        "wheel_radius": drawer.WHEEL_RADIUS,
        "wheel_offset": drawer.WHEEL_OFFSET,
        "body_clearance": drawer.BODY_CLEARANCE,
        "sleeve_length": drawer.SLEEVE_LENGTH,
        "dust_radius": drawer.DUST_RADIUS,
    }
    return {
        "drawer": "vacuumbot",
        "width": MOTION_SIZE[0],
        "height": MOTION_SIZE[1],
        "times": [float(t) for t in times],
        "states": [[float(v) for v in s] for s in states],
        "tips": [[float(x), float(y)] for x, y in tips],
        "waypoint_times": [float(t) for t in trajectory.times],
        "waypoint_states": [[float(v) for v in s] for s in trajectory.states],
        "dust_x": float(trajectory.task.params["dust_x"]),
        "view": [float(low), float(high)],
        "geometry": geometry,
        "colours": {name: list(rgb) for name, rgb in colours.items()},
    }


PAGE_SCENES: dict[str, Callable[[Trajectory], dict[str, Any]]] = {
    "vadcli.render.vacuumbot": vacuumbot_scene,
}
"""Renderer module (the registry entry's ``renderer``) -> the scene its page drawer takes."""


def page_draws(renderer: str | None) -> bool:
    """Whether the page draws the motions of robots drawn by ``renderer`` (so nobody draws PNGs ahead)."""
    return renderer in PAGE_SCENES


def page_scene(renderer: str | None, trajectory: Trajectory) -> dict[str, Any] | None:
    """The scene the page draws ``trajectory`` from, or None where the page shows the PNG sheet."""
    build = PAGE_SCENES.get(renderer) if renderer is not None else None
    return None if build is None else build(trajectory)
