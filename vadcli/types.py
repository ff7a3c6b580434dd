"""Small validated value types shared by every part of vad. Imports only numpy.

Conventions: float64 everywhere; a trajectory's ``states`` include the initial state, so a trajectory
with T control intervals has T + 1 states; waypoint k (k = 1..T) is the state reached after interval k.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from vadcli.errors import InvalidInputError

FloatArray = npt.NDArray[np.float64]

VAD_AXES = ("valence", "arousal", "dominance")


@dataclass(frozen=True)
class VAD:
    """A point of emotion space E = [-1, 1]^3, axes valence, arousal, dominance."""

    valence: float
    arousal: float
    dominance: float

    def __post_init__(self) -> None:
        for axis in VAD_AXES:
            value = getattr(self, axis)
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value):
                raise InvalidInputError(f"VAD {axis} must be a finite number, got {value!r}")
            if not -1.0 <= float(value) <= 1.0:
                raise InvalidInputError(f"VAD {axis} must lie in [-1, 1], got {float(value):g}")
            object.__setattr__(self, axis, float(value))

    @classmethod
    def from_array(cls, values: Any) -> VAD:
        array = np.asarray(values, dtype=np.float64).reshape(-1)
        if array.shape != (3,):
            raise InvalidInputError(f"a VAD needs exactly 3 values, got {array.size}")
        return cls(float(array[0]), float(array[1]), float(array[2]))

    @classmethod
    def parse(cls, text: str) -> VAD:
        """Parse ``"0.8,0.5,-0.2"`` (commas or spaces)."""
        parts = [p for p in text.replace(",", " ").split() if p]
        if len(parts) != 3:
            raise InvalidInputError(f"a VAD needs 3 comma-separated numbers like 0.8,0.5,-0.2; got {text!r}")
        try:
            numbers = [float(p) for p in parts]
        except ValueError:
            raise InvalidInputError(f"a VAD needs 3 numbers like 0.8,0.5,-0.2; got {text!r}") from None
        return cls(*numbers)

    def as_array(self) -> FloatArray:
        return np.array([self.valence, self.arousal, self.dominance], dtype=np.float64)

    def __str__(self) -> str:
        return f"({self.valence:+.2f}, {self.arousal:+.2f}, {self.dominance:+.2f})"


@dataclass(frozen=True)
class Task:
    """One functional task of a robot. ``params`` is JSON-serialisable and rebuilds the task exactly."""

    robot: str
    params: Mapping[str, Any]
    seed: int | None = None

    def to_json(self) -> str:
        return json.dumps(
            {"robot": self.robot, "params": dict(self.params), "seed": self.seed}, sort_keys=True
        )

    @classmethod
    def from_json(cls, text: str) -> Task:
        data = json.loads(text)
        return cls(robot=data["robot"], params=data["params"], seed=data.get("seed"))


@dataclass(frozen=True)
class SolveRecord:
    """How one trajectory optimisation went. ``converged`` is False for any failed or capped solve."""

    status: str
    """``"converged"``, ``"max_iterations"``, ``"infeasible"`` or a solver-specific status."""
    iterations: int
    constraint_violation: float
    """Largest positive constraint value (0 when every g <= 0 holds)."""
    wall_time_s: float
    success: bool
    """The task's success constraint holds at the returned trajectory."""
    objective: float = float("nan")
    style_cost: float = float("nan")

    @property
    def feasible(self) -> bool:
        return self.constraint_violation <= 1e-6


@dataclass(frozen=True)
class Trajectory:
    """A planned motion.

    states: shape (T + 1, S), the initial state first.
    controls: shape (T, U); control k is held for dts[k] seconds.
    dts: shape (T,), seconds per interval (positive).
    """

    task: Task
    states: FloatArray
    controls: FloatArray
    dts: FloatArray
    target: VAD | None = None
    solve: SolveRecord | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        states = np.asarray(self.states, dtype=np.float64)
        controls = np.asarray(self.controls, dtype=np.float64)
        dts = np.asarray(self.dts, dtype=np.float64)
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "controls", controls)
        object.__setattr__(self, "dts", dts)
        if controls.ndim != 2 or controls.shape[0] == 0:
            raise InvalidInputError(f"controls must have shape (T, U) with T > 0, got {controls.shape}")
        steps = controls.shape[0]
        if states.ndim != 2 or states.shape[0] != steps + 1:
            raise InvalidInputError(f"states must have T + 1 = {steps + 1} rows, got shape {states.shape}")
        if dts.shape != (steps,):
            raise InvalidInputError(f"dts must have shape ({steps},), got {dts.shape}")
        if not (np.all(np.isfinite(states)) and np.all(np.isfinite(controls)) and np.all(np.isfinite(dts))):
            raise InvalidInputError("trajectory contains NaN or infinite values")
        if np.any(dts <= 0):
            raise InvalidInputError("trajectory time steps must be positive")

    @property
    def steps(self) -> int:
        return int(self.controls.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.dts.sum())

    @property
    def times(self) -> FloatArray:
        """Shape (T + 1,): the time of each state, starting at 0."""
        return np.concatenate([[0.0], np.cumsum(self.dts)])
