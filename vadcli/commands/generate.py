"""``vad generate``: optimise trajectories for a target emotion with a trained style model."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from robots import load_robot
from vadcli import defaults
from vadcli.commands.query import plan_trajectories
from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidOptionError
from vadcli.queries import QueryTarget
from vadcli.seeding import child_seed
from vadcli.session.model import ModelRecord, Session, StoredTrajectory
from vadcli.types import VAD, Task


@dataclass(frozen=True)
class GenerateOptions:
    alpha: float = defaults.ALPHA
    base_iterations: int = defaults.BASE_ITERATIONS
    style_iterations: int = defaults.STYLE_ITERATIONS
    task_seed: int = 0
    tasks: int = 1

    def __post_init__(self) -> None:
        if self.tasks <= 0:
            raise InvalidOptionError(f"--tasks must be positive, got {self.tasks}")


def sample_tasks(robot_name: str, seed: int, count: int, name: str = "generate-task") -> list[Task]:
    robot = load_robot(robot_name)
    seeds = [child_seed(seed, name, i) for i in range(count)]
    tasks = []
    for s in seeds:
        task = robot.sample_task(np.random.default_rng(s))
        tasks.append(Task(robot=task.robot, params=task.params, seed=s))
    return tasks


def run(
    model: ModelRecord,
    targets: Sequence[QueryTarget],
    options: GenerateOptions,
    *,
    tasks: Sequence[Task] | None = None,
    origin: str = "generate",
    report: Reporter = NULL_REPORTER,
) -> Session:
    """One trajectory per (task, target): every target on every task."""
    robot = load_robot(model.robot)
    if tasks is None:
        tasks = sample_tasks(model.robot, options.task_seed, options.tasks)
    for task in tasks:
        robot.validate_task(task)
    pairs = [(task, target) for target in targets for task in tasks]
    trajectories = plan_trajectories(
        model.robot,
        [p[0] for p in pairs],
        [p[1] for p in pairs],
        model,
        alpha=options.alpha,
        base_iterations=options.base_iterations,
        style_iterations=options.style_iterations,
        report=report,
        description=f"optimising {len(pairs)} trajectories",
    )
    items = [
        StoredTrajectory(
            trajectory=traj,
            features=robot.features(traj),
            origin=origin,
            seed=task.seed if task.seed is not None else -1,
            method=model.method,
            model_hash=model.sha256,
            target_name=target.name,
        )
        for traj, (task, target) in zip(trajectories, pairs, strict=True)
    ]
    failed = sum(1 for t in trajectories if t.solve is not None and not t.solve.success)
    if failed:
        report.warn(f"{failed} of {len(items)} trajectories do not meet the success constraint (flagged)")
    session = Session(robot=model.robot, robot_spec=robot.spec.as_dict())
    return session.with_trajectories(items).with_history(
        origin,
        options={
            **asdict(options),
            "targets": [str(t.vad) for t in targets],
            "names": [t.name for t in targets],
        },
    )


def resolve_target(emotion: str | None, vad: str | None, lexicon: str | None = None) -> QueryTarget:
    """``--emotion NAME`` (evaluation emotion or lexicon word) or ``--vad v,a,d``."""
    if (emotion is None) == (vad is None):
        raise InvalidOptionError("give exactly one of --emotion NAME or --vad V,A,D")
    if vad is not None:
        return QueryTarget(vad=VAD.parse(vad))
    from lexicon import EVALUATION_EMOTIONS, emotion_vad

    assert emotion is not None
    name = emotion.strip().lower()
    value = emotion_vad(name, lexicon)
    return QueryTarget(vad=value, name=name if name in EVALUATION_EMOTIONS else "")
