"""``vad experiment``: the paper's simulated-human experiment (SPEC §6) as a sweep of independent runs.

One run is (method, N, seed): starting from an untrained model, K rounds of B queries each, the
queries' targets drawn by the ``eval`` strategy (the N evaluation emotions with replacement, for every
method, so that the methods see the same targets and tasks for the same seed), labelled by the simulated
human, and the model retrained on every label so far; the model is evaluated (``vadcli.evaluation``,
M tasks per emotion) before training and after every round. Everything random in a run comes from its
seed, so a run gives the same numbers on any executor and any number of workers.

A run is made of the commands' own functions: ``query.choose`` picks the queries (as ``vad query
--strategy eval`` does), ``vadcli.planning.plan`` optimises, ``label.run_simulated`` labels,
``train.run`` trains and ``vadcli.evaluation`` evaluates. Speed: the optimiser's cost is dominated by
per-iteration overhead, not batch size, so each phase optimises its evaluation trajectories and the
next round's queries (both use the same model) in one batch (``combine_batches``);
``combine_batches=False`` calls ``query.run`` instead, with the same numbers.

A run's result is a typed ``RunResult`` (``vadcli.session.model``); executors move it between processes
as its JSON-able ``as_dict()`` and the sweep reads it back with ``RunResult.from_dict``. The sweep
(``run_sweep``) does no IO; the results file (HDF5, layout in ``vadcli.session.schema``) is read and
written by ``read_results`` / ``write_results`` (``vadcli.session.experiment_io``), the tidy CSV by
``write_csv``; the CLI saves both after each run, so that an interrupted sweep resumes without redoing
finished runs.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import platform
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from vadcli import __version__, defaults
from vadcli.atomic import replacing
from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidOptionError
from vadcli.executors import Executor, single_thread_torch
from vadcli.model.records import METHODS
from vadcli.planning import PlanSettings
from vadcli.seeding import check_seed
from vadcli.session.experiment_io import read_experiment_results, write_experiment_results
from vadcli.session.model import (
    EvaluationSummary,
    ExperimentResults,
    PhaseResult,
    PlanTiming,
    RunResult,
    RunTimings,
    TrainingSummary,
    WorkerInfo,
    record_from_dict,
)
from vadcli.session.schema import CURVE_METRICS, EMOTION_METRICS, run_key
from vadcli.teachers import DEFAULT_TEACHER

if TYPE_CHECKING:
    from robots.base import Robot
    from vadcli.commands.query import QueryOptions
    from vadcli.queries import QueryTarget
    from vadcli.session.model import ModelRecord, Session, StoredTrajectory
    from vadcli.types import Task

EMOTION_COUNTS = (2, 4, 6)
CSV_COLUMNS = ("method", "emotions", "seed", "round", "queries", "emotion", "metric", "value", "chance")


# ------------------------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class RunSettings:
    """Everything every run of a sweep shares; a results file holds runs of one RunSettings only."""

    rounds: int = 4
    batch: int = 20
    tasks: int = 6
    """M: evaluation tasks per emotion."""
    reuse: bool = False
    """Ask the choice question of the Likert trajectories (halves the evaluation's optimisations)."""
    plan: PlanSettings = field(default_factory=PlanSettings)
    restarts: int = defaults.RESTARTS
    """Starts per trajectory. Recorded so that results of other optimiser settings are not mixed in
    one file; the optimiser always uses ``vadcli.defaults.RESTARTS`` (``run_one`` refuses others)."""
    train_iterations: int = 3000
    robot: str = "vacuumbot"
    combine_batches: bool = True
    teacher: str = DEFAULT_TEACHER
    """Who labels the queries (``vadcli.teachers``, its canonical name); each run's teacher is seeded
    with the run's seed, and the evaluator scores against this teacher's noiseless perception."""
    strategy: str = "eval"
    """How each round's query targets are chosen (``vadcli.queries.STRATEGIES``)."""
    ensemble: int = 1
    """K style networks trained together (ours); the uncertainty strategies use their disagreement."""
    population: tuple[str, ...] = ()
    """Personal mode: the other teachers whose pooled labels train a population prior, which the run
    starts from and adapts to its teacher's labels. Empty: every run starts from scratch."""
    population_queries: int = 60
    """Personal mode: trajectories every population teacher labels (planned for uniform random targets,
    each batch of ``batch`` with a different untrained network)."""
    adapt: str = "finetune"
    """Personal mode: how the prior adapts (``vadcli.commands.train.TrainOptions.adapt``)."""
    prior_weight: float = 0.1
    """Personal mode, ``finetune``: the pull towards the prior (``TrainOptions.prior_weight``)."""
    first_round: str = "model"
    """How round 1's queries are made (``vadcli.queries.FIRST_ROUNDS``): ``model``, the strategy's
    targets planned with the untrained model; ``diverse``, the most spread-out in feature space of
    ``diverse_networks`` x ``first_batch`` candidates of as many untrained networks; ``corners``, the
    corners and centre of E planned with the untrained model."""
    diverse_networks: int = 8
    first_batch: int = 0
    """Queries in round 1 (0: ``batch``, as every other round)."""
    train_l1: float = 2e-4
    """``TrainOptions.l1`` of every training (ours)."""
    train_tolerance: float = 1e-4
    """``TrainOptions.tolerance``: training stops when the loss fell by less than this fraction over
    ``TrainOptions.check_every`` iterations."""
    augment: tuple[str, ...] = ()
    """``TrainOptions.augment`` of every training: the robot's symmetries whose transforms of each
    labelled trajectory join the training set."""
    pool: int = 1
    """With an ensemble: plan ``pool`` x the round's queries and keep those the members disagree on most
    (``vadcli.commands.query.select_uncertain``)."""

    def __post_init__(self) -> None:
        for name in ("rounds", "batch", "tasks", "train_iterations", "ensemble", "population_queries"):
            if getattr(self, name) <= 0:
                raise InvalidOptionError(
                    f"--{name.replace('_', '-')} must be positive, got {getattr(self, name)}"
                )
        for name in ("pool", "diverse_networks"):
            if not 1 <= getattr(self, name) <= 64:
                raise InvalidOptionError(
                    f"--{name.replace('_', '-')} must be between 1 and 64, got {getattr(self, name)}"
                )
        if self.plan.plan_with != "first" and self.ensemble == 1:
            raise InvalidOptionError(
                f"--plan-with {self.plan.plan_with} plans with an ensemble's members: "
                "add --ensemble K (K > 1)"
            )
        if self.first_batch < 0:
            raise InvalidOptionError(
                f"--first-batch must be 0 (as --batch) or positive, got {self.first_batch}"
            )
        if not (self.train_l1 >= 0 and math.isfinite(self.train_l1)):
            raise InvalidOptionError(f"--l1 must be non-negative, got {self.train_l1}")
        if not (self.prior_weight >= 0 and math.isfinite(self.prior_weight)):
            raise InvalidOptionError(f"--prior-weight must be non-negative, got {self.prior_weight}")
        if not (self.train_tolerance >= 0 and math.isfinite(self.train_tolerance)):
            raise InvalidOptionError(f"--train-tolerance must be non-negative, got {self.train_tolerance}")
        from vadcli.queries import FIRST_ROUNDS, STRATEGIES

        if self.first_round not in FIRST_ROUNDS:
            raise InvalidOptionError(
                f"--first-round must be one of {', '.join(FIRST_ROUNDS)}, got {self.first_round!r}"
            )
        from vadcli.teachers import parse_teacher

        if self.strategy not in STRATEGIES:
            raise InvalidOptionError(
                f"--strategy must be one of {', '.join(STRATEGIES)}, got {self.strategy!r}"
            )
        if self.augment:
            from vadcli.commands.train import symmetries
            from vadcli.registry import load_robot

            symmetries(load_robot(self.robot), self.augment)
        object.__setattr__(self, "teacher", parse_teacher(self.teacher).name)
        object.__setattr__(self, "population", tuple(parse_teacher(t).name for t in self.population))

    @property
    def personal(self) -> bool:
        return bool(self.population)

    def round_size(self, round_index: int) -> int:
        """Queries of round ``round_index`` (0-based): ``first_batch`` for round 0 if set, else ``batch``."""
        return self.first_batch if round_index == 0 and self.first_batch else self.batch

    def labels_after(self, rounds: int) -> int:
        """Labels after the first ``rounds`` rounds."""
        return sum(self.round_size(k) for k in range(rounds))

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "experiment settings") -> RunSettings:
        """Settings from JSON (missing ones take their defaults); a wrong one is a SessionFileError."""
        return record_from_dict(cls, data, where)


