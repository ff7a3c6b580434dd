"""``vad predict``, ``vad inspect`` and ``vad labels export`` through typer's CliRunner (``register``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from tests.helpers import REPOSITORY, mounted, teach
from vadcli.cli_model import register
from vadcli.commands.labels import read_rows
from vadcli.errors import InvalidOptionError, PreconditionError
from vadcli.model.records import predict, untrained_model
from vadcli.registry import load_robot
from vadcli.session import read_session, write_session
from vadcli.session.model import Session


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    return mounted(register)


@pytest.fixture(scope="module")
def folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("taught")
    sessions, trained = teach(1, 4, seed=2)
    write_session(sessions[0], path / "l1.h5")
    write_session(trained, path / "m.h5")
    return path


def test_predict_json_is_the_networks_prediction(app: typer.Typer, folder: Path) -> None:
    result = CliRunner().invoke(
        app, ["predict", "--model", str(folder / "m.h5"), str(folder / "l1.h5"), "--json"]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    model = read_session(folder / "m.h5").model
    assert model is not None
    expected = predict(model, [t.features for t in read_session(folder / "l1.h5").trajectories])
    np.testing.assert_allclose([row["vad"] for row in data["trajectories"]], expected)
    table = CliRunner().invoke(app, ["predict", "--model", str(folder / "m.h5"), str(folder / "l1.h5")])
    assert table.exit_code == 0 and f"{expected[0][0]:+.2f}" in table.stdout


def test_inspect_draws_the_figure_and_labels_export_writes_the_csv(app: typer.Typer, folder: Path) -> None:
    figure = folder / "inspect.png"
    result = CliRunner().invoke(
        app,
        [
            "inspect",
            "--model",
            str(folder / "m.h5"),
            str(folder / "l1.h5"),
            "-o",
            str(figure),
            "--json",
            "-q",
        ],
    )
    assert result.exit_code == 0, result.output
    assert figure.read_bytes().startswith(b"\x89PNG")
    assert json.loads(result.stdout)["sets"]["trained"]["labels"] == 4
    csv_path = folder / "labels.csv"
    exported = CliRunner().invoke(app, ["labels", "export", str(folder / "l1.h5"), "-o", str(csv_path), "-q"])
    assert exported.exit_code == 0, exported.output
    rows = read_rows(csv_path.read_text(encoding="utf-8"))
    labels = read_session(folder / "l1.h5").labels
    assert [r["trajectory_uid"] for r in rows] == [label.trajectory for label in labels]
    assert [r["valence"] for r in rows] == [label.vad.valence for label in labels]


def test_inspect_errors(app: typer.Typer, folder: Path, tmp_path: Path) -> None:
    bad = CliRunner().invoke(
        app, ["inspect", "--model", str(folder / "m.h5"), str(folder / "l1.h5"), "-o", "x.jpg"]
    )
    assert isinstance(bad.exception, InvalidOptionError)
    robot = load_robot("vacuumbot")
    untrained = Session(robot="vacuumbot", robot_spec=robot.spec.as_dict()).with_model(
        untrained_model(robot, 0)
    )
    write_session(untrained, tmp_path / "u.h5")
    empty = CliRunner().invoke(
        app,
        ["inspect", "--model", str(tmp_path / "u.h5"), str(tmp_path / "u.h5"), "-o", str(tmp_path / "f.png")],
    )
    assert isinstance(empty.exception, PreconditionError)


def test_the_real_cli_answers_in_one_line_and_info_is_injection_safe(folder: Path) -> None:
    code = (
        "import sys\nfrom vadcli.cli import app, main\nfrom vadcli.cli_model import register\n"
        "register(app)\nmain(sys.argv[1:])\n"
    )
    run = [sys.executable, "-c", code]
    bad = subprocess.run([*run, "predict", "--model", str(folder / "l1.h5"), str(folder / "l1.h5")],
                         capture_output=True, text=True, cwd=REPOSITORY, timeout=120)  # fmt: skip
    assert bad.returncode == 5 and bad.stderr.strip().startswith("error:") and "holds no model" in bad.stderr
    info = subprocess.run(
        [*run, "info", str(folder / "m.h5")], capture_output=True, text=True, cwd=REPOSITORY, timeout=120
    )
    assert info.returncode == 0 and "lineage" in info.stdout and "written by" in info.stdout
