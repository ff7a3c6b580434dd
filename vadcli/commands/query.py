"""``vad query``: optimise a batch of query trajectories for chosen target emotions."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.planning import PlanRequest, PlanSettings, plan, sample_tasks
from vadcli.queries import STRATEGIES, QueryTarget, select_targets
from vadcli.registry import check_robot_name, load_robot
from vadcli.seeding import child_seed, stream
from vadcli.session.model import ModelRecord, Session
from vadcli.types import Task

MAX_BATCH = 1_000
"""The most queries in one batch (``--batch``): a person labels a few dozen; refused before planning."""
MAX_ROUND = 1_000_000


@dataclass(frozen=True)
class QueryOptions:
    robot: str = "vacuumbot"
    batch: int = 20
    strategy: str = "active"
    seed: int = 0
    round: int | None = None
    """Defaults to one more than the largest round in the label files."""
    plan: PlanSettings = field(default_factory=PlanSettings)
    evaluation_emotions: int = 6
    lexicon: str | None = None
    emotive_threshold: float = 0.7
    method: str = "ours"
    extra: dict[str, object] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_robot_name(self.robot)
        if not 0 < self.batch <= MAX_BATCH:
            raise InvalidOptionError(f"--batch must be between 1 and {MAX_BATCH:,}, got {self.batch}")
        if self.round is not None and not 0 <= self.round <= MAX_ROUND:
            raise InvalidOptionError(f"--round must be between 0 and {MAX_ROUND:,}, got {self.round}")
        if self.strategy not in STRATEGIES:
            raise InvalidOptionError(
                f"--strategy must be one of {', '.join(STRATEGIES)}, got {self.strategy!r}"
            )


def query_round(labels: Sequence[Session], options: QueryOptions) -> int:
    """The batch's round: ``options.round``, else one more than the largest round in the label files."""
    return options.round if options.round is not None else max([s.rounds for s in labels], default=0)


def choose(labels: Sequence[Session], options: QueryOptions) -> tuple[list[QueryTarget], list[Task]]:
    """The batch's targets (by ``options.strategy``) and tasks, one per query; nothing is optimised.

    ``run`` optimises exactly these, and ``vad experiment`` plans them in one batch with its evaluation.
    Each task records its seed, ``child_seed(options.seed, "task", round, i)``.
    """
    robot = load_robot(options.robot)
    previous = np.array([label.vad.as_array() for s in labels for label in s.labels]).reshape(-1, 3)
    round_index = query_round(labels, options)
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
    return targets, sample_tasks(robot, task_seeds)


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
    round_index = query_round(labels, options)
    seed = options.seed
    targets, tasks = choose(labels, options)
    if model is None:
        from vadcli.model.records import untrained_model

        model = untrained_model(robot, seed)
        report.info("no model given: queries use an untrained (randomly initialised) network, as in round 1")
    items = plan(
        robot.spec.name,
        [
            PlanRequest(task, target, "query", round_index)
            for task, target in zip(tasks, targets, strict=True)
        ],
        model,
        options.plan,
        report=report,
        description=f"round {round_index + 1}: optimising {options.batch} queries",
    )
    session = Session(robot=robot.spec.name, robot_spec=robot.spec.as_dict())
    return session.with_trajectories(items).with_history("query", options=asdict(options), seed=seed)
