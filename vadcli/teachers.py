"""Simulated teachers: who answers ``vad label --simulated`` and the experiment's queries.

A teacher is a *perception* (what the person truly sees in a motion, noiseless) followed by a *response
style* (how they put it on the sliders). It is written as components joined by ``+``, each optionally
with parameters, ``name:key=value,key=value`` (or the recorded form ``name(key=value,...)``)::

    paper                          the robot's own simulated human (SPEC §3, its ``perceive``)
    noisy:sigma=0.5+slider7        Gaussian noise, then answers on a 7-point slider
    peak-end+coupled:weight=0.3    another perception function, no response noise

Components apply left to right, each result clipped to [-1, 1]. The first may be a *reading* (``paper``
or ``peak-end``; ``paper`` when none is given); then come *perception* components (``coupled``,
``vivid``: they change what the person perceives), then *response* components (``noisy``, ``slider``,
``lapses``, ``compressed``, ``offset``: they change only the answer). A perception component after a
response component is refused, so that ``perceive`` (the person's true notion, which the experiment's
evaluator scores against) is always well defined: the reading and the perception components, no
response. See docs/teachers.md for every component and its rationale.

Randomness is explicit: a teacher has a seed, and the answer for a trajectory draws from a stream named
by the seed and the trajectory's content (states and time steps), so an answer does not depend on the
order of the questions, and the same motion asked in another round gets the same answer. A teacher
works for every robot with a ``perceive``: the readings use only the robot's ``perceive`` (on the whole
motion or on windows of it) and VAD arithmetic, never the robot's name.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal

import numpy as np

from vadcli.errors import InvalidOptionError
from vadcli.seeding import check_seed, stream
from vadcli.types import VAD, FloatArray, Trajectory

if TYPE_CHECKING:
    from robots.base import Robot

Kind = Literal["reading", "perception", "response"]
LABELLER_PREFIX = "teacher:"
DEFAULT_TEACHER = "paper"
DEFAULT_POPULATION = (
    "paper",
    "peak-end",
    "coupled:weight=0.25",
    "vivid",
    "peak-end+vivid:gain=1.5",
)
"""``vad experiment --personal``: five teachers whose pooled labels make the population prior (none of
them is ``peak-end+coupled``, the personalisation goal's target teacher)."""


@dataclass(frozen=True)
class Component:
    """One kind of component: its parameters (name -> (default, low, high)) and what it does."""

    name: str
    kind: Kind
    parameters: Mapping[str, tuple[float, float, float]]
    summary: str


COMPONENTS: dict[str, Component] = {
    c.name: c
    for c in (
        Component(
            "paper", "reading", {}, "the robot's simulated human (its perceive), the paper's heuristic"
        ),
        Component(
            "peak-end",
            "reading",
            {"window": (0.25, 0.05, 1.0)},
            "the robot's perceive on windows of the motion (a `window` share of its waypoints): per "
            "dimension the mean of the most extreme window and the last window (the peak-end rule)",
        ),
        Component(
            "coupled",
            "perception",
            {"weight": (0.4, 0.0, 1.0)},
            "dimensions bleed into each other: V <- (1-w) V + w D (a raised, upright motion looks "
            "pleasant), D <- (1-w) D + w A (a fast motion looks forceful)",
        ),
        Component(
            "vivid",
            "perception",
            {"gain": (2.5, 0.1, 10.0)},
            "reads emotion more strongly near neutral: tanh(g v) / tanh(g) per dimension",
        ),
        Component(
            "noisy", "response", {"sigma": (0.5, 0.0, 5.0)}, "Gaussian noise of std sigma per dimension"
        ),
        Component(
            "slider",
            "response",
            {"points": (7, 2, 101)},
            "answers on a slider of `points` evenly spaced values in [-1, 1] (the nearest one)",
        ),
        Component(
            "lapses",
            "response",
            {"rate": (0.1, 0.0, 1.0)},
            "with probability `rate` an answer uniform in [-1, 1]^3 instead (a lapse of attention)",
        ),
        Component(
            "compressed",
            "response",
            {"scale": (0.5, 0.0, 1.0)},
            "uses only the middle of the range: scale * v",
        ),
        Component("offset", "response", {"shift": (0.3, -1.0, 1.0)}, "answers shifted: v + shift"),
    )
}
ALIASES = {"slider7": ("slider", {"points": 7.0})}
"""Short names: ``slider7`` is ``slider:points=7``."""
INTEGER_PARAMETERS = {("slider", "points")}


@dataclass(frozen=True)
class Step:
    """One component of a teacher with its parameter values."""

    name: str
    values: Mapping[str, float] = field(default_factory=dict)

    @property
    def component(self) -> Component:
        return COMPONENTS[self.name]

    def describe(self) -> str:
        if not self.values:
            return self.name
        shown = ",".join(f"{key}={_number(value)}" for key, value in self.values.items())
        return f"{self.name}({shown})"


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(float(value))


@dataclass(frozen=True)
class Teacher:
    """A simulated teacher: its components (``parse_teacher``) and its seed.

    ``perceive(robot, trajectory)`` is the noiseless perception (reading and perception components);
    ``answer(robot, trajectory)`` adds the response style, drawing its randomness from the seed and the
    trajectory's content.
    """

    steps: tuple[Step, ...]
    seed: int = 0

    def __post_init__(self) -> None:
        check_seed(self.seed, "--teacher-seed")
        if not self.steps or self.steps[0].component.kind != "reading":
            raise InvalidOptionError("a teacher starts with a reading (paper or peak-end)")
        seen_response = False
        for step in self.steps[1:]:
            kind = step.component.kind
            if kind == "reading":
                raise InvalidOptionError(f"--teacher: {step.name} is a reading and can only come first")
            if kind == "perception" and seen_response:
                raise InvalidOptionError(
                    f"--teacher: {step.name} changes what the teacher perceives; put it before the "
                    "response components (noisy, slider, lapses, compressed, offset)"
                )
            seen_response = seen_response or kind == "response"

    @property
    def name(self) -> str:
        """The canonical spelling (``parse_teacher`` reads it back to an equal teacher)."""
        return "+".join(step.describe() for step in self.steps)

    @property
    def short_name(self) -> str:
        """For legends and titles: parameters at their defaults and an implied ``paper`` left out."""
        parts = []
        for index, step in enumerate(self.steps):
            if index == 0 and step.name == "paper" and len(self.steps) > 1:
                continue
            changed = {k: v for k, v in step.values.items() if v != step.component.parameters[k][0]}
            for alias, (target, preset) in ALIASES.items():
                if step.name == target and all(step.values[k] == v for k, v in preset.items()):
                    rest = {k: v for k, v in changed.items() if k not in preset}
                    parts.append(Step(alias, rest).describe() if rest else alias)
                    break
            else:
                parts.append(Step(step.name, changed).describe())
        return "+".join(parts)

    @property
    def perception_name(self) -> str:
        """The noiseless part's spelling: the teacher the evaluator scores against."""
        return "+".join(step.describe() for step in self.steps if step.component.kind != "response")

    @property
    def noiseless(self) -> bool:
        return all(step.component.kind != "response" for step in self.steps)

    @property
    def labeller(self) -> str:
        """What each label records in its ``labeller`` field: ``teacher:NAME;seed=S``."""
        return f"{LABELLER_PREFIX}{self.name};seed={self.seed}"

    def description(self) -> dict[str, object]:
        """The teacher as JSON (recorded in the session history)."""
        return {
            "teacher": self.name,
            "seed": self.seed,
            "perception": self.perception_name,
            "steps": [{"name": s.name, "kind": s.component.kind, **dict(s.values)} for s in self.steps],
        }

    def perceive(self, robot: Robot, trajectory: Trajectory) -> VAD:
        """The teacher's true notion of the motion: no noise, no slider, no lapses."""
        value = _READINGS[self.steps[0].name](robot, trajectory, self.steps[0].values)
        for step in self.steps[1:]:
            if step.component.kind == "perception":
                value = np.clip(_PERCEPTIONS[step.name](value, step.values), -1.0, 1.0)
        return VAD.from_array(value)

    def answer(self, robot: Robot, trajectory: Trajectory) -> VAD:
        """The teacher's answer: the perception, then the response components in order."""
        value = self.perceive(robot, trajectory).as_array()
        rng = stream(self.seed, "teacher-answer", *_content_key(trajectory))
        for step in self.steps:
            if step.component.kind == "response":
                value = np.clip(_RESPONSES[step.name](value, step.values, rng), -1.0, 1.0)
        return VAD.from_array(value)

    def answerer(self, robot: Robot) -> Callable[[Trajectory], VAD]:
        """``trajectory -> VAD`` for ``vadcli.commands.label.run_answers``."""
        return lambda trajectory: self.answer(robot, trajectory)


# --------------------------------------------------------------------------------------- parsing
def parse_teacher(text: str, seed: int = 0) -> Teacher:
    """A teacher from its spelling (see the module docstring); a one-line InvalidOptionError otherwise.

    ``teacher:NAME;seed=S`` (a label's ``labeller``) is read too, its seed replacing ``seed``."""
    spec = text.strip()
    if spec.startswith(LABELLER_PREFIX):
        spec = spec[len(LABELLER_PREFIX) :]
        spec, _, seed_part = spec.partition(";seed=")
        if seed_part:
            if not (seed_part.isascii() and seed_part.isdigit()):
                raise InvalidOptionError(f"--teacher: the seed in {text!r} is not a whole number")
            seed = int(seed_part)
    if not spec:
        raise InvalidOptionError("--teacher needs a name, e.g. paper, noisy+slider7 or peak-end")
    if len(spec) > 200:
        raise InvalidOptionError("--teacher: the description is longer than 200 characters")
    steps = [_step(part.strip(), text) for part in _split(spec)]
    if steps[0].component.kind != "reading":
        steps.insert(0, Step("paper"))
    return Teacher(tuple(steps), seed)


def _split(spec: str) -> list[str]:
    """``spec`` split at the ``+`` signs outside parentheses."""
    parts, depth, current = [], 0, ""
    for char in spec:
        depth += {"(": 1, ")": -1}.get(char, 0)
        if char == "+" and depth == 0:
            parts.append(current)
            current = ""
        else:
            current += char
    parts.append(current)
    return parts


def _step(part: str, text: str) -> Step:
    if not part:
        raise InvalidOptionError(f"--teacher: an empty component in {text!r} (components are joined by +)")
    if part.endswith(")") and "(" in part:
        name, _, rest = part[:-1].partition("(")
    else:
        name, _, rest = part.partition(":")
    name = name.strip()
    values: dict[str, float] = {}
    if name in ALIASES:
        name, preset = ALIASES[name]
        values.update(preset)
    if name not in COMPONENTS:
        known = ", ".join([*COMPONENTS, *ALIASES])
        raise InvalidOptionError(f"--teacher: unknown component {name[:40]!r}; known: {known}")
    component = COMPONENTS[name]
    for assignment in filter(None, (a.strip() for a in rest.split(","))):
        key, equals, raw = assignment.partition("=")
        key = key.strip()
        if not equals or key not in component.parameters:
            allowed = ", ".join(component.parameters) or "none"
            raise InvalidOptionError(
                f"--teacher: {name} has no parameter {key[:40]!r} (its parameters: {allowed}; "
                "write name:key=value)"
            )
        try:
            number = float(raw)
        except ValueError:
            raise InvalidOptionError(f"--teacher: {name}:{key} must be a number, got {raw[:40]!r}") from None
        _, low, high = component.parameters[key]
        if not (math.isfinite(number) and low <= number <= high):
            raise InvalidOptionError(f"--teacher: {name}:{key} must lie in [{low:g}, {high:g}], got {raw}")
        if (name, key) in INTEGER_PARAMETERS and not number.is_integer():
            raise InvalidOptionError(f"--teacher: {name}:{key} must be a whole number, got {raw}")
        values[key] = number
    full = {key: values.get(key, default) for key, (default, _, _) in component.parameters.items()}
    return Step(name, full)


# ------------------------------------------------------------------------------------ components
def _content_key(trajectory: Trajectory) -> tuple[int, int]:
    """Two 32-bit words naming the trajectory's content (states and time steps)."""
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(trajectory.states).tobytes())
    digest.update(np.ascontiguousarray(trajectory.dts).tobytes())
    raw = digest.digest()
    return int.from_bytes(raw[:4], "little"), int.from_bytes(raw[4:8], "little")


