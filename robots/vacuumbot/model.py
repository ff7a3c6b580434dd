"""VacuumBot's mathematics: task sampler, batched torch dynamics, constraints, cost, features, human.

Units are pixels and seconds; the floor is y = 0. State ``[x, theta, y, dx, dtheta, dy]``: cart
position, arm angle from horizontal (pi/2 points straight down), cart height (> 0 jumping, < 0
crouching) and their rates. Control ``u`` in [-1, 1]^3 scales to accelerations ``[300, 10, 1000] * u``.

Deliberate choices against the authors' release (research/anchor_vacuumbot.md §1.3):
* gravity is a real acceleration (450 px/s^2), so a jump looks the same for any time step;
* vertical thrust is linear in u (the release squared it) and acts only while on the floor;
* a landing stops at the floor and zeroes the vertical speed (the release let the cart sink into a
  crouch after every landing); hitting a position bound zeroes the speed that pushes into it;
* the arm spring is a real spring (stiffness ``arm_spring`` 1/s^2) outside the angles where the arm
  reaches the floor, soft enough (sqrt(k) dt < 1.3 for every allowed dt) that the explicit update stays
  faithful to continuous physics; friction is a parameter (default 0, as in the release);
* within an interval the acceleration is constant and positions advance by the mean of the old and new
  velocity (exact for constant acceleration), not by the new velocity (semi-implicit Euler, the
  release's choice): a plan is then what continuous physics (the pymunk world) actually does, also for
  a jump's take-off interval and for time steps up to 0.6 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from robots.base import FeatureTransform, RobotSpec
from vadcli.errors import InvalidInputError
from vadcli.types import VAD, FloatArray, Task, Trajectory

if TYPE_CHECKING:
    import torch

WORLD_WIDTH = 1280.0
CART_WIDTH = 180.0
CART_HEIGHT = 92.5
ARM_LENGTH = 126.0
"""Maximum reach of the telescoping arm (px)."""
ARM_PIVOT_HEIGHT = 70.0
"""Height of the arm's pivot above the cart's base (px)."""
MIN_FLOOR_ANGLE = math.asin(ARM_PIVOT_HEIGHT / ARM_LENGTH)
"""Smallest arm angle from horizontal at which the arm still reaches the floor (0.589 rad)."""
MAX_FLOOR_ANGLE = math.pi - MIN_FLOOR_ANGLE
"""Largest such angle (arm pointing back): the arm spring acts outside [MIN, MAX]."""
CLAIM_RADIUS = 20.0
"""Success: the arm tip is within this L1 distance (px) of the dust on the floor."""
STATE_LOW = np.array([-72.0, 0.01, -9.25, -300.0, -10.0, -300.0])
STATE_HIGH = np.array([1352.0, math.pi - 0.01, 216.75, 300.0, 10.0, 300.0])
CONTROL_SCALE = np.array([300.0, 10.0, 1000.0])
NOMINAL_DT = 0.2
DT_BOUNDS = (NOMINAL_DT / 3.0, NOMINAL_DT * 3.0)
FLOOR_TOLERANCE = 1.0
"""The cart counts as on the floor while |y| <= 1 px (thrust allowed, no gravity)."""


@dataclass(frozen=True)
class VacuumBotParameters:
    gravity: float = 450.0
    """px/s^2 while airborne (the release's 90 px/s per 0.2 s step)."""
    friction: float = 0.0
    """Exponential decay rate (1/s) of the cart's horizontal speed; 0 as in the release."""
    arm_spring: float = 4.0
    """Stiffness (1/s^2) pushing the arm back inside the angles where it reaches the floor."""


class VacuumBot:
    """The VacuumBot robot (registered as ``vacuumbot``)."""

    spec = RobotSpec(
        name="vacuumbot",
        backend="torch",
        state_names=("x", "theta", "y", "dx", "dtheta", "dy"),
        control_names=("u_x", "u_theta", "u_y"),
        feature_names=("x", "theta", "y", "dx", "dtheta", "dy", "dust_x", "dt"),
        dt_bounds_s=DT_BOUNDS,
        nominal_dt_s=NOMINAL_DT,
        network_hidden=(8, 16),
    )

    control_time_exponents = (2.0, 2.0, 0.0)
    """The optimiser slows x and arm motions down along the same path when dt grows (not the thrust)."""
    success_projection_weights = (1.0, 0.1, 0.5)
    """Restoring the success constraint moves mostly the cart, little the arm."""

    state_units = ("px", "rad", "px", "px/s", "rad/s", "px/s")
    control_units = ("1", "1", "1")
    """Controls are fractions of the largest accelerations ``CONTROL_SCALE`` (300 px/s^2, 10 rad/s^2,
    1000 px/s^2)."""
    position_rows = (0, 1, 2)
    velocity_rows = (3, 4, 5)

    @property
    def feature_symmetries(self) -> dict[str, FeatureTransform]:
        """Transforms of a motion's features that show the same motion elsewhere, each a function
        (T, 8) -> list of (T, 8). ``mirror``: seen from the other side (x -> 1280 - x, theta -> pi -
        theta, the dust mirrored too); the world, its bounds and the task distribution are mirror
        symmetric, so it is a feasible motion of the mirrored task. ``shift``: the same motion moved
        sideways, left and right, by ``SHIFT_REACH`` of the room and the dust's range (two copies).
        The simulated human's V, A and D (height, |speed|, |theta - pi/2|) are unchanged by both."""
        return {"mirror": mirror_features, "shift": shifted_features}

    def __init__(self, parameters: VacuumBotParameters | None = None) -> None:
        self.parameters = parameters or VacuumBotParameters()

    # ----------------------------------------------------------------------------------- tasks
    def make_task(self, start_x: float, dust_x: float, seed: int | None = None) -> Task:
        task = Task(robot="vacuumbot", params={"start_x": float(start_x), "dust_x": float(dust_x)}, seed=seed)
        self.validate_task(task)
        return task

    def sample_task(self, rng: np.random.Generator) -> Task:
        start = float(rng.uniform(STATE_LOW[0], STATE_HIGH[0]))
        while True:
            dust = float(128 + rng.integers(0, 1024))
            if abs(dust - start) > 220.0:
                return self.make_task(start, dust)

    def validate_task(self, task: Task) -> None:
        if task.robot != self.spec.name:
            raise InvalidInputError(f"task is for robot {task.robot!r}, not vacuumbot")
        try:
            start, dust = float(task.params["start_x"]), float(task.params["dust_x"])
        except (KeyError, TypeError, ValueError):
            raise InvalidInputError(
                f"a vacuumbot task needs numbers start_x and dust_x, got {task.params}"
            ) from None
        if not (math.isfinite(start) and STATE_LOW[0] <= start <= STATE_HIGH[0]):
            raise InvalidInputError(
                f"start_x must lie in [{STATE_LOW[0]:g}, {STATE_HIGH[0]:g}], got {start:g}"
            )
        if not (math.isfinite(dust) and 0.0 <= dust <= WORLD_WIDTH):
            raise InvalidInputError(f"dust_x must lie in [0, {WORLD_WIDTH:g}], got {dust:g}")

    def horizon(self, task: Task) -> int:
        distance = abs(float(task.params["dust_x"]) - float(task.params["start_x"]))
        expected_time = 2.0 * (1.0 + distance / STATE_HIGH[3])
        return max(2, int(1 + expected_time // NOMINAL_DT))

    def initial_state(self, task: Task) -> FloatArray:
        return np.array([float(task.params["start_x"]), math.pi / 2, 0.0, 0.0, 0.0, 0.0])

    def initial_controls(self, task: Task) -> FloatArray:
        """Bang-bang in x that stops at the dust in T * 0.2 s; arm and height idle."""
        steps = self.horizon(task)
        distance = float(task.params["dust_x"]) - float(task.params["start_x"])
        duration = steps * NOMINAL_DT
        u_x = float(np.clip(4.0 * distance / duration**2 / CONTROL_SCALE[0], -1.0, 1.0))
        controls = np.zeros((steps, 3))
        half = steps // 2
        controls[:half, 0] = u_x
        controls[steps - half :, 0] = -u_x
        return controls

    def task_tensor(self, tasks: list[Task]) -> torch.Tensor:
        import torch

        return torch.from_numpy(self.task_array(tasks))

    def task_array(self, tasks: list[Task]) -> FloatArray:
        """Shape (B, 2): each task's start and dust x (``task_tensor`` in numpy)."""
        return np.array(
            [[float(t.params["start_x"]), float(t.params["dust_x"])] for t in tasks], dtype=np.float64
        ).reshape(len(tasks), 2)

    # -------------------------------------------------------------------------------- dynamics
    def simulate(self, task: Task, controls: FloatArray, dt: float) -> Trajectory:
        """The trajectory that ``controls`` (T, 3) held for ``dt`` each produce from the task's start."""
        import torch

        steps = len(controls)
        states = self.rollout(
            torch.tensor(self.initial_state(task))[None],
            torch.tensor(controls)[None],
            torch.tensor([dt], dtype=torch.float64),
            torch.ones(1, steps, dtype=torch.bool),
        )[0].numpy()
        return Trajectory(task=task, states=states, controls=controls, dts=np.full(steps, dt))

    def rollout(
        self, initial: torch.Tensor, controls: torch.Tensor, dt: torch.Tensor, active: torch.Tensor
    ) -> torch.Tensor:
        import torch

        p = self.parameters
        dtype = initial.dtype
        scale = torch.as_tensor(CONTROL_SCALE, dtype=dtype)
        low = torch.as_tensor(STATE_LOW, dtype=dtype)
        high = torch.as_tensor(STATE_HIGH, dtype=dtype)
        dt_col = dt[:, None]
        accelerations = controls * scale  # (B, T, 3)
        state = initial
        states = [state]
        for k in range(controls.shape[1]):
            _, theta, y, dx, dtheta, dy = state.unbind(-1)
            accel = accelerations[:, k]
            on_floor = y.abs() <= FLOOR_TOLERANCE
            airborne = y > FLOOR_TOLERANCE
            spring = p.arm_spring * (
                (MIN_FLOOR_ANGLE - theta).clamp(min=0.0) - (theta - MAX_FLOOR_ANGLE).clamp(min=0.0)
            )
            thrust = torch.where(on_floor | (y < 0), accel[:, 2], torch.zeros_like(y))
            new_dx = dx + accel[:, 0] * dt
            if p.friction != 0.0:
                new_dx = new_dx * torch.exp(-p.friction * dt)
            new_dtheta = dtheta + (accel[:, 1] + spring) * dt
            new_dy = dy + (thrust - torch.where(airborne, p.gravity, 0.0)) * dt
            velocity = torch.stack([new_dx, new_dtheta, new_dy], -1).clamp(low[3:], high[3:])
            # A falling cart lands exactly on the floor (positions integrate the mean velocity).
            landing_speed = -2.0 * y / dt - dy
            vy = torch.where(airborne, torch.maximum(velocity[:, 2], landing_speed), velocity[:, 2])
            velocity = torch.stack([velocity[:, 0], velocity[:, 1], vy], -1)
            position = (state[:, :3] + 0.5 * dt_col * (state[:, 3:] + velocity)).clamp(low[:3], high[:3])
            landed = airborne & (position[:, 2] <= 1e-9)
            at_low = position <= low[:3]
            at_high = position >= high[:3]
            velocity = torch.where(
                (at_low & (velocity < 0)) | (at_high & (velocity > 0)), torch.zeros_like(velocity), velocity
            )
            velocity = torch.where(
                torch.stack([torch.zeros_like(landed), torch.zeros_like(landed), landed], -1),
                torch.zeros_like(velocity),
                velocity,
            )
            new_state = torch.cat([position, velocity], -1)
            state = torch.where(active[:, k, None], new_state, state)
            states.append(state)
        return torch.stack(states, 1)

    def interval_accelerations(self, trajectory: Trajectory) -> FloatArray:
        """Shape (T, 3): the constant acceleration of x, theta and y in each interval.

        The rollout advances positions by the mean of the old and new velocity, i.e. exactly by a
        constant acceleration ``2 (p+ - p - v dt) / dt^2`` from the interval's start velocity (which is
        ``(v+ - v) / dt`` except where a landing or a bound stops the cart at the interval's end).
        """
        states, dts = trajectory.states, trajectory.dts[:, None]
        change = states[1:, :3] - states[:-1, :3] - states[:-1, 3:] * dts
        accelerations: FloatArray = 2.0 * change / dts**2
        return accelerations

    # ------------------------------------------------------------------------ costs, features
    @staticmethod
    def _tip(x: torch.Tensor, theta: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        import torch

        sin = torch.sin(theta)
        extension = torch.minimum(torch.full_like(y, ARM_LENGTH), (ARM_PIVOT_HEIGHT + y) / sin)
        return x + extension * torch.cos(theta), y + ARM_PIVOT_HEIGHT - extension * sin

    def torch_success_error(self, final_states: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        tip_x, tip_y = self._tip(final_states[:, 0], final_states[:, 1], final_states[:, 2])
        return ((tip_x - task[:, 1]).abs() + tip_y.abs()) / CLAIM_RADIUS - 1.0

    def torch_base_cost(self, controls: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        weights = active.to(controls.dtype)
        return (controls.abs().sum(-1) * weights).sum(-1) / (3.0 * weights.sum(-1))

    def torch_features(self, states: torch.Tensor, dt: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        import torch

        dtype = states.dtype
        low = torch.as_tensor(STATE_LOW, dtype=dtype)
        span = torch.as_tensor(STATE_HIGH - STATE_LOW, dtype=dtype)
        waypoints = (states[:, 1:] - low) / span
        steps = waypoints.shape[1]
        dust = (task[:, 1] / WORLD_WIDTH)[:, None, None].expand(-1, steps, 1)
        dts = dt[:, None, None].expand(-1, steps, 1)
        return torch.cat([waypoints, dust, dts], -1)

    def batch_features(self, states: FloatArray, dt: FloatArray, task: FloatArray) -> FloatArray:
        """``torch_features`` in numpy: (B, T, 8) from states (B, T + 1, 6), dt (B,), task (B, 2)."""
        waypoints = (states[:, 1:] - STATE_LOW) / (STATE_HIGH - STATE_LOW)
        batch, steps = waypoints.shape[:2]
        dust = np.broadcast_to((task[:, 1] / WORLD_WIDTH)[:, None, None], (batch, steps, 1))
        dts = np.broadcast_to(np.asarray(dt, dtype=np.float64)[:, None, None], (batch, steps, 1))
        return np.concatenate([waypoints, dust, dts], -1)

    def features(self, trajectory: Trajectory) -> FloatArray:
        waypoints = (trajectory.states[1:] - STATE_LOW) / (STATE_HIGH - STATE_LOW)
        steps = waypoints.shape[0]
        dust = np.full((steps, 1), float(trajectory.task.params["dust_x"]) / WORLD_WIDTH)
        return np.concatenate([waypoints, dust, trajectory.dts[:, None]], axis=1)

    def success_error(self, trajectory: Trajectory) -> float:
        x, theta, y = trajectory.states[-1, :3]
        return tip_error(float(x), float(theta), float(y), float(trajectory.task.params["dust_x"]))

    # ------------------------------------------------------------------------ simulated human
    def perceive(self, trajectory: Trajectory) -> VAD:
        return VAD.from_array(perceive_states(trajectory.states[1:]))


MIRRORED_FEATURES = (0, 1, 3, 4, 6)
"""Feature columns a mirror maps to 1 - v (x, theta, dx, dtheta, dust_x: their scaling is symmetric)."""


def mirror_features(features: FloatArray) -> list[FloatArray]:
    """Features (T, 8) of the mirrored motion: min-max scaled over symmetric bounds, so 1 - v."""
    out = np.array(features, dtype=np.float64, copy=True)
    out[:, MIRRORED_FEATURES] = 1.0 - out[:, MIRRORED_FEATURES]
    return [out]


DUST_RANGE = (128.0, 1151.0)
"""Where the task sampler puts the dust (px)."""


SHIFT_REACH = 0.9
"""How far ``shifted_features`` moves a motion: this fraction of the room it has on each side (so the
copies keep clear of the walls, where the cart would stop)."""


def shifted_features(features: FloatArray) -> list[FloatArray]:
    """Features (T, 8) of the motion moved sideways to the left and to the right (two copies), each by
    ``SHIFT_REACH`` of the most (px) that keeps the cart inside its x bounds and the dust inside the
    sampler's range."""
    span = STATE_HIGH[0] - STATE_LOW[0]
    x = features[:, 0] * span + STATE_LOW[0]
    dust = float(features[0, 6]) * WORLD_WIDTH
    left = max(STATE_LOW[0] - float(x.min()), DUST_RANGE[0] - dust, -span)
    right = min(STATE_HIGH[0] - float(x.max()), DUST_RANGE[1] - dust, span)
    out = []
    for shift in (SHIFT_REACH * min(left, 0.0), SHIFT_REACH * max(right, 0.0)):
        moved = np.array(features, dtype=np.float64, copy=True)
        moved[:, 0] += shift / span
        moved[:, 6] += shift / WORLD_WIDTH
        out.append(moved)
    return out


def tip_position(x: float, theta: float, y: float) -> tuple[float, float]:
    """Where the telescoping arm's tip is (px), for a cart at (x, y) with arm angle theta."""
    sin = math.sin(theta)
    extension = min(ARM_LENGTH, (ARM_PIVOT_HEIGHT + y) / sin)
    return x + extension * math.cos(theta), y + ARM_PIVOT_HEIGHT - extension * sin


def tip_error(x: float, theta: float, y: float, dust_x: float) -> float:
    tip_x, tip_y = tip_position(x, theta, y)
    return (abs(tip_x - dust_x) + abs(tip_y)) / CLAIM_RADIUS - 1.0


def perceive_states(waypoints: FloatArray) -> FloatArray:
    """The simulated human of SPEC §3.1 on waypoints (T, 6) (initial state excluded): VAD (3,)."""
    y = waypoints[:, 2]
    height = float(np.mean(y) + 0.5 * np.max(y))
    valence = height / ARM_PIVOT_HEIGHT if height >= 0 else height / 9.25
    arousal = (float(np.mean(np.abs(waypoints[:, 3]))) - 90.0) / 40.0
    deflection = float(np.mean(np.abs(waypoints[:, 1] - math.pi / 2)))
    dominance = (deflection - math.pi / 5) / (math.pi / 5)
    return np.clip(np.array([valence, arousal, dominance]), -1.0, 1.0)


def torch_perceive(states: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
    """The simulated human in torch: states (B, T + 1, 6), active (B, T) -> VAD (B, 3).

    Not clipped to [-1, 1] (so its gradient never vanishes), and differentiable almost everywhere; used
    to check what the optimiser can reach with a perfect style model, never for labelling.
    """
    import torch

    waypoints = states[:, 1:]
    weights = active.to(states.dtype)
    count = weights.sum(1)
    y = waypoints[..., 2]
    peak = torch.where(active, y, torch.full_like(y, -torch.inf)).amax(1)
    height = (y * weights).sum(1) / count + 0.5 * peak
    valence = torch.where(height >= 0, height / ARM_PIVOT_HEIGHT, height / 9.25)
    arousal = ((waypoints[..., 3].abs() * weights).sum(1) / count - 90.0) / 40.0
    deflection = ((waypoints[..., 1] - math.pi / 2).abs() * weights).sum(1) / count
    dominance = (deflection - math.pi / 5) / (math.pi / 5)
    return torch.stack([valence, arousal, dominance], -1)