@dataclass(frozen=True)
class ExperimentConfig:
    methods: tuple[str, ...] = METHODS
    emotion_counts: tuple[int, ...] = EMOTION_COUNTS
    seeds: tuple[int, ...] = tuple(range(6))
    settings: RunSettings = field(default_factory=RunSettings)

    def __post_init__(self) -> None:
        for method in self.methods:
            if method not in METHODS:
                raise InvalidOptionError(
                    f"--methods: unknown method {method!r}; choose from {', '.join(METHODS)}"
                )
        for count in self.emotion_counts:
            if count not in EMOTION_COUNTS:
                raise InvalidOptionError(f"--emotions: N must be 2, 4 or 6, got {count}")
        for seed in self.seeds:
            check_seed(seed)
        if not (self.methods and self.emotion_counts and self.seeds):
            raise InvalidOptionError("a sweep needs at least one method, one N and one seed")
        needs_ours = [
            flag
            for flag, on in (
                ("--ensemble", self.settings.ensemble > 1),
                ("--personal/--population", self.settings.personal),
                (f"--first-round {self.settings.first_round}", self.settings.first_round != "model"),
            )
            if on
        ]
        others = [m for m in self.methods if m != "ours"]
        if needs_ours and others:
            raise InvalidOptionError(
                f"{' and '.join(needs_ours)} apply to method ours only; drop {', '.join(others)} "
                "(--methods ours)"
            )
        if self.settings.first_round == "diverse" and self.settings.personal:
            raise InvalidOptionError(
                "--first-round diverse plans with untrained networks; it cannot start from a prior"
            )

    def runs(self) -> list[RunSpec]:
        """Every run, seed by seed (an interrupted sweep holds whole seeds), heaviest first within a seed
        (so that the pool stays busy to the end)."""
        specs = [
            RunSpec(method, count, seed, self.settings)
            for seed in dict.fromkeys(self.seeds)
            for count in dict.fromkeys(self.emotion_counts)
            for method in dict.fromkeys(self.methods)
        ]
        position = {seed: i for i, seed in enumerate(dict.fromkeys(self.seeds))}
        return sorted(specs, key=lambda spec: (position[spec.seed], -spec.weight))


