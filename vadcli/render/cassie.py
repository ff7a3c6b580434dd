"""Draw and export Cassie trajectories: a kinematic stick figure, GIFs, PNG strips, CSV and motion.csv.

The stick figure is for looking at, not physics: a pelvis bar and two legs of two 0.5 m links. Each
stance phase (6 intervals) has one stance foot, fixed where the model placed it
(``Cassie.foot_positions``) and shifted sideways by the hip half-width so the legs do not overlap; the
legs alternate, the swing foot travels on an arc (0.1 m high) from its previous placement to its next,
and the knee follows by two-link inverse kinematics (knee bent forward, in the plane of the leg and
the heading).

A frame has a caption band (caption left, time right) and two panels: left, the **top view** (world
x right, y up) with the cones' keep-out circles, the goal and its 5 cm tolerance, the planned path and
the footprints so far; right, the **side view** of the vertical plane through the start and the goal
(horizontal: distance along start -> goal; vertical: height), where lean and crouch show.

``export_csv`` writes the pelvis trajectory with a header; ``export_motion_csv`` writes the release's
headerless 21-row ``motion.csv``, the layout the Blender rig of the authors' public code reads
(Sripathy et al., IROS 2022).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from robots.cassie.model import (
    CONE_RADIUS,
    GOAL_TOLERANCE,
    STEPS_PER_PHASE,
    Cassie,
)
from vadcli.atomic import replacing
from vadcli.errors import InvalidInputError
from vadcli.render.common import (
    BACKGROUND_RGB,
    SceneRenderer,
    draw_caption_band,
    output_path,
    state_at,
)
from vadcli.render.common import BAND_RGB as BAND_RGB  # part of this renderer's interface
from vadcli.render.common import font as _font
from vadcli.render.common import frame_times as frame_times  # part of this renderer's interface
from vadcli.types import FloatArray, Trajectory

DEFAULT_SIZE = (640, 256)
SUPERSAMPLE = 2
BAND_SHARE = 0.1
"""The caption band's share of a frame's height (it is at least 16 px); the terminal drawer cuts
the band off."""
THIGH = 0.5
SHIN = 0.5
HIP_HALF_WIDTH = 0.135
"""Half the distance between Cassie's hips (m), visual only."""
STEP_HEIGHT = 0.1
"""Apex of the swing foot's arc (m)."""
TORSO = 0.35
"""Drawn length of the torso above the pelvis in the side view (m)."""
HEADING = 0.25
"""Drawn length of the heading tick ahead of the pelvis in the top view (m)."""

PANEL_RGB = (255, 253, 248)
GRID_RGB = (228, 222, 210)
CONE_RGB = (244, 162, 97)
KEEP_OUT_RGB = (252, 226, 204)
KEEP_OUT_EDGE_RGB = (231, 111, 81)
GOAL_RGB = (42, 157, 143)
PATH_RGB = (190, 205, 214)
TRACE_RGB = (69, 123, 157)
FOOT_RGB = (120, 110, 140)
PELVIS_RGB = (29, 53, 87)
LEFT_LEG_RGB = (230, 57, 70)
RIGHT_LEG_RGB = (69, 123, 157)
GROUND_RGB = (92, 84, 112)
TEXT_RGB = (90, 90, 100)

MOTION_ROWS = 21
"""Rows of the release's motion.csv: time, 6 pelvis, 7 per leg (left, then right)."""
CSV_COLUMNS = (
    "time_s",
    "x_m",
    "y_m",
    "z_m",
    "dx_m_s",
    "dy_m_s",
    "dz_m_s",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
    "droll_rad_s",
    "dpitch_rad_s",
    "dyaw_rad_s",
)
"""Columns of ``export_csv``: the time and the 12 pelvis states in ``STATE_NAMES`` order, SI units
(angles in radians)."""

_CASSIE = Cassie()