def _paper(robot: Robot, trajectory: Trajectory, values: Mapping[str, float]) -> FloatArray:
    return robot.perceive(trajectory).as_array()


def windows(trajectory: Trajectory, share: float) -> list[Trajectory]:
    """Overlapping windows of ``trajectory``: each ``share`` of its waypoints (at least one), starting at
    every waypoint; each a trajectory of its own whose first state is the one before the window."""
    steps = trajectory.steps
    width = max(1, min(steps, round(share * steps)))
    out = []
    for start in range(steps - width + 1):
        out.append(
            Trajectory(
                task=trajectory.task,
                states=trajectory.states[start : start + width + 1],
                controls=trajectory.controls[start : start + width],
                dts=trajectory.dts[start : start + width],
            )
        )
    return out


def _peak_end(robot: Robot, trajectory: Trajectory, values: Mapping[str, float]) -> FloatArray:
    readings = np.stack([robot.perceive(w).as_array() for w in windows(trajectory, values["window"])])
    peak = readings[np.argmax(np.abs(readings), axis=0), np.arange(3)]
    return np.asarray(0.5 * (peak + readings[-1]), dtype=np.float64)


def _coupled(value: FloatArray, values: Mapping[str, float]) -> FloatArray:
    w = values["weight"]
    v, a, d = value
    return np.array([(1 - w) * v + w * d, a, (1 - w) * d + w * a])


