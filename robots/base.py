"""What a robot is: only its mathematics.

A robot supplies a task sampler, dynamics, constraints (g <= 0), a base cost, the feature map the style
network sees, and a simulated human. Optimisers, rendering and file IO live outside and take a robot.

``TorchRobot`` robots are optimised by single shooting in PyTorch (``vadcli.optim.shooting``); their
dynamics are batched torch functions. Collocation robots (Cassie) expose CasADi expressions instead.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

import numpy as np

from vadcli.types import VAD, FloatArray, Task, Trajectory

if TYPE_CHECKING:
    import torch


@dataclass(frozen=True)
class RobotSpec:
    """Static description of a robot, stored verbatim in every session file."""

    name: str
    backend: Literal["torch", "casadi"]
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    feature_names: tuple[str, ...]
    """Columns of ``features()``: the style network's per-waypoint input."""
    dt_bounds_s: tuple[float, float]
    nominal_dt_s: float
    network_hidden: tuple[int, int]
    """(per-waypoint hidden size, trajectory hidden size) of the style network (SPEC §2)."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "backend": self.backend,
            "state_names": list(self.state_names),
            "control_names": list(self.control_names),
            "feature_names": list(self.feature_names),
            "dt_bounds_s": list(self.dt_bounds_s),
            "nominal_dt_s": self.nominal_dt_s,
            "network_hidden": list(self.network_hidden),
        }


@runtime_checkable
class Robot(Protocol):
    spec: RobotSpec

    def sample_task(self, rng: np.random.Generator) -> Task:
        """A task drawn from this robot's task distribution."""
        ...

    def validate_task(self, task: Task) -> None:
        """Raise InvalidInputError if ``task`` is not a task of this robot."""
        ...

    def features(self, trajectory: Trajectory) -> FloatArray:
        """Shape (T, F): the network input, one row per waypoint 1..T (numpy)."""
        ...

    def perceive(self, trajectory: Trajectory) -> VAD:
        """The simulated human's reading of a trajectory, in [-1, 1]^3."""
        ...

    def success_error(self, trajectory: Trajectory) -> float:
        """The success constraint's value g at the trajectory (<= 0 means the task is done)."""
        ...


