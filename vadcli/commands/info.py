"""``vad info``: a readable summary of a session file (or JSON)."""

from __future__ import annotations

from typing import Any

import numpy as np

from vadcli.session.io import LoadedSession
from vadcli.session.model import Session


def summary(loaded: LoadedSession) -> dict[str, Any]:
    session = loaded.session
    trajectories = session.trajectories
    solved = [t for t in trajectories if t.trajectory.solve is not None]
    origins: dict[str, int] = {}
    for t in trajectories:
        origins[t.origin] = origins.get(t.origin, 0) + 1
    sources: dict[str, int] = {}
    for label in session.labels:
        sources[label.source] = sources.get(label.source, 0) + 1
    out: dict[str, Any] = {
        "path": loaded.path,
        "sha256": loaded.sha256,
        "session_id": session.session_id,
        "created_at": session.created_at,
        "robot": session.robot,
        "tasks": len(session.tasks),
        "trajectories": len(trajectories),
        "origins": origins,
        "rounds": session.rounds,
        "labels": len(session.labels),
        "label_sources": sources,
        "unlabelled": len(session.unlabelled()),
        "solver": {
            "success": sum(1 for t in solved if t.trajectory.solve and t.trajectory.solve.success),
            "failed": sum(1 for t in solved if t.trajectory.solve and not t.trajectory.solve.success),
            "median_iterations": float(np.median([t.trajectory.solve.iterations for t in solved]))  # type: ignore[union-attr]
            if solved
            else None,
        },
        "model": None,
        "evaluation": session.evaluation.get("summary") if session.evaluation else None,
        "history": [
            {"command": h.get("command"), "time": h.get("time"), "parents": len(h.get("parents", []))}
            for h in session.history
        ],
    }
    if session.model is not None:
        m = session.model
        out["model"] = {
            "method": m.method,
            "networks": sorted(m.networks),
            "architecture": dict(m.architecture),
            "sha256": m.sha256,
            "labels": m.training.get("labels"),
        }
    return out


def render(info: dict[str, Any], session: Session) -> Any:
    from rich.table import Table

    table = Table(title=f"{info['path']}", show_header=False, title_justify="left")
    table.add_column("field", style="bold")
    table.add_column("value")
    table.add_row("robot", info["robot"])
    table.add_row("session", f"{info['session_id']} ({info['created_at']})")
    table.add_row("sha256", info["sha256"][:16] + "…")
    table.add_row("trajectories", f"{info['trajectories']} " + str(info["origins"] or ""))
    table.add_row("rounds", str(info["rounds"]))
    table.add_row(
        "labels", f"{info['labels']} {info['label_sources'] or ''}; {info['unlabelled']} unlabelled"
    )
    solver = info["solver"]
    if info["trajectories"]:
        table.add_row("solver", f"{solver['success']} succeeded, {solver['failed']} failed")
    if info["model"]:
        m = info["model"]
        table.add_row(
            "model", f"{m['method']} {m['networks']} trained on {m['labels']} labels, {m['sha256'][:12]}…"
        )
    if info["evaluation"]:
        table.add_row("evaluation", str(info["evaluation"]))
    table.add_row("history", " → ".join(h["command"] for h in info["history"]) or "-")
    return table