@dataclass(frozen=True)
class RunSpec:
    method: str
    emotions: int
    seed: int
    settings: RunSettings

    @property
    def key(self) -> str:
        return run_key(self.method, self.emotions, self.seed)

    @property
    def evaluation_trajectories(self) -> int:
        return self.emotions * self.settings.tasks * (1 if self.settings.reuse else 2)

    @property
    def weight(self) -> float:
        """Rough cost in 'trajectory optimisations' (for the progress bar's ETA only)."""
        s = self.settings
        networks = s.ensemble if self.method == "ours" else self.emotions
        prior = (s.population_queries + 8.0) if s.personal else 0.0
        return (
            (s.rounds + 1) * self.evaluation_trajectories
            + s.labels_after(s.rounds) * (s.diverse_networks if s.first_round == "diverse" else 1)
            + 8.0 * networks * s.rounds
            + prior
        )

    def as_job(self) -> dict[str, Any]:
        return {
            "method": self.method,
            "emotions": self.emotions,
            "seed": self.seed,
            "settings": self.settings.as_dict(),
        }

    @classmethod
    def from_job(cls, job: Mapping[str, Any]) -> RunSpec:
        return cls(
            method=str(job["method"]),
            emotions=int(job["emotions"]),
            seed=int(job["seed"]),
            settings=RunSettings.from_dict(job["settings"]),
        )


