"""The one planning seam: ``plan(robot, requests, model, settings) -> list[StoredTrajectory]``.

Every command that makes trajectories (query, generate, evaluate, say, demo, experiment) calls ``plan``.
It turns each request's target into the model's style term with the style weight α in the robot's unit
(``RobotEntry.alpha_unit``), hands the batch to the robot's planner (torch single shooting or CasADi
collocation, named by the registry entry), and wraps each optimised trajectory as a ``StoredTrajectory``
with its features and provenance. ``PlanSettings`` is the one home of α and the iteration caps; each
trajectory records the α it was optimised with (``meta["alpha"]``) and its ``SolveRecord``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from vadcli import defaults
from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.queries import QueryTarget
from vadcli.registry import RobotEntry, entry_for

if TYPE_CHECKING:
    from robots.base import Robot
    from vadcli.model.network import StyleTerm
    from vadcli.session.model import ModelRecord, StoredTrajectory
    from vadcli.types import Task, Trajectory

Progress = Callable[[int, int], None]


MAX_ITERATIONS = 100_000
"""The largest iteration cap of a solve (``--base-iterations``, ``--style-iterations``)."""


@dataclass(frozen=True)
class PlanSettings:
    """The style weight and the iteration caps of every planner (the command line's --alpha, ...)."""

    alpha: float = defaults.ALPHA
    """Style weight against the base cost, in the robot's unit (``RobotEntry.alpha_unit``)."""
    base_iterations: int = defaults.BASE_ITERATIONS
    """Iteration cap of the base solve (no style)."""
    style_iterations: int = defaults.STYLE_ITERATIONS
    """Iteration cap of the style solve, warm-started from the base solve."""
    plan_with: str = "first"
    """Which networks of an ensemble model the style cost uses (``network.PLAN_WITH``: member 0, the
    members' mean VAD, or the members' mean cost); a single network plans alone whatever this says."""

    def __post_init__(self) -> None:
        from vadcli.model.network import PLAN_WITH

        if self.plan_with not in PLAN_WITH:
            raise InvalidOptionError(
                f"--plan-with must be one of {', '.join(PLAN_WITH)}, got {self.plan_with!r}"
            )
        if not (math.isfinite(self.alpha) and self.alpha >= 0):
            raise InvalidOptionError(f"--alpha must be a non-negative number, got {self.alpha}")
        for name in ("base_iterations", "style_iterations"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= MAX_ITERATIONS:
                raise InvalidOptionError(
                    f"--{name.replace('_', '-')} must be a whole number in "
                    f"[0, {MAX_ITERATIONS:,}], got {value}"
                )


@dataclass(frozen=True)
class PlanRequest:
    """One trajectory to optimise: a task, the emotion to show, and where the result comes from."""

    task: Task
    target: QueryTarget
    origin: str = "query"
    """Recorded with the trajectory (``query``, ``generate``, ``say``, ``evaluate``)."""
    round: int = -1
    """The teaching round of a query (-1: not a query)."""


def plan(
    robot: str | RobotEntry,
    requests: Sequence[PlanRequest],
    model: ModelRecord,
    settings: PlanSettings | None = None,
    *,
    report: Reporter = NULL_REPORTER,
    description: str = "optimising",
) -> list[StoredTrajectory]:
    """Optimise one trajectory per request, all in one batch, with the model's style cost.

    Trajectories come back in the order of ``requests``, each with its ``SolveRecord``; one that misses
    the task's success constraint is flagged there (``success`` False), never passed off as solved.
    """
    from vadcli.session.model import StoredTrajectory

    entry = robot if isinstance(robot, RobotEntry) else entry_for(robot)
    settings = settings or PlanSettings()
    if model.robot != entry.name:
        raise InvalidInputError(f"the model is for robot {model.robot!r}, not {entry.name!r}")
    robot_model = entry.load()
    for request in requests:
        robot_model.validate_task(request.task)
    terms = style_terms(entry, model, [r.target for r in requests], settings.alpha, settings.plan_with)
    members = max((term.architecture.members for term in terms), default=1)
    tasks = [r.task for r in requests]
    with report.progress(description, total=max(len(tasks), 1)) as bar:
        batch = _Batch(robot_model, list(tasks), list(terms), settings, bar.update)
        trajectories = _PLANNERS[entry.planner](batch)
    if members == 1 and settings.plan_with != "first" and model.method == "ours":
        report.warn(
            f"--plan-with {settings.plan_with}: the model has one network (train it with --ensemble K), "
            "so that network plans alone"
        )
    if members > 1:  # recorded only where an ensemble planned, so other outputs stay as they were
        planned = {"plan_with": settings.plan_with, "ensemble_members": members}
        trajectories = [replace(t, meta={**t.meta, **planned}) for t in trajectories]
    items = [
        StoredTrajectory(
            trajectory=trajectory,
            features=robot_model.features(trajectory),
            origin=request.origin,
            round=request.round,
            seed=-1 if request.task.seed is None else int(request.task.seed),
            method=model.method,
            model_hash=model.sha256,
            target_name=request.target.name,
        )
        for request, trajectory in zip(requests, trajectories, strict=True)
    ]
    missed = failed(items)
    if missed:
        report.warn(
            f"{len(missed)} of {len(items)} trajectories miss the task's success constraint "
            f"(flagged in their solver records, kept all the same): {missed}"
        )
    return items


def style_terms(
    entry: RobotEntry,
    model: ModelRecord,
    targets: Sequence[QueryTarget],
    alpha: float,
    plan_with: str = "first",
) -> list[StyleTerm]:
    """The style term of each target (α in the robot's unit; an ensemble's members as ``plan_with``
    says, ``vadcli.model.network.PLAN_WITH``)."""
    from vadcli.model.records import style_terms as model_style_terms

    weight = alpha * entry.alpha_unit
    return model_style_terms(model, [(target.vad, target.name) for target in targets], weight, plan_with)


def failed(items: Sequence[StoredTrajectory]) -> list[int]:
    """Indices of the trajectories whose solve did not meet the task's success constraint."""
    return [
        i
        for i, item in enumerate(items)
        if item.trajectory.solve is not None and not item.trajectory.solve.success
    ]


def sample_tasks(robot: Robot, seeds: Sequence[int]) -> list[Task]:
    """One task per seed from the robot's task distribution, each recording its seed."""
    import numpy as np

    from vadcli.types import Task

    tasks = []
    for seed in seeds:
        task = robot.sample_task(np.random.default_rng(seed))
        tasks.append(Task(robot=task.robot, params=task.params, seed=seed))
    return tasks


# ----------------------------------------------------------------------------------------- planners
@dataclass(frozen=True)
class _Batch:
    """What a planner is handed: one trajectory to optimise per task, with its style term."""

    robot: Robot
    tasks: list[Task]
    terms: list[StyleTerm]
    settings: PlanSettings
    progress: Progress
    """progress(done, total)"""


def _plan_by_shooting(batch: _Batch) -> list[Trajectory]:
    """Torch single shooting, the whole batch at once (progress in iterations)."""
    from vadcli.optim.shooting import PlanOptions
    from vadcli.optim.shooting import plan as shoot

    options = PlanOptions(
        base_iterations=batch.settings.base_iterations,
        style_iterations=batch.settings.style_iterations,
        restarts=defaults.RESTARTS,
    )
    return shoot(batch.robot, batch.tasks, list(batch.terms), options, progress=batch.progress)  # type: ignore[arg-type]


def _plan_by_collocation(batch: _Batch) -> list[Trajectory]:
    """CasADi collocation with IPOPT, task by task (progress in trajectories)."""
    from vadcli.optim.collocation import CollocationOptions, plan_collocation

    options = CollocationOptions(
        max_iter_base=batch.settings.base_iterations, max_iter_style=batch.settings.style_iterations
    )
    styles: list[StyleTerm | None] = list(batch.terms)
    return plan_collocation(batch.robot, batch.tasks, styles, options, progress=batch.progress)  # type: ignore[arg-type]


_PLANNERS: dict[str, Callable[[_Batch], list[Trajectory]]] = {
    "shooting": _plan_by_shooting,
    "collocation": _plan_by_collocation,
}
