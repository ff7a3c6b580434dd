"""``vad query``: optimise a batch of query trajectories for chosen target emotions."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.planning import PlanRequest, PlanSettings, plan, sample_tasks
from vadcli.queries import STRATEGIES, UNCERTAINTY_STRATEGIES, QueryTarget, Uncertainty, select_targets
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


def choose(
    labels: Sequence[Session],
    options: QueryOptions,
    model: ModelRecord | None = None,
    *,
    report: Reporter = NULL_REPORTER,
) -> tuple[list[QueryTarget], list[Task]]:
    """The batch's targets (by ``options.strategy``) and tasks, one per query; nothing is optimised.

    ``run`` optimises exactly these, and ``vad experiment`` plans them in one batch with its evaluation.
    Each task records its seed, ``child_seed(options.seed, "task", round, i)``. ``disagreement`` and
    ``info-gain`` read the ``model``'s ensemble on the label files' trajectories; without one (no model,
    a single network, or no trajectories yet) they fall back to ``active`` and report it.
    """
    robot = load_robot(options.robot)
    previous = np.array([label.vad.as_array() for s in labels for label in s.labels]).reshape(-1, 3)
    round_index = query_round(labels, options)
    seed = options.seed
    emotive = None
    uncertainty = ensemble_uncertainty(labels, options.strategy, model, report)
    # A first active round is uniform (select_targets): the lexicon is read only when it is used, or to
    # check one the user named (reading the bundled one is a sizeable part of a cold `vad query`).
    coverage = options.strategy in ("active", *UNCERTAINTY_STRATEGIES)
    needs_lexicon = options.strategy == "kmeans" or (coverage and len(previous) > 0)
    if needs_lexicon or (coverage and options.lexicon is not None):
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
        uncertainty=uncertainty,
    )
    task_seeds = [child_seed(seed, "task", round_index, i) for i in range(options.batch)]
    return targets, sample_tasks(robot, task_seeds)


def ensemble_uncertainty(
    labels: Sequence[Session], strategy: str, model: ModelRecord | None, report: Reporter
) -> Uncertainty | None:
    """The ensemble's mean and variance on every trajectory of the label files (uncertainty strategies)."""
    if strategy not in UNCERTAINTY_STRATEGIES:
        return None
    from vadcli.model.records import ensemble_size, predict_with_spread

    members = ensemble_size(model) if model is not None else 0
    features = [item.features for s in labels for item in s.trajectories]
    if members < 2 or not features:
        why = (
            "no model"
            if model is None
            else "no trajectories in the label files"
            if members >= 2
            else f"the model has no ensemble (K = {members}; train with --ensemble 5)"
        )
        report.warn(f"--strategy {strategy}: {why}, so the targets follow the coverage objective (active)")
        return None
    assert model is not None
    mean, spread = predict_with_spread(model, features)
    return Uncertainty(means=mean, variances=spread**2)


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
    targets, tasks = choose(labels, options, model, report=report)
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
