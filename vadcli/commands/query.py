"""``vad query``: optimise a batch of query trajectories for chosen target emotions."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from robots import load_robot
from robots.base import TorchRobot
from vadcli import defaults
from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.model.style_net import StyleTerm
from vadcli.queries import STRATEGIES, QueryTarget, select_targets
from vadcli.seeding import child_seed, stream
from vadcli.session.model import ModelRecord, Session, StoredTrajectory
from vadcli.types import Task, Trajectory


@dataclass(frozen=True)
class QueryOptions:
    robot: str = "vacuumbot"
    batch: int = 20
    strategy: str = "active"
    seed: int = 0
    round: int | None = None
    """Defaults to one more than the largest round in the label files."""
    alpha: float = defaults.ALPHA
    base_iterations: int = defaults.BASE_ITERATIONS
    style_iterations: int = defaults.STYLE_ITERATIONS
    evaluation_emotions: int = 6
    lexicon: str | None = None
    emotive_threshold: float = 0.7
    method: str = "ours"
    extra: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.batch <= 0:
            raise InvalidOptionError(f"--batch must be positive, got {self.batch}")
        if self.strategy not in STRATEGIES:
            raise InvalidOptionError(
                f"--strategy must be one of {', '.join(STRATEGIES)}, got {self.strategy!r}"
            )


def plan_trajectories(
    robot_name: str,
    tasks: Sequence[Task],
    targets: Sequence[QueryTarget],
    model: ModelRecord,
    *,
    alpha: float,
    base_iterations: int,
    style_iterations: int,
    report: Reporter,
    description: str = "optimising",
) -> list[Trajectory]:
    """Optimise one trajectory per (task, target) with the model's style cost, batched."""
    from vadcli.model.records import style_term

    robot = load_robot(robot_name)
    effective_alpha = alpha * float(getattr(robot, "alpha_unit", 1.0))
    terms = [style_term(model, t.vad, effective_alpha, t.name) for t in targets]
    if robot.spec.backend == "torch":
        from vadcli.optim.shooting import PlanOptions, plan

        options = PlanOptions(
            alpha=alpha,
            base_iterations=base_iterations,
            style_iterations=style_iterations,
            restarts=defaults.RESTARTS,
        )
        with report.progress(description, total=1.0) as bar:

            def progress(done: int, total: int) -> None:
                bar.update(done, total)

            torch_robot: TorchRobot = robot  # type: ignore[assignment]
            return plan(torch_robot, tasks, terms, options, progress=progress)
    from vadcli.optim.collocation import CollocationOptions, plan_cassie

    options_c = CollocationOptions(
        max_iter_base=max(base_iterations, 1), max_iter_style=max(style_iterations, 1)
    )
    with report.progress(description, total=len(tasks)) as bar:
        styles: list[StyleTerm | None] = list(terms)
        return list(
            plan_cassie(robot, list(tasks), styles, options_c, progress=lambda d, t: bar.update(d, t))  # type: ignore[arg-type]
        )


def run(
    labels: Sequence[Session],
    options: QueryOptions,
    *,
    model: ModelRecord | None = None,
    report: Reporter = NULL_REPORTER,
) -> Session:
    robot = load_robot(options.robot)
    for s in labels:
        if s.robot != robot.spec.name:
            raise InvalidInputError(f"label file is for robot {s.robot!r}, not {robot.spec.name!r}")
    if model is not None and model.robot != robot.spec.name:
        raise InvalidInputError(f"model is for robot {model.robot!r}, not {robot.spec.name!r}")
    previous = np.array([label.vad.as_array() for s in labels for label in s.labels]).reshape(-1, 3)
    round_index = options.round if options.round is not None else max([s.rounds for s in labels], default=0)
    seed = options.seed
    emotive = None
    if options.strategy in ("active", "kmeans"):
        from lexicon import emotive_points, load_lexicon

        emotive = emotive_points(load_lexicon(options.lexicon), options.emotive_threshold)
    evaluation = None
    if options.strategy == "eval":
        from lexicon import evaluation_emotions

        evaluation = evaluation_emotions(options.evaluation_emotions)
    targets = select_targets(
        options.strategy,
        options.batch,
        stream(seed, "targets", round_index),
        emotive=emotive,
        previous_labels=previous,
        evaluation=evaluation,
    )
    task_seeds = [child_seed(seed, "task", round_index, i) for i in range(options.batch)]
    tasks = [
        Task(robot=t.robot, params=t.params, seed=s)
        for t, s in ((robot.sample_task(np.random.default_rng(s)), s) for s in task_seeds)
    ]
    if model is None:
        from vadcli.model.records import untrained_model

        model = untrained_model(robot, seed)
        report.info("no model given: queries use an untrained (randomly initialised) network, as in round 1")
    trajectories = plan_trajectories(
        robot.spec.name,
        tasks,
        targets,
        model,
        alpha=options.alpha,
        base_iterations=options.base_iterations,
        style_iterations=options.style_iterations,
        report=report,
        description=f"round {round_index + 1}: optimising {options.batch} queries",
    )
    items = [
        StoredTrajectory(
            trajectory=traj,
            features=robot.features(traj),
            origin="query",
            round=round_index,
            seed=task_seeds[i],
            method=model.method,
            model_hash=model.sha256,
            target_name=targets[i].name,
        )
        for i, traj in enumerate(trajectories)
    ]
    failed = [i for i, t in enumerate(trajectories) if t.solve is not None and not t.solve.success]
    if failed:
        report.warn(f"{len(failed)} of {len(items)} queries do not meet the success constraint: {failed}")
    session = Session(robot=robot.spec.name, robot_spec=robot.spec.as_dict())
    return session.with_trajectories(items).with_history("query", options=asdict(options), seed=seed)