def _vivid(value: FloatArray, values: Mapping[str, float]) -> FloatArray:
    gain = values["gain"]
    return np.asarray(np.tanh(gain * value) / math.tanh(gain), dtype=np.float64)


def _noisy(value: FloatArray, values: Mapping[str, float], rng: np.random.Generator) -> FloatArray:
    return value + rng.normal(0.0, values["sigma"], size=3)


def _slider(value: FloatArray, values: Mapping[str, float], rng: np.random.Generator) -> FloatArray:
    steps = int(values["points"]) - 1
    return np.asarray(np.round((np.clip(value, -1.0, 1.0) + 1.0) / 2.0 * steps) / steps * 2.0 - 1.0)


def _lapses(value: FloatArray, values: Mapping[str, float], rng: np.random.Generator) -> FloatArray:
    lapse = rng.random() < values["rate"]
    random_answer = rng.uniform(-1.0, 1.0, size=3)  # drawn either way: one stream layout for any rate
    return random_answer if lapse else value


def _compressed(value: FloatArray, values: Mapping[str, float], rng: np.random.Generator) -> FloatArray:
    return values["scale"] * value


def _offset(value: FloatArray, values: Mapping[str, float], rng: np.random.Generator) -> FloatArray:
    return value + values["shift"]


_READINGS: dict[str, Callable[[Robot, Trajectory, Mapping[str, float]], FloatArray]] = {
    "paper": _paper,
    "peak-end": _peak_end,
}
_PERCEPTIONS: dict[str, Callable[[FloatArray, Mapping[str, float]], FloatArray]] = {
    "coupled": _coupled,
    "vivid": _vivid,
}
_RESPONSES: dict[str, Callable[[FloatArray, Mapping[str, float], np.random.Generator], FloatArray]] = {
    "noisy": _noisy,
    "slider": _slider,
    "lapses": _lapses,
    "compressed": _compressed,
    "offset": _offset,
}


def teachers_from(names: Sequence[str], seed: int) -> list[Teacher]:
    """Several teachers (a population), the i-th seeded with ``child_seed(seed, "population-teacher", i)``."""
    from vadcli.seeding import child_seed

    return [parse_teacher(name, child_seed(seed, "population-teacher", i)) for i, name in enumerate(names)]
