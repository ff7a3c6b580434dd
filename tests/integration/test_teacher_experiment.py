"""``vad experiment`` with simulated teachers, query strategies, ensembles and a population prior."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from tests.helpers import one_line_error, vad
from vadcli.commands.experiment import (
    ExperimentConfig,
    RunSettings,
    RunSpec,
    population_prior,
    read_results,
    run_one,
    run_sweep,
    settings_difference,
    write_results,
)
from vadcli.errors import InvalidOptionError, SessionFileError
from vadcli.executors import SerialExecutor
from vadcli.planning import PlanSettings
from vadcli.session.model import ExperimentResults

TINY = RunSettings(
    rounds=1, batch=4, tasks=1, plan=PlanSettings(base_iterations=8, style_iterations=8), train_iterations=60
)


def test_new_settings_default_to_the_paper_protocol_and_old_files_read_with_them() -> None:
    assert (TINY.teacher, TINY.strategy, TINY.ensemble, TINY.population) == ("paper", "eval", 1, ())
    old = {
        k: v for k, v in TINY.as_dict().items() if k not in ("teacher", "strategy", "ensemble", "population")
    }
    assert RunSettings.from_dict(old) == TINY
    assert settings_difference(old, TINY) == []
    noisy = replace(TINY, teacher="noisy:sigma=0.5+slider7")
    assert noisy.teacher == "paper+noisy(sigma=0.5)+slider(points=7)"  # stored canonical
    assert settings_difference(TINY.as_dict(), noisy) == [
        "teacher: file 'paper', now 'paper+noisy(sigma=0.5)+slider(points=7)'"
    ]


def test_settings_and_configs_refuse_what_cannot_run() -> None:
    with pytest.raises(InvalidOptionError, match="unknown component 'nobody'"):
        replace(TINY, teacher="nobody")
    with pytest.raises(InvalidOptionError, match="--strategy must be one of"):
        replace(TINY, strategy="psychic")
    with pytest.raises(InvalidOptionError, match="--ensemble must be positive"):
        replace(TINY, ensemble=0)
    with pytest.raises(InvalidOptionError, match="apply to method ours only; drop sep"):
        ExperimentConfig(methods=("ours", "sep"), settings=replace(TINY, population=("paper",)))
    bad = {**TINY.as_dict(), "teacher": "noisy:sigma=9"}
    with pytest.raises(SessionFileError, match="noisy:sigma must lie in"):
        RunSettings.from_dict(bad, "r.h5:/@settings")


@pytest.fixture(scope="module")
def paper_and_noisy() -> tuple[Any, Any]:
    paper = run_one(RunSpec("ours", 2, 0, TINY))
    noisy = run_one(RunSpec("ours", 2, 0, replace(TINY, teacher="noisy:sigma=0.5+slider7")))
    return paper, noisy


def test_a_teachers_noise_changes_what_is_learnt_but_not_the_yardstick(
    paper_and_noisy: tuple[Any, Any],
) -> None:
    paper, noisy = paper_and_noisy
    # same targets, tasks and untrained model: round 0 is the same evaluation ...
    assert paper.phases[0].evaluation.model.sha256 == noisy.phases[0].evaluation.model.sha256
    assert paper.metrics["quality"][0] == noisy.metrics["quality"][0]
    # ... scored by the same noiseless perception (the paper's), named as the teacher's
    assert {p.evaluation.evaluator for p in paper.phases} == {"teacher:paper"}
    assert {p.evaluation.evaluator for p in noisy.phases} == {"teacher:paper"}
    # the noisy labels train another model
    assert paper.training[0].sha256 != noisy.training[0].sha256
    assert noisy.settings["teacher"] == "paper+noisy(sigma=0.5)+slider(points=7)"


def test_the_paper_teacher_gives_todays_numbers(paper_and_noisy: tuple[Any, Any]) -> None:
    """``--teacher paper`` labels with the robot's perceive, as before teachers existed."""
    from vadcli.commands import label
    from vadcli.commands.experiment import query_options, query_session
    from vadcli.commands.query import choose
    from vadcli.model.records import untrained_model
    from vadcli.planning import PlanRequest, plan
    from vadcli.registry import load_robot
    from vadcli.teachers import parse_teacher

    spec = RunSpec("ours", 2, 0, TINY)
    options = query_options(spec, 0)
    targets, tasks = choose([], options)
    model = untrained_model(load_robot("vacuumbot"), 0)
    queries = query_session(
        options,
        plan(
            "vacuumbot",
            [PlanRequest(t, q, "query", 0) for t, q in zip(tasks, targets, strict=True)],
            model,
            TINY.plan,
        ),
    )
    before = label.run_simulated(queries, label.LabelOptions())
    now = label.run_simulated(queries, label.LabelOptions(), teacher=parse_teacher("paper", 0))
    assert [a.vad for a in before.labels] == [b.vad for b in now.labels]
    assert {b.labeller for b in now.labels} == {"teacher:paper;seed=0"}
    assert now.history[-1]["options"]["teacher"]["teacher"] == "paper"