# ------------------------------------------------------------------------------------- one run
def untrained_cost_model(robot: Robot, method: str, emotions: int, seed: int) -> ModelRecord:
    """SEP / SEP-ALL before any label: one randomly initialised cost network per evaluation emotion.

    Initialised exactly as ``vad train`` initialises them (``child_seed(seed, "network-init", i)``).
    """
    import torch

    from lexicon import evaluation_emotions
    from vadcli.model.records import default_architecture
    from vadcli.model.style_net import StyleNet
    from vadcli.seeding import child_seed
    from vadcli.session.model import ModelRecord

    architecture = default_architecture(robot, "cost")
    networks = {}
    for index, name in enumerate(evaluation_emotions(emotions)):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(child_seed(seed, "network-init", index))
            networks[name] = StyleNet(architecture).weights()
    return ModelRecord(
        method=method,
        robot=robot.spec.name,
        architecture=architecture.as_dict(),
        networks=networks,
        training={"labels": 0, "note": "untrained"},
    )


def initial_model(robot: Robot, method: str, emotions: int, seed: int) -> ModelRecord:
    from vadcli.model.records import untrained_model

    if method == "ours":
        return untrained_model(robot, seed)
    return untrained_cost_model(robot, method, emotions, seed)


def query_options(spec: RunSpec, round_index: int) -> QueryOptions:
    from vadcli.commands.query import QueryOptions

    s = spec.settings
    return QueryOptions(
        robot=s.robot,
        batch=s.round_size(round_index),
        strategy=s.strategy,
        seed=spec.seed,
        round=round_index,
        plan=s.plan,
        evaluation_emotions=spec.emotions,
        method=spec.method,
        first_round=s.first_round,
        diverse_networks=s.diverse_networks,
        pool=s.pool,
    )


def query_session(options: QueryOptions, items: Sequence[StoredTrajectory]) -> Session:
    """The session ``query.run`` would return for these already optimised queries."""
    from vadcli.registry import load_robot
    from vadcli.session.model import Session

    robot = load_robot(options.robot)
    session = Session(robot=robot.spec.name, robot_spec=robot.spec.as_dict())
    return session.with_trajectories(items).with_history("query", options=asdict(options), seed=options.seed)


def choose_queries(
    labels: Sequence[Session], options: QueryOptions, model: ModelRecord
) -> tuple[list[QueryTarget], list[Task]]:
    """``query.choose`` with the current model (the uncertainty strategies use its ensemble)."""
    from vadcli.commands import query

    return query.choose(labels, options, model)


