"""``vad export`` and ``vad render --all`` through typer's CliRunner on a throwaway app (``register``),
and once through the real ``vad`` app with ``register`` applied (the old ``render`` is replaced)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import typer
from typer.testing import CliRunner

from tests.helpers import small_session
from vadcli.cli_export import register
from vadcli.session.io import write_session


@pytest.fixture
def app() -> typer.Typer:
    application = typer.Typer(pretty_exceptions_enable=False, add_completion=False)

    @application.command("render")
    def old_render() -> None:  # replaced by register
        raise AssertionError("the old render ran")

    register(application)
    return application


@pytest.fixture
def session_file(tmp_path: Path) -> Path:
    path = tmp_path / "queries.h5"
    session = small_session(2, labelled=False)
    named = [
        replace(t, target_name=name)
        for t, name in zip(session.trajectories, ["Joy!", "sad / tired"], strict=True)
    ]
    write_session(replace(session, trajectories=tuple(named)), path)
    return path


def test_export_csv_with_a_rate_and_a_json_summary(
    app: typer.Typer, session_file: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out.csv"
    result = CliRunner().invoke(app, ["export", str(session_file), "-o", str(out), "--rate", "20", "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary == {"format": "csv", "trajectories": 2, "rate_hz": 20.0, "files": [str(out)]}
    rows = list(csv.DictReader(out.read_text(encoding="utf-8").splitlines()))
    assert {"time_s", "x_px", "theta_rad", "dy_px_s", "u_y"} <= set(rows[0])
    assert rows[1]["time_s"] == "0.05"


def test_export_a_bag_and_stdout(app: typer.Typer, session_file: Path, tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    result = CliRunner().invoke(
        app, ["export", str(session_file), "-o", str(bag), "--format", "rosbag2", "-q"]
    )
    assert result.exit_code == 0, result.output
    assert (bag / "metadata.yaml").exists()
    result = CliRunner().invoke(app, ["export", str(session_file), "-o", "-", "--format", "json"])
    assert result.exit_code == 0 and json.loads(result.stdout)["robot"] == "vacuumbot"


def test_export_refuses_its_input(app: typer.Typer, session_file: Path) -> None:
    result = CliRunner().invoke(app, ["export", str(session_file), "-o", str(session_file)])
    assert result.exit_code != 0 and "refusing to overwrite an input" in str(result.exception)


def test_render_all_names_files_by_index_and_target(
    app: typer.Typer, session_file: Path, tmp_path: Path
) -> None:
    folder = tmp_path / "stimuli"
    result = CliRunner().invoke(app, ["render", str(session_file), "--all", "-o", str(folder), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["000_joy.gif", "001_sad-tired.gif"]
    assert summary["trajectories"] == 2 and len(summary["files"]) == 2
    single = tmp_path / "one.png"
    result = CliRunner().invoke(app, ["render", str(session_file), "-o", str(single), "--index", "1"])
    assert result.exit_code == 0 and single.stat().st_size > 0


def test_the_real_cli_with_register_exits_with_one_error_line(session_file: Path, tmp_path: Path) -> None:
    code = (
        "import sys\n"
        "from vadcli.cli import app, main\n"
        "from vadcli.cli_export import register\n"
        "register(app)\n"
        "main(sys.argv[1:])\n"
    )
    args = ["export", str(session_file), "-o", str(tmp_path / "x.txt")]
    result = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, timeout=120)
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert result.returncode == 2 and len(errors) == 1 and "unknown export type" in errors[0], result.stderr
