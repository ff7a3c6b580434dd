"""Pictures and files for people and tools, by robot: GIF animations, PNG strips, CSV waypoints."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from vadcli.atomic import replacing
from vadcli.types import Trajectory

if TYPE_CHECKING:
    from vadcli.session.model import Session


def write_gif_for(robot: str, trajectory: Trajectory, path: Path, *, caption: str | None = None) -> None:
    """The robot's animated GIF of ``trajectory``."""
    _renderer(robot, "write_gif")(trajectory, path, caption=caption)


def write_strip_for(robot: str, trajectory: Trajectory, path: Path, *, caption: str | None = None) -> None:
    """The robot's PNG strip of frames of ``trajectory``."""
    _renderer(robot, "write_strip")(trajectory, path, caption=caption)


def _renderer(robot: str, name: str) -> Callable[..., object]:
    """The function ``name`` of the robot's renderer; robots without one are drawn by the generic
    channel plots of ``vadcli.labeller.video``."""
    from vadcli.registry import entry_for

    module = entry_for(robot).renderer_module()
    if module is None:
        from vadcli.labeller import video

        generic: Callable[..., object] = video.write_gif if name == "write_gif" else video.write_strip
        return generic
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


SESSION_SUFFIXES = (".h5", ".hdf5")
EXPORT_SUFFIXES = (*SESSION_SUFFIXES, ".csv", ".json", ".gif", ".png")


def check_export_paths(paths: Sequence[Path]) -> None:
    """Every path's suffix names an export; an InvalidOptionError naming the first that does not."""
    from vadcli.errors import InvalidOptionError

    for path in paths:
        if path.suffix.lower() not in EXPORT_SUFFIXES:
            raise InvalidOptionError(f"{path}: unknown export type; use .h5, .csv, .json, .gif or .png")


def export_trajectory(
    session: Session, path: Path, *, caption: str, summary: Mapping[str, object], index: int = 0
) -> None:
    """Write trajectory ``index`` of ``session`` to ``path`` by its suffix (not a session file):
    ``.gif`` animation, ``.png`` frame strip, ``.csv`` waypoints, ``.json`` summary with the arrays."""
    traj = session.trajectories[index].trajectory
    suffix = path.suffix.lower()
    if suffix == ".gif":
        write_gif_for(session.robot, traj, path, caption=caption)
    elif suffix == ".png":
        write_strip_for(session.robot, traj, path, caption=caption)
    elif suffix == ".csv":
        spec = session.robot_spec
        write_waypoints_csv(list(spec["state_names"]), list(spec["control_names"]), traj, path)
    elif suffix == ".json":
        arrays = {
            "states": traj.states.tolist(),
            "controls": traj.controls.tolist(),
            "dts": traj.dts.tolist(),
        }
        write_json(dict(summary) | arrays, path)
    else:
        from vadcli.errors import InvalidOptionError

        raise InvalidOptionError(f"{path}: not a trajectory export (.gif, .png, .csv or .json)")
