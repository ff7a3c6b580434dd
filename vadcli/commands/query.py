"""``vad query``: optimise a batch of query trajectories for chosen target emotions."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.planning import PlanRequest, PlanSettings, plan, sample_tasks
from vadcli.queries import (
    DIVERSE_NETWORKS,
    EVALUATION_STRATEGIES,
    FIRST_ROUNDS,
    STRATEGIES,
    UNCERTAINTY_STRATEGIES,
    QueryTarget,
    Uncertainty,
    corner_targets,
    farthest_point_indices,
    most_uncertain_indices,
    select_targets,
    trajectory_summaries,
)
from vadcli.registry import check_robot_name, load_robot
from vadcli.seeding import child_seed, stream
from vadcli.session.model import ModelRecord, Session, StoredTrajectory
from vadcli.types import VAD, Task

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
    first_round: str = "model"
    """A session with no labels (``vadcli.queries.FIRST_ROUNDS``): ``model`` plans the strategy's
    targets with the (untrained) model; ``diverse`` keeps the ``batch`` most spread-out of
    ``diverse_networks`` x ``batch`` candidates planned by as many untrained networks; ``corners`` plans
    for the corners and the centre of E. Ignored once there are labels."""
    diverse_networks: int = DIVERSE_NETWORKS
    pool: int = 1
    """With an ensemble model (K > 1): plan ``pool`` x ``batch`` candidates (the strategy's targets on
    as many tasks) and keep the ``batch`` the members disagree on most (``select_uncertain``)."""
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
        if self.first_round not in FIRST_ROUNDS:
            raise InvalidOptionError(
                f"--first-round must be one of {', '.join(FIRST_ROUNDS)}, got {self.first_round!r}"
            )
        if not 1 <= self.pool <= 64:
            raise InvalidOptionError(f"--pool must be between 1 and 64, got {self.pool}")
        if not 1 <= self.diverse_networks <= 64:
            raise InvalidOptionError(
                f"--diverse-networks must be between 1 and 64, got {self.diverse_networks}"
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
    With ``options.pool`` > 1 and an ensemble, ``candidate_count`` of them (``select_uncertain`` keeps
    ``batch`` once they are planned).

    ``run`` optimises exactly these, and ``vad experiment`` plans them in one batch with its evaluation.
    Each task records its seed, ``child_seed(options.seed, "task", round, i)``. ``disagreement`` and
    ``info-gain`` read the ``model``'s ensemble on the label files' trajectories; without one (no model,
    a single network, or no trajectories yet) they fall back to ``active`` and report it.
    """
    robot = load_robot(options.robot)
    previous = np.array([label.vad.as_array() for s in labels for label in s.labels]).reshape(-1, 3)
    round_index = query_round(labels, options)
    seed = options.seed
    count = candidate_count(options, model)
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
    if options.strategy in EVALUATION_STRATEGIES:
        from lexicon import evaluation_emotions

        evaluation = evaluation_emotions(options.evaluation_emotions)
    asked: dict[str, int] = {}
    for s in labels:
        for item in s.trajectories:
            if item.origin == "query" and item.target_name:
                asked[item.target_name] = asked.get(item.target_name, 0) + 1
    if options.first_round == "corners" and len(previous) == 0:
        targets = corner_targets(options.batch, stream(seed, "corner-targets", round_index))
    else:
        targets = select_targets(
            options.strategy,
            count,
            stream(seed, "targets", round_index),
            emotive=emotive,
            previous_labels=previous,
            evaluation=evaluation,
            uncertainty=uncertainty,
            asked=asked,
        )
    task_seeds = [child_seed(seed, "task", round_index, i) for i in range(len(targets))]
    return targets, sample_tasks(robot, task_seeds)


def candidate_count(options: QueryOptions, model: ModelRecord | None) -> int:
    """Trajectories to plan for a batch: ``pool`` x ``batch`` with an ensemble model, else ``batch``."""
    from vadcli.model.records import ensemble_size

    members = ensemble_size(model) if model is not None else 0
    return options.batch * options.pool if options.pool > 1 and members >= 2 else options.batch


def select_uncertain(
    model: ModelRecord | None, items: Sequence[StoredTrajectory], batch: int
) -> list[StoredTrajectory]:
    """``--pool``: of the planned candidates, the ``batch`` on which the model's ensemble disagrees most
    (total variance of its members' predictions), most uncertain first; ``items`` as they are when there
    are no more of them than ``batch``."""
    if len(items) <= batch or model is None:
        return list(items)
    from vadcli.model.records import predict_with_spread

    _, spread = predict_with_spread(model, [item.features for item in items])
    return [items[i] for i in most_uncertain_indices(spread**2, batch)]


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


def plan_diverse(
    options: QueryOptions, round_index: int, *, report: Reporter = NULL_REPORTER
) -> list[StoredTrajectory]:
    """``--first-round diverse``: the ``batch`` most spread-out of ``diverse_networks`` x ``batch``
    candidates, in the order picked (``farthest_point_indices`` on ``trajectory_summaries``).

    Candidate i optimises task ``child_seed(seed, "task", round, i)`` for a target uniform in E
    (``stream(seed, "diverse-targets", round)``) with untrained network i // batch: network 0 is
    ``untrained_model(robot, seed)`` (the network of a plain first round), network r > 0
    ``untrained_model(robot, child_seed(seed, "diverse-network", r))``. Networks of other random weights
    show other styles for the same target, so the pool is wider than one network's.
    """
    from vadcli.model.records import untrained_model

    robot = load_robot(options.robot)
    seed, batch = options.seed, options.batch
    pool = options.diverse_networks * batch
    values = stream(seed, "diverse-targets", round_index).uniform(-1.0, 1.0, size=(pool, 3))
    tasks = sample_tasks(robot, [child_seed(seed, "task", round_index, i) for i in range(pool)])
    candidates: list[StoredTrajectory] = []
    for r in range(options.diverse_networks):
        network = untrained_model(robot, seed if r == 0 else child_seed(seed, "diverse-network", r))
        requests = [
            PlanRequest(tasks[i], QueryTarget(vad=VAD.from_array(values[i])), "query", round_index)
            for i in range(r * batch, (r + 1) * batch)
        ]
        candidates.extend(
            plan(
                robot.spec.name,
                requests,
                network,
                options.plan,
                report=report,
                description=f"round {round_index + 1}: candidates, network {r + 1}",
            )
        )
    picks = farthest_point_indices(trajectory_summaries([c.features for c in candidates]), batch)
    return [candidates[i] for i in picks]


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
    session = Session(robot=robot.spec.name, robot_spec=robot.spec.as_dict())
    if options.first_round == "diverse" and not any(s.labels for s in labels):
        if model is not None and int(model.training.get("labels", 0)) > 0:
            raise InvalidOptionError(
                "--first-round diverse plans with untrained networks; drop --model (a trained model)"
            )
        items = plan_diverse(options, round_index, report=report)
        return session.with_trajectories(items).with_history("query", options=asdict(options), seed=seed)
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
        description=f"round {round_index + 1}: optimising {len(tasks)} queries",
    )
    items = select_uncertain(model, items, options.batch)
    return session.with_trajectories(items).with_history("query", options=asdict(options), seed=seed)
