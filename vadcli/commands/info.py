"""``vad info``: a readable summary of a session file (or JSON), its lineage and what wrote it.

Every string in a session file is untrusted: the human view passes each one through
``vadcli.console.printable`` (control characters shown as escapes, long text cut) and hands rich
``Text`` objects, never markup, so a session id holding ``ESC]0;...BEL`` cannot reach the terminal raw
and one holding ``[/bold]`` cannot break rich. The JSON view keeps the values as they are
(``json.dumps`` escapes control characters).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from vadcli.console import printable
from vadcli.session.io import LoadedSession
from vadcli.session.model import Session


def _lineage_entry(entry: Mapping[str, Any]) -> dict[str, Any]:
    parents = entry.get("parents") or []
    return {
        "command": entry.get("command"),
        "time": entry.get("time"),
        "argv": list(entry.get("argv") or []),
        "seed": entry.get("seed"),
        "tool_version": entry.get("tool_version"),
        "parents": [
            {"path": p.get("path"), "sha256": p.get("sha256"), "session_id": p.get("session_id")}
            for p in parents
            if isinstance(p, Mapping)
        ],
    }


def _environment(loaded: LoadedSession) -> dict[str, Any] | None:
    if loaded.path == "<stdin>":
        return None  # the bytes are gone; the reader does not keep the environment (yet)
    from vadcli.session.provenance import read_environment

    return read_environment(loaded.path)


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
        "history": [_lineage_entry(h) for h in session.history if isinstance(h, Mapping)],
        "environment": _environment(loaded),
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
        augment = m.training.get("augment")
        if isinstance(augment, list) and augment and all(isinstance(a, str) for a in augment):
            out["model"]["augment"] = augment
    return out


def _text(value: object, limit: int = 200) -> Any:
    """A rich Text of ``value`` made printable: shown literally, never read as markup."""
    from rich.text import Text

    return Text(printable("-" if value is None else value, limit))


def _counts(counts: Mapping[str, int]) -> str:
    return ", ".join(f"{name} {count}" for name, count in counts.items())


def _short(digest: object, length: int = 12) -> str:
    text = str(digest or "")
    return text[:length] + "…" if len(text) > length else text or "?"


def render(info: dict[str, Any], session: Session) -> Any:
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    table = Table(title=_text(info["path"]), show_header=False, title_justify="left")
    table.add_column("field", style="bold")
    table.add_column("value")

    def row(field: str, value: object, limit: int = 200) -> None:
        table.add_row(field, _text(value, limit))

    row("robot", info["robot"])
    row("session", f"{info['session_id']} ({info['created_at']})")
    row("sha256", _short(info["sha256"], 16))
    origins = f" ({_counts(info['origins'])})" if info["origins"] else ""
    row("trajectories", f"{info['trajectories']}{origins}")
    row("rounds", info["rounds"])
    sources = f" ({_counts(info['label_sources'])})" if info["label_sources"] else ""
    row("labels", f"{info['labels']}{sources}; {info['unlabelled']} unlabelled")
    solver = info["solver"]
    if info["trajectories"]:
        row("solver", f"{solver['success']} succeeded, {solver['failed']} failed")
    if info["model"]:
        m = info["model"]
        networks = ", ".join(str(n) for n in m["networks"])
        copies = f" and their {', '.join(m['augment'])} copies" if m.get("augment") else ""
        trained = f"trained on {m['labels']} labels{copies}"
        row("model", f"{m['method']} [{networks}] {trained}, {_short(m['sha256'])}", 400)
    if info["evaluation"]:
        row("evaluation", info["evaluation"], 400)
    environment = info.get("environment")
    if environment:
        packages = environment.get("packages") or {}
        versions = ", ".join(f"{name} {version or 'absent'}" for name, version in packages.items())
        row("written by", f"Python {environment.get('python', '?')}; {versions}", 400)
        row("git commit", environment.get("git_commit") or "- (not run from a git checkout)")
    else:
        row("written by", "- (not recorded)")
    parts: list[Any] = [table]
    history = info["history"]
    if history:
        lineage = Table(title=_text("lineage (oldest first)"), title_justify="left", show_lines=False)
        for column in ("#", "command", "time", "command line", "parents (sha256, path)"):
            lineage.add_column(column, justify="right" if column == "#" else "left")
        for index, entry in enumerate(history, start=1):
            parents = Text("\n").join(_text(f"{_short(p['sha256'])} {p['path']}") for p in entry["parents"])
            lineage.add_row(
                str(index),
                _text(entry["command"]),
                _text(entry["time"]),
                _text(" ".join(str(a) for a in entry["argv"]) or "-", 400),
                parents if entry["parents"] else _text("-"),
            )
        parts.append(lineage)
    else:
        table.add_row("lineage", _text("- (no command recorded)"))
    return Group(*parts)
