"""Cassie's mathematics: a reduced-order pelvis model, its constraints, cost, features and simulated human.

State ``[x, y, z, dx, dy, dz, roll, pitch, yaw, droll, dpitch, dyaw]`` (m, m/s, rad, rad/s); the six
controls are the pelvis accelerations. A task is a goal on the floor and two cones; Cassie starts at
the origin standing at z = 0.98 and must walk to the goal (softly: a penalty, success within 5 cm)
around the cones in a free final time T in [t_min, 4 t_min], t_min = 0.5 + ||goal||, on a grid of
K = 6 * round(2 t_min / 0.3) equal intervals (dt = T / K, 0.05 s at T = 2 t_min).

Every formula below is written once, over rows of knots, and evaluated both on numpy arrays (to
check a returned solution, to compute features) and on CasADi SX matrices (inside the NLP).

Deliberate choices against the authors' release (research/anchor_cassie.md):

* **Dynamics: an honest double integrator.** The release's "SLIP" spring term evaluates to NaN
  (``math.sqrt`` on a symbol) and CasADi simplifies it away, leaving ``x'' = (x - p_x) + u``; the
  inputs never approach their bounds, so the spring is only a reparametrisation of u (§1.3: a pure
  double integrator gives the same optimum to 1e-9). We say what we solve: ``q'' = u``, with u the
  net pelvis acceleration (gravity compensated by the legs).
* **Integration: exact zero-order hold.** ``q+ = q + dt v + dt^2/2 u``, ``v+ = v + dt u``: exact for
  piecewise-constant accelerations, so a stored trajectory is a true solution of the model (the
  release's "lagged trapezoid" averaged the current and the *previous* derivative).
* **Foot placement kept, rotated by yaw.** Every 6 intervals the stance foot moves, at the
  touchdown knot, by the release's touchdown regressions (leg length, leg pitch and abduction from
  height and body-frame velocity); we rotate that step into the world with the heading (yaw). The
  release rotated it with roll (index 6), a bug its optimiser exploited by pushing roll to +-5 deg;
  ``CassieParameters.step_heading="roll"`` reproduces it. The regressions give the leg's horizontal
  vector *from the foot to the pelvis* at touchdown (it points backwards when walking fast, so the
  foot lands ahead of the pelvis, as a stable gait needs); the release's sign is not documented.
  The leg-length constraint (pelvis within 1 m of the stance foot) holds at every knot.
* **Gait-library hull: hard, as facets.** The release wrote (local v_x, local v_y, z) as a convex
  combination of 24 vertices with a penalised slack (24 extra variables per knot); we use the same 24
  vertices (§2.1) as our own constants, turned into the hull's 21 facets at import, and require
  ``A [v_x, v_y, z] <= b`` at every knot: no slack, no weights, the same set.
* **Cones: hard circles.** Keep-out radius 0.5384 m (cone half-diagonal + robot radius 0.4 + margin
  0.05), as a hard ``||p - c||^2 >= r^2`` at every knot. The release used a power-4 superellipse (a
  rounded square) with a quadratically penalised slack, which lets the pelvis into the keep-out.
* **Goal: soft, fixed typo.** ``1e6 ||p_K - g||^2 + 1e4 (||v_K||^2 + ||w_K||^2)``: reach the goal and
  come to rest; final height and angles are free (the release penalised final roll at 1e6, most
  likely a typo for yaw, which is itself irrelevant once the walk is aligned with the heading).
* **Base cost: the release's terms, integrated.** Per interval ``|u|^2 + 0.5 |v|^2 + 0.25 |w|^2 +
  0.1 v_lat^2 + 1e3 (v_lat^2 + max(-v_fwd, 0)^2)`` (the last term forbids sideways and backward
  walking) weighted by ``dt / 0.05`` (a quadrature of the running cost, equal to the release's plain
  sum at the nominal step, but independent of the grid and honest about a free T), plus 1e3 T. The
  release's ``0 ** (z - 0.98)^2`` height term (NaN gradient on CasADi >= 3.7) is dropped: its
  intended weight was 0.
* **Features: normalised, translation invariant.** Per waypoint 1..K: z scaled to [-1, 1] over
  [0.65, 1.0], the velocities, angles and rates divided by their bounds, yaw as (cos, sin), and
  dt / 0.1 (12 numbers). The release fed raw world coordinates (x, y up to +-2 m next to values of
  1e-2); position is task geometry, not style, and the simulated human never reads it, so it is out.
* **Yaw bound +-2 pi** (the release: +-pi), so a path around a cone never hits the wrap-around;
  features only see cos/sin of yaw.
* **Kept as in the release:** the start (origin, z = 0.98, at rest, facing +x: ``start_yaw`` 0, so
  with the alignment cost and 30 deg/s the robot first turns towards the goal), the state bounds, the
  free final time and its bounds, the grid rule, the task sampler and the simulated human (on
  waypoints 1..K; the release used 16-20 sub-sampled knots). ``CassieParameters.phases`` fixes the
  grid for every task instead (one NLP to build rather than up to five).
* **Warm start:** the release interpolated a straight line through the cones; ``initial_guess`` turns
  in place, then walks a path pushed out of the keep-out circles, rolled out exactly (feasible
  dynamics, no NaN anywhere: the NLP has no ``**``, ``sqrt`` or ``math.*`` on symbols).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations
from typing import Any, Literal

import casadi as ca
import numpy as np

from robots.base import FeatureTransform, RobotSpec
from vadcli.errors import InvalidInputError
from vadcli.types import VAD, FloatArray, Task, Trajectory

DEG = math.pi / 180.0

STATE_NAMES = ("x", "y", "z", "dx", "dy", "dz", "roll", "pitch", "yaw", "droll", "dpitch", "dyaw")
CONTROL_NAMES = ("ddx", "ddy", "ddz", "ddroll", "ddpitch", "ddyaw")
FEATURE_NAMES = (
    "height",
    "dx",
    "dy",
    "dz",
    "roll",
    "pitch",
    "cos_yaw",
    "sin_yaw",
    "droll",
    "dpitch",
    "dyaw",
    "dt",
)
POSITION_ROWS = (0, 1, 2, 6, 7, 8)
VELOCITY_ROWS = (3, 4, 5, 9, 10, 11)

STATE_LOW = np.array(
    [-50.0, -50.0, 0.65, -1.0, -1.0, -0.2, -5 * DEG, -15 * DEG, -2 * math.pi, -5 * DEG, -15 * DEG, -30 * DEG]
)
STATE_HIGH = -STATE_LOW
STATE_HIGH[2] = 1.0
CONTROL_BOUND = 100.0
"""|u| <= 100 m/s^2 (rad/s^2), as in the release; never active."""

START_HEIGHT = 0.98
LEG_LENGTH = 1.0
STEPS_PER_PHASE = 6
NOMINAL_DT = 0.05
PHASE_DURATION = STEPS_PER_PHASE * NOMINAL_DT
CONE_SIZE = 0.125
ROBOT_RADIUS = 0.4
SAFETY_MARGIN = 0.05
CONE_RADIUS = math.hypot(CONE_SIZE, CONE_SIZE) / 2 + ROBOT_RADIUS + SAFETY_MARGIN
"""Keep-out radius around a cone's centre for the pelvis (0.5384 m)."""
GOAL_TOLERANCE = 0.05
"""Success: the final pelvis position is within this distance (m) of the goal."""
N_CONES = 2
WORKSPACE = 1.5
"""The sampler draws goal and cones in [-1.5, 1.5]^2."""
HEIGHT_CENTRE, HEIGHT_HALF_RANGE = 0.825, 0.175
DT_SCALE = 0.1
"""dt feature = dt / 0.1 (dt lies in about [0.025, 0.105] s)."""
TASK_VECTOR_NAMES = (
    *(f"start_{name}" for name in STATE_NAMES),
    "goal_x",
    "goal_y",
    *(f"cone{c}_{axis}" for c in range(N_CONES) for axis in ("x", "y")),
)
"""The NLP's task parameters (``task_vector``): the start state first, then the goal, then the cones."""
GOAL_INDEX = TASK_VECTOR_NAMES.index("goal_x")
CONES_INDEX = TASK_VECTOR_NAMES.index("cone0_x")

