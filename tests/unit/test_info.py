"""``vad info``: lineage with the parents' hashes, the environment that wrote a file, and no injection."""

from __future__ import annotations

import io
from importlib import metadata
from pathlib import Path

import pytest
from rich.console import Console

from tests.helpers import small_session
from vadcli.commands.info import render, summary
from vadcli.session import write_session
from vadcli.session.io import load_session
from vadcli.session.provenance import environment, git_commit, read_environment

HOSTILE_ID = "evil\x1b]0;pwned\x07\x1b[2J[/bold][red]x"


def shown(path: Path) -> str:
    loaded = load_session(path)
    console = Console(file=io.StringIO(), force_terminal=True, width=200, color_system="truecolor")
    console.print(render(summary(loaded), loaded.session))
    return console.file.getvalue()  # type: ignore[attr-defined]


@pytest.fixture()
def lineage(tmp_path: Path) -> tuple[Path, list[dict[str, str]]]:
    first, second = tmp_path / "a.h5", tmp_path / "b.h5"
    write_session(small_session(2), first)
    write_session(small_session(1), second)
    parents = [load_session(first).parent_record(), load_session(second).parent_record()]
    session = small_session(1).with_history(
        "train", argv=["vad", "train", "a.h5", "b.h5"], seed=3, parents=parents
    )
    write_session(session, tmp_path / "m.h5")
    return tmp_path / "m.h5", parents


def test_the_lineage_lists_every_command_its_argv_and_its_parents_hashes(
    lineage: tuple[Path, list[dict[str, str]]],
) -> None:
    path, parents = lineage
    history = summary(load_session(path))["history"]
    assert [h["command"] for h in history] == ["test", "train"]
    assert history[1]["argv"] == ["vad", "train", "a.h5", "b.h5"] and history[1]["seed"] == 3
    assert history[1]["parents"] == parents
    text = shown(path)
    for parent in parents:
        assert parent["sha256"][:12] in text and Path(parent["path"]).name in text
    assert "vad train a.h5 b.h5" in text


def test_the_environment_is_written_and_shown(tmp_path: Path) -> None:
    write_session(small_session(1), tmp_path / "s.h5")
    stored = read_environment(tmp_path / "s.h5")
    assert stored == environment()
    assert stored is not None
    for name in ("torch", "casadi", "numpy", "h5py"):
        assert stored["packages"][name] == metadata.version(name)
    assert summary(load_session(tmp_path / "s.h5"))["environment"] == stored
    text = shown(tmp_path / "s.h5")
    assert f"numpy {metadata.version('numpy')}" in text and "Python " in text


def test_git_commit_reads_dot_git_and_never_fails(tmp_path: Path) -> None:
    sha = "a" * 40
    assert git_commit(tmp_path) is None  # no .git
    git = tmp_path / ".git"
    (git / "refs" / "heads").mkdir(parents=True)
    (git / "HEAD").write_text("ref: refs/heads/main\n")
    assert git_commit(tmp_path) is None  # an unborn branch
    (git / "packed-refs").write_text(f"# pack-refs\n{sha} refs/heads/main\n")
    assert git_commit(tmp_path) == sha
    (git / "refs" / "heads" / "main").write_text("b" * 40 + "\n")
    assert git_commit(tmp_path) == "b" * 40
    (git / "HEAD").write_text("c" * 40)
    assert git_commit(tmp_path) == "c" * 40
    (git / "HEAD").write_bytes(b"\xff\xfe")
    assert git_commit(tmp_path) is None


def test_strings_from_the_file_never_reach_the_terminal_raw_nor_as_markup(tmp_path: Path) -> None:
    session = small_session(1)
    from dataclasses import replace

    hostile = replace(session, session_id=HOSTILE_ID, robot="vacuumbot").with_history(
        "\x1b[31mred[/]",
        argv=["vad", "[bold]x\x07"],
        parents=[{"path": "\x1b]8;;evil\x07p", "sha256": "[/red]"}],
    )
    write_session(hostile, tmp_path / "h.h5")
    text = shown(tmp_path / "h.h5")
    assert "\x07" not in text and "\x1b]" not in text and "\x1b[2J" not in text and "\x1b[31m" not in text
    assert "\\x1b]0;pwned\\x07" in text and "[/bold][red]x" in text and "[bold]x\\x07" in text
    assert summary(load_session(tmp_path / "h.h5"))["session_id"] == HOSTILE_ID  # JSON keeps the value


def test_a_model_trained_with_symmetries_says_so_and_a_hostile_record_is_shown_safely(tmp_path: Path) -> None:
    from vadcli.commands import train

    trained = train.run([small_session(3)], train.TrainOptions(iterations=100, augment=("mirror", "shift")))
    write_session(trained, tmp_path / "m.h5")
    assert "trained on 3 labels and their mirror, shift copies" in shown(tmp_path / "m.h5")
    assert summary(load_session(tmp_path / "m.h5"))["model"]["augment"] == ["mirror", "shift"]
    assert trained.model is not None
    from dataclasses import replace

    for odd in (["\x1b[2Jwipe"], "mirror", [3]):
        model = replace(trained.model, training={**trained.model.training, "augment": odd})
        write_session(trained.with_model(model), tmp_path / "odd.h5")
        text = shown(tmp_path / "odd.h5")
        assert "\x1b[2J" not in text
        if isinstance(odd, list) and isinstance(odd[0], str):
            assert "their \\x1b[2Jwipe copies" in text
        else:
            assert (
                "copies" not in text and "augment" not in summary(load_session(tmp_path / "odd.h5"))["model"]
            )
