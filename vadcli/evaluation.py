"""Evaluation of a style model (SPEC §6): Quality (Likert), Top-1 and Top-2, with chance levels.

The protocol, for N evaluation emotions (whole diametric pairs, ``lexicon.EVALUATION_PAIRS``) and M
tasks per emotion:

* M random *Likert tasks* and, unless ``reuse``, M further random *choice tasks* are drawn from the
  evaluation seed. Every emotion is optimised on every task (a paired design: the emotions of a pair are
  compared on the same tasks, and so are methods and rounds that share the seed). The release drew
  fresh tasks per emotion from one global RNG, so its tasks differed between methods after round 0.
* **Quality.** Each Likert trajectory optimised for an emotion of the pair (A, B) gets the question
  "is this more B than A?", answered 1..7. For the simulated human,
  ``s = <E_B - E_A, l - E_A> / ||E_B - E_A||^2`` and ``rating = clip(1 + 6 s, 1, 7)`` (continuous, as in
  the release); the quality is the rating for B-targets and ``8 - rating`` for A-targets. Chance: 4.
* **Top-1 / Top-2.** Each choice trajectory gets "which of these N emotions does it show most (and
  second most)?". Top-1 is the fraction whose first choice is the intended emotion, Top-2 the fraction
  whose first or second choice is. The simulated human ranks the emotions by Euclidean distance of its
  label to their targets. Chance: 1/N and 2/N (Top-2 is trivially 1 for N = 2).
* ``reuse`` asks the choice question of the Likert trajectories instead of M new ones (the anchor study
  did so to halve its optimisation time). Metrics keep their expectation; they are computed from half
  as many trajectories, so they are noisier. The default follows the release: separate trajectories.
* Questions are asked in a random (seeded) order, and the N emotions are offered in a random order per
  question, as a person would see them; the records keep the canonical order.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from lexicon.emotions import EVALUATION_EMOTIONS, EVALUATION_PAIRS, evaluation_emotions
from vadcli.console import NULL_REPORTER, Reporter
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.planning import PlanRequest, PlanSettings, plan
from vadcli.queries import QueryTarget
from vadcli.seeding import stream
from vadcli.session.model import AnswerRecord, ModelRecord, StoredTrajectory
from vadcli.types import VAD, FloatArray, Task, Trajectory

if TYPE_CHECKING:
    from robots.base import Robot
    from vadcli.teachers import Teacher

QUALITY_CHANCE = 4.0
LIKERT_LOW, LIKERT_HIGH = 1.0, 7.0
METRICS = ("quality", "top1", "top2")


# ------------------------------------------------------------------------------------------ metrics
def _vector(value: VAD | Sequence[float] | FloatArray) -> FloatArray:
    if isinstance(value, VAD):
        return value.as_array()
    array = np.asarray(value, dtype=np.float64).reshape(-1)
    if array.shape != (3,):
        raise InvalidInputError(f"a VAD needs exactly 3 values, got {array.size}")
    return array


def likert_score(
    label: VAD | Sequence[float] | FloatArray,
    emotion_a: VAD | Sequence[float] | FloatArray,
    emotion_b: VAD | Sequence[float] | FloatArray,
) -> float:
    """``s = <E_B - E_A, l - E_A> / ||E_B - E_A||^2``: 0 at E_A, 1 at E_B (the projection on A→B)."""
    a, b, point = _vector(emotion_a), _vector(emotion_b), _vector(label)
    axis = b - a
    norm = float(axis @ axis)
    if norm == 0.0:
        raise InvalidInputError("the two emotions of a Likert question must differ")
    return float(axis @ (point - a)) / norm


def likert_rating(
    label: VAD | Sequence[float] | FloatArray,
    emotion_a: VAD | Sequence[float] | FloatArray,
    emotion_b: VAD | Sequence[float] | FloatArray,
) -> float:
    """The simulated human's answer to "is this more B than A?": ``clip(1 + 6 s, 1, 7)``, continuous."""
    return float(np.clip(1.0 + 6.0 * likert_score(label, emotion_a, emotion_b), LIKERT_LOW, LIKERT_HIGH))


def quality(rating: float, target_is_b: bool) -> float:
    """The rating for a trajectory meant to be B, ``8 - rating`` for one meant to be A."""
    return rating if target_is_b else LIKERT_LOW + LIKERT_HIGH - rating


