"""The problem: what a collocation robot supplies, and the style cost scored on a trajectory.

A robot gives dynamics, constraints ``g <= 0`` and a base cost as CasADi expressions over symbolic
knots, controls and a task vector, plus numpy checks of a returned trajectory. Nothing here knows a
robot's sizes: they are read from the robot (``Dimensions.of``).
"""

from __future__ import annotations

from collections.abc import Hashable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import casadi as ca
import numpy as np

from vadcli.errors import InvalidInputError
from vadcli.model import casadi_net
from vadcli.model.network import Architecture, StyleTerm
from vadcli.types import VAD_AXES, FloatArray, Task, Trajectory

if TYPE_CHECKING:
    from robots.base import RobotSpec

TARGET_SIZE = len(VAD_AXES)
"""A style target is one VAD point."""


class CollocationRobot(Protocol):
    """What a robot offers the transcription (see robots.cassie.model.Cassie).

    Sizes: S = ``len(spec.state_names)`` states, U = ``len(spec.control_names)`` controls and
    P = ``len(task_vector_names)`` task values. The task vector's first S entries are the start
    state X_0 (in ``spec.state_names`` order): the transcription fixes knot 0 to them. The other
    entries (a goal, obstacles) are read only by the robot's own ``casadi_*`` functions.
    """

    @property
    def spec(self) -> RobotSpec: ...
    @property
    def parameters(self) -> Hashable:
        """Frozen, hashable settings of the robot (part of the NLP cache key)."""
        ...

    @property
    def task_vector_names(self) -> tuple[str, ...]:
        """Names of ``task_vector``'s P entries, the start state's S first."""
        ...

    @property
    def state_low(self) -> FloatArray:
        """Shape (S,): bounds on the knots 1..K."""
        ...

    @property
    def state_high(self) -> FloatArray: ...
    @property
    def control_bound(self) -> float:
        """|u| <= control_bound for every control."""
        ...

    def validate_task(self, task: Task) -> None: ...
    def intervals(self, task: Task) -> int:
        """The grid size K (equal intervals dt = T / K)."""
        ...

    def time_bounds(self, task: Task) -> tuple[float, float]:
        """(T_min, T_max) of the free final time, seconds."""
        ...

    def task_vector(self, task: Task) -> FloatArray:
        """Shape (P,): the task as the NLP's parameters, start state first."""
        ...

    def initial_guess(self, task: Task) -> Trajectory:
        """The base solve's warm start, on the grid ``intervals(task)``."""
        ...

    def features(self, trajectory: Trajectory) -> FloatArray: ...
    def success_error(self, trajectory: Trajectory) -> float: ...
    def constraint_violation(self, trajectory: Trajectory) -> float:
        """Largest positive value over every constraint of the NLP, evaluated in numpy."""
        ...

    def casadi_dynamics(self, knots: ca.SX, controls: ca.SX, dt: ca.SX) -> ca.SX:
        """Equality residuals (S, K) from knots (S, K + 1) (the start first) and controls (U, K)."""
        ...

    def casadi_inequalities(self, knots: ca.SX, task_vector: ca.SX) -> dict[str, ca.SX]:
        """Named ``g <= 0`` blocks on knots (S, K + 1) and the task vector (P,)."""
        ...

    def casadi_base_cost(
        self, duration: ca.SX, knots: ca.SX, controls: ca.SX, task_vector: ca.SX
    ) -> ca.SX: ...
    def casadi_features(self, waypoints: ca.SX, dt: ca.SX) -> ca.SX:
        """Features (K, F) of waypoints (S, K), as ``features`` in CasADi."""
        ...


@dataclass(frozen=True)
class Dimensions:
    """A robot's sizes as the transcription sees them."""

    states: int
    controls: int
    task: int
    """Task vector entries; the first ``states`` are the start state."""

    @classmethod
    def of(cls, robot: CollocationRobot) -> Dimensions:
        dimensions = cls(
            states=len(robot.spec.state_names),
            controls=len(robot.spec.control_names),
            task=len(robot.task_vector_names),
        )
        if dimensions.task < dimensions.states:
            raise ValueError(
                f"robot {robot.spec.name!r}: the task vector must start with the {dimensions.states} "
                f"start-state entries, but it has only {dimensions.task}"
            )
        return dimensions


_STYLE_FUNCTIONS: dict[tuple[Architecture, int], ca.Function] = {}


def evaluate_style_cost(
    robot: CollocationRobot, trajectory: Trajectory, style: StyleTerm, weights: FloatArray | None = None
) -> float:
    """The plain network's style cost of a trajectory (without alpha)."""
    key = (style.architecture, trajectory.steps)
    function = _STYLE_FUNCTIONS.get(key)
    if function is None:
        function = casadi_net.casadi_style_function(style.architecture, trajectory.steps)
        _STYLE_FUNCTIONS[key] = function
    flat = casadi_net.flatten_weights(style.architecture, style.weights) if weights is None else weights
    return float(function(robot.features(trajectory), flat, style_target(style)))


def style_target(style: StyleTerm) -> FloatArray:
    """The NLP's target parameter: the style's VAD (kind "vad"), zeros for a cost network."""
    if style.architecture.kind == "cost":
        return np.zeros(TARGET_SIZE)
    if style.target is None:
        raise InvalidInputError("a style term of kind 'vad' needs a target VAD")
    target = np.asarray(style.target, dtype=np.float64).reshape(-1)
    if target.shape != (TARGET_SIZE,) or not np.all(np.isfinite(target)):
        raise InvalidInputError(f"a style target needs {TARGET_SIZE} finite values, got {style.target!r}")
    return target
