"""The robot registry: each robot's entry names all of its parts, and nothing else knows robot names.

A ``RobotEntry`` says where a robot's mathematics lives (``robots/``, numpy/torch/CasADi only), which
planner optimises it and in which unit its style weight α is given, which renderer draws it, which
world executes its plans (if any), which command-line values make one of its tasks, and which
exporters write its trajectories. Every part is named as ``"module:attribute"`` and imported only when
used, so listing robots or checking a ``--robot`` name imports nothing heavy (no torch, no casadi).

Robots come from two places: the built-in entries below and the ``vad.robots`` entry-point group of
installed packages (each entry point names a ``RobotEntry``; see docs/robots.md). Code outside this
module asks the entry (``entry_for(name)``, ``robot_entry(robot)``); it never compares a robot's name.
"""

from __future__ import annotations

import importlib
import reprlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cache
from typing import TYPE_CHECKING, Any, Literal

from vadcli.errors import InvalidOptionError, UnknownRobotError

if TYPE_CHECKING:
    from robots.base import Robot
    from vadcli.types import Task, Trajectory

ENTRY_POINT_GROUP = "vad.robots"
PLANNERS = ("shooting", "collocation")
"""Planners the planning seam knows (``vadcli.planning``): torch single shooting, CasADi collocation."""

TaskValueKind = Literal["number", "point", "points"]
"""How a task option's text is read: ``1.5``, ``X,Y`` or ``X1,Y1,X2,Y2,...``."""


@dataclass(frozen=True)
class TaskOption:
    """One command-line value that makes a task (``--start 100``), passed to ``make_task(parameter=...)``."""

    flag: str
    """The option's name without dashes (``start`` for ``--start``)."""
    parameter: str
    """The keyword of the robot's ``make_task`` that receives the value."""
    kind: TaskValueKind = "number"
    help: str = ""


@dataclass(frozen=True)
class RobotEntry:
    """Everything vad needs to know about a robot, each part named as ``"module:attribute"``."""

    name: str
    model: str
    """The robot's mathematics: a class (or factory) taking no arguments, e.g. ``robots.toy:ToyRobot``."""
    planner: Literal["shooting", "collocation"]
    description: str = ""
    alpha_unit: float = 1.0
    """The command line's style weight α is multiplied by this for the robot (its base cost's scale)."""
    rollout: str | None = None
    """Shooting only: a factory ``(robot) -> (rollout, probe_factory | None)`` of the robot's fastest
    differentiable rollout; without it the planner uses ``robot.rollout``."""
    renderer: str | None = None
    """A module with ``draw_frame``, ``frames``, ``write_gif``, ``write_strip``, ``BAND_RGB`` and
    ``BAND_SHARE`` (the caption band's colour and share of the height, which the terminal drawer cuts
    off); without one, motions are drawn as state channels over time."""
    world: str | None = None
    """A function ``(trajectory) -> report`` that executes a plan in a physics world; the report has
    ``success`` (bool). None: the robot is not executed (its plans are its motions)."""
    task_options: tuple[TaskOption, ...] = ()
    """Command-line values that make an explicit task with the robot's ``make_task``."""
    exporters: Mapping[str, str] = field(default_factory=dict)
    """Extra file formats: name -> function ``(trajectory, path) -> path``."""
    rosbag_layout: str = "vadcli.exports:joint_trajectory_messages"
    """ROS 2 bag messages of one trajectory: a function ``(robot, trajectory, samples, typestore) ->
    [(topic, msgtype, message)]`` (topics relative to the trajectory's namespace). The default, a
    ``trajectory_msgs/msg/JointTrajectory`` of the robot's position rows, suits any robot whose maths
    give ``position_rows``, ``velocity_rows`` and ``interval_accelerations``."""
    terminal_rows_per_column: float | None = None
    """Terminal pictures: rows the robot's picture needs per column (None: as many as there are)."""
    picture: str = "each state channel (scaled to its range) against time; the bar is now"
    """What the robot's animation shows, in one line (for help screens)."""

    def __post_init__(self) -> None:
        if self.planner not in PLANNERS:
            raise InvalidOptionError(
                f"robot {self.name!r}: unknown planner {self.planner!r}; known: {', '.join(PLANNERS)}"
            )
        if not self.alpha_unit > 0:
            raise InvalidOptionError(f"robot {self.name!r}: alpha_unit must be positive")

    # ------------------------------------------------------------------------------------ parts
    def load(self) -> Robot:
        """The robot's mathematics (one instance per entry and process)."""
        return _instance(self)

    def renderer_module(self) -> Any | None:
        return None if self.renderer is None else importlib.import_module(self.renderer)

    def execute(self, trajectory: Trajectory) -> Any | None:
        """The world's execution report of a plan, or None when the robot has no world."""
        if self.world is None:
            return None
        return resolve(self.world)(trajectory)

    def executes(self, trajectory: Trajectory) -> bool | None:
        """Whether the executed plan still does the task (None: the robot has no world)."""
        report = self.execute(trajectory)
        return None if report is None else bool(report.success)

    def exporter(self, name: str) -> Callable[..., Any]:
        try:
            return resolve(self.exporters[name])
        except KeyError:
            known = ", ".join(sorted(self.exporters)) or "none"
            raise InvalidOptionError(
                f"robot {self.name} has no {name!r} export (its exports: {known})"
            ) from None

    def make_task(self, values: Mapping[str, Any], seed: int | None = None) -> Task | None:
        """The task given by command-line values (``{"start": 100.0, "dust": 500.0}``); None when no
        value is given. Values for options the robot does not have, or only some of its options, are
        an ``InvalidOptionError`` naming what the robot takes."""
        given = {flag: value for flag, value in values.items() if value is not None}
        if not given:
            return None
        own = {option.flag: option for option in self.task_options}
        flags = " ".join(f"--{flag}" for flag in own) or "none"
        foreign = sorted(set(given) - set(own))
        if foreign:
            named = ", ".join(f"--{flag}" for flag in foreign)
            raise InvalidOptionError(
                f"{named}: not a task option of robot {self.name} (its task options: {flags})"
            )
        missing = [flag for flag in own if flag not in given]
        if missing:
            raise InvalidOptionError(f"robot {self.name}'s task needs all of {flags}; missing --{missing[0]}")
        arguments = {own[flag].parameter: parse_task_value(own[flag], value) for flag, value in given.items()}
        robot = self.load()
        task: Task = robot.make_task(**arguments, seed=seed)  # type: ignore[attr-defined]
        return task


