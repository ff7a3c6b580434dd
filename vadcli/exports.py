"""Pictures and files for people and tools, by robot: GIF animations, PNG strips, CSV waypoints."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Mapping
from pathlib import Path

from vadcli.atomic import replacing
from vadcli.errors import InvalidOptionError
from vadcli.types import Trajectory


def write_gif_for(robot: str, trajectory: Trajectory, path: Path, *, caption: str | None = None) -> None:
    """The robot's animated GIF of ``trajectory``."""
    _renderer(robot, "write_gif")(trajectory, path, caption=caption)


def write_strip_for(robot: str, trajectory: Trajectory, path: Path, *, caption: str | None = None) -> None:
    """The robot's PNG strip of frames of ``trajectory``."""
    _renderer(robot, "write_strip")(trajectory, path, caption=caption)


def _renderer(robot: str, name: str) -> Callable[..., object]:
    if robot == "vacuumbot":
        from vadcli.render import vacuumbot as module
    elif robot == "cassie":
        from vadcli.render import cassie as module  # type: ignore[no-redef]
    else:
        raise InvalidOptionError(f"no renderer for robot {robot!r}")
    function: Callable[..., object] = getattr(module, name)
    return function


def write_waypoints_csv(
    state_names: list[str], control_names: list[str], trajectory: Trajectory, path: Path
) -> None:
    """Columns: time_s, every state, then the control held from this waypoint on (empty on the last)."""
    with replacing(path) as temporary, temporary.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time_s", *state_names, *control_names])
        times = trajectory.times
        for k in range(trajectory.steps + 1):
            if k < trajectory.steps:
                controls = [f"{v:.6f}" for v in trajectory.controls[k]]
            else:
                controls = [""] * len(control_names)
            writer.writerow([f"{times[k]:.6f}", *(f"{v:.6f}" for v in trajectory.states[k]), *controls])


def write_json(payload: Mapping[str, object], path: Path, *, create_folder: bool = False) -> None:
    """``payload`` as indented JSON (numpy numbers as floats), replacing ``path`` atomically."""
    with replacing(path, create_folder=create_folder) as temporary:
        temporary.write_text(json.dumps(payload, indent=2, default=float) + "\n", encoding="utf-8")