def population_prior(spec: RunSpec, report: Reporter = NULL_REPORTER) -> tuple[ModelRecord, dict[str, Any]]:
    """Personal mode's starting model: ``ours`` trained on the population teachers' pooled labels.

    ``population_queries`` trajectories for uniform random targets on random tasks are planned in
    batches of ``batch``, each batch with its own untrained network (so that their styles vary), and
    every population teacher labels every one of them (teacher i seeded with ``child_seed(seed,
    "population-teacher", i)``). All seeds derive from the run's seed and none from N, so runs of one
    seed share their prior. Returns the model and a JSON-able record of how it was made.

    (Planning the later batches with the model trained on the pooled labels so far, as a person's own
    later rounds are, gave a worse prior in a one-seed trial: Quality 5.50 against 5.66 - 6.14.)
    """
    from vadcli.commands import label, train
    from vadcli.commands.query import QueryOptions
    from vadcli.model.records import untrained_model
    from vadcli.planning import PlanRequest, plan
    from vadcli.registry import load_robot
    from vadcli.seeding import child_seed
    from vadcli.teachers import teachers_from

    s = spec.settings
    robot = load_robot(s.robot)
    seed = child_seed(spec.seed, "population")
    pooled: list[Session] = []
    teachers = teachers_from(s.population, spec.seed)
    done = 0
    batch = 0
    while done < s.population_queries:
        count = min(s.batch, s.population_queries - done)
        options = QueryOptions(
            robot=s.robot, batch=count, strategy="uniform", seed=seed, round=batch, plan=s.plan
        )
        network = untrained_model(robot, child_seed(seed, "population-network", batch))
        targets, tasks = choose_queries([], options, network)
        requests = [
            PlanRequest(task, target, "query", batch) for task, target in zip(tasks, targets, strict=True)
        ]
        queries = query_session(options, plan(s.robot, requests, network, s.plan))
        pooled.extend(label.run_simulated(queries, label.LabelOptions(), teacher=t) for t in teachers)
        done += count
        batch += 1
    trained = train.run(
        pooled,
        train.TrainOptions(
            method="ours",
            seed=seed,
            iterations=s.train_iterations,
            ensemble=s.ensemble,
            l1=s.train_l1,
            augment=s.augment,
        ),
    )
    assert trained.model is not None
    record = {
        "sha256": trained.model.sha256,
        "labels": int(trained.model.training.get("labels", 0)),
        "teachers": [t.labeller for t in teachers],
        "trajectories": done,
    }
    report.info(f"{spec.key}: population prior from {record['labels']} labels of {len(teachers)} teachers")
    return trained.model, record


def _training_summary(model: ModelRecord, round_index: int, where: str) -> TrainingSummary:
    """A round's ``TrainingSummary``: the model's training record (fields the summary does not know, such
    as an ensemble's size or the prior's hash, are left to the run's settings)."""
    import dataclasses

    known = {f.name for f in dataclasses.fields(TrainingSummary)}
    data = {"round": round_index, "sha256": model.sha256, **dict(model.training)}
    return TrainingSummary.from_dict(_plain({k: v for k, v in data.items() if k in known}), where)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def _plain(data: Mapping[str, Any]) -> Any:
    """Pure JSON data (numpy scalars and arrays made Python), as every executor moves and stores it."""
    return json.loads(json.dumps(data, default=_json_default))