def parse_task_value(option: TaskOption, value: Any) -> Any:
    """A task option's value from its text (numbers pass through), per ``option.kind``."""
    if option.kind == "number":
        if isinstance(value, int | float):
            return float(value)
        return _numbers(option, value, 1)[0]
    numbers = _numbers(option, value, None)
    if len(numbers) % 2 or (option.kind == "point" and len(numbers) != 2):
        shape = "X,Y" if option.kind == "point" else "X1,Y1,X2,Y2,..."
        raise InvalidOptionError(f"--{option.flag} needs {shape}, got {value!r}")
    pairs = [[numbers[i], numbers[i + 1]] for i in range(0, len(numbers), 2)]
    return pairs[0] if option.kind == "point" else pairs


def _numbers(option: TaskOption, value: Any, count: int | None) -> list[float]:
    """The numbers of a task option's value: text (``"2,1"``) or numbers, flat or nested."""
    import math

    try:
        if isinstance(value, str):
            numbers = [float(p) for p in value.replace(" ", ",").split(",") if p]
        else:
            numbers = [float(v) for v in _flat(value)]
    except (TypeError, ValueError):
        raise InvalidOptionError(f"--{option.flag} needs numbers, got {value!r}") from None
    if not numbers or (count is not None and len(numbers) != count) or not all(map(math.isfinite, numbers)):
        raise InvalidOptionError(f"--{option.flag} needs finite numbers, got {value!r}")
    return numbers


def _flat(value: Any) -> list[Any]:
    if isinstance(value, str | bytes) or not hasattr(value, "__iter__"):
        return [value]
    return [number for part in value for number in _flat(part)]


# --------------------------------------------------------------------------------- built-in robots
BUILT_IN: tuple[RobotEntry, ...] = (
    RobotEntry(
        name="vacuumbot",
        model="robots.vacuumbot:VacuumBot",
        planner="shooting",
        description="side-view cart with a telescoping arm that reaches a dust particle (2-D)",
        alpha_unit=1.0,
        rollout="robots.vacuumbot.fast_rollout:default_rollout",
        renderer="vadcli.render.vacuumbot",
        world="vadcli.sim.vacuumbot_world:execute",
        task_options=(
            TaskOption("start", "start_x", help="VacuumBot start x (px), with --dust."),
            TaskOption("dust", "dust_x", help="VacuumBot dust x (px), with --start."),
        ),
        terminal_rows_per_column=0.14,
        picture="side view: floor, cart, telescoping arm and the dust it must reach",
    ),
    RobotEntry(
        name="cassie",
        model="robots.cassie:Cassie",
        planner="collocation",
        description="the Cassie biped's pelvis walking to a goal around cones (CasADi + IPOPT)",
        # vad's default α (1000) becomes the release's 1e5 for Cassie, whose base cost holds 1e3 * T
        # and a 1e6 goal term.
        alpha_unit=100.0,
        renderer="vadcli.render.cassie",
        task_options=(
            TaskOption("goal", "goal", kind="point", help="Cassie goal X,Y (m), with --cones."),
            TaskOption("cones", "cones", kind="points", help="Cassie cones X1,Y1,X2,Y2 (m), with --goal."),
        ),
        exporters={
            "pelvis-csv": "vadcli.render.cassie:export_csv",
            "motion-csv": "vadcli.render.cassie:export_motion_csv",
        },
        rosbag_layout="vadcli.exports:pelvis_path_messages",
        picture="left: top view with cones, goal and path; right: side view of pelvis height and pitch",
    ),
    RobotEntry(
        name="toy",
        model="robots.toy:ToyRobot",
        planner="shooting",
        description="a 1-D point mass that stops at a goal (for tests)",
    ),
)


