"""``vad evaluate`` and ``vad experiment`` through typer's CliRunner on a throwaway app (``register``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from tests.helpers import mounted
from vadcli.cli_eval import register
from vadcli.errors import InvalidOptionError, OutputError, PreconditionError, SessionFileError
from vadcli.model.records import untrained_model
from vadcli.registry import load_robot
from vadcli.session import read_session, write_session
from vadcli.session.model import Session

FAST = ["--base-iterations", "6", "--style-iterations", "6"]
TINY_SWEEP = [
    "--methods",
    "ours",
    "--emotions",
    "2",
    "--seeds",
    "1",
    "--rounds",
    "1",
    "--batch",
    "3",
    "-M",
    "1",
    "--train-iterations",
    "40",
    "--executor",
    "serial",
    *FAST,
]


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    return mounted(register)


@pytest.fixture(scope="module")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    robot = load_robot("vacuumbot")
    path = tmp_path_factory.mktemp("model") / "model.h5"
    session = Session(robot="vacuumbot", robot_spec=robot.spec.as_dict()).with_model(
        untrained_model(robot, 0)
    )
    write_session(session, path)
    return path


def test_evaluate_writes_every_trajectory_and_answer(
    app: typer.Typer, model_file: Path, tmp_path: Path
) -> None:
    out = tmp_path / "eval.h5"
    args = ["evaluate", "--model", str(model_file), "-N", "2", "-M", "2", "--seed", "4", "-o", str(out)]
    result = CliRunner().invoke(app, [*args, *FAST, "--json", "--quiet"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["chance"] == {"quality": 4.0, "top1": 0.5, "top2": 1.0}
    assert summary["emotions"] == 2 and summary["tasks_per_emotion"] == 2 and summary["seed"] == 4
    assert 1.0 <= summary["overall"]["quality"] <= 7.0
    assert set(summary["per_emotion"]) == {"sadness", "joy"}
    session = read_session(out)
    assert session.model is not None and session.evaluation is not None
    assert len(session.trajectories) == 2 * 2 * 2  # N × M × (Likert + choice)
    assert {t.origin for t in session.trajectories} == {"evaluate"}
    records = session.evaluation["records"]
    uids = {t.uid for t in session.trajectories}
    assert len(records) == 8 and {r["uid"] for r in records} == uids
    assert session.evaluation["overall"]["quality"] == pytest.approx(summary["overall"]["quality"])
    assert session.history[-1]["command"] == "evaluate"
    # the same seed gives the same answers
    again = CliRunner().invoke(app, [*args[:-1], str(tmp_path / "again.h5"), *FAST, "--json", "--quiet"])
    assert json.loads(again.stdout)["overall"] == summary["overall"]


def test_evaluate_shows_a_table_and_reuse_halves_the_trajectories(
    app: typer.Typer, model_file: Path, tmp_path: Path
) -> None:
    out = tmp_path / "eval.h5"
    args = ["evaluate", "--model", str(model_file), "-N", "4", "-M", "1", "--reuse", "-o", str(out), *FAST]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "overall" in result.output and "chance" in result.output and "confidence" in result.output
    assert len(read_session(out).trajectories) == 4


def test_evaluate_errors(app: typer.Typer, model_file: Path, tmp_path: Path) -> None:
    robot = load_robot("vacuumbot")
    empty = tmp_path / "empty.h5"
    write_session(Session(robot="vacuumbot", robot_spec=robot.spec.as_dict()), empty)
    cases = [
        (["--model", str(empty), "-o", str(tmp_path / "x.h5")], PreconditionError),
        (["--model", str(model_file), "-o", str(model_file)], OutputError),
        (["--model", str(model_file), "-N", "3", "-o", str(tmp_path / "x.h5")], InvalidOptionError),
        (["--model", str(model_file), "--evaluator", "me", "-o", str(tmp_path / "x.h5")], InvalidOptionError),
        (["--model", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "x.h5")], SessionFileError),
    ]
    for args, error in cases:
        result = CliRunner().invoke(app, ["evaluate", *args, "--quiet"])
        assert isinstance(result.exception, error), (args, result.exception)
    assert not (tmp_path / "x.h5").exists()


def test_experiment_runs_resumes_and_redraws(app: typer.Typer, tmp_path: Path) -> None:
    out = tmp_path / "results.h5"
    first = CliRunner().invoke(app, ["experiment", "-o", str(out), *TINY_SWEEP, "--json", "--quiet"])
    assert first.exit_code == 0, first.output
    report = json.loads(first.stdout)
    assert report["computed"] == ["ours/n2/s0"] and report["skipped"] == []
    assert Path(report["csv"]).exists() and Path(report["figure"]).read_bytes()[:4] == b"\x89PNG"
    assert report["final"][0]["method"] == "ours" and report["final"][0]["queries"] == 3
    # one more seed: the finished run is not redone
    more = [*TINY_SWEEP]
    more[more.index("--seeds") + 1] = "2"
    second = CliRunner().invoke(app, ["experiment", "-o", str(out), *more, "--json", "--quiet"])
    assert second.exit_code == 0, second.output
    resumed = json.loads(second.stdout)
    assert resumed["computed"] == ["ours/n2/s1"] and resumed["skipped"] == ["ours/n2/s0"]
    figure = tmp_path / "again.png"
    redraw = CliRunner().invoke(app, ["experiment", "--plot", str(out), "-o", str(figure), "--quiet"])
    assert redraw.exit_code == 0, redraw.output
    assert figure.read_bytes()[:4] == b"\x89PNG"
    # other settings cannot be mixed into the same file
    other = [*TINY_SWEEP]
    other[other.index("--batch") + 1] = "4"
    mixed = CliRunner().invoke(app, ["experiment", "-o", str(out), *other, "--quiet"])
    assert isinstance(mixed.exception, InvalidOptionError) and "batch" in str(mixed.exception)


def test_experiment_errors(app: typer.Typer, tmp_path: Path) -> None:
    cases = [
        (["-o", "-"], InvalidOptionError),
        (["-o", str(tmp_path / "r.h5"), "--methods", "ours,magic"], InvalidOptionError),
        (["-o", str(tmp_path / "r.h5"), "--emotions", "2,five"], InvalidOptionError),
        (["-o", str(tmp_path / "r.h5"), "--executor", "slurm"], InvalidOptionError),
        (["-o", str(tmp_path / "r.h5"), "--figure", str(tmp_path / "f.gif")], InvalidOptionError),
        (["-o", str(tmp_path / "no" / "r.h5"), *TINY_SWEEP], OutputError),
        (["--plot", str(tmp_path / "missing.h5"), "-o", str(tmp_path / "f.png")], SessionFileError),
    ]
    for args, error in cases:
        result = CliRunner().invoke(app, ["experiment", *args, "--quiet"])
        assert isinstance(result.exception, error), (args, result.exception)


def test_the_module_imports_nothing_heavy() -> None:
    probe = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys, vadcli.cli_eval; print(sorted({'torch', 'h5py', 'matplotlib'} & set(sys.modules)))",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    assert probe.stdout.strip() == "[]"


def test_ctrl_c_keeps_the_finished_runs_and_says_how_to_resume(
    app: typer.Typer, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import vadcli.executors as executors
    from vadcli.commands.experiment import read_results
    from vadcli.errors import Interrupted

    class OneThenCtrlC(executors.SerialExecutor):
        def map_unordered(self, function, jobs):  # type: ignore[no-untyped-def]
            yield 0, function(jobs[0])
            raise KeyboardInterrupt

    monkeypatch.setattr(executors, "make_executor", lambda *args, **kwargs: OneThenCtrlC())
    out = tmp_path / "results.h5"
    more = [*TINY_SWEEP]
    more[more.index("--seeds") + 1] = "2"
    result = CliRunner().invoke(app, ["experiment", "-o", str(out), *more, "--quiet"])
    assert isinstance(result.exception, Interrupted)
    assert "1 finished runs are saved" in str(result.exception) and "again to resume" in str(result.exception)
    stored = read_results(out)
    assert list(stored.results) == ["ours/n2/s0"]
    assert stored.sweeps[-1]["status"] == "interrupted"
