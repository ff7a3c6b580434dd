"""The first round's choices: farthest-point selection, feature summaries, corner targets, diverse pools."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from vadcli.commands import query
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.planning import PlanSettings
from vadcli.queries import (
    corner_targets,
    farthest_point_indices,
    most_uncertain_indices,
    trajectory_summaries,
)


def test_farthest_point_picks_the_extreme_then_the_farthest_from_those_picked() -> None:
    points = np.array([[0.0], [1.0], [2.0], [10.0], [11.0]])  # mean 4.8
    # 11 is farthest from the mean; then 0 (11 away); then 2 (2 from 0, the most of any other)
    assert farthest_point_indices(points, 3) == [4, 0, 2]
    assert farthest_point_indices(points, 5) == [4, 0, 2, 1, 3]  # 1 and 10 tie at 1: lower index first


def test_farthest_point_counts_fixed_points_as_already_chosen() -> None:
    points = np.array([[0.0, 0.0], [1.0, 0.0], [5.0, 0.0], [0.0, 6.0]])
    assert farthest_point_indices(points, 1, fixed=np.array([[0.0, 5.0]])) == [2]
    assert farthest_point_indices(points, 2, fixed=np.array([[0.0, 5.0]])) == [2, 0]


def test_farthest_point_spreads_more_than_the_first_rows() -> None:
    """On a cloud with a tight cluster first, the picks' smallest pairwise distance beats the first rows'."""
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.normal(0.0, 0.05, (20, 3)), rng.uniform(-3.0, 3.0, (20, 3))])
    picks = farthest_point_indices(points, 5)

    def smallest_gap(rows: list[int]) -> float:
        return min(float(np.linalg.norm(points[a] - points[b])) for a, b in itertools.combinations(rows, 2))

    assert len(set(picks)) == 5
    assert smallest_gap(picks) > 1.0 > smallest_gap(list(range(5)))


def test_farthest_point_refuses_more_picks_than_candidates() -> None:
    with pytest.raises(InvalidOptionError, match="cannot pick 3 of 2"):
        farthest_point_indices(np.zeros((2, 3)), 3)


def test_summaries_are_z_scored_mean_std_min_max_per_feature() -> None:
    first = np.array([[0.0, 1.0], [2.0, 1.0]])  # mean 1, 1; std 1, 0; min 0, 1; max 2, 1
    second = np.array([[4.0, 1.0], [4.0, 1.0], [4.0, 1.0]])  # mean 4, 1; std 0, 0; min 4, 1; max 4, 1
    table = trajectory_summaries([first, second])
    assert table.shape == (2, 8)
    # two rows: each varying column is -1 / +1 after z-scoring; a column equal in both is 0
    raw = np.array([[1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 2.0, 1.0], [4.0, 1.0, 0.0, 0.0, 4.0, 1.0, 4.0, 1.0]])
    expected = np.where(raw[0] != raw[1], np.sign(raw - raw.mean(0)), 0.0)
    np.testing.assert_allclose(table, expected)


def test_summaries_refuse_mismatched_features() -> None:
    with pytest.raises(InvalidInputError, match="same number of columns"):
        trajectory_summaries([np.zeros((3, 2)), np.zeros((3, 4))])


def test_corner_targets_visit_every_corner_and_the_centre_once_before_repeating() -> None:
    targets = corner_targets(11, np.random.default_rng(3))
    values = [tuple(t.vad.as_array()) for t in targets]
    cube = {(v, a, d) for v in (-1.0, 1.0) for a in (-1.0, 1.0) for d in (-1.0, 1.0)} | {(0.0, 0.0, 0.0)}
    assert set(values[:9]) == cube
    assert len(set(values[:9])) == 9
    assert set(values[9:]) <= cube


def test_diverse_first_round_keeps_the_most_spread_out_candidates() -> None:
    """On the toy robot: the diverse batch is spread wider in feature space than a plain first round."""
    plan = PlanSettings(base_iterations=10, style_iterations=10)
    options = query.QueryOptions(
        robot="toy", batch=3, seed=1, plan=plan, strategy="uniform", first_round="diverse", diverse_networks=4
    )
    diverse = query.run([], options)
    plain = query.run([], query.QueryOptions(robot="toy", batch=3, seed=1, plan=plan, strategy="uniform"))
    assert len(diverse.trajectories) == 3
    both = trajectory_summaries([item.features for item in (*diverse.trajectories, *plain.trajectories)])

    def spread(rows: np.ndarray) -> float:
        return float(np.mean([np.linalg.norm(a - b) for a, b in itertools.combinations(rows, 2)]))

    assert spread(both[:3]) > spread(both[3:])
    assert len({item.uid for item in diverse.trajectories}) == 3
    assert {item.round for item in diverse.trajectories} == {0}


def test_diverse_first_round_refuses_a_trained_model() -> None:
    from vadcli.model.records import untrained_model
    from vadcli.registry import load_robot

    trained = dataclasses.replace(untrained_model(load_robot("toy"), 0), training={"labels": 3})
    options = query.QueryOptions(robot="toy", batch=3, first_round="diverse")
    with pytest.raises(InvalidOptionError, match="untrained networks"):
        query.run([], options, model=trained)


def test_most_uncertain_keeps_the_largest_total_variance_first() -> None:
    variances = np.array(
        [[0.1, 0.0, 0.0], [0.3, 0.3, 0.3], [0.0, 0.5, 0.0], [0.2, 0.2, 0.1], [0.5, 0.0, 0.0]]
    )
    # totals 0.1, 0.9, 0.5, 0.5, 0.5: the three tied at 0.5 in index order
    assert most_uncertain_indices(variances, 3) == [1, 2, 3]
    assert most_uncertain_indices(variances, 5) == [1, 2, 3, 4, 0]
    with pytest.raises(InvalidOptionError, match="cannot pick 6 of 5"):
        most_uncertain_indices(variances, 6)


def test_a_pool_is_planned_only_for_an_ensemble() -> None:
    from vadcli.model.records import untrained_model
    from vadcli.registry import load_robot

    robot = load_robot("toy")
    single = untrained_model(robot, 0)
    pair = dataclasses.replace(
        single, networks={"vad": single.networks["vad"], "vad.1": untrained_model(robot, 1).networks["vad"]}
    )
    options = query.QueryOptions(robot="toy", batch=3, pool=4)
    assert query.candidate_count(options, single) == 3
    assert query.candidate_count(options, pair) == 12
    assert query.candidate_count(dataclasses.replace(options, pool=1), pair) == 3


def test_experiment_round_sizes_and_labels_after_each_round() -> None:
    from vadcli.commands.experiment import RunSettings

    settings = RunSettings(rounds=3, batch=5, first_batch=10)
    assert [settings.round_size(k) for k in range(3)] == [10, 5, 5]
    assert [settings.labels_after(k) for k in range(4)] == [0, 10, 15, 20]
    plain = RunSettings(rounds=4, batch=5)
    assert [plain.labels_after(k) for k in range(5)] == [0, 5, 10, 15, 20]


def test_experiment_refuses_first_round_options_it_cannot_honour() -> None:
    from vadcli.commands.experiment import ExperimentConfig, RunSettings

    with pytest.raises(InvalidOptionError, match="--first-round must be one of"):
        RunSettings(first_round="spread")
    with pytest.raises(InvalidOptionError, match="--pool must be between 1 and 64"):
        RunSettings(pool=0)
    with pytest.raises(InvalidOptionError, match="apply to method ours only"):
        ExperimentConfig(methods=("ours", "sep"), settings=RunSettings(first_round="diverse"))
    with pytest.raises(InvalidOptionError, match="cannot start from a prior"):
        ExperimentConfig(
            methods=("ours",), settings=RunSettings(first_round="diverse", population=("vivid",))
        )


def test_balanced_asks_every_evaluation_emotion_in_turn() -> None:
    from lexicon import evaluation_emotions
    from vadcli.queries import select_targets

    emotions = evaluation_emotions(6)
    asked: dict[str, int] = {}
    for round_index in range(4):  # 4 rounds of 5: every emotion 3 or 4 times
        targets = select_targets(
            "balanced", 5, np.random.default_rng(round_index), evaluation=emotions, asked=asked
        )
        for target in targets:
            np.testing.assert_array_equal(target.vad.as_array(), emotions[target.name].as_array())
            asked[target.name] = asked.get(target.name, 0) + 1
    assert sorted(asked.values()) == [3, 3, 3, 3, 4, 4]
    # an emotion asked twice already is left out until the others have caught up
    names = list(emotions)
    again = select_targets("balanced", 5, np.random.default_rng(9), evaluation=emotions, asked={names[0]: 2})
    assert sorted(t.name for t in again) == sorted(names[1:])


def test_balanced_counts_the_label_files_queries_by_target_name() -> None:
    from vadcli.commands import label

    plan = PlanSettings(base_iterations=5, style_iterations=5)
    options = query.QueryOptions(robot="toy", batch=4, seed=2, plan=plan, strategy="balanced")
    first = label.run_simulated(query.run([], options), label.LabelOptions())
    targets, _ = query.choose([first], dataclasses.replace(options, batch=2))
    before = [item.target_name for item in first.trajectories]
    assert len(set(before)) == 4
    assert len({t.name for t in targets} | set(before)) == 6  # the two not asked yet


def test_an_experiment_run_with_a_larger_diverse_first_round() -> None:
    """A run on the toy robot: round 1 asks ``first_batch`` diverse queries, the next ``batch``."""
    from vadcli.commands.experiment import RunSettings, RunSpec, run_one

    settings = RunSettings(
        robot="toy",
        rounds=2,
        batch=2,
        first_batch=3,
        first_round="diverse",
        diverse_networks=2,
        tasks=1,
        plan=PlanSettings(base_iterations=5, style_iterations=5),
        train_iterations=20,
    )
    result = run_one(RunSpec("ours", 2, 0, settings))
    assert result.queries == (0, 3, 5)
    assert [t.labels for t in result.training] == [3, 5]
    assert [p.queries for p in result.timings.plans] == [3, 2, 0]
    assert [p.combined for p in result.timings.plans] == [False, True, False]


def test_vad_query_first_round_through_the_command_line(tmp_path: Path) -> None:
    from tests.helpers import one_line_error, vad
    from vadcli.session import read_session

    out = tmp_path / "q.h5"
    fast = ["--robot", "toy", "--batch", "2", "--base-iterations", "5", "--style-iterations", "5", "-q"]
    done = vad("query", *fast, "--first-round", "diverse", "--diverse-networks", "2", "-o", str(out))
    assert done.returncode == 0, done.stderr.decode()
    session = read_session(out)
    assert len(session.trajectories) == 2
    options = session.history[-1]["options"]
    assert (options["first_round"], options["diverse_networks"]) == ("diverse", 2)
    refused = vad("query", *fast, "--first-round", "spread", "-o", str(tmp_path / "r.h5"))
    one_line_error(refused, "--first-round must be one of model, diverse, corners")


def test_comparison_lines_name_round_sizes_and_l1_and_ignore_settings_a_file_predates() -> None:
    from vadcli.experiment_plot import line_labels

    older = {"teacher": "paper", "rounds": 4, "batch": 5}  # written before first_round, pool, train_l1
    newer = {**older, "first_round": "model", "first_batch": 0, "pool": 1, "train_l1": 2e-4}
    assert line_labels([older, newer], ["a.h5", "b.h5"]) == ["a.h5", "b.h5"]
    smaller = {**newer, "rounds": 10, "batch": 2, "train_l1": 2e-3}
    assert line_labels([older, smaller], ["a", "b"]) == [
        "4 rounds, batch 5, L1 0.0002",
        "10 rounds, batch 2, L1 0.002",
    ]