# ---------------------------------------------------------------------------------------- lookup
def robot_names() -> tuple[str, ...]:
    """Every registered robot's name (built-in and installed), sorted; imports no robot."""
    return tuple(sorted(set(_built_in()) | set(_installed_names())))


def check_robot_name(name: str) -> str:
    """``name`` if a robot is registered under it; else UnknownRobotError naming the known robots."""
    if name in _built_in() or name in _installed_names():
        return name
    raise UnknownRobotError(f"unknown robot {name!r}; known robots: {', '.join(robot_names())}")


def entry_for(name: str) -> RobotEntry:
    """The registry entry of the robot called ``name``."""
    built_in = _built_in()
    if name in built_in:
        return built_in[name]
    check_robot_name(name)
    return _installed_entry(name)


def robot_entry(robot: Robot) -> RobotEntry:
    """The entry of a robot object (by the name in its spec)."""
    return entry_for(robot.spec.name)


def load_robot(name: str) -> Robot:
    """The robot registered under ``name``; raises UnknownRobotError with the known names."""
    return entry_for(name).load()


@cache
def _built_in() -> dict[str, RobotEntry]:
    return {entry.name: entry for entry in BUILT_IN}


@cache
def _installed_names() -> tuple[str, ...]:
    return tuple(point.name for point in _entry_points() if point.name not in _built_in())


def _entry_points() -> tuple[Any, ...]:
    from importlib.metadata import entry_points

    return tuple(entry_points(group=ENTRY_POINT_GROUP))


@cache
def _installed_entry(name: str) -> RobotEntry:
    point = next(p for p in _entry_points() if p.name == name)
    try:
        value = point.load()
        # A callable entry point (a function returning the entry) runs here, inside the same guard.
        entry = value() if callable(value) and not isinstance(value, RobotEntry) else value
    except Exception as error:  # a broken plug-in must not take vad down with a traceback
        raise UnknownRobotError(
            f"robot {name!r} is installed but cannot be loaded (entry point {point.value}): "
            f"{_first_line(error)}"
        ) from None
    if not isinstance(entry, RobotEntry):
        raise UnknownRobotError(
            f"robot {name!r}: entry point {point.value} gives {reprlib.repr(entry)} "
            f"({type(entry).__name__}), not a RobotEntry"
        )
    if entry.name != name:
        raise UnknownRobotError(f"robot {name!r}: its entry point's RobotEntry is named {entry.name!r}")
    return entry


def _first_line(error: BaseException) -> str:
    """An exception as one line of text (its type when it has no message)."""
    text = str(error).strip()
    return text.splitlines()[0] if text else type(error).__name__


_INSTANCES: dict[str, Robot] = {}


def _instance(entry: RobotEntry) -> Robot:
    robot = _INSTANCES.get(entry.name)
    if robot is not None:
        return robot
    try:
        factory = resolve(entry.model)
    except (ImportError, AttributeError) as error:  # a missing back end, or a misspelt "module:Class"
        raise UnknownRobotError(
            f"robot {entry.name!r} is registered but not available (model {entry.model}): "
            f"{_first_line(error)}"
        ) from None
    robot = factory()
    if robot.spec.name != entry.name:
        raise UnknownRobotError(f"robot {entry.name!r}: its model's spec is named {robot.spec.name!r}")
    _INSTANCES[entry.name] = robot
    return robot


def resolve(reference: str) -> Any:
    """The object a ``"module:attribute"`` reference names (imported now)."""
    module_name, _, attribute = reference.partition(":")
    value: Any = importlib.import_module(module_name)
    for part in attribute.split(".") if attribute else ():
        value = getattr(value, part)
    return value
