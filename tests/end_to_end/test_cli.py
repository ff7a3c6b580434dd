"""The command line through real subprocesses: exit codes, one-line errors, pipes, no tracebacks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.helpers import one_line_error, small_session, vad
from vadcli.session import read_session, write_session
from vadcli.session import schema as S

FAST = ["--batch", "3", "--base-iterations", "10", "--style-iterations", "20"]


def test_version_names_the_tool_and_the_session_format() -> None:
    from vadcli import __version__
    from vadcli.session.schema import FORMAT_MINOR, FORMAT_VERSION

    result = vad("--version")
    assert result.returncode == 0
    expected = f"vad {__version__} (session format {FORMAT_VERSION}.{FORMAT_MINOR})"
    assert result.stdout.decode().strip() == expected


def test_help_lists_the_commands_and_imports_nothing_heavy() -> None:
    """Instant help, by values: nothing heavy is imported (its time is in `make bench`, bench_cli)."""
    result = vad("--help")
    out = result.stdout.decode()
    assert result.returncode == 0
    for command in ("query", "label", "train", "generate", "info", "demo", "lexicon"):
        assert command in out
    # The CLI module imports nothing heavy.
    probe = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys, vadcli.cli; heavy = ('torch', 'casadi', 'h5py', 'pymunk', 'transformers'); "
            "print(sorted(m for m in heavy if m in sys.modules))",
        ],
        capture_output=True,
        text=True,
    )
    assert probe.stdout.strip() == "[]"


def test_the_teaching_loop_runs_through_files_and_pipes(tmp_path: Path) -> None:
    query = vad("query", "--robot", "vacuumbot", *FAST, "--strategy", "uniform", "--seed", "3", "-o", "-")
    assert query.returncode == 0, query.stderr.decode()
    labelled = vad("label", "--simulated", "-", "-o", str(tmp_path / "l1.h5"), stdin=query.stdout)
    assert labelled.returncode == 0, labelled.stderr.decode()
    session = read_session(tmp_path / "l1.h5")
    assert len(session.trajectories) == 3 and len(session.labels) == 3
    assert session.history[-1]["parents"][0]["path"] == "<stdin>"
    trained = vad("train", str(tmp_path / "l1.h5"), "-o", str(tmp_path / "m.h5"), "--iterations", "200")
    assert trained.returncode == 0, trained.stderr.decode()
    model = read_session(tmp_path / "m.h5").model
    assert model is not None and model.training["labels"] == 3
    second = vad(
        "query",
        *FAST,
        "--model",
        str(tmp_path / "m.h5"),
        "--labels",
        str(tmp_path / "l1.h5"),
        "--strategy",
        "active",
        "-o",
        str(tmp_path / "q2.h5"),
    )
    assert second.returncode == 0, second.stderr.decode()
    q2 = read_session(tmp_path / "q2.h5")
    assert {t.round for t in q2.trajectories} == {1}
    generated = vad(
        "generate",
        "--model",
        str(tmp_path / "m.h5"),
        "--emotion",
        "joy",
        "--start",
        "100",
        "--dust",
        "600",
        "--style-iterations",
        "20",
        "-o",
        str(tmp_path / "g.h5"),
        "--gif",
        str(tmp_path / "g.gif"),
        "--json",
    )
    assert generated.returncode == 0, generated.stderr.decode()
    assert (tmp_path / "g.gif").stat().st_size > 1000
    import json

    rows = json.loads(generated.stdout)["trajectories"]
    assert rows[0]["target_name"] == "joy" and rows[0]["success"] is True
    info = vad("info", str(tmp_path / "l1.h5"), "--json")
    assert json.loads(info.stdout)["labels"] == 3


@pytest.fixture()
def labels_file(tmp_path: Path) -> Path:
    path = tmp_path / "labels.h5"
    write_session(small_session(3), path)
    return path


def test_foreign_file(tmp_path: Path) -> None:
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f["x"] = 1
    one_line_error(
        vad("train", str(path), "-o", str(tmp_path / "m.h5")), "foreign.h5", "not a vad session file"
    )


def test_truncated_file(tmp_path: Path, labels_file: Path) -> None:
    data = labels_file.read_bytes()
    labels_file.write_bytes(data[:2000])
    one_line_error(vad("info", str(labels_file)), "labels.h5")


def test_nan_label(tmp_path: Path, labels_file: Path) -> None:
    with h5py.File(labels_file, "a") as f:
        f[S.LABELS][S.LABEL_VAD][0, 2] = np.nan
    one_line_error(vad("train", str(labels_file), "-o", str(tmp_path / "m.h5")), "/labels/vad[0]", "finite")


def test_out_of_range_vad(tmp_path: Path, labels_file: Path) -> None:
    write = vad("train", str(labels_file), "-o", str(tmp_path / "m.h5"), "--iterations", "50")
    assert write.returncode == 0
    result = vad(
        "generate", "--model", str(tmp_path / "m.h5"), "--vad", "2,0,0", "-o", str(tmp_path / "g.h5")
    )
    one_line_error(result, "valence", "[-1, 1]")
    result = vad(
        "generate", "--model", str(tmp_path / "m.h5"), "--vad", "nan,0,0", "-o", str(tmp_path / "g.h5")
    )
    one_line_error(result, "valence", "finite")
    assert not (tmp_path / "g.h5").exists()


def test_unknown_robot(tmp_path: Path) -> None:
    one_line_error(vad("query", "--robot", "wall-e", "-o", str(tmp_path / "q.h5")), "unknown robot 'wall-e'")


def test_unknown_word(tmp_path: Path, labels_file: Path) -> None:
    assert vad("train", str(labels_file), "-o", str(tmp_path / "m.h5"), "--iterations", "50").returncode == 0
    result = vad(
        "generate", "--model", str(tmp_path / "m.h5"), "--emotion", "qwxzzyv", "-o", str(tmp_path / "g.h5")
    )
    one_line_error(result, "qwxzzyv")
    lookup = vad("lexicon", "lookup", "qwxzzyv")
    one_line_error(lookup, "qwxzzyv")


def test_writing_over_the_input(labels_file: Path) -> None:
    before = labels_file.read_bytes()
    one_line_error(
        vad("label", "--simulated", "--relabel", str(labels_file), "-o", str(labels_file)), "input"
    )
    one_line_error(vad("train", str(labels_file), "-o", str(labels_file)), "input")
    assert labels_file.read_bytes() == before


def test_usage_errors_are_one_line_too(tmp_path: Path) -> None:
    one_line_error(
        vad("query", "--batch", "abc", "-o", str(tmp_path / "q.h5")), "--batch", "vad query --help"
    )
    one_line_error(vad("bogus"), "bogus")
    one_line_error(vad("train"), "Missing argument")


def test_missing_file_and_bad_options(tmp_path: Path) -> None:
    one_line_error(vad("info", str(tmp_path / "nope.h5")), "no such file")
    one_line_error(vad("query", "--batch", "0", "-o", str(tmp_path / "q.h5")), "--batch")
    one_line_error(vad("query", "--seed", "-1", "-o", str(tmp_path / "q.h5")), "--seed")


def test_human_evaluation_in_plain_mode_from_a_piped_script(tmp_path: Path) -> None:
    import shutil

    from vadcli.default_models import default_model_path

    model = tmp_path / "model.h5"
    shutil.copy(default_model_path("vacuumbot"), model)
    answers = ("1\n" * 20).encode()
    args = ["--model", str(model), "-N", "2", "-M", "1", "--evaluator", "human", "--plain"]
    result = vad("evaluate", *args, "--style-iterations", "30", "-o", str(tmp_path / "he.h5"), stdin=answers)
    assert result.returncode == 0, result.stderr.decode()
    assert "Is this motion more JOY than SADNESS?" in result.stdout.decode()
    evaluation = read_session(tmp_path / "he.h5").evaluation
    assert evaluation is not None and evaluation["evaluator"].startswith("human:")
    # Always answering "1" (clearly sadness / first emotion): sadness scores 7, joy 1 -> quality 4.
    assert evaluation["overall"]["quality"] == 4.0
    assert (tmp_path / "he.h5.answers.jsonl").read_text().count("\n") == 4
