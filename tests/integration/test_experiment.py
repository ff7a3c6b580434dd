"""The simulated-experiment sweep: executor independence, resume, results file, CSV and figure.

The results file's format itself (typed records, bad files, version 1) is tested in test_session.py.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import pytest

from vadcli.commands import query
from vadcli.commands.experiment import (
    CSV_COLUMNS,
    ExperimentConfig,
    RunSettings,
    RunSpec,
    aggregate,
    execute_run,
    final_table,
    query_options,
    read_results,
    run_one,
    run_sweep,
    write_csv,
    write_results,
)
from vadcli.executors import ProcessExecutor, SerialExecutor, make_executor
from vadcli.planning import PlanSettings
from vadcli.session.model import ExperimentResults, RunResult

TINY = RunSettings(
    rounds=1, batch=4, tasks=1, plan=PlanSettings(base_iterations=8, style_iterations=8), train_iterations=60
)
CONFIG = ExperimentConfig(methods=("ours",), emotion_counts=(2,), seeds=(0, 1), settings=TINY)
VOLATILE = {"timings", "worker", "seconds"}


def _numbers(value: Any) -> Any:
    """A result without what legitimately differs between executions (wall times, process ids)."""
    if isinstance(value, RunResult):
        return _numbers(value.as_dict())
    if isinstance(value, dict):
        return {k: _numbers(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_numbers(v) for v in value]
    return value


@pytest.fixture(scope="module")
def serial_outcome() -> Any:
    return run_sweep(CONFIG, SerialExecutor())


def test_one_and_two_workers_give_identical_numbers(serial_outcome: Any) -> None:
    parallel = run_sweep(CONFIG, ProcessExecutor(2))
    assert list(serial_outcome.results) == list(parallel.results) == ["ours/n2/s0", "ours/n2/s1"]
    for key in serial_outcome.results:
        assert _numbers(serial_outcome.results[key]) == _numbers(parallel.results[key]), key
    pids = {r.worker.pid for r in parallel.results.values()}
    assert len(pids) >= 1
    # the seeds really differ (so the equality above is not vacuous)
    first, second = (serial_outcome.results[k].phases[0].evaluation for k in serial_outcome.results)
    assert first.records[0].perceived != second.records[0].perceived


def test_a_run_records_curves_every_answer_and_where_time_went(serial_outcome: Any) -> None:
    result = serial_outcome.results["ours/n2/s0"]
    assert isinstance(result, RunResult)
    assert result.queries == (0, 4)
    assert set(result.metrics) == {"quality", "top1", "top2", "success_rate"}
    assert result.chance == {"quality": 4.0, "top1": 0.5, "top2": 1.0}
    assert result.metrics["top2"] == (1.0, 1.0)  # N = 2: trivially 1
    records = result.phases[1].evaluation.records
    assert len(records) == 2 * 1 * 2  # N emotions × M tasks × (Likert + choice)
    assert {r.role for r in records} == {"likert", "choice"}
    assert result.training[0].labels == 4
    timings = result.timings
    assert timings.optimisation_s > 0 and timings.training_s > 0
    assert [p.combined for p in timings.plans] == [True, False]


def test_a_run_crosses_between_processes_as_a_dict_that_reads_back_the_same(serial_outcome: Any) -> None:
    import json

    result = serial_outcome.results["ours/n2/s0"]
    data = result.as_dict()
    assert json.loads(json.dumps(data)) == data  # plain JSON, as every executor moves it
    assert RunResult.from_dict(data) == result
    again = execute_run(RunSpec("ours", 2, 0, TINY).as_job())
    assert _numbers(again) == _numbers(result)


def test_the_combined_batch_picks_the_queries_vad_query_picks() -> None:
    from vadcli.model.records import untrained_model
    from vadcli.registry import load_robot

    spec = RunSpec(
        "sep", 4, 7, RunSettings(batch=5, plan=PlanSettings(base_iterations=1, style_iterations=1))
    )
    options = query_options(spec, 2)
    targets, tasks = query.choose([], options)
    reference = query.run([], options, model=untrained_model(load_robot("vacuumbot"), 7))
    assert [t.target_name for t in reference.trajectories] == [t.name for t in targets]
    assert [t.trajectory.task for t in reference.trajectories] == tasks
    assert [t.seed for t in reference.trajectories] == [t.seed for t in tasks]
    assert [t.trajectory.target for t in reference.trajectories] == [t.vad for t in targets]
    assert {t.name for t in targets} <= {"sadness", "joy", "fear", "confidence"}
    assert len({t.seed for t in tasks}) == 5


def test_run_one_and_vad_query_pick_queries_with_the_one_function(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[tuple[int, int | None]] = []
    choose = query.choose

    def spy(labels: Any, options: query.QueryOptions, model: Any = None, **keywords: Any) -> Any:
        calls.append((len(labels), options.round))
        return choose(labels, options, model, **keywords)

    monkeypatch.setattr(query, "choose", spy)
    spec = RunSpec("ours", 2, 5, RunSettings.from_dict({**TINY.as_dict(), "rounds": 2}))
    result = run_one(spec)
    # one call per round, with the labels so far and the experiment's own query options
    assert calls == [(0, 0), (1, 1)]
    assert [t.labels for t in result.training] == [4, 8]
    calls.clear()
    separate = RunSpec(
        "ours", 2, 5, RunSettings.from_dict({**spec.settings.as_dict(), "combine_batches": False})
    )
    assert _numbers(run_one(separate))["metrics"] == _numbers(result)["metrics"]
    assert calls == [(0, 0), (1, 1)]  # query.run, called by the sweep, chooses through it too


def test_combined_and_separate_batches_agree() -> None:
    spec = RunSpec("sep-all", 2, 3, TINY)
    separate = RunSpec("sep-all", 2, 3, RunSettings.from_dict({**TINY.as_dict(), "combine_batches": False}))
    a, b = run_one(spec), run_one(separate)
    assert a.metrics["quality"] == pytest.approx(b.metrics["quality"], abs=1e-6)
    assert a.training[0].labels == b.training[0].labels == 4


def test_resume_skips_finished_runs(tmp_path: Path, serial_outcome: Any) -> None:
    path = tmp_path / "results.h5"
    first = {"ours/n2/s0": serial_outcome.results["ours/n2/s0"]}
    write_results(path, ExperimentResults(settings=TINY.as_dict(), results=first))
    stored = read_results(path)
    assert RunSettings.from_dict(stored.settings) == TINY and stored.results == first
    saved: list[str] = []
    outcome = run_sweep(
        CONFIG,
        SerialExecutor(),
        finished=stored.results,
        on_result=lambda result, _all: saved.append(result.key),
    )
    assert outcome.skipped == ("ours/n2/s0",)
    assert outcome.computed == ("ours/n2/s1",) and saved == ["ours/n2/s1"]
    assert _numbers(outcome.results["ours/n2/s1"]) == _numbers(serial_outcome.results["ours/n2/s1"])
    nothing = run_sweep(CONFIG, SerialExecutor(), finished=outcome.results)
    assert nothing.computed == () and len(nothing.skipped) == 2


def test_csv_is_tidy(tmp_path: Path, serial_outcome: Any) -> None:
    path = tmp_path / "results.csv"
    write_csv(path, serial_outcome.results.values())
    with path.open() as handle:
        reader = csv.DictReader(handle)
        assert tuple(reader.fieldnames or ()) == CSV_COLUMNS
        rows = list(reader)
    # per run and round: 4 overall metrics + 3 metrics × 2 emotions
    assert len(rows) == 2 * 2 * (4 + 3 * 2)
    overall = [r for r in rows if r["emotion"] == "all" and r["metric"] == "quality" and r["seed"] == "0"]
    values = serial_outcome.results["ours/n2/s0"].metrics["quality"]
    assert [float(r["value"]) for r in overall] == pytest.approx(values)
    assert {r["chance"] for r in rows if r["metric"] == "top1"} == {"0.5"}


def test_aggregate_means_and_standard_errors(serial_outcome: Any) -> None:
    rows = aggregate(serial_outcome.results.values())
    values = [r.metrics["quality"][1] for r in serial_outcome.results.values()]
    row = next(r for r in rows if r["metric"] == "quality" and r["round"] == 1)
    assert row["mean"] == pytest.approx(sum(values) / 2)
    assert row["se"] == pytest.approx(abs(values[0] - values[1]) / 2)  # sd / sqrt(2) for two seeds
    (final,) = final_table(serial_outcome.results.values())
    assert (final["method"], final["emotions"], final["queries"], final["seeds"]) == ("ours", 2, 4, 2)
    assert final["quality"] == pytest.approx(row["mean"]) and final["quality_se"] == pytest.approx(row["se"])
    assert final["top1_chance"] == 0.5


def test_figure_is_a_png_of_sensible_size(tmp_path: Path, serial_outcome: Any) -> None:
    from PIL import Image

    from vadcli.experiment_plot import draw_figure

    path = draw_figure(serial_outcome.results.values(), tmp_path / "figure.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(path) as image:
        width, height = image.size
    assert 400 <= width <= 3000 and 600 <= height <= 3000
    assert path.stat().st_size > 20_000


def test_config_checks_and_executor_choice() -> None:
    from vadcli.errors import InvalidOptionError

    with pytest.raises(InvalidOptionError, match="method"):
        ExperimentConfig(methods=("magic",))
    with pytest.raises(InvalidOptionError, match="N must be"):
        ExperimentConfig(emotion_counts=(3,))
    with pytest.raises(InvalidOptionError, match="rounds"):
        RunSettings(rounds=0)
    assert isinstance(make_executor("process", 1), SerialExecutor)
    assert isinstance(make_executor("process", 2), ProcessExecutor)
    with pytest.raises(InvalidOptionError, match="address"):
        make_executor("process", 2, "ray://head:10001")
    specs = ExperimentConfig().runs()
    assert len(specs) == 54 and len({s.key for s in specs}) == 54
    assert [s.seed for s in specs[:9]] == [0] * 9  # seed by seed: an interrupted sweep holds whole seeds


@pytest.mark.slow
def test_ray_gives_the_same_numbers(serial_outcome: Any) -> None:
    pytest.importorskip("ray")
    from vadcli.executors import RayExecutor

    executor = RayExecutor(workers=2)
    try:
        outcome = run_sweep(CONFIG, executor)
    finally:
        executor.shutdown()
    for key in serial_outcome.results:
        assert _numbers(serial_outcome.results[key]) == _numbers(outcome.results[key]), key


def test_a_version_1_results_file_resumes(tmp_path: Path, serial_outcome: Any) -> None:
    """A sweep stopped under the old format goes on: its run is kept, the file is rewritten as version 2."""
    import h5py

    from tests.unit.test_session import _flat, write_version_1
    from vadcli.cli_eval import run_experiment
    from vadcli.console import NULL_REPORTER
    from vadcli.session import schema

    old = serial_outcome.results["ours/n2/s0"].as_dict()
    old["settings"] = _flat(old["settings"])
    path = tmp_path / "old.h5"
    write_version_1(path, [old], _flat(TINY.as_dict()))
    outcome = run_experiment(CONFIG, path, tmp_path / "old.csv", "serial", 1, None, False, NULL_REPORTER)
    assert outcome.skipped == ("ours/n2/s0",) and outcome.computed == ("ours/n2/s1",)
    with h5py.File(path, "r") as handle:
        assert handle.attrs[schema.ATTR_FORMAT_VERSION] == schema.RESULTS_FORMAT_VERSION
    stored = read_results(path)
    assert _numbers(stored.results) == _numbers(serial_outcome.results)
    assert [s["status"] for s in stored.sweeps] == ["finished", "finished"]


def test_a_results_file_with_unusable_settings_is_refused(tmp_path: Path) -> None:
    import json

    import h5py

    from vadcli.errors import SessionFileError

    path = tmp_path / "r.h5"
    write_results(path, ExperimentResults(settings=TINY.as_dict(), results={}))
    for settings, message in (
        ({**TINY.as_dict(), "rounds": "four"}, r"r\.h5:/@settings: rounds: expected a whole number"),
        ({**TINY.as_dict(), "rounds": 0}, r"r\.h5:/@settings: --rounds must be positive"),
        ({**TINY.as_dict(), "colour": "red"}, r"r\.h5:/@settings: unknown field 'colour'"),
    ):
        with h5py.File(path, "a") as handle:
            handle.attrs["settings"] = json.dumps(settings)
        with pytest.raises(SessionFileError, match=message):
            read_results(path)