def run_one(spec: RunSpec, report: Reporter = NULL_REPORTER) -> RunResult:
    """One (method, N, seed) run: evaluate, then K times (query, label, train, evaluate).

    Returns the metric curves, every evaluation (summary and per-trajectory answers), each round's
    training summary and where the time went.
    """
    from lexicon import evaluation_emotions
    from vadcli.commands import label, query, train
    from vadcli.evaluation import (
        EvaluationOptions,
        SimulatedEvaluator,
        evaluation_items,
        evaluation_requests,
        score,
    )
    from vadcli.planning import PlanRequest, plan
    from vadcli.registry import load_robot
    from vadcli.teachers import parse_teacher

    s = spec.settings
    if s.restarts != defaults.RESTARTS:
        raise InvalidOptionError(
            f"this vad optimises every trajectory from {defaults.RESTARTS} starts; "
            f"a run with {s.restarts} cannot be made (or resumed) with it"
        )
    started = time.perf_counter()
    spent = {"optimisation_s": 0.0, "training_s": 0.0, "labelling_s": 0.0, "scoring_s": 0.0}
    plans: list[PlanTiming] = []
    with single_thread_torch():
        robot = load_robot(s.robot)
        teacher = parse_teacher(s.teacher, spec.seed)
        evaluator = SimulatedEvaluator(robot, teacher=teacher)
        targets = evaluation_emotions(spec.emotions)
        prior = None
        if s.personal:
            tick = time.perf_counter()
            prior, _ = population_prior(spec, report)
            spent["training_s"] += time.perf_counter() - tick
            model = prior
        else:
            model = initial_model(robot, spec.method, spec.emotions, spec.seed)
        options = EvaluationOptions(reuse=s.reuse, plan=s.plan)
        items = evaluation_items(robot.spec.name, spec.emotions, s.tasks, spec.seed, reuse=s.reuse)
        evaluation = evaluation_requests(items, spec.emotions)
        label_sessions: list[Session] = []
        phases: list[PhaseResult] = []
        training: list[TrainingSummary] = []
        for phase in range(s.rounds + 1):
            querying = phase < s.rounds
            options_q = query_options(spec, phase) if querying else None
            tick = time.perf_counter()
            queries = None
            # A diverse first round plans its candidates with networks of its own (``query.run``).
            diverse = phase == 0 and s.first_round == "diverse"
            if options_q is not None and s.combine_batches and not diverse:
                q_targets, q_tasks = choose_queries(label_sessions, options_q, model)
                requests = [
                    PlanRequest(t, q, "query", phase) for t, q in zip(q_tasks, q_targets, strict=True)
                ]
                planned = plan(s.robot, evaluation + requests, model, s.plan)
                stored = planned[: len(items)]
                kept = query.select_uncertain(model, planned[len(items) :], options_q.batch)
                queries = query_session(options_q, kept)
            else:
                stored = plan(s.robot, evaluation, model, s.plan)
                if options_q is not None:
                    queries = query.run(label_sessions, options_q, model=model)
            seconds = time.perf_counter() - tick
            spent["optimisation_s"] += seconds
            plans.append(
                PlanTiming(
                    phase=phase,
                    evaluation=len(items),
                    queries=s.round_size(phase) if querying else 0,
                    combined=bool(querying and s.combine_batches and not diverse),
                    seconds=seconds,
                )
            )
            tick = time.perf_counter()
            result = score(model, items, stored, evaluator, spec.emotions, s.tasks, spec.seed, options)
            spent["scoring_s"] += time.perf_counter() - tick
            summary = EvaluationSummary.from_dict(_plain(result.as_dict()), f"{spec.key}: round {phase}")
            phases.append(PhaseResult(round=phase, queries=s.labels_after(phase), evaluation=summary))
            if queries is None:
                continue
            tick = time.perf_counter()
            label_sessions.append(label.run_simulated(queries, label.LabelOptions(), teacher=teacher))
            spent["labelling_s"] += time.perf_counter() - tick
            tick = time.perf_counter()
            trained = train.run(
                label_sessions,
                train.TrainOptions(
                    method=spec.method,
                    seed=spec.seed,
                    iterations=s.train_iterations,
                    evaluation_emotions=spec.emotions,
                    ensemble=s.ensemble,
                    adapt=s.adapt,
                    prior_weight=s.prior_weight,
                    l1=s.train_l1,
                    tolerance=s.train_tolerance,
                    augment=s.augment,
                ),
                prior=prior,
            )
            spent["training_s"] += time.perf_counter() - tick
            assert trained.model is not None
            model = trained.model
            training.append(_training_summary(model, phase + 1, f"{spec.key}: training of round {phase + 1}"))
            report.info(f"{spec.key}: round {phase + 1} trained on {model.training.get('labels')} labels")
    total = time.perf_counter() - started
    names = list(targets)
    return RunResult(
        key=spec.key,
        method=spec.method,
        emotions=spec.emotions,
        seed=spec.seed,
        settings=s.as_dict(),
        emotion_names=tuple(names),
        queries=tuple(p.queries for p in phases),
        chance=phases[0].evaluation.chance,
        metrics={
            metric: tuple(getattr(p.evaluation.overall, metric) for p in phases) for metric in CURVE_METRICS
        },
        per_emotion={
            metric: {
                name: tuple(getattr(p.evaluation.per_emotion[name], metric) for p in phases) for name in names
            }
            for metric in EMOTION_METRICS
        },
        phases=tuple(phases),
        training=tuple(training),
        timings=RunTimings(**spent, total_s=total, other_s=total - sum(spent.values()), plans=tuple(plans)),
        worker=WorkerInfo(pid=os.getpid(), host=platform.node()),
        tool_version=__version__,
    )


