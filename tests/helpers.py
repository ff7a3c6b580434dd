"""Small builders shared by tests (real components, fast settings)."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import typer

from robots.vacuumbot import VacuumBot
from vadcli.commands import label, query, train
from vadcli.console import NullReporter
from vadcli.planning import PlanSettings
from vadcli.session.model import Label, Session, StoredTrajectory
from vadcli.types import VAD

FAST = {"base_iterations": 20, "style_iterations": 40}
REPOSITORY = Path(__file__).resolve().parent.parent
"""The checkout these tests run in (its docs/, vadcli/data/, ...)."""


def vad(
    *args: str, stdin: bytes | None = None, cwd: Path | None = None
) -> subprocess.CompletedProcess[bytes]:
    return subprocess.run(
        [sys.executable, "-m", "vadcli", *args], input=stdin, capture_output=True, cwd=cwd, timeout=300
    )


def mounted(register: Callable[[typer.Typer], None]) -> typer.Typer:
    """A throwaway typer app holding the commands a CLI module's ``register`` adds."""
    application = typer.Typer(pretty_exceptions_enable=False, add_completion=False)
    register(application)
    return application


def one_line_error(result: subprocess.CompletedProcess[bytes], *fragments: str) -> str:
    err = result.stderr.decode()
    assert result.returncode != 0
    assert "Traceback" not in err
    lines = [line for line in err.strip().splitlines() if line.startswith("error:")]
    assert len(lines) == 1, err
    for fragment in fragments:
        assert fragment in lines[0], err
    return lines[0]


def straight_trajectory(start: float = 100.0, dust: float = 700.0) -> StoredTrajectory:
    """The warm-start motion of a task, rolled out exactly (no optimisation)."""
    robot = VacuumBot()
    task = robot.make_task(start, dust)
    traj = replace(robot.simulate(task, robot.initial_controls(task), 0.2), target=VAD(0.1, 0.2, 0.3))
    return StoredTrajectory(trajectory=traj, features=robot.features(traj), origin="query", round=0, seed=7)


def small_session(count: int = 3, labelled: bool = True) -> Session:
    robot = VacuumBot()
    items = [straight_trajectory(100.0 + 50 * i, 700.0 + 10 * i) for i in range(count)]
    session = Session(robot="vacuumbot", robot_spec=robot.spec.as_dict()).with_trajectories(items)
    if labelled:
        session = session.with_labels(
            Label(trajectory=t.uid, vad=robot.perceive(t.trajectory), source="simulated") for t in items
        )
    return session.with_history("test", options={"count": count}, seed=0)


def teach(rounds: int, batch: int, seed: int = 0, **plan: int) -> tuple[list[Session], Session]:
    """Run the teaching loop in memory: (label sessions, last model session)."""
    settings = {**FAST, **plan}
    sessions: list[Session] = []
    model = None
    trained = None
    for r in range(rounds):
        options = query.QueryOptions(
            batch=batch, strategy="active", seed=seed, round=r, plan=PlanSettings(**settings)
        )
        queries = query.run(sessions, options, model=model)
        sessions.append(label.run_simulated(queries, label.LabelOptions()))
        trained = train.run(sessions, train.TrainOptions(seed=seed))
        model = trained.model
    assert trained is not None
    return sessions, trained


def with_target_names(session: Session, names: list[str]) -> Session:
    """The session's trajectories as if queried for the named emotions (round 0, seed 1), labels kept."""
    items = [
        StoredTrajectory(
            trajectory=t.trajectory,
            features=t.features,
            origin=t.origin,
            round=0,
            seed=1,
            target_name=name,
            uid=t.uid,
        )
        for t, name in zip(session.trajectories, names, strict=True)
    ]
    out = Session(robot=session.robot, robot_spec=session.robot_spec).with_trajectories(items)
    return out.with_labels(session.labels)


class WarningsReporter(NullReporter):
    """A reporter that keeps the warnings it is given (``messages``) and says nothing else."""

    def __init__(self) -> None:
        self.messages: list[str] = []

    def warn(self, message: str) -> None:
        self.messages.append(message)