def test_an_evaluation_against_another_perception_is_named_and_scored_by_it() -> None:
    result = run_one(RunSpec("ours", 2, 1, replace(TINY, rounds=1, teacher="peak-end+coupled")))
    assert result.phases[0].evaluation.evaluator == "teacher:peak-end(window=0.25)+coupled(weight=0.4)"
    paper = run_one(RunSpec("ours", 2, 1, TINY))
    perceived = [r.perceived for r in result.phases[0].evaluation.records]
    paper_perceived = [r.perceived for r in paper.phases[0].evaluation.records]
    assert [r.uid for r in result.phases[0].evaluation.records] == [
        r.uid for r in paper.phases[0].evaluation.records
    ]  # the same round-0 motions, read differently
    assert not np.allclose(np.array(perceived), np.array(paper_perceived))


def test_a_personal_run_starts_from_the_population_prior() -> None:
    settings = replace(TINY, population=("paper", "vivid"), population_queries=6, teacher="coupled")
    spec = RunSpec("ours", 2, 0, settings)
    prior, record = population_prior(spec)
    assert record["labels"] == 12 and record["trajectories"] == 6
    assert record["teachers"][1].startswith("teacher:paper+vivid(gain=2.5);seed=")
    result = run_one(spec)
    assert result.phases[0].evaluation.model.sha256 == prior.sha256  # round 0 evaluates the prior
    assert result.phases[0].evaluation.model.labels == 12
    assert result.training[0].labels == settings.batch  # then it adapts to its own teacher's labels
    scratch = run_one(RunSpec("ours", 2, 0, replace(settings, population=())))
    assert scratch.phases[0].evaluation.model.labels == 0


def test_plot_compares_results_files_with_their_differences_as_labels(
    tmp_path: Path, paper_and_noisy: tuple[Any, Any]
) -> None:
    paper, noisy = paper_and_noisy
    files = []
    for name, result in (("a", paper), ("b", noisy)):
        path = tmp_path / f"{name}.h5"
        settings = ExperimentResults(settings=dict(result.settings), results={result.key: result})
        write_results(path, settings)
        files.append(str(path))
        assert read_results(path).results[result.key].metrics == result.metrics
    figure = tmp_path / "compare.png"
    done = vad("experiment", "--plot", ",".join(files), "-o", str(figure), "--json")
    assert done.returncode == 0, done.stderr.decode()
    import json

    lines = json.loads(done.stdout)["lines"]
    assert [line["label"] for line in lines] == [
        "teacher paper",
        "teacher noisy+slider7",
    ]
    assert [line["quality"] for line in lines] == [paper.metrics["quality"][-1], noisy.metrics["quality"][-1]]
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and figure.stat().st_size > 20_000