class TorchRobot(Robot, Protocol):
    """A robot whose dynamics are batched, differentiable torch functions (single shooting)."""

    control_time_exponents: tuple[float, ...]
    """Per control: the optimiser applies ``v * (dt0 / dt) ** e`` so e = 2 keeps a path when slowed."""
    success_projection_weights: tuple[float, ...]
    """Per control: how much each channel moves when the optimiser restores the success constraint."""

    def horizon(self, task: Task) -> int:
        """Number of control intervals T for a task."""
        ...

    def initial_state(self, task: Task) -> FloatArray: ...

    def initial_controls(self, task: Task) -> FloatArray:
        """Shape (T, U): a warm start for the base solve."""
        ...

    def task_tensor(self, tasks: list[Task]) -> torch.Tensor:
        """Shape (B, P): the per-task numbers the torch functions need."""
        ...

    def rollout(
        self, initial: torch.Tensor, controls: torch.Tensor, dt: torch.Tensor, active: torch.Tensor
    ) -> torch.Tensor:
        """States (B, T + 1, S) from initial (B, S), controls (B, T, U) in [-1, 1], dt (B,).

        ``active`` (B, T) is False for padding steps, which leave the state unchanged.
        """
        ...

    def torch_features(self, states: torch.Tensor, dt: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        """Shape (B, T, F) from states (B, T + 1, S) (waypoints 1..T), as ``features`` in torch."""
        ...

    def torch_success_error(self, final_states: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        """Shape (B,): the success constraint g at the final state (<= 0 is success)."""
        ...

    def torch_base_cost(self, controls: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        """Shape (B,): the task's base cost (no style)."""
        ...


@runtime_checkable
class NumpyTwins(Protocol):
    """A shooting robot with numpy twins of the torch functions the planner needs around a compiled
    loop (``task_tensor``, ``torch_features``), so planning with the loop imports no torch."""

    def task_array(self, tasks: list[Task]) -> FloatArray:
        """Shape (B, P): ``task_tensor``'s numbers as float64."""
        ...

    def batch_features(self, states: FloatArray, dt: FloatArray, task: FloatArray) -> FloatArray:
        """Shape (B, T, F) from states (B, T + 1, S), dt (B,), task (B, P): ``torch_features`` in numpy."""
        ...


@runtime_checkable
class HasUnits(Protocol):
    """A robot that names the unit of each state and control (``"px/s"``, ``"rad"``, ``"1"``: none)."""

    state_units: tuple[str, ...]
    control_units: tuple[str, ...]


FeatureTransform = Callable[[FloatArray], list[FloatArray]]
"""A symmetry in feature space: a motion's features (T, F) -> the features of its transformed copies."""


@runtime_checkable
class Symmetric(Protocol):
    """A robot whose world has symmetries under which a person is assumed to read a motion the same way.

    ``feature_symmetries`` maps a name to a function of a trajectory's features (T, F) -> a list of
    (T', F) arrays, the features of the transformed motions, as many for every trajectory (for
    VacuumBot, ``mirror``: the same motion seen from the other side of the room). Training with
    ``augment`` adds each labelled trajectory's transforms with its label (``vadcli.commands.train``).
    A robot without symmetries simply does not have the attribute."""

    feature_symmetries: dict[str, FeatureTransform]


@runtime_checkable
class Interpolating(Protocol):
    """A robot that says how its motion runs between waypoints: each position row moves with a constant
    acceleration within an interval (its velocity row changes linearly); other rows hold their value."""

    position_rows: tuple[int, ...]
    velocity_rows: tuple[int, ...]
    """The state row of each position's rate (same length as ``position_rows``)."""

    def interval_accelerations(self, trajectory: Trajectory) -> FloatArray:
        """Shape (T, P): the constant acceleration of each position row in each interval, as the
        robot's dynamics integrate it."""
        ...


def sample_constant_acceleration(
    trajectory: Trajectory,
    position_rows: tuple[int, ...],
    velocity_rows: tuple[int, ...],
    accelerations: FloatArray,
    times: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """States (N, S) and accelerations (N, P) at ``times`` (seconds from the start, within the motion).

    Inside interval k (from waypoint k): ``p = p_k + v_k t + a_k t^2 / 2``, ``v = v_k + a_k t``; rows that
    are neither positions nor velocities hold waypoint k's value. At a waypoint's own time the result is
    the stored waypoint, bit for bit; the acceleration given there is the interval's that starts there
    (zero at the last waypoint).
    """
    knots = trajectory.times
    query = np.asarray(times, dtype=np.float64)
    if query.ndim != 1 or np.any(query < 0.0) or np.any(query > knots[-1]):
        raise ValueError(f"times must lie in [0, {knots[-1]:g}] s")
    interval = np.clip(np.searchsorted(knots, query, side="right") - 1, 0, trajectory.steps - 1)
    elapsed = (query - knots[interval])[:, None]
    positions, velocities = list(position_rows), list(velocity_rows)
    acceleration = accelerations[interval]
    states = trajectory.states[interval].copy()
    start_velocity = states[:, velocities]
    states[:, positions] = states[:, positions] + start_velocity * elapsed + 0.5 * acceleration * elapsed**2
    states[:, velocities] = start_velocity + acceleration * elapsed
    at_knot = np.searchsorted(knots, query, side="left")
    exact = (at_knot < len(knots)) & (knots[np.minimum(at_knot, len(knots) - 1)] == query)
    states[exact] = trajectory.states[at_knot[exact]]
    acceleration = acceleration.copy()
    last = exact & (at_knot == trajectory.steps)
    acceleration[last] = 0.0
    return states, acceleration