# Gait-library command hull (anchor_cassie.md §2.1): per height, v_x range at v_y = 0, v_x range at
# +-v_y, and v_y. Our own constants (the release's CSV is unlicensed); 6 vertices per height.
_HULL_LEVELS = {
    0.7: ((-0.4, 0.2), (-0.4, 0.1), 0.4),
    0.8: ((-0.6, 0.7), (-0.5, 0.6), 0.4),
    0.9: ((-0.7, 1.05), (-0.3, 0.6), 0.2),
    1.0: ((-0.7, 1.1), (-0.2, 0.5), 0.1),
}


def _hull_vertices() -> FloatArray:
    vertices = []
    for height, ((low0, high0), (low1, high1), side) in _HULL_LEVELS.items():
        vertices += [(low0, 0.0, height), (high0, 0.0, height)]
        for sign in (1.0, -1.0):
            vertices += [(low1, sign * side, height), (high1, sign * side, height)]
    return np.array(vertices)


def _hull_facets(vertices: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Facets (A, b) with unit normals, ``A y <= b`` exactly on the convex hull of ``vertices``.

    Every plane through three vertices (all triples at once: this runs at import) that has all
    vertices on one side is a facet, its normal pointing out."""
    i, j, k = np.array(list(combinations(range(len(vertices)), 3))).T
    normals = np.cross(vertices[j] - vertices[i], vertices[k] - vertices[i])
    lengths = np.sqrt(np.einsum("ij,ij->i", normals, normals))
    keep = lengths >= 1e-12
    normals = normals[keep] / lengths[keep, None]
    offsets = np.einsum("ij,ij->i", normals, vertices[i[keep]])
    side = normals @ vertices.T - offsets[:, None]
    below, above = np.all(side <= 1e-9, axis=1), np.all(side >= -1e-9, axis=1)
    planes = np.column_stack([normals, offsets])
    facets = np.vstack([planes[below], -planes[above & ~below]])
    unique = np.unique(np.round(facets, 12) + 0.0, axis=0)
    return unique[:, :3], unique[:, 3]


HULL_VERTICES = _hull_vertices()
"""Shape (24, 3): (local v_x, local v_y, height) the gait library can track."""
HULL_A, HULL_B = _hull_facets(HULL_VERTICES)
"""The hull as ``HULL_A @ [v_x, v_y, z] <= HULL_B`` (21 facets)."""


@dataclass(frozen=True)
class CassieParameters:
    """Weights of the base cost and the modelling switches (defaults as documented above)."""

    acceleration_weight: float = 1.0
    velocity_weight: float = 0.5
    rate_weight: float = 0.25
    lateral_weight: float = 0.1
    alignment_weight: float = 1e3
    time_weight: float = 1e3
    goal_weight: float = 1e6
    terminal_velocity_weight: float = 1e4
    step_heading: Literal["yaw", "roll"] = "yaw"
    """Angle that rotates the touchdown step into the world ("roll" reproduces the release's bug)."""
    phases: int | None = None
    """Stance phases (6 intervals each) for every task; None: the release's 6 round(2 t_min / 0.3)
    intervals, 13 to 17 phases on the sampler's tasks, i.e. up to 5 NLPs to build. A fixed count (15
    gives dt 0.044 to 0.058 s at T = 2 t_min) means one NLP for all tasks."""

    def __post_init__(self) -> None:
        if self.phases is not None and not 1 <= self.phases <= 200:
            raise InvalidInputError(f"phases must lie in [1, 200], got {self.phases}")
        if self.step_heading not in ("yaw", "roll"):
            raise InvalidInputError(f"step_heading must be 'yaw' or 'roll', got {self.step_heading!r}")


class _NumpyOps:
    cos = staticmethod(np.cos)
    sin = staticmethod(np.sin)
    maximum = staticmethod(np.maximum)


class _CasadiOps:
    cos = staticmethod(ca.cos)
    sin = staticmethod(ca.sin)
    maximum = staticmethod(ca.fmax)


Ops = type[_NumpyOps] | type[_CasadiOps]


# ------------------------------------------------------------------ formulas over rows of knots
def local_velocity(dx: Any, dy: Any, yaw: Any, ops: Ops) -> tuple[Any, Any]:
    """Body-frame (forward, lateral) velocity from world-frame (dx, dy) and heading."""
    cos, sin = ops.cos(yaw), ops.sin(yaw)
    return cos * dx + sin * dy, -sin * dx + cos * dy


def touchdown_offset(z: Any, forward: Any, lateral: Any, ops: Ops) -> tuple[Any, Any]:
    """Body-frame horizontal vector from the new stance foot to the pelvis at touchdown (m)."""
    leg = -0.04091 + 0.9212 * z - 0.008783 * forward
    leg_pitch = math.pi / 2 - (0.1452 - 0.1017 * z - 0.2149 * forward)
    abduction = 0.003686 - 0.1663 * lateral
    reach = (leg + 0.1) * ops.cos(leg_pitch)
    return reach * ops.cos(abduction), reach * ops.sin(abduction)


def running_cost_terms(state: Any, control_sq: Any, parameters: CassieParameters, ops: Ops) -> Any:
    """The running cost per interval (before the dt / 0.05 quadrature weight), over rows of knots.

    ``state`` is indexable by state row; ``control_sq`` is sum_i u_i^2 per interval.
    """
    p = parameters
    forward, lateral = local_velocity(state[3], state[4], state[8], ops)
    velocity_sq = state[3] ** 2 + state[4] ** 2 + state[5] ** 2
    rate_sq = state[9] ** 2 + state[10] ** 2 + state[11] ** 2
    backward = ops.maximum(-forward, 0.0)
    return (
        p.acceleration_weight * control_sq
        + p.velocity_weight * velocity_sq
        + p.rate_weight * rate_sq
        + p.lateral_weight * lateral**2
        + p.alignment_weight * (lateral**2 + backward**2)
    )


def hull_rows(state: Any, ops: Ops) -> list[Any]:
    """g <= 0: one row per hull facet, ``a . (v_fwd, v_lat, z) - b``."""
    forward, lateral = local_velocity(state[3], state[4], state[8], ops)
    return [
        float(a[0]) * forward + float(a[1]) * lateral + float(a[2]) * state[2] - float(b)
        for a, b in zip(HULL_A, HULL_B, strict=True)
    ]


def feature_rows(state: Any, dt: Any, ops: Ops) -> list[Any]:
    """The 12 normalised features (FEATURE_NAMES) as rows over waypoints."""
    return [
        (state[2] - HEIGHT_CENTRE) / HEIGHT_HALF_RANGE,
        state[3] / STATE_HIGH[3],
        state[4] / STATE_HIGH[4],
        state[5] / STATE_HIGH[5],
        state[6] / STATE_HIGH[6],
        state[7] / STATE_HIGH[7],
        ops.cos(state[8]),
        ops.sin(state[8]),
        state[9] / STATE_HIGH[9],
        state[10] / STATE_HIGH[10],
        state[11] / STATE_HIGH[11],
        dt / DT_SCALE,
    ]


MIRRORED_FEATURES = (2, 4, 7, 8, 10)
"""Feature columns a mirror in the x-z plane negates: dy, roll, sin(yaw), droll, dyaw."""


def mirror_features(features: FloatArray) -> list[FloatArray]:
    """Features (T, 12) of the motion mirrored in the x-z plane."""
    out = np.array(features, dtype=np.float64, copy=True)
    out[:, MIRRORED_FEATURES] = -out[:, MIRRORED_FEATURES]
    return [out]


def phase_count(intervals: int) -> int:
    """Number of stance phases (the last may be shorter than 6 intervals)."""
    return -(-intervals // STEPS_PER_PHASE)


def perceive_states(waypoints: FloatArray) -> FloatArray:
    """The simulated human of SPEC §3.2 on waypoints (T, 12) (initial state excluded): VAD (3,)."""
    valence = -float(np.mean(waypoints[:, 7])) / (10 * DEG)
    arousal = (float(np.mean(np.abs(waypoints[:, 3:6]))) - 0.3) / 0.25
    dominance = (float(np.mean(waypoints[:, 2])) - 0.85) / 0.1
    return np.clip(np.array([valence, arousal, dominance]), -1.0, 1.0)


def _minimum_jerk(tau: Any) -> FloatArray:
    tau = np.clip(tau, 0.0, 1.0)
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class Cassie:
    """The Cassie robot (registered as ``cassie``)."""

    spec = RobotSpec(
        name="cassie",
        backend="casadi",
        state_names=STATE_NAMES,
        control_names=CONTROL_NAMES,
        feature_names=FEATURE_NAMES,
        dt_bounds_s=(0.02, 0.12),
        nominal_dt_s=NOMINAL_DT,
        network_hidden=(16, 32),
    )

    task_vector_names = TASK_VECTOR_NAMES
    state_low = STATE_LOW
    state_high = STATE_HIGH
    control_bound = CONTROL_BOUND
    state_units = ("m", "m", "m", "m/s", "m/s", "m/s", "rad", "rad", "rad", "rad/s", "rad/s", "rad/s")
    control_units = ("m/s^2", "m/s^2", "m/s^2", "rad/s^2", "rad/s^2", "rad/s^2")
    position_rows = POSITION_ROWS
    velocity_rows = VELOCITY_ROWS

    @property
    def feature_symmetries(self) -> dict[str, FeatureTransform]:
        """``mirror``: the motion reflected in the x-z plane (y, roll and yaw negated). Start, workspace
        and task sampler are symmetric under it, so it is a feasible motion of the mirrored task; the
        simulated human's V, A and D (pitch, |speeds|, height) are unchanged by it."""
        return {"mirror": mirror_features}

    def __init__(self, parameters: CassieParameters | None = None) -> None:
        self.parameters = parameters or CassieParameters()

    def interval_accelerations(self, trajectory: Trajectory) -> FloatArray:
        """Shape (T, 6): the zero-order hold of the dynamics: each interval's acceleration is its
        control (``q+ = q + dt v + dt^2 u / 2``, ``v+ = v + dt u`` is exact for it)."""
        return np.array(trajectory.controls, dtype=np.float64)

    # ----------------------------------------------------------------------------------- tasks
    def make_task(
        self,
        goal: tuple[float, float] | list[float] | FloatArray,
        cones: list[Any] | FloatArray,
        start_yaw: float = 0.0,
        seed: int | None = None,
    ) -> Task:
        params = {
            "goal": [float(v) for v in np.asarray(goal, dtype=np.float64).reshape(-1)],
            "cones": [[float(v) for v in np.asarray(c, dtype=np.float64).reshape(-1)] for c in cones],
            "start_yaw": float(start_yaw),
        }
        task = Task(robot="cassie", params=params, seed=seed)
        self.validate_task(task)
        return task

    def sample_task(self, rng: np.random.Generator) -> Task:
        """The release's sampler (anchor_cassie.md §4.4).

        Goal ~ U[-1.5, 1.5]^2 with ||goal|| >= 1.5; two cones ~ U[-1.5, 1.5]^2, each >= 0.5625 m from
        the goal, >= 0.75 m from the start and >= 1.5 m from the other; after 1000 failed cone draws
        the goal is drawn again.
        """
        while True:
            goal = rng.uniform(-WORKSPACE, WORKSPACE, size=2)
            if np.linalg.norm(goal) < 4 * (0.25 + 0.125):
                continue
            cones: list[FloatArray] = []
            for _ in range(1000):
                cone = rng.uniform(-WORKSPACE, WORKSPACE, size=2)
                if (
                    np.linalg.norm(cone - goal) >= 0.5625
                    and np.linalg.norm(cone) >= 0.75
                    and all(np.linalg.norm(cone - other) >= 1.5 for other in cones)
                ):
                    cones.append(cone)
                    if len(cones) == N_CONES:
                        return self.make_task(goal, cones)

    def validate_task(self, task: Task) -> None:
        if task.robot != self.spec.name:
            raise InvalidInputError(f"task is for robot {task.robot!r}, not cassie")
        params = task.params
        try:
            goal = np.asarray(params["goal"], dtype=np.float64)
            cones = np.asarray(params["cones"], dtype=np.float64)
            start_yaw = float(params.get("start_yaw", 0.0))
        except (KeyError, TypeError, ValueError):
            raise InvalidInputError(
                f"a cassie task needs goal [x, y] and cones [[x, y], [x, y]] (numbers), got {dict(params)}"
            ) from None
        if goal.shape != (2,) or not np.all(np.isfinite(goal)):
            raise InvalidInputError(f"cassie goal must be 2 finite numbers [x, y], got {params['goal']!r}")
        distance = float(np.linalg.norm(goal))
        if not 0.1 <= distance <= 10.0:
            raise InvalidInputError(f"cassie goal must lie 0.1 to 10 m from the start, got {distance:.3g} m")
        if cones.shape != (N_CONES, 2) or not np.all(np.isfinite(cones)):
            raise InvalidInputError(
                f"cassie cones must be {N_CONES} finite [x, y] pairs, got {params['cones']!r}"
            )
        if np.any(np.abs(cones) > STATE_HIGH[0]):
            raise InvalidInputError(
                f"cassie cones must lie within +-{STATE_HIGH[0]:g} m, got {cones.tolist()}"
            )
        if not (math.isfinite(start_yaw) and abs(start_yaw) <= math.pi):
            raise InvalidInputError(f"cassie start_yaw must lie in [-pi, pi], got {start_yaw!r}")

    def goal(self, task: Task) -> FloatArray:
        return np.asarray(task.params["goal"], dtype=np.float64)

    def cones(self, task: Task) -> FloatArray:
        """Shape (2, 2): cone centres."""
        return np.asarray(task.params["cones"], dtype=np.float64).reshape(N_CONES, 2)

    def time_bounds(self, task: Task) -> tuple[float, float]:
        """(t_min, t_max) = (0.5 + ||goal||, 4 t_min) seconds."""
        t_min = 0.5 + float(np.linalg.norm(self.goal(task)))
        return t_min, 4.0 * t_min

    def intervals(self, task: Task) -> int:
        """K = 6 round(2 t_min / 0.3) (78 to 102 for the sampler's tasks), or 6 ``phases``."""
        if self.parameters.phases is not None:
            return STEPS_PER_PHASE * self.parameters.phases
        t_min, _ = self.time_bounds(task)
        return STEPS_PER_PHASE * max(1, round(2.0 * t_min / PHASE_DURATION))

    def initial_state(self, task: Task) -> FloatArray:
        state = np.zeros(12)
        state[2] = START_HEIGHT
        state[8] = float(task.params.get("start_yaw", 0.0))
        return state

    def task_vector(self, task: Task) -> FloatArray:
        """The task as the NLP's parameters (TASK_VECTOR_NAMES): start state, goal, cone centres."""
        return np.concatenate([self.initial_state(task), self.goal(task), self.cones(task).reshape(-1)])

    # ------------------------------------------------------------------------------ warm start
    def initial_guess(self, task: Task) -> Trajectory:
        """A dynamically consistent warm start: turn in place towards the goal, then walk around the
        cones (a straight line pushed radially out of each keep-out circle) with a minimum-jerk
        progress profile, at z = 0.98."""
        goal, cones = self.goal(task), self.cones(task)
        start = self.initial_state(task)
        t_min, t_max = self.time_bounds(task)
        steps = self.intervals(task)

        samples = np.linspace(0.0, 1.0, 401)[:, None] * goal[None, :]
        direction = goal / np.linalg.norm(goal)
        normal = np.array([-direction[1], direction[0]])
        clearance = 1.25 * CONE_RADIUS
        for cone in cones:
            offset = samples - cone
            distance = np.linalg.norm(offset, axis=1)
            inside = distance < clearance
            away = np.where(distance[:, None] > 1e-9, offset / np.maximum(distance, 1e-9)[:, None], normal)
            samples[inside] = cone + clearance * away[inside]
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(samples, axis=0), axis=1))])
        length = float(arc[-1])
        heading_samples = np.unwrap(np.arctan2(*np.diff(samples, axis=0).T[::-1]))
        heading_samples = np.append(heading_samples, heading_samples[-1])
        turn = _wrap(float(heading_samples[0]) - start[8])
        heading_samples += start[8] + turn - heading_samples[0]

        turn_time = abs(turn) / (20 * DEG)
        walk_time = 1.875 * length / 0.6
        duration = float(np.clip(turn_time + walk_time, 1.05 * t_min, 0.9 * t_max))
        scale = duration / (turn_time + walk_time)
        turn_time, walk_time = turn_time * scale, walk_time * scale
        dt = duration / steps
        times = dt * np.arange(steps + 1)

        turning = _minimum_jerk(times / max(turn_time, 1e-9))
        progress = _minimum_jerk((times - turn_time) / walk_time) * length
        states = np.tile(start, (steps + 1, 1))
        states[:, 0] = np.interp(progress, arc, samples[:, 0])
        states[:, 1] = np.interp(progress, arc, samples[:, 1])
        walking_heading = np.interp(progress, arc, heading_samples)
        states[:, 8] = np.where(times < turn_time, start[8] + turn * turning, walking_heading)
        for position, velocity in zip(POSITION_ROWS, VELOCITY_ROWS, strict=True):
            states[:, velocity] = np.gradient(states[:, position], dt)
        states[:, VELOCITY_ROWS] = np.clip(
            states[:, VELOCITY_ROWS],
            0.95 * STATE_LOW[list(VELOCITY_ROWS)],
            0.95 * STATE_HIGH[list(VELOCITY_ROWS)],
        )
        states[0] = start
        states[-1, VELOCITY_ROWS] = 0.0
        controls = np.diff(states[:, VELOCITY_ROWS], axis=0) / dt
        return Trajectory(
            task=task,
            states=self.rollout(start, controls, np.full(steps, dt)),
            controls=controls,
            dts=np.full(steps, dt),
        )

    # -------------------------------------------------------------------------------- dynamics
    @staticmethod
    def rollout(initial: FloatArray, controls: FloatArray, dts: FloatArray) -> FloatArray:
        """States (T + 1, 12) of the double integrator under zero-order-hold accelerations."""
        states = np.empty((controls.shape[0] + 1, 12))
        states[0] = initial
        position, velocity = list(POSITION_ROWS), list(VELOCITY_ROWS)
        for k, (u, dt) in enumerate(zip(controls, dts, strict=True)):
            states[k + 1, position] = states[k, position] + dt * states[k, velocity] + 0.5 * dt**2 * u
            states[k + 1, velocity] = states[k, velocity] + dt * u
        return states

    def foot_positions(self, states: FloatArray) -> FloatArray:
        """Shape (P, 2): the stance foot of each phase (phase j covers intervals 6j .. 6j + 5).

        The first foot is under the start; foot j >= 1 lands at knot 6j.
        """
        steps = states.shape[0] - 1
        touchdown = states[STEPS_PER_PHASE:steps:STEPS_PER_PHASE][: phase_count(steps) - 1].T
        feet = self._feet(touchdown, states[0, :2], _NumpyOps)
        return np.stack(feet, axis=1)

    def _feet(self, touchdown: Any, start_xy: Any, ops: Ops) -> tuple[Any, Any]:
        """Rows (foot x, foot y) over phases from the touchdown knots (rows = state components)."""
        forward, lateral = local_velocity(touchdown[3], touchdown[4], touchdown[8], ops)
        along, across = touchdown_offset(touchdown[2], forward, lateral, ops)
        angle = touchdown[8] if self.parameters.step_heading == "yaw" else touchdown[6]
        cos, sin = ops.cos(angle), ops.sin(angle)
        foot_x = touchdown[0] - (cos * along - sin * across)
        foot_y = touchdown[1] - (sin * along + cos * across)
        if ops is _NumpyOps:
            return np.concatenate([[start_xy[0]], foot_x]), np.concatenate([[start_xy[1]], foot_y])
        return ca.horzcat(start_xy[0], foot_x), ca.horzcat(start_xy[1], foot_y)

    def touchdown_foot(self, state: FloatArray) -> FloatArray:
        """Where the next stance foot lands (x, y) if a phase ended at ``state`` (12,)."""
        rows = np.asarray(state, dtype=np.float64).reshape(12, 1)
        foot_x, foot_y = self._feet(rows, rows[:2, 0], _NumpyOps)
        return np.array([foot_x[-1], foot_y[-1]])

    # --------------------------------------------------------------------- numpy: constraints
    def constraint_values(self, trajectory: Trajectory) -> dict[str, FloatArray]:
        """Every constraint of the NLP as g <= 0, evaluated on a trajectory (numpy)."""
        task = trajectory.task
        states, controls, dts = trajectory.states, trajectory.controls, trajectory.dts
        steps = trajectory.steps
        knots = states[1:].T
        t_min, t_max = self.time_bounds(task)
        duration = float(dts.sum())
        predicted = self.rollout_step(states[:-1], controls, dts)
        feet = self.foot_positions(states)
        stance = np.repeat(feet, STEPS_PER_PHASE, axis=0)[:steps]
        leg = (knots[0] - stance[:, 0]) ** 2 + (knots[1] - stance[:, 1]) ** 2 + knots[2] ** 2 - LEG_LENGTH**2
        cone_rows = [
            1.0 - ((knots[0] - cx) ** 2 + (knots[1] - cy) ** 2) / CONE_RADIUS**2
            for cx, cy in self.cones(task)
        ]
        return {
            "dynamics": np.abs(states[1:] - predicted).reshape(-1),
            "start": np.abs(states[0] - self.initial_state(task)),
            "uniform_grid": np.abs(dts - duration / steps),
            "time": np.array([t_min - duration, duration - t_max]),
            "state_bounds": np.concatenate(
                [(STATE_LOW - states[1:]).reshape(-1), (states[1:] - STATE_HIGH).reshape(-1)]
            ),
            "control_bounds": (np.abs(controls) - CONTROL_BOUND).reshape(-1),
            "leg_length": leg,
            "hull": np.concatenate(hull_rows(knots, _NumpyOps)),
            "cones": np.concatenate(cone_rows),
        }

    def constraint_violation(self, trajectory: Trajectory) -> float:
        """Largest positive constraint value over all constraints (0 when all hold)."""
        return max(0.0, *(float(np.max(v)) for v in self.constraint_values(trajectory).values() if v.size))

    @staticmethod
    def rollout_step(states: FloatArray, controls: FloatArray, dts: FloatArray) -> FloatArray:
        """One exact zero-order-hold step from each of states (N, 12) with controls (N, 6), dts (N,)."""
        nxt = np.array(states, dtype=np.float64, copy=True)
        position, velocity = list(POSITION_ROWS), list(VELOCITY_ROWS)
        dt = dts[:, None]
        nxt[:, position] = states[:, position] + dt * states[:, velocity] + 0.5 * dt**2 * controls
        nxt[:, velocity] = states[:, velocity] + dt * controls
        return nxt

    def base_cost(self, trajectory: Trajectory) -> float:
        """The NLP's base objective at a trajectory (numpy)."""
        p = self.parameters
        knots = trajectory.states[1:].T
        weights = trajectory.dts / NOMINAL_DT
        running = running_cost_terms(knots, np.sum(trajectory.controls**2, axis=1), p, _NumpyOps)
        final = trajectory.states[-1]
        terminal = p.goal_weight * float(np.sum((final[:2] - self.goal(trajectory.task)) ** 2))
        terminal += p.terminal_velocity_weight * float(np.sum(final[list(VELOCITY_ROWS)] ** 2))
        return float(weights @ running) + p.time_weight * trajectory.duration_s + terminal

    # ------------------------------------------------------------------- casadi: the NLP pieces
    def casadi_dynamics(self, knots: ca.SX, controls: ca.SX, dt: ca.SX) -> ca.SX:
        """Equality residuals (12, K): knots (12, K + 1) including the start, controls (6, K)."""
        position, velocity = list(POSITION_ROWS), list(VELOCITY_ROWS)
        before = knots[:, :-1]
        after = knots[:, 1:]
        residual_position = (
            after[position, :] - before[position, :] - dt * before[velocity, :] - 0.5 * dt**2 * controls
        )
        residual_velocity = after[velocity, :] - before[velocity, :] - dt * controls
        return ca.vertcat(residual_position, residual_velocity)

    def casadi_inequalities(self, knots: ca.SX, task_vector: ca.SX) -> dict[str, ca.SX]:
        """g <= 0 constraint blocks (rows x K) on knots (12, K + 1) with the start as column 0."""
        steps = knots.shape[1] - 1
        after = knots[:, 1:]
        rows = [after[i, :] for i in range(12)]
        phases = phase_count(steps)
        touchdown = knots[:, STEPS_PER_PHASE : STEPS_PER_PHASE * (phases - 1) + 1 : STEPS_PER_PHASE]
        feet_x, feet_y = self._feet([touchdown[i, :] for i in range(12)], knots[:2, 0], _CasadiOps)
        columns = [min(k // STEPS_PER_PHASE, phases - 1) for k in range(steps)]
        stance_x = ca.horzcat(*[feet_x[j] for j in columns])
        stance_y = ca.horzcat(*[feet_y[j] for j in columns])
        leg = (rows[0] - stance_x) ** 2 + (rows[1] - stance_y) ** 2 + rows[2] ** 2 - LEG_LENGTH**2
        cones = []
        for c in range(N_CONES):
            cx, cy = task_vector[CONES_INDEX + 2 * c], task_vector[CONES_INDEX + 2 * c + 1]
            cones.append(1.0 - ((rows[0] - cx) ** 2 + (rows[1] - cy) ** 2) / CONE_RADIUS**2)
        return {
            "leg_length": leg,
            "hull": ca.vertcat(*hull_rows(rows, _CasadiOps)),
            "cones": ca.vertcat(*cones),
        }

    def casadi_base_cost(self, duration: ca.SX, knots: ca.SX, controls: ca.SX, task_vector: ca.SX) -> ca.SX:
        p = self.parameters
        steps = controls.shape[1]
        dt = duration / steps
        rows = [knots[i, 1:] for i in range(12)]
        running = running_cost_terms(rows, ca.sum1(controls**2), p, _CasadiOps)
        final = knots[:, -1]
        goal = task_vector[GOAL_INDEX : GOAL_INDEX + 2]
        terminal = p.goal_weight * ca.sumsqr(final[:2] - goal)
        terminal += p.terminal_velocity_weight * ca.sumsqr(final[list(VELOCITY_ROWS)])
        return (dt / NOMINAL_DT) * ca.sum2(running) + p.time_weight * duration + terminal

    def casadi_features(self, waypoints: Any, dt: Any) -> Any:
        """Features (K, F) of waypoints (12, K) (SX, or DM for numbers), as ``features`` in CasADi."""
        steps = waypoints.shape[1]
        rows = feature_rows([waypoints[i, :] for i in range(12)], dt, _CasadiOps)
        rows[-1] = ca.repmat(rows[-1], 1, steps)
        return ca.vertcat(*rows).T

    # ----------------------------------------------------------------- features, human, success
    def features(self, trajectory: Trajectory) -> FloatArray:
        rows = feature_rows(trajectory.states[1:].T, trajectory.dts, _NumpyOps)
        return np.stack(rows, axis=1)

    def perceive(self, trajectory: Trajectory) -> VAD:
        """V = -mean(pitch)/10 deg, A = (mean |dx|,|dy|,|dz| - 0.3)/0.25, D = (mean z - 0.85)/0.1."""
        return VAD.from_array(perceive_states(trajectory.states[1:]))

    def success_error(self, trajectory: Trajectory) -> float:
        """Final pelvis distance to the goal minus 5 cm (m): <= 0 means the goal was reached."""
        final = trajectory.states[-1, :2]
        return float(np.linalg.norm(final - self.goal(trajectory.task))) - GOAL_TOLERANCE