def test_experiment_option_errors_are_one_line(tmp_path: Path) -> None:
    out = str(tmp_path / "r.h5")
    one_line_error(vad("experiment", "-o", out, "--personal"), "apply to method ours only")
    assert not Path(out).exists()


def test_a_sweep_with_a_teacher_resumes_only_with_the_same_teacher(tmp_path: Path) -> None:
    from vadcli.cli_eval import run_experiment
    from vadcli.console import NULL_REPORTER

    config = ExperimentConfig(
        methods=("ours",), emotion_counts=(2,), seeds=(0,), settings=replace(TINY, teacher="lapses")
    )
    path = tmp_path / "r.h5"
    run_experiment(config, path, tmp_path / "r.csv", "serial", 1, None, False, NULL_REPORTER)
    assert read_results(path).settings["teacher"] == "paper+lapses(rate=0.1)"
    other = replace(config, settings=TINY)
    with pytest.raises(InvalidOptionError, match=r"teacher: file 'paper\+lapses\(rate=0.1\)', now 'paper'"):
        run_experiment(other, path, tmp_path / "r.csv", "serial", 1, None, False, NULL_REPORTER)
    again = run_sweep(config, SerialExecutor(), finished=read_results(path).results)
    assert again.computed == () and again.skipped == ("ours/n2/s0",)


def test_an_ensemble_run_trains_k_members_and_queries_by_their_disagreement() -> None:
    settings = replace(TINY, rounds=2, strategy="disagreement", ensemble=2)
    result = run_one(RunSpec("ours", 2, 0, settings))
    assert [set(t.networks) for t in result.training] == [{"vad", "vad.1"}] * 2
    assert result.settings["strategy"] == "disagreement" and result.settings["ensemble"] == 2
    eval_run = run_one(RunSpec("ours", 2, 0, replace(settings, strategy="eval")))
    # the same round 0; then other targets (round 1 falls back to the coverage objective), another model
    assert result.metrics["quality"][0] == eval_run.metrics["quality"][0]
    assert result.training[0].sha256 != eval_run.training[0].sha256


def test_the_pull_towards_the_prior_is_a_setting_of_the_run() -> None:
    settings = replace(TINY, population=("paper", "vivid"), population_queries=6, teacher="coupled")
    pulled = run_one(RunSpec("ours", 2, 0, replace(settings, prior_weight=5.0)))
    default = run_one(RunSpec("ours", 2, 0, settings))
    assert RunSettings.from_dict(replace(settings, prior_weight=5.0).as_dict()).prior_weight == 5.0
    assert pulled.phases[0].evaluation.model.sha256 == default.phases[0].evaluation.model.sha256  # one prior
    assert pulled.phases[-1].evaluation.model.sha256 != default.phases[-1].evaluation.model.sha256


def test_a_run_trained_with_symmetries_records_them_and_trains_on_the_copies() -> None:
    settings = replace(TINY, augment=("mirror", "shift"))
    assert RunSettings.from_dict(settings.as_dict()).augment == ("mirror", "shift")
    old = {k: v for k, v in TINY.as_dict().items() if k != "augment"}
    assert RunSettings.from_dict(old).augment == ()  # files written before the option read as none
    assert settings_difference(TINY.as_dict(), settings) == ["augment: file (), now ('mirror', 'shift')"]
    plain = run_one(RunSpec("ours", 2, 0, TINY))
    grown = run_one(RunSpec("ours", 2, 0, settings))
    # the same untrained round 0 and queries, then a model fitted to six copies of each of the 4 labels
    assert grown.metrics["quality"][0] == plain.metrics["quality"][0]
    assert grown.training[0].sha256 != plain.training[0].sha256
    assert tuple(grown.settings["augment"]) == ("mirror", "shift")
    with pytest.raises(InvalidOptionError, match="'spin' is not a symmetry of this robot"):
        replace(TINY, augment=("spin",))
