"""Robot registry: name -> "module:Class", imported lazily (asking for VacuumBot never imports casadi)."""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

from vadcli.errors import UnknownRobotError

if TYPE_CHECKING:
    from robots.base import Robot

_ROBOTS: dict[str, str] = {
    "vacuumbot": "robots.vacuumbot:VacuumBot",
    "cassie": "robots.cassie:Cassie",
    "toy": "robots.toy:ToyRobot",
}


def robot_names() -> tuple[str, ...]:
    return tuple(sorted(_ROBOTS))


def load_robot(name: str) -> Robot:
    """The robot registered under ``name``; raises UnknownRobotError with the known names."""
    try:
        module_name, attr = _ROBOTS[name].split(":")
    except KeyError:
        raise UnknownRobotError(f"unknown robot {name!r}; known robots: {', '.join(robot_names())}") from None
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as error:
        raise UnknownRobotError(f"robot {name!r} is registered but not available: {error}") from None
    robot: Robot = getattr(module, attr)()
    return robot