def execute_run(job: dict[str, Any]) -> dict[str, Any]:
    """The executors' job function: a run described by ``RunSpec.as_job()``, as JSON-able data."""
    return run_one(RunSpec.from_job(job)).as_dict()


# ----------------------------------------------------------------------------------------- sweep
@dataclass(frozen=True)
class SweepOutcome:
    results: dict[str, RunResult]
    """Every run of the config that is done (finished before, or now), by key."""
    computed: tuple[str, ...]
    skipped: tuple[str, ...]
    wall_time_s: float


def run_sweep(
    config: ExperimentConfig,
    executor: Executor,
    *,
    finished: Mapping[str, RunResult] | None = None,
    on_result: Callable[[RunResult, dict[str, RunResult]], None] | None = None,
    report: Reporter = NULL_REPORTER,
) -> SweepOutcome:
    """Run every run of ``config`` that ``finished`` does not hold yet.

    ``on_result(result, all_results)`` is called after each run (the CLI saves the file there).
    """
    finished = dict(finished or {})
    specs = config.runs()
    todo = [spec for spec in specs if spec.key not in finished]
    skipped = tuple(spec.key for spec in specs if spec.key in finished)
    results = {spec.key: finished[spec.key] for spec in specs if spec.key in finished}
    if skipped:
        report.info(f"resuming: {len(skipped)} of {len(specs)} runs are already done")
    computed: list[str] = []
    start = time.perf_counter()
    total = sum(spec.weight for spec in todo)
    if todo:
        report.info(
            f"{len(todo)} runs on {executor.workers} worker(s) ({executor.name}): "
            f"{', '.join(config.methods)} × N {{{', '.join(map(str, config.emotion_counts))}}} × "
            f"{len(config.seeds)} seeds, {config.settings.rounds} rounds of {config.settings.batch} queries"
        )
    with report.progress(f"experiment: {len(todo)} runs", total=total) as bar:
        stream = executor.map_unordered(execute_run, [spec.as_job() for spec in todo])
        try:
            for index, payload in stream:
                spec = todo[index]
                result = RunResult.from_dict(payload, f"run {spec.key} from {executor.name}")
                results[spec.key] = result
                computed.append(spec.key)
                if on_result is not None:
                    on_result(result, results)
                final = {m: result.metrics[m][-1] for m in ("quality", "top1", "top2")}
                report.info(
                    f"[{len(computed)}/{len(todo)}] {spec.key}: Quality {final['quality']:.2f}, "
                    f"Top-1 {final['top1']:.2f}, Top-2 {final['top2']:.2f} "
                    f"({result.timings.total_s:.0f} s)"
                )
                bar.advance(spec.weight)
        finally:
            close = getattr(stream, "close", None)
            if close is not None:
                close()
    ordered = {spec.key: results[spec.key] for spec in specs if spec.key in results}
    return SweepOutcome(ordered, tuple(computed), skipped, time.perf_counter() - start)


# ----------------------------------------------------------------------------------- aggregation
def _finite(values: Iterable[Any]) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def aggregate(results: Iterable[RunResult]) -> list[dict[str, Any]]:
    """Mean and standard error over seeds: one row per (method, N, round, metric)."""
    groups: dict[tuple[str, int], list[RunResult]] = {}
    for result in results:
        groups.setdefault((result.method, result.emotions), []).append(result)
    rows = []
    order = {m: i for i, m in enumerate(METHODS)}
    for (method, count), runs in sorted(groups.items(), key=lambda g: (g[0][1], order.get(g[0][0], 99))):
        rounds = min(len(r.queries) for r in runs)
        for metric in CURVE_METRICS:
            for k in range(rounds):
                values = _finite(r.metrics[metric][k] for r in runs)
                mean = float(np.mean(values)) if values else None
                se = float(np.std(values, ddof=1) / math.sqrt(len(values))) if len(values) > 1 else None
                rows.append(
                    {
                        "method": method,
                        "emotions": count,
                        "round": k,
                        "queries": runs[0].queries[k],
                        "metric": metric,
                        "mean": mean,
                        "se": se,
                        "seeds": len(values),
                        "chance": runs[0].chance.get(metric),
                    }
                )
    return rows