# -------------------------------------------------------------------------------- kinematics
def _rotation(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Body-to-world rotation Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@dataclass(frozen=True)
class LegPose:
    """Both legs at one instant (world coordinates, m): index 0 is the left leg, 1 the right."""

    hips: FloatArray
    """(2, 3)"""
    knees: FloatArray
    """(2, 3)"""
    feet: FloatArray
    """(2, 3)"""
    rotation: FloatArray
    """(3, 3) pelvis body-to-world rotation."""


class Gait:
    """Foot placements of a trajectory and the stick figure's legs at any time."""

    def __init__(self, trajectory: Trajectory) -> None:
        self.trajectory = trajectory
        states = trajectory.states
        steps = trajectory.steps
        feet = _CASSIE.foot_positions(states)  # (P, 2), centred under the pelvis
        phases = feet.shape[0]
        # Where the next foot would land after the last phase: the touchdown rule at the final knot.
        last = _CASSIE.touchdown_foot(states[-1])
        centres = np.vstack([feet, last[None, :]])
        touchdown_knots = [min(STEPS_PER_PHASE * j, steps) for j in range(phases + 1)]
        yaws = states[touchdown_knots, 8]
        lefts = np.stack([-np.sin(yaws), np.cos(yaws)], axis=1)
        # Phase j's stance leg is j % 2 (0 left); it stands at centre j shifted to its own side.
        sides = np.array([1.0 if j % 2 == 0 else -1.0 for j in range(phases + 1)])
        self.placements = centres + HIP_HALF_WIDTH * sides[:, None] * lefts
        start_left = -np.array([-math.sin(states[0, 8]), math.cos(states[0, 8])])
        self.start_right = states[0, :2] + HIP_HALF_WIDTH * start_left
        self.phase_times = trajectory.times[touchdown_knots]
        self.phases = phases

    def foot(self, leg: int, time_s: float) -> FloatArray:
        """World position (3,) of ``leg``'s foot (0 left, 1 right)."""
        times = self.phase_times
        t = float(np.clip(time_s, 0.0, times[-1]))
        phase = int(np.clip(np.searchsorted(times, t, side="right") - 1, 0, self.phases - 1))
        if phase % 2 == leg:  # stance
            xy = self.placements[phase]
            return np.array([xy[0], xy[1], 0.0])
        start = self.placements[phase - 1] if phase >= 1 else self.start_right
        end = self.placements[phase + 1]
        span = max(times[phase + 1] - times[phase], 1e-9)
        s = float(np.clip((t - times[phase]) / span, 0.0, 1.0))
        blend = s * s * (3 - 2 * s)
        xy = (1 - blend) * start + blend * end
        return np.array([xy[0], xy[1], STEP_HEIGHT * math.sin(math.pi * s)])

    def pose(self, time_s: float) -> LegPose:
        state = state_at(self.trajectory, time_s)
        rotation = _rotation(state[6], state[7], state[8])
        pelvis = state[:3]
        hips, knees, feet = [], [], []
        for leg, side in ((0, 1.0), (1, -1.0)):
            hip = pelvis + rotation @ np.array([0.0, side * HIP_HALF_WIDTH, 0.0])
            foot = self.foot(leg, time_s)
            hips.append(hip)
            feet.append(foot)
            knees.append(_knee(hip, foot, rotation[:, 0]))
        return LegPose(np.array(hips), np.array(knees), np.array(feet), rotation)


def _knee(hip: FloatArray, foot: FloatArray, forward: FloatArray) -> FloatArray:
    """Two-link IK: the knee, bent towards ``forward``, for a leg from ``hip`` to ``foot``."""
    leg = foot - hip
    length = float(np.linalg.norm(leg))
    reach = 0.999 * (THIGH + SHIN)
    if length > reach:
        leg = leg * (reach / length)
        length = reach
    axis = leg / max(length, 1e-9)
    bend = forward - (forward @ axis) * axis
    if np.linalg.norm(bend) < 1e-9:
        bend = np.array([1.0, 0.0, 0.0]) - axis[0] * axis
    bend = bend / np.linalg.norm(bend)
    along = (THIGH**2 - SHIN**2 + length**2) / (2 * max(length, 1e-9))
    out = math.sqrt(max(THIGH**2 - along**2, 0.0))
    return hip + along * axis + out * bend


# ------------------------------------------------------------------------------------ drawing
class _View:
    """An affine world-to-pixel map into a panel with equal scale on both axes."""

    def __init__(
        self, box: tuple[float, float, float, float], bounds: tuple[float, float, float, float]
    ) -> None:
        left, top, right, bottom = box
        x0, x1, y0, y1 = bounds
        self.scale = min((right - left) / max(x1 - x0, 1e-9), (bottom - top) / max(y1 - y0, 1e-9))
        self.cx = (left + right) / 2 - self.scale * (x0 + x1) / 2
        self.cy = (top + bottom) / 2 + self.scale * (y0 + y1) / 2

    def point(self, x: float, y: float) -> tuple[float, float]:
        return self.cx + self.scale * x, self.cy - self.scale * y


def _top_bounds(trajectory: Trajectory, gait: Gait) -> tuple[float, float, float, float]:
    """World (x0, x1, y0, y1) the top view must hold at every time: the path, every foot placement,
    the legs (hips, knees, feet) and the heading tick at each knot and half-knot, the goal with its
    tolerance circle and the cones with their keep-out circles, plus a margin for the markers that are
    drawn in pixels (pelvis dot, goal cross)."""
    points = [trajectory.states[:, :2], gait.placements, gait.start_right[None, :]]
    knots = trajectory.times
    for time_s in np.concatenate([knots, (knots[:-1] + knots[1:]) / 2]):
        pose = gait.pose(float(time_s))
        points += [pose.hips[:, :2], pose.knees[:, :2], pose.feet[:, :2]]
    yaw = trajectory.states[:, 8]
    points.append(trajectory.states[:, :2] + HEADING * np.stack([np.cos(yaw), np.sin(yaw)], axis=1))
    goal = _CASSIE.goal(trajectory.task)
    points += [goal[None, :] - GOAL_TOLERANCE, goal[None, :] + GOAL_TOLERANCE]
    cones = _CASSIE.cones(trajectory.task)
    points += [cones - CONE_RADIUS, cones + CONE_RADIUS]
    every = np.vstack(points)
    low, high = every.min(axis=0), every.max(axis=0)
    margin = 0.25
    return low[0] - margin, high[0] + margin, low[1] - margin, high[1] + margin


def _draw_top(
    draw: ImageDraw.ImageDraw, view: _View, trajectory: Trajectory, gait: Gait, t: float, unit: float
) -> None:
    task = trajectory.task
    for cx, cy in _CASSIE.cones(task):
        x0, y0 = view.point(cx - CONE_RADIUS, cy + CONE_RADIUS)
        x1, y1 = view.point(cx + CONE_RADIUS, cy - CONE_RADIUS)
        draw.ellipse(
            (x0, y0, x1, y1), fill=KEEP_OUT_RGB, outline=KEEP_OUT_EDGE_RGB, width=max(1, round(unit))
        )
        px, py = view.point(cx, cy)
        r = max(3 * unit, 0.0625 * view.scale)
        draw.polygon([(px, py - 1.6 * r), (px - r, py + r), (px + r, py + r)], fill=CONE_RGB)
    gx, gy = _CASSIE.goal(task)
    x0, y0 = view.point(gx - GOAL_TOLERANCE, gy + GOAL_TOLERANCE)
    x1, y1 = view.point(gx + GOAL_TOLERANCE, gy - GOAL_TOLERANCE)
    draw.ellipse((x0, y0, x1, y1), outline=GOAL_RGB, width=max(1, round(unit)))
    px, py = view.point(gx, gy)
    arm = 5 * unit
    draw.line((px - arm, py - arm, px + arm, py + arm), fill=GOAL_RGB, width=max(1, round(1.5 * unit)))
    draw.line((px - arm, py + arm, px + arm, py - arm), fill=GOAL_RGB, width=max(1, round(1.5 * unit)))

    states, times = trajectory.states, trajectory.times
    path = [view.point(float(s[0]), float(s[1])) for s in states]
    draw.line(path, fill=PATH_RGB, width=max(1, round(1.5 * unit)), joint="curve")
    state = state_at(trajectory, t)
    done = [view.point(float(s[0]), float(s[1])) for s in states[times < t]]
    done.append(view.point(float(state[0]), float(state[1])))
    if len(done) >= 2:
        draw.line(done, fill=TRACE_RGB, width=max(1, round(2 * unit)), joint="curve")
    landed = gait.placements[: int(np.searchsorted(gait.phase_times, t, side="right"))]
    for fx, fy in landed:
        qx, qy = view.point(float(fx), float(fy))
        r = 2 * unit
        draw.ellipse((qx - r, qy - r, qx + r, qy + r), fill=FOOT_RGB)

    pose = gait.pose(t)
    for leg, colour in ((0, LEFT_LEG_RGB), (1, RIGHT_LEG_RGB)):
        chain = [
            view.point(float(p[0]), float(p[1])) for p in (pose.hips[leg], pose.knees[leg], pose.feet[leg])
        ]
        draw.line(chain, fill=colour, width=max(1, round(2 * unit)), joint="curve")
    hips = [view.point(float(p[0]), float(p[1])) for p in pose.hips]
    draw.line(hips, fill=PELVIS_RGB, width=max(2, round(4 * unit)))
    px, py = view.point(float(state[0]), float(state[1]))
    heading = view.point(
        float(state[0] + HEADING * math.cos(state[8])), float(state[1] + HEADING * math.sin(state[8]))
    )
    draw.line((px, py, *heading), fill=PELVIS_RGB, width=max(1, round(2 * unit)))
    r = 4 * unit
    draw.ellipse((px - r, py - r, px + r, py + r), fill=PELVIS_RGB)


def _draw_side(
    draw: ImageDraw.ImageDraw,
    box: tuple[float, float, float, float],
    trajectory: Trajectory,
    gait: Gait,
    t: float,
    unit: float,
) -> None:
    goal = _CASSIE.goal(trajectory.task)
    direction = goal / max(float(np.linalg.norm(goal)), 1e-9)
    along = np.concatenate([trajectory.states[:, :2] @ direction, gait.placements @ direction])
    start = min(float(along.min()), 0.0) - 0.4
    end = max(float(along.max()), float(np.linalg.norm(goal))) + 0.4
    view = _View(box, (start, end, -0.05, 1.35))
    gx0, gy0 = view.point(start, 0.0)
    gx1, _ = view.point(end, 0.0)
    draw.line((gx0, gy0, gx1, gy0), fill=GROUND_RGB, width=max(1, round(2 * unit)))
    for height in (0.7, 1.0):
        hx0, hy = view.point(start, height)
        hx1, _ = view.point(end, height)
        draw.line((hx0, hy, hx1, hy), fill=GRID_RGB, width=max(1, round(unit)))
        draw.text(
            (hx0 + 2 * unit, hy - 2 * unit),
            f"{height:.1f} m",
            fill=TEXT_RGB,
            font=_font(round(9 * unit)),
            anchor="lb",
        )
    goal_point = view.point(float(np.linalg.norm(goal)), 0.0)
    arm = 5 * unit
    draw.line(
        (goal_point[0], goal_point[1] - 2 * arm, goal_point[0], goal_point[1]),
        fill=GOAL_RGB,
        width=max(1, round(2 * unit)),
    )

    def project(p: FloatArray) -> tuple[float, float]:
        return view.point(float(p[:2] @ direction), float(p[2]))

    heights = [project(s[:3]) for s in trajectory.states]
    draw.line(heights, fill=PATH_RGB, width=max(1, round(1.5 * unit)), joint="curve")
    state = state_at(trajectory, t)
    pose = gait.pose(t)
    for leg, colour in ((1, RIGHT_LEG_RGB), (0, LEFT_LEG_RGB)):
        chain = [project(p) for p in (pose.hips[leg], pose.knees[leg], pose.feet[leg])]
        draw.line(chain, fill=colour, width=max(2, round(3 * unit)), joint="curve")
    pelvis = state[:3]
    top = pelvis + pose.rotation @ np.array([0.0, 0.0, TORSO])
    draw.line((*project(pelvis), *project(top)), fill=PELVIS_RGB, width=max(3, round(6 * unit)))
    px, py = project(pelvis)
    r = 5 * unit
    draw.ellipse((px - r, py - r, px + r, py + r), fill=PELVIS_RGB)


def _draw_scene(
    trajectory: Trajectory, time_s: float, caption: str | None, size: tuple[int, int]
) -> Image.Image:
    if trajectory.task.robot != Cassie.spec.name:
        raise InvalidInputError(f"the Cassie renderer cannot draw a {trajectory.task.robot!r} trajectory")
    width, height = size[0] * SUPERSAMPLE, size[1] * SUPERSAMPLE
    unit = SUPERSAMPLE * max(0.5, min(size) / 256)
    image = Image.new("RGB", (width, height), BACKGROUND_RGB)
    draw = ImageDraw.Draw(image)
    band = max(16, round(size[1] * BAND_SHARE)) * SUPERSAMPLE
    t = float(np.clip(time_s, 0.0, trajectory.duration_s))
    gait, bounds = _gait(trajectory)
    pad = 4 * SUPERSAMPLE
    split = width // 2
    top_box = (pad, band + pad, split - pad, height - pad)
    side_box = (split + pad, band + pad, width - pad, height - pad)
    for box in (top_box, side_box):
        draw.rectangle(box, fill=PANEL_RGB, outline=GRID_RGB, width=max(1, round(unit)))
    inner = 6 * SUPERSAMPLE
    top_inner = (top_box[0] + inner, top_box[1] + inner, top_box[2] - inner, top_box[3] - inner)
    _draw_top(draw, _View(top_inner, bounds), trajectory, gait, t, unit)
    side_inner = (side_box[0] + inner, side_box[1] + inner, side_box[2] - inner, side_box[3] - inner)
    _draw_side(draw, side_inner, trajectory, gait, t, unit)
    small = _font(max(8, round(9 * unit)))
    draw.text((top_box[0] + 3 * unit, top_box[1] + 2 * unit), "top view", fill=TEXT_RGB, font=small)
    draw.text(
        (side_box[0] + 3 * unit, side_box[1] + 2 * unit),
        "side view (start -> goal)",
        fill=TEXT_RGB,
        font=small,
    )

    draw_caption_band(draw, width, band, t, caption)
    return image.reduce(SUPERSAMPLE) if SUPERSAMPLE > 1 else image


_GAITS: dict[int, tuple[Trajectory, Gait, tuple[float, float, float, float]]] = {}


def _gait(trajectory: Trajectory) -> tuple[Gait, tuple[float, float, float, float]]:
    """The trajectory's Gait and top-view bounds, memoised for the frames of one animation (one view
    for every frame, so the picture does not zoom)."""
    cached = _GAITS.get(id(trajectory))
    if cached is not None and cached[0] is trajectory:
        return cached[1], cached[2]
    gait = Gait(trajectory)
    bounds = _top_bounds(trajectory, gait)
    _GAITS.clear()
    _GAITS[id(trajectory)] = (trajectory, gait, bounds)
    return gait, bounds


# The module's interface (``draw_frame``, ``frames``, ``write_gif``, ``write_strip``), shared with every
# renderer; only the drawing and the strip's header are Cassie's.
RENDERER = SceneRenderer(_draw_scene, DEFAULT_SIZE, strip_header_fraction=0.1)
draw_frame = RENDERER.draw_frame
frames = RENDERER.frames
write_gif = RENDERER.write_gif
write_strip = RENDERER.write_strip


# ------------------------------------------------------------------------------------ exports
def export_csv(trajectory: Trajectory, path: str | Path) -> Path:
    """The pelvis trajectory, one row per knot (T + 1 rows), columns ``CSV_COLUMNS`` with a header."""
    target = output_path(path)
    with replacing(target) as temporary, temporary.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(CSV_COLUMNS)
        for time_s, state in zip(trajectory.times, trajectory.states, strict=True):
            writer.writerow([f"{time_s:.6f}", *(f"{v:.9g}" for v in state)])
    return target


# Offsets that map our two-link legs onto Cassie's motor angles: standing at 0.825 m with the foot
# under the hip gives the gait library's typical pose [0.015, 0, 0.73, -1.63, -1.82] (§5.1).
_NOMINAL_BEND = math.pi - 2 * math.asin(0.825 / 2 / THIGH)
_NOMINAL_FLEXION = _NOMINAL_BEND / 2
_KNEE_SPRING_OFFSET = math.radians(13.0)


def joint_angles(trajectory: Trajectory) -> FloatArray:
    """Shape (T + 1, 14): approximate [hip abduction, hip rotation, hip flexion, knee, knee-to-shin,
    ankle, toe] of the left then the right leg at every knot, from the stick figure.

    Not Cassie's real leg kinematics (a four-bar with springs): the two-link IK angles are offset so
    the nominal stance matches the gait library; knee-to-shin is 0 and ankle = 13 deg - knee, the
    release's rigid-spring rule.
    """
    gait = Gait(trajectory)
    out = np.zeros((trajectory.steps + 1, 14))
    for k, time_s in enumerate(trajectory.times):
        pose = gait.pose(float(time_s))
        for leg, side in ((0, 1.0), (1, -1.0)):
            thigh_world = pose.knees[leg] - pose.hips[leg]
            leg_world = pose.feet[leg] - pose.hips[leg]
            thigh = pose.rotation.T @ thigh_world
            body_leg = pose.rotation.T @ leg_world
            abduction = 0.015 + math.atan2(-side * body_leg[1], -body_leg[2])
            flexion = math.atan2(thigh[0], -thigh[2])
            length = min(float(np.linalg.norm(leg_world)), 0.999 * (THIGH + SHIN))
            interior = math.acos(np.clip((THIGH**2 + SHIN**2 - length**2) / (2 * THIGH * SHIN), -1.0, 1.0))
            bend = math.pi - interior
            knee = -1.63 - (bend - _NOMINAL_BEND)
            hip_flexion = 0.73 + (flexion - _NOMINAL_FLEXION)
            out[k, 7 * leg : 7 * leg + 7] = [
                abduction,
                0.0,
                hip_flexion,
                knee,
                0.0,
                _KNEE_SPRING_OFFSET - knee,
                -1.82,
            ]
    return out


def export_motion_csv(trajectory: Trajectory, path: str | Path) -> Path:
    """The release's ``motion.csv`` layout: no header, 21 rows x (T + 1) columns, one column per knot.

    Row 0 time (s; true times, without the release's x grid/(grid-1) stretch); rows 1-6 pelvis x, y,
    z, roll, pitch, yaw; rows 7-13 the left leg and 14-20 the right leg, each [hip abduction, hip
    rotation, hip flexion, knee, knee-to-shin, ankle, toe] (rad, approximate: ``joint_angles``).
    """
    rows = np.vstack(
        [
            trajectory.times[None, :],
            trajectory.states[:, [0, 1, 2, 6, 7, 8]].T,
            joint_angles(trajectory).T,
        ]
    )
    assert rows.shape[0] == MOTION_ROWS
    target = output_path(path)
    with replacing(target) as temporary, temporary.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        for row in rows:
            writer.writerow([f"{v:.9g}" for v in row])
    return target
