"""Hostile command lines and files through the real CLI: one `error:` line, a non-zero exit, no
traceback, and nothing raw (ESC, BEL, rich markup) from a file reaches the terminal."""

from __future__ import annotations

import io
import re
from dataclasses import replace
from pathlib import Path

import pytest

from tests.helpers import one_line_error, small_session, vad
from vadcli.session.io import read_session, write_session
from vadcli.types import SolveRecord

HOSTILE = "\x1b]0;pwned\x07\x1b[2J[/bold][red]x"
HEADER = "trajectory,valence,arousal,dominance\n"


@pytest.fixture
def queries(tmp_path: Path) -> Path:
    path = tmp_path / "queries.h5"
    write_session(small_session(3, labelled=False), path)
    return path


def test_undecodable_labeller_is_one_error_line(queries: Path, tmp_path: Path) -> None:
    result = vad(
        "label", str(queries), "--simulated", "--labeller", "\udcff\udcfe", "-o", str(tmp_path / "l.h5")
    )
    one_line_error(result, "--labeller", "not UTF-8")
    assert not (tmp_path / "l.h5").exists()


@pytest.mark.parametrize("batch", ["99999999999999999999", "1000000000"])
def test_huge_batch_is_refused_before_allocating(tmp_path: Path, batch: str) -> None:
    result = vad("query", "--robot", "toy", "--batch", batch, "-o", str(tmp_path / "q.h5"))
    one_line_error(result, "--batch must be between 1 and 1,000")


def test_huge_iteration_caps_are_refused(tmp_path: Path) -> None:
    result = vad("query", "--robot", "toy", "--style-iterations", "10000000000", "-o", str(tmp_path / "q.h5"))
    one_line_error(result, "--style-iterations", "100,000")


@pytest.mark.parametrize(
    ("content", "fragments"),
    [
        (HEADER + "²,0.1,0.1,0.1\n", ("line 2", "no trajectory '²'")),
        ("trajectory,text\n0," + "x" * 140_000 + "\n", ("line 2", "longer than 10,000 characters")),
        (HEADER + "0,0.1,0.1,0.1\n1,0.2,0.2,0.2\n0,-0.9,-0.9,-0.9\n", ("line 4", "first on line 2")),
        (HEADER + "0,0.1,0.1,0.1\n" * 100_000, ("line 3", "first on line 2")),
    ],
    ids=["unicode-digit", "huge-field", "contradictory-duplicate", "100000-identical-rows"],
)
def test_bad_label_csv_is_one_error_line(
    queries: Path, tmp_path: Path, content: str, fragments: tuple[str, ...]
) -> None:
    table = tmp_path / "labels.csv"
    table.write_text(content, encoding="utf-8")
    one_line_error(
        vad("label", str(queries), "--from-csv", str(table), "-o", str(tmp_path / "l.h5")), *fragments
    )
    assert not (tmp_path / "l.h5").exists()


def test_label_csv_that_is_a_directory_or_not_utf8(queries: Path, tmp_path: Path) -> None:
    one_line_error(
        vad("label", str(queries), "--from-csv", str(tmp_path), "-o", str(tmp_path / "l.h5")),
        "is a directory",
    )
    latin = tmp_path / "latin.csv"
    latin.write_bytes(HEADER.encode() + b"0,0.1,0.1,0.1,caf\xe9\n")
    one_line_error(
        vad("label", str(queries), "--from-csv", str(latin), "-o", str(tmp_path / "l.h5")), "not UTF-8"
    )


def test_the_count_label_reports_is_stored_and_trained_on(queries: Path, tmp_path: Path) -> None:
    table = tmp_path / "labels.csv"
    table.write_text(HEADER + "0,0.1,0.2,0.3\n2,-0.4,0.5,0.6\n", encoding="utf-8")
    labelled = vad("label", str(queries), "--from-csv", str(table), "-o", str(tmp_path / "l.h5"))
    assert labelled.returncode == 0, labelled.stderr.decode()
    assert re.search(r"^2 labels → .*\(2 in all\)$", labelled.stderr.decode(), re.M), labelled.stderr.decode()
    assert len(read_session(tmp_path / "l.h5").labels) == 2
    trained = vad("train", str(tmp_path / "l.h5"), "--iterations", "5", "-o", str(tmp_path / "m.h5"))
    assert trained.returncode == 0, trained.stderr.decode()
    assert "trained ours on 2 labels" in trained.stderr.decode()


def test_the_summary_table_escapes_names_and_statuses_from_files() -> None:
    from rich.console import Console

    from vadcli.cli import _summarise_trajectories
    from vadcli.console import RichReporter

    session = small_session(2, labelled=False)
    solve = SolveRecord(
        status=HOSTILE, iterations=3, constraint_violation=0.0, wall_time_s=0.1, success=False
    )
    items = tuple(
        replace(item, target_name=HOSTILE, trajectory=replace(item.trajectory, solve=solve))
        for item in session.trajectories
    )
    session = replace(session, trajectories=items)
    report = RichReporter()
    out = io.StringIO()
    report.console = Console(file=out, width=300, force_terminal=False, color_system=None, highlight=False)
    _summarise_trajectories(session, report, as_json=False, title=f"queries {HOSTILE} → x.h5")
    text = out.getvalue()
    assert "\x1b" not in text and "\x07" not in text
    assert text.count("\\x1b]0;pwned\\x07\\x1b[2J[/bold][red]x") == 5  # title, 2 names, 2 statuses
    assert "✗ not reached" in text


def test_option_limits_are_refused_on_construction() -> None:
    from vadcli.commands.evaluate import EvaluateOptions
    from vadcli.commands.generate import GenerateOptions
    from vadcli.errors import InvalidOptionError

    with pytest.raises(InvalidOptionError, match="--tasks must be between 1 and 1,000"):
        GenerateOptions(tasks=10**20)
    with pytest.raises(InvalidOptionError, match="--task-seed"):
        GenerateOptions(task_seed=-1)
    with pytest.raises(InvalidOptionError, match="-M/--tasks must be between 1 and 100"):
        EvaluateOptions(tasks=10**9)