def final_table(results: Iterable[RunResult]) -> list[dict[str, Any]]:
    """The last round's mean ± SE per (method, N) for Quality, Top-1, Top-2 and the success rate."""
    rows = aggregate(results)
    last: dict[tuple[str, int], int] = {}
    for row in rows:
        key = (row["method"], row["emotions"])
        last[key] = max(last.get(key, 0), row["round"])
    table: dict[tuple[str, int], dict[str, Any]] = {}
    for row in rows:
        key = (row["method"], row["emotions"])
        if row["round"] != last[key]:
            continue
        entry = table.setdefault(
            key, {"method": key[0], "emotions": key[1], "queries": row["queries"], "seeds": row["seeds"]}
        )
        entry[row["metric"]] = row["mean"]
        entry[row["metric"] + "_se"] = row["se"]
        entry[row["metric"] + "_chance"] = row["chance"]
    return list(table.values())


def timing_summary(results: Iterable[RunResult]) -> dict[str, float]:
    """Seconds spent (summed over runs, i.e. CPU-seconds of the workers) per activity."""
    totals = {"optimisation_s": 0.0, "training_s": 0.0, "labelling_s": 0.0, "scoring_s": 0.0, "total_s": 0.0}
    for result in results:
        for name in totals:
            totals[name] += float(getattr(result.timings, name))
    return totals


# ---------------------------------------------------------------------------------- results file
def read_results(path: str | Path) -> ExperimentResults:
    """A results file (``vadcli.session.experiment_io``), its settings checked as ``RunSettings``."""
    contents = read_experiment_results(path)
    RunSettings.from_dict(contents.settings, f"{path}:/@settings")
    return contents


def write_results(path: str | Path, contents: ExperimentResults) -> None:
    """Write the whole results file atomically (temp file + rename)."""
    write_experiment_results(path, contents)


def tidy_rows(results: Iterable[RunResult]) -> list[dict[str, Any]]:
    """One row per (run, round, emotion or "all", metric)."""
    rows = []
    for result in sorted(results, key=lambda r: (r.method, r.emotions, r.seed)):
        for k, queries in enumerate(result.queries):
            base = {
                "method": result.method,
                "emotions": result.emotions,
                "seed": result.seed,
                "round": k,
                "queries": queries,
            }
            for metric in CURVE_METRICS:
                rows.append(
                    {
                        **base,
                        "emotion": "all",
                        "metric": metric,
                        "value": result.metrics[metric][k],
                        "chance": result.chance.get(metric, ""),
                    }
                )
            for metric in EMOTION_METRICS:
                for emotion, values in result.per_emotion[metric].items():
                    rows.append(
                        {
                            **base,
                            "emotion": emotion,
                            "metric": metric,
                            "value": values[k],
                            "chance": result.chance[metric],
                        }
                    )
    return rows


def write_csv(path: str | Path, results: Iterable[RunResult]) -> None:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(CSV_COLUMNS), lineterminator="\n")
    writer.writeheader()
    for row in tidy_rows(results):
        writer.writerow({k: ("" if row[k] is None else row[k]) for k in CSV_COLUMNS})
    with replacing(path) as temp:
        temp.write_text(buffer.getvalue(), encoding="utf-8")


def settings_difference(stored: Mapping[str, Any], wanted: RunSettings) -> list[str]:
    """What differs between a results file's settings (``ExperimentResults.settings``) and ``wanted``."""
    a, b = RunSettings.from_dict(stored).as_dict(), wanted.as_dict()
    return [f"{k}: file {a[k]!r}, now {b[k]!r}" for k in a if a[k] != b[k]]


def machine_load() -> dict[str, Any]:
    try:
        one, five, fifteen = os.getloadavg()
    except OSError:  # pragma: no cover - not on every platform
        one = five = fifteen = float("nan")
    return {"cpu_count": os.cpu_count(), "load_1m": one, "load_5m": five, "load_15m": fifteen}
