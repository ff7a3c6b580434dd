"""Pictures and files for people and tools, by robot: GIF animations, PNG strips, CSV waypoints."""

from __future__ import annotations

import csv
import json
from collections.abc import Mapping
from pathlib import Path

from vadcli.atomic import replacing
from vadcli.errors import InvalidOptionError, OutputError
from vadcli.types import Trajectory


def write_gif_for(robot: str, trajectory: Trajectory, path: Path, *, caption: str | None = None) -> None:
    try:
        if robot == "vacuumbot":
            from vadcli.render.vacuumbot import write_gif

            write_gif(trajectory, path, caption=caption)
        elif robot == "cassie":
            from vadcli.render.cassie import write_gif as write_cassie_gif  # type: ignore[import-not-found]

            write_cassie_gif(trajectory, path, caption=caption)
        else:
            raise InvalidOptionError(f"no renderer for robot {robot!r}")
    except OSError as error:
        raise OutputError(f"{path}: cannot write ({error.strerror or error})") from None


def write_strip_for(robot: str, trajectory: Trajectory, path: Path, *, caption: str | None = None) -> None:
    try:
        if robot == "vacuumbot":
            from vadcli.render.vacuumbot import write_strip

            write_strip(trajectory, path, caption=caption)
        elif robot == "cassie":
            from vadcli.render.cassie import write_strip as write_cassie_strip  # type: ignore[import-not-found]

            write_cassie_strip(trajectory, path, caption=caption)
        else:
            raise InvalidOptionError(f"no renderer for robot {robot!r}")
    except OSError as error:
        raise OutputError(f"{path}: cannot write ({error.strerror or error})") from None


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
