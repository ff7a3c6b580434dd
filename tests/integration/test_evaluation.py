"""Evaluation metrics (SPEC §6), the question protocol, and a statistical end-to-end check."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest

from lexicon import EVALUATION_EMOTIONS
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.evaluation import (
    EvaluationOptions,
    EvaluationResult,
    SimulatedEvaluator,
    ask,
    chance_levels,
    evaluate,
    evaluation_items,
    likert_rating,
    likert_score,
    make_evaluator,
    pair_of,
    quality,
    rank_emotions,
    summarise,
)
from vadcli.planning import PlanSettings
from vadcli.registry import load_robot
from vadcli.session.model import StoredTrajectory
from vadcli.types import VAD, Trajectory

SADNESS, JOY = EVALUATION_EMOTIONS["sadness"], EVALUATION_EMOTIONS["joy"]


# ------------------------------------------------------------------------------------ the formulas
def test_a_label_equal_to_b_rates_7_and_equal_to_a_rates_1() -> None:
    assert likert_score(JOY, SADNESS, JOY) == pytest.approx(1.0)
    assert likert_rating(JOY, SADNESS, JOY) == pytest.approx(7.0)
    assert likert_rating(SADNESS, SADNESS, JOY) == pytest.approx(1.0)
    assert quality(7.0, target_is_b=True) == 7.0
    assert quality(7.0, target_is_b=False) == 1.0
    assert quality(2.5, target_is_b=False) == 5.5


def test_likert_on_hand_made_points() -> None:
    a, b = (-1.0, 0.0, 0.0), (1.0, 0.0, 0.0)
    assert likert_score((0.0, 0.9, -0.3), a, b) == pytest.approx(0.5)  # orthogonal offsets do not count
    assert likert_rating((0.0, 0.9, -0.3), a, b) == pytest.approx(4.0)
    assert likert_rating((0.5, 0.0, 0.0), a, b) == pytest.approx(5.5)  # s = 0.75
    assert likert_rating((-0.5, 0.0, 0.0), a, b) == pytest.approx(2.5)  # s = 0.25
    # s = <(2,0,0), (l - a)> / 4; beyond either end the rating is clipped
    assert likert_score((3.0, 0.0, 0.0), a, b) == pytest.approx(2.0)
    assert likert_rating((3.0, 0.0, 0.0), a, b) == 7.0
    assert likert_rating((-2.0, 0.0, 0.0), a, b) == 1.0
    # a diagonal pair: axis (2, 2, 0), |axis|^2 = 8; l - a = (1, 0, 0) -> s = 2/8
    assert likert_score((0.0, -1.0, 0.0), (-1.0, -1.0, 0.0), (1.0, 1.0, 0.0)) == pytest.approx(0.25)
    midpoint = (SADNESS.as_array() + JOY.as_array()) / 2
    assert likert_rating(midpoint, SADNESS, JOY) == pytest.approx(4.0)


def test_likert_needs_two_different_emotions() -> None:
    with pytest.raises(InvalidInputError, match="must differ"):
        likert_score(JOY, JOY, JOY)
    with pytest.raises(InvalidInputError, match="3 values"):
        likert_score((0.0, 1.0), SADNESS, JOY)


def test_choices_rank_by_euclidean_distance() -> None:
    emotions = {
        "a": VAD(0.0, 0.0, 0.0),
        "b": VAD(1.0, 0.0, 0.0),
        "c": VAD(0.0, 0.5, 0.0),
    }
    assert rank_emotions((0.9, 0.0, 0.0), emotions) == ["b", "a", "c"]
    assert rank_emotions((0.1, 0.4, 0.0), emotions) == ["c", "a", "b"]
    # ties keep the given order
    assert rank_emotions((0.5, 0.0, 0.0), {"b": emotions["b"], "a": emotions["a"]}) == ["b", "a"]
    ranked = rank_emotions(EVALUATION_EMOTIONS["fear"], EVALUATION_EMOTIONS)
    assert ranked[0] == "fear"
    assert ranked[1] == "anger"  # the nearest other target: (-0.918, 0.974, 0.727)


def test_chance_levels_and_pairs() -> None:
    assert chance_levels(2) == {"quality": 4.0, "top1": 0.5, "top2": 1.0}
    assert chance_levels(4) == {"quality": 4.0, "top1": 0.25, "top2": 0.5}
    six = chance_levels(6)
    assert six["top1"] == pytest.approx(1 / 6) and six["top2"] == pytest.approx(1 / 3)
    assert pair_of("patience", 6) == ("anger", "patience")
    assert pair_of("joy", 2) == ("sadness", "joy")
    with pytest.raises(InvalidOptionError):
        pair_of("fear", 2)
    with pytest.raises(InvalidOptionError):
        chance_levels(1)
    with pytest.raises(InvalidOptionError, match="evaluator"):
        make_evaluator("telepathic", load_robot("vacuumbot"))


# --------------------------------------------------------------------------------- the protocol
class _TargetReader:
    """An evaluator that sees the intended emotion (it reads ``trajectory.target``): a perfect rater."""

    name = "oracle"

    def __init__(self, answer_likert: float | None = None) -> None:
        self.answer_likert = answer_likert
        self.calls: list[tuple[str, str]] = []

    def _emotion(self, trajectory: Trajectory) -> str:
        assert trajectory.target is not None
        return next(n for n, v in EVALUATION_EMOTIONS.items() if v == trajectory.target)

    def likert(self, trajectory: Trajectory, emotion_a: str, emotion_b: str) -> float:
        self.calls.append(("likert", self._emotion(trajectory)))
        if self.answer_likert is not None:
            return self.answer_likert
        return 7.0 if self._emotion(trajectory) == emotion_b else 1.0

    def choose(self, trajectory: Trajectory, emotions: Sequence[str]) -> list[str]:
        self.calls.append(("choice", self._emotion(trajectory)))
        intended = self._emotion(trajectory)
        return [intended, *[e for e in emotions if e != intended]]


def _fake_trajectories(emotions: int, tasks: int, reuse: bool) -> tuple[list, list[StoredTrajectory]]:
    items = evaluation_items("vacuumbot", emotions, tasks, seed=3, reuse=reuse)
    stored = []
    for i, item in enumerate(items):
        steps = 4
        states = np.zeros((steps + 1, 6))
        states[:, 0] = float(item.task.params["start_x"]) + i  # distinct trajectories
        trajectory = Trajectory(
            task=item.task,
            states=states,
            controls=np.zeros((steps, 3)),
            dts=np.full(steps, 0.2),
            target=EVALUATION_EMOTIONS[item.emotion],
        )
        stored.append(
            StoredTrajectory(trajectory=trajectory, features=np.zeros((steps, 8)), origin="evaluate")
        )
    return items, stored


def test_items_pair_every_emotion_with_the_same_tasks() -> None:
    items = evaluation_items("vacuumbot", 4, 3, seed=0)
    assert len(items) == 4 * 3 * 2
    likert_tasks = {(i.emotion, i.task.to_json()) for i in items if i.likert}
    per_emotion = {e: {t for (name, t) in likert_tasks if name == e} for e in ("sadness", "joy", "fear")}
    assert per_emotion["sadness"] == per_emotion["joy"] == per_emotion["fear"]
    choice_tasks = {i.task.to_json() for i in items if i.choice}
    assert not choice_tasks & {t for (_, t) in likert_tasks}  # fresh tasks for the choice question
    reused = evaluation_items("vacuumbot", 4, 3, seed=0, reuse=True)
    assert len(reused) == 12 and all(i.likert and i.choice for i in reused)
    assert evaluation_items("vacuumbot", 4, 3, seed=0) == items  # seeded
    assert evaluation_items("vacuumbot", 4, 3, seed=1) != items


def test_a_perfect_rater_scores_7_1_1_and_an_indifferent_one_scores_4() -> None:
    items, stored = _fake_trajectories(6, 2, reuse=False)
    oracle = _TargetReader()
    records = ask(items, stored, oracle, 6, seed=0)
    summary = summarise(records, 6)
    assert summary["overall"]["quality"] == 7.0
    assert summary["overall"]["top1"] == 1.0 and summary["overall"]["top2"] == 1.0
    assert summary["overall"]["likert_count"] == 12 and summary["overall"]["choice_count"] == 12
    # "always 7": B-targets get 7, A-targets 8 - 7 = 1, so the mean is exactly chance
    records = ask(items, stored, _TargetReader(answer_likert=7.0), 6, seed=0)
    per_emotion = summarise(records, 6)["per_emotion"]
    assert per_emotion["joy"]["quality"] == 7.0 and per_emotion["sadness"]["quality"] == 1.0
    assert summarise(records, 6)["overall"]["quality"] == 4.0


def test_questions_come_in_a_seeded_random_order_and_records_keep_the_canonical_one() -> None:
    items, stored = _fake_trajectories(4, 2, reuse=True)
    first, second, other = _TargetReader(), _TargetReader(), _TargetReader()
    records = ask(items, stored, first, 4, seed=5)
    ask(items, stored, second, 4, seed=5)
    ask(items, stored, other, 4, seed=6)
    canonical = [(kind, i.emotion) for i in items for kind in ("likert", "choice")]
    assert first.calls == second.calls != other.calls
    assert first.calls != canonical and sorted(first.calls) == sorted(canonical)
    assert [r.emotion for r in records] == [i.emotion for i in items]
    assert all(r.role == "likert+choice" for r in records)
    assert all(sorted(r.offered) == sorted(["sadness", "joy", "fear", "confidence"]) for r in records)


def test_bad_answers_are_refused() -> None:
    items, stored = _fake_trajectories(2, 1, reuse=True)
    with pytest.raises(InvalidInputError, match=r"1\.\.7"):
        ask(items, stored, _TargetReader(answer_likert=9.0), 2, seed=0)

    class Confused(_TargetReader):
        def choose(self, trajectory: Trajectory, emotions: Sequence[str]) -> list[str]:
            return ["boredom"]

    with pytest.raises(InvalidInputError, match="choices"):
        ask(items, stored, Confused(), 2, seed=0)
    with pytest.raises(InvalidInputError):
        ask(items, stored[:-1], _TargetReader(), 2, seed=0)


# ------------------------------------------------------------------------------ end to end
def _binomial_tail(successes: int, trials: int, p: float) -> float:
    """P(X >= successes) for X ~ Binomial(trials, p)."""
    return sum(math.comb(trials, k) * p**k * (1 - p) ** (trials - k) for k in range(successes, trials + 1))


def _t_statistic(values: Sequence[float], mean: float) -> float:
    return float((np.mean(values) - mean) / (np.std(values, ddof=1) / math.sqrt(len(values))))


def _evidence(result: EvaluationResult, emotions: int) -> dict[str, float]:
    """t statistic of Quality against 4, and one-sided binomial p-values of Top-1/Top-2 against chance."""
    qualities = [r.quality for r in result.records if r.quality is not None]
    top1 = [bool(r.top1) for r in result.records if r.top1 is not None]
    top2 = [bool(r.top2) for r in result.records if r.top2 is not None]
    return {
        "t_quality": _t_statistic(qualities, 4.0),
        "p_top1": _binomial_tail(sum(top1), len(top1), 1 / emotions),
        "p_top2": _binomial_tail(sum(top2), len(top2), min(1.0, 2 / emotions)),
    }


def _teach(emotions: int, rounds: int, batch: int, seed: int, iterations: tuple[int, int]) -> tuple:
    from vadcli.commands import label, query, train
    from vadcli.model.records import untrained_model

    robot = load_robot("vacuumbot")
    untrained = untrained_model(robot, seed)
    model = untrained
    sessions = []
    for round_index in range(rounds):
        options = query.QueryOptions(
            batch=batch,
            strategy="eval",
            seed=seed,
            round=round_index,
            evaluation_emotions=emotions,
            plan=PlanSettings(base_iterations=iterations[0], style_iterations=iterations[1]),
        )
        sessions.append(label.run_simulated(query.run(sessions, options, model=model), label.LabelOptions()))
        trained = train.run(sessions, train.TrainOptions(seed=seed))
        assert trained.model is not None
        model = trained.model
    assert model.training["labels"] == rounds * batch
    return untrained, model


def _compare(
    emotions: int, rounds: int, iterations: tuple[int, int], tasks: int, reuse: bool
) -> tuple[dict, dict, dict, dict]:
    untrained, trained = _teach(emotions=emotions, rounds=rounds, batch=20, seed=0, iterations=iterations)
    evaluator = SimulatedEvaluator(load_robot("vacuumbot"))
    plan = PlanSettings(base_iterations=iterations[0], style_iterations=iterations[1])
    options = EvaluationOptions(reuse=reuse, plan=plan)
    good = evaluate(trained, emotions, tasks, seed=123, evaluator=evaluator, options=options)
    bad = evaluate(untrained, emotions, tasks, seed=123, evaluator=evaluator, options=options)
    for metric in ("quality", "top1", "top2"):
        assert good.summary["overall"][metric] > bad.summary["overall"][metric], metric
    # Both models were asked about the same tasks and emotions: a paired t statistic of the gain.
    gains = [
        g.quality - b.quality
        for g, b in zip(good.records, bad.records, strict=True)
        if g.quality is not None and b.quality is not None
    ]
    good_evidence = {**_evidence(good, emotions), "t_gain": _t_statistic(gains, 0.0)}
    return good.summary["overall"], good_evidence, bad.summary["overall"], _evidence(bad, emotions)


@pytest.mark.slow
def test_a_model_taught_80_simulated_labels_beats_chance_and_an_untrained_one_does_not() -> None:
    """The paper's setting: 4 rounds of 20 queries (N = 6, strategy eval, default optimiser), then
    N = 6, M = 4: 24 Likert and 24 choice trajectories per model. About 30 s of CPU."""
    good, good_evidence, bad, bad_evidence = _compare(6, 4, (100, 300), 4, reuse=False)
    # Trained: far above chance on every metric (t > 4 is p < 1e-4; binomial tails below 1e-4).
    assert good["quality"] > 5.0 and good_evidence["t_quality"] > 4.0, (good, good_evidence)
    assert good_evidence["p_top1"] < 1e-4 and good_evidence["p_top2"] < 1e-4, (good, good_evidence)
    assert good_evidence["t_gain"] > 3.0, good_evidence
    # Untrained: no such evidence on any metric.
    assert bad_evidence["t_quality"] < 3.0, (bad, bad_evidence)
    assert bad_evidence["p_top1"] > 1e-3 and bad_evidence["p_top2"] > 1e-3, (bad, bad_evidence)


def test_a_model_taught_40_simulated_labels_beats_chance_and_the_untrained_one() -> None:
    """The fast variant: N = 4, 2 rounds of 20, a shorter optimisation, 24 trajectories asked both
    questions (``reuse``). A single random network can be lucky on Quality (its mean over initialisations
    is chance, 4, but this one rates 4.9), so here the untrained model is beaten by a paired test."""
    good, good_evidence, bad, bad_evidence = _compare(4, 2, (50, 150), 6, reuse=True)
    assert good_evidence["t_quality"] > 3.0, (good, good_evidence)
    assert good_evidence["p_top1"] < 1e-3 and good_evidence["p_top2"] < 1e-2, (good, good_evidence)
    assert good_evidence["t_gain"] > 2.5, good_evidence
    assert bad_evidence["p_top1"] > 1e-3 and bad_evidence["p_top2"] > 1e-3, (bad, bad_evidence)