def rank_emotions(label: VAD | Sequence[float] | FloatArray, emotions: Mapping[str, VAD]) -> list[str]:
    """Emotion names from nearest to farthest (Euclidean) from ``label``; ties keep the given order."""
    point = _vector(label)
    names = list(emotions)
    distances = [float(np.linalg.norm(point - emotions[name].as_array())) for name in names]
    order = sorted(range(len(names)), key=lambda i: (distances[i], i))
    return [names[i] for i in order]


def chance_levels(emotions: int) -> dict[str, float]:
    """What a rater who answers at random scores: Quality 4, Top-1 1/N, Top-2 2/N (at most 1)."""
    if emotions < 2:
        raise InvalidOptionError(f"evaluation needs at least 2 emotions, got {emotions}")
    return {"quality": QUALITY_CHANCE, "top1": 1.0 / emotions, "top2": min(1.0, 2.0 / emotions)}


def pair_of(emotion: str, emotions: int) -> tuple[str, str]:
    """The diametric pair (A, B) among the first ``emotions`` evaluation emotions that holds ``emotion``."""
    for a, b in EVALUATION_PAIRS[: emotions // 2]:
        if emotion in (a, b):
            return a, b
    raise InvalidOptionError(f"{emotion!r} is not one of the first {emotions} evaluation emotions")


# ---------------------------------------------------------------------------------------- evaluators
@runtime_checkable
class Evaluator(Protocol):
    """Whoever answers the evaluation questions: the simulated human, or a person at a terminal."""

    name: str

    def likert(self, trajectory: Trajectory, emotion_a: str, emotion_b: str) -> float:
        """How much more ``emotion_b`` than ``emotion_a`` the motion looks, 1 (all A) .. 7 (all B)."""
        ...

    def choose(self, trajectory: Trajectory, emotions: Sequence[str]) -> list[str]:
        """The offered emotions the motion shows, most first (at least one; usually two or all)."""
        ...


class SimulatedEvaluator:
    """The robot's simulated human (``perceive``) answering with the formulas of SPEC §6.

    With a ``teacher`` (``vadcli.teachers``) it answers with that teacher's *noiseless* perception, the
    person's true notion of the motion: the teacher's noise, slider, lapses and range affect what the
    model learns from its labels, never the yardstick it is scored with.
    """

    name = "simulated-human"

    def __init__(
        self, robot: Robot, emotions: Mapping[str, VAD] | None = None, teacher: Teacher | None = None
    ) -> None:
        self.robot = robot
        self.emotions = dict(EVALUATION_EMOTIONS if emotions is None else emotions)
        self.teacher = teacher
        if teacher is not None:
            self.name = f"teacher:{teacher.perception_name}"

    def perceive(self, trajectory: Trajectory) -> VAD:
        if self.teacher is not None:
            return self.teacher.perceive(self.robot, trajectory)
        return self.robot.perceive(trajectory)

    def _target(self, name: str) -> VAD:
        try:
            return self.emotions[name]
        except KeyError:
            raise InvalidInputError(f"the simulated evaluator knows no emotion {name!r}") from None

    def likert(self, trajectory: Trajectory, emotion_a: str, emotion_b: str) -> float:
        return likert_rating(self.perceive(trajectory), self._target(emotion_a), self._target(emotion_b))

    def choose(self, trajectory: Trajectory, emotions: Sequence[str]) -> list[str]:
        offered = {name: self._target(name) for name in emotions}
        return rank_emotions(self.perceive(trajectory), offered)


EVALUATORS = ("simulated", "human")


def make_evaluator(name: str, robot: Robot) -> Evaluator:
    """An evaluator by its command-line name."""
    if name == "simulated":
        return SimulatedEvaluator(robot)
    if name == "human":
        from vadcli.labeller import HumanEvaluator

        return HumanEvaluator(plain=True)  # type: ignore[return-value]
    raise InvalidOptionError(
        f"--evaluator must be one of {', '.join(EVALUATORS)}, got {name!r} "
        "(a person answering in the terminal comes with the interactive labeller)"
    )


# ----------------------------------------------------------------------------------------- protocol
@dataclass(frozen=True)
class EvaluationOptions:
    reuse: bool = False
    """Ask the choice question of the Likert trajectories instead of M new ones."""
    plan: PlanSettings = field(default_factory=PlanSettings)


@dataclass(frozen=True)
class EvaluationItem:
    """One trajectory to optimise: the emotion it is for, its task, and the questions it will get."""

    emotion: str
    task: Task
    task_index: int
    """Index in the Likert task set (or in the choice task set for choice-only items)."""
    likert: bool
    choice: bool

    @property
    def role(self) -> str:
        return "+".join(r for r, on in (("likert", self.likert), ("choice", self.choice)) if on)


def evaluation_items(
    robot_name: str, emotions: int, tasks: int, seed: int, *, reuse: bool = False
) -> list[EvaluationItem]:
    """Every (emotion, task) of an evaluation, emotion by emotion: M Likert (+ M choice) items each."""
    from vadcli.planning import sample_tasks
    from vadcli.registry import load_robot
    from vadcli.seeding import child_seed

    if tasks <= 0:
        raise InvalidOptionError(f"-M/--tasks must be positive, got {tasks}")
    names = list(evaluation_emotions(emotions))
    robot = load_robot(robot_name)

    def draw(name: str) -> list[Task]:
        return sample_tasks(robot, [child_seed(seed, name, i) for i in range(tasks)])

    likert_tasks = draw("evaluate-likert-task")
    choice_tasks = [] if reuse else draw("evaluate-choice-task")
    items: list[EvaluationItem] = []
    for name in names:
        items.extend(EvaluationItem(name, task, j, True, reuse) for j, task in enumerate(likert_tasks))
        items.extend(EvaluationItem(name, task, j, False, True) for j, task in enumerate(choice_tasks))
    return items


EvaluationRecord = AnswerRecord
"""Everything asked about one evaluation trajectory and every answer (one record type, in the schema)."""


@dataclass(frozen=True)
class EvaluationResult:
    records: tuple[EvaluationRecord, ...]
    summary: Mapping[str, Any]
    """JSON-able: settings, chance levels, overall and per-emotion metrics (see ``summarise``)."""
    trajectories: tuple[StoredTrajectory, ...] = field(default=(), repr=False)

    def as_dict(self) -> dict[str, Any]:
        """What a session file stores under /evaluation: the summary and every record."""
        return {**dict(self.summary), "records": [r.as_dict() for r in self.records]}


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _standard_error(values: Sequence[float]) -> float | None:
    return float(np.std(values, ddof=1) / math.sqrt(len(values))) if len(values) > 1 else None


def _metrics(records: Sequence[EvaluationRecord]) -> dict[str, Any]:
    qualities = [r.quality for r in records if r.quality is not None]
    top1 = [float(r.top1) for r in records if r.top1 is not None]
    top2 = [float(r.top2) for r in records if r.top2 is not None]
    return {
        "quality": _mean(qualities),
        "top1": _mean(top1),
        "top2": _mean(top2),
        "quality_se": _standard_error(qualities),
        "top1_se": _standard_error(top1),
        "top2_se": _standard_error(top2),
        "likert_count": len(qualities),
        "choice_count": len(top1),
    }


def summarise(records: Sequence[EvaluationRecord], emotions: int) -> dict[str, Any]:
    """Overall and per-emotion metrics; standard errors are over trajectories (None below 2)."""
    names = list(evaluation_emotions(emotions))
    per_emotion = {name: _metrics([r for r in records if r.emotion == name]) for name in names}
    for name in names:
        perceived = [r.perceived for r in records if r.emotion == name and r.perceived is not None]
        if perceived:
            per_emotion[name]["mean_perceived"] = [float(v) for v in np.mean(np.array(perceived), axis=0)]
    overall = _metrics(records)
    overall["success_rate"] = _mean([float(r.success) for r in records])
    return {"chance": chance_levels(emotions), "overall": overall, "per_emotion": per_emotion}


def ask(
    items: Sequence[EvaluationItem],
    trajectories: Sequence[StoredTrajectory],
    evaluator: Evaluator,
    emotions: int,
    seed: int,
) -> list[EvaluationRecord]:
    """Put every question to ``evaluator`` in a seeded random order; one record per trajectory."""
    if len(items) != len(trajectories):
        raise InvalidInputError(f"{len(items)} evaluation items but {len(trajectories)} trajectories")
    names = list(evaluation_emotions(emotions))
    questions = [
        (i, kind) for i, item in enumerate(items) for kind in ("likert", "choice") if getattr(item, kind)
    ]
    rng = stream(seed, "evaluation-order")
    order = rng.permutation(len(questions))
    answers: dict[tuple[int, str], Any] = {}
    for q in order:
        index, kind = questions[int(q)]
        item, trajectory = items[index], trajectories[index].trajectory
        if kind == "likert":
            a, b = pair_of(item.emotion, emotions)
            rating = float(evaluator.likert(trajectory, a, b))
            if not (math.isfinite(rating) and LIKERT_LOW <= rating <= LIKERT_HIGH):
                raise InvalidInputError(f"{evaluator.name}: a Likert rating must lie in 1..7, got {rating!r}")
            answers[index, kind] = rating
        else:
            offered = [names[int(k)] for k in rng.permutation(len(names))]
            ranked = list(evaluator.choose(trajectory, offered))
            if not ranked or len(set(ranked)) != len(ranked) or not set(ranked) <= set(names):
                raise InvalidInputError(
                    f"{evaluator.name}: choices must be distinct names among {', '.join(names)}, got {ranked}"
                )
            answers[index, kind] = (tuple(offered), tuple(ranked))
    records = []
    for index, item in enumerate(items):
        stored = trajectories[index]
        solve = stored.trajectory.solve
        fields: dict[str, Any] = {}
        if item.likert:
            a, b = pair_of(item.emotion, emotions)
            rating = answers[index, "likert"]
            fields.update(pair=(a, b), rating=rating, quality=quality(rating, item.emotion == b))
        if item.choice:
            offered, ranked = answers[index, "choice"]
            fields.update(
                offered=offered,
                choices=ranked,
                top1=ranked[0] == item.emotion,
                top2=item.emotion in ranked[:2],
            )
        if isinstance(evaluator, SimulatedEvaluator):
            perceived = evaluator.perceive(stored.trajectory).as_array()
            fields["perceived"] = (float(perceived[0]), float(perceived[1]), float(perceived[2]))
        records.append(
            EvaluationRecord(
                index=index,
                uid=stored.uid,
                emotion=item.emotion,
                role=item.role,
                task_index=item.task_index,
                task_seed=-1 if item.task.seed is None else int(item.task.seed),
                success=bool(solve.success) if solve is not None else False,
                **fields,
            )
        )
    return records


def evaluation_requests(items: Sequence[EvaluationItem], emotions: int) -> list[PlanRequest]:
    """What ``plan`` optimises for the items: each item's emotion on its task (origin "evaluate")."""
    targets = evaluation_emotions(emotions)
    return [
        PlanRequest(item.task, QueryTarget(targets[item.emotion], item.emotion), "evaluate") for item in items
    ]


def settings(
    model: ModelRecord, emotions: int, tasks: int, seed: int, evaluator: Evaluator, options: EvaluationOptions
) -> dict[str, Any]:
    return {
        "emotions": emotions,
        "emotion_names": list(evaluation_emotions(emotions)),
        "tasks_per_emotion": tasks,
        "seed": seed,
        "evaluator": evaluator.name,
        "options": asdict(options),
        "model": {
            "method": model.method,
            "sha256": model.sha256,
            "labels": int(model.training.get("labels", 0)),
        },
    }


def score(
    model: ModelRecord,
    items: Sequence[EvaluationItem],
    trajectories: Sequence[StoredTrajectory],
    evaluator: Evaluator,
    emotions: int,
    tasks: int,
    seed: int,
    options: EvaluationOptions,
) -> EvaluationResult:
    """Ask the questions about already optimised evaluation trajectories and summarise the answers."""
    records = ask(items, trajectories, evaluator, emotions, seed)
    summary = {**settings(model, emotions, tasks, seed, evaluator, options), **summarise(records, emotions)}
    return EvaluationResult(records=tuple(records), summary=summary, trajectories=tuple(trajectories))


def evaluate(
    model: ModelRecord,
    emotions: int,
    tasks: int,
    seed: int,
    evaluator: Evaluator,
    options: EvaluationOptions | None = None,
    report: Reporter = NULL_REPORTER,
) -> EvaluationResult:
    """Optimise M (or 2M) trajectories per evaluation emotion on fresh random tasks and score them."""
    options = options or EvaluationOptions()
    targets = evaluation_emotions(emotions)
    if model.method != "ours":
        missing = [name for name in targets if name not in model.networks]
        if missing:
            raise InvalidInputError(
                f"the {model.method} model has no network for {', '.join(missing)}; "
                f"it was trained for {', '.join(sorted(model.networks))} (use -N {len(model.networks)})"
            )
    items = evaluation_items(model.robot, emotions, tasks, seed, reuse=options.reuse)
    stored = plan(
        model.robot,
        evaluation_requests(items, emotions),
        model,
        options.plan,
        report=report,
        description=f"evaluation: optimising {len(items)} trajectories",
    )
    return score(model, items, stored, evaluator, emotions, tasks, seed, options)
