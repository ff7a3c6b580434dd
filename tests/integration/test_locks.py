"""One writer per output: the labeller, ``vad label``, ``vad train`` and the evaluation answers file
hold their output's lock for the whole run; a second writer is refused at once, naming the first; a
lock whose holder is gone is taken over; another labeller's output is resumed only when asked."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.helpers import REPOSITORY, one_line_error, small_session, straight_trajectory, vad
from vadcli.errors import OutputBusyError, OutputError
from vadcli.labeller.human_eval import HumanEvaluator
from vadcli.labeller.store import LabelQueue, LabelStore, make_label
from vadcli.locks import acquire, holder_of, lock_path
from vadcli.session.io import read_session, write_session
from vadcli.types import VAD

HOLD = (
    "import sys; sys.path.insert(0, {root!r}); from vadcli.locks import acquire; "
    "lock = acquire(sys.argv[1], labeller='ann'); print('held', flush=True); sys.stdin.read()"
)


@pytest.fixture
def queries(tmp_path: Path) -> Path:
    path = tmp_path / "q.h5"
    write_session(small_session(4, labelled=False), path)
    return path


@pytest.fixture
def held_elsewhere(tmp_path: Path) -> Iterator[tuple[Path, int]]:
    """``l.h5`` locked by labeller 'ann' in another process (released when the test ends)."""
    out = tmp_path / "l.h5"
    child = subprocess.Popen(
        [sys.executable, "-c", HOLD.format(root=str(REPOSITORY)), str(out)],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert child.stdout is not None and child.stdout.readline().strip() == "held"
    try:
        yield out, child.pid
    finally:
        assert child.stdin is not None
        child.stdin.close()
        child.wait(timeout=30)


def _dead_pid() -> int:
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    return int(done.stdout)


def test_a_second_labeller_is_refused_naming_the_first(queries: Path, tmp_path: Path) -> None:
    out = tmp_path / "l.h5"
    first = subprocess.Popen(
        [sys.executable, "-m", "vadcli", "label", str(queries), "-o", str(out), "--plain", "--motion", "none",
         "--labeller", "ann"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
    )  # fmt: skip
    assert first.stdin is not None and first.stdout is not None

    def read_until(marker: str) -> None:
        seen = ""
        while marker not in seen:
            character = first.stdout.read(1)  # type: ignore[union-attr]
            assert character, f"the first labeller ended before {marker!r}: {seen}"
            seen += character

    try:
        read_until("query 1 of 4")
        first.stdin.write("0.1 0.2 0.3\n")
        first.stdin.flush()
        read_until("query 2 of 4")
        args = ("label", str(queries), "-o", str(out), "--plain", "--motion", "none", "--labeller", "bob")
        second = vad(*args, stdin=b"0.9 0.9 0.9\n0.8 0.8 0.8\n")
        line = one_line_error(
            second, f"{out}: in use by labeller 'ann'", f"pid {first.pid}", socket.gethostname()
        )
        assert second.returncode == 4, line
        first.stdin.write("-0.4 0.5 -0.6\n")
        first.stdin.flush()
        read_until("query 3 of 4")
        first.stdin.write("q\n")
        first.stdin.flush()
        assert first.wait(timeout=60) == 0
    finally:
        if first.poll() is None:
            first.kill()
            first.wait(timeout=10)
    labels = read_session(out).labels
    assert [(label.labeller, round(label.vad.valence, 6)) for label in labels] == [
        ("ann", 0.1),
        ("ann", -0.4),
    ]
    assert not lock_path(out).exists()  # given back at the end


def test_train_and_simulated_labels_are_refused_while_a_labeller_holds_the_output(
    queries: Path, held_elsewhere: tuple[Path, int]
) -> None:
    out, pid = held_elsewhere
    trained = vad("train", str(queries), "-o", str(out), "--iterations", "1")
    one_line_error(trained, f"{out}: in use by labeller 'ann' (pid {pid}")
    assert trained.returncode == 4
    simulated = vad("label", "--simulated", str(queries), "-o", str(out))
    one_line_error(simulated, "in use by labeller 'ann'")
    assert not out.exists()
    assert holder_of(out) is not None and holder_of(out).pid == pid  # type: ignore[union-attr]


def test_the_store_is_refused_and_the_answers_file_too(
    queries: Path, held_elsewhere: tuple[Path, int]
) -> None:
    out, pid = held_elsewhere
    with pytest.raises(OutputBusyError, match=rf"in use by labeller 'ann' \(pid {pid} on "):
        LabelStore.open(queries, out, labeller="bob")
    assert not out.exists()

    # The answers file of `vad evaluate --evaluator human` (here locked as if it were another's).
    human = HumanEvaluator(plain=True, answers_path=out, evaluator="human:bob", motion="none")
    with pytest.raises(OutputBusyError, match="in use by labeller 'ann'"):
        human.likert(straight_trajectory().trajectory, "happy", "sad")


def test_a_stale_lock_is_taken_over(queries: Path, tmp_path: Path) -> None:
    out = tmp_path / "l.h5"
    stale = {
        "pid": _dead_pid(),
        "host": socket.gethostname(),
        "since": "2020-01-01T00:00:00",
        "labeller": "ann",
    }
    lock_path(out).write_text(json.dumps(stale))
    store = LabelStore.open(queries, out, labeller="bob")
    holder = holder_of(out)
    assert holder is not None and holder.pid == os.getpid() and holder.labeller == "bob"
    store.close()
    assert not lock_path(out).exists()

    # Held by an orphan (a child of the dead holder keeps the flock): broken because the pid is gone.
    orphan = (
        "import fcntl, os, sys, json; fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT); "
        "fcntl.flock(fd, fcntl.LOCK_EX); os.write(fd, sys.argv[2].encode()); print('held', flush=True); "
        "sys.stdin.read()"
    )
    child = subprocess.Popen(
        [sys.executable, "-c", orphan, str(lock_path(out)), json.dumps(stale)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "held"
        with acquire(out, labeller="bob"):
            assert holder_of(out).labeller == "bob"  # type: ignore[union-attr]
    finally:
        assert child.stdin is not None
        child.stdin.close()
        child.wait(timeout=30)


def test_the_same_process_takes_its_own_lock_again(tmp_path: Path) -> None:
    out = tmp_path / "o.h5"
    outer = acquire(out)
    inner = acquire(out, labeller="kim")
    assert holder_of(out).labeller == "kim"  # type: ignore[union-attr]
    inner.release()
    assert lock_path(out).exists()
    outer.release()
    outer.release()  # once only
    assert not lock_path(out).exists()


def test_resuming_another_labellers_output_needs_asking(queries: Path, tmp_path: Path) -> None:
    out = tmp_path / "l.h5"
    store = LabelStore.open(queries, out, labeller="ann")
    queue = LabelQueue(store)
    queue.accept(make_label(queue.items[0].uid, VAD(0.1, 0.2, 0.3), labeller="ann"))
    store.close()
    with pytest.raises(OutputError, match=r"holds labels by 'ann'; resuming as 'bob' would mix"):
        LabelStore.open(queries, out, labeller="bob")
    assert not lock_path(out).exists()
    again = LabelStore.open(queries, out, labeller="ann")  # the same person resumes freely
    assert again.resumed == 1
    again.close()

    refused = vad("label", str(queries), "-o", str(out), "--plain", "--motion", "none", "--labeller", "bob",
                  stdin=b"q\n")  # fmt: skip
    one_line_error(refused, "holds labels by 'ann'", "--add-labeller")
    assert refused.returncode == 4
    added = vad("label", str(queries), "-o", str(out), "--plain", "--motion", "none", "--labeller", "bob",
                "--add-labeller", stdin=b"0.5 0.5 0.5\nq\n")  # fmt: skip
    assert added.returncode == 0, added.stderr.decode()
    assert [label.labeller for label in read_session(out).labels] == ["ann", "bob"]
