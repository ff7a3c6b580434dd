"""What the command line prints about a session's trajectories (one row per trajectory)."""

from __future__ import annotations

from typing import Any

from vadcli.registry import load_robot
from vadcli.session.model import Session


def trajectory_rows(session: Session) -> list[dict[str, Any]]:
    """Per trajectory: target, what the simulated human sees, the solver's status and the duration."""
    robot = load_robot(session.robot)
    rows: list[dict[str, Any]] = []
    for index, item in enumerate(session.trajectories):
        traj = item.trajectory
        solve = traj.solve
        rows.append(
            {
                "index": index,
                "uid": item.uid,
                "target": None if traj.target is None else list(traj.target.as_array()),
                "target_name": item.target_name,
                "perceived": list(robot.perceive(traj).as_array()),
                "status": solve.status if solve else "",
                "success": solve.success if solve else None,
                "iterations": solve.iterations if solve else None,
                "duration_s": traj.duration_s,
            }
        )
    return rows


def choose_robot(requested: str | None, sessions: list[Session]) -> str:
    """The robot of a command: the one asked for, else the input files' (which must agree), else
    VacuumBot."""
    from vadcli.errors import InvalidInputError

    known = {s.robot for s in sessions}
    if requested is not None:
        return requested
    if len(known) > 1:
        raise InvalidInputError(f"the input files are for different robots: {', '.join(sorted(known))}")
    return known.pop() if known else "vacuumbot"
