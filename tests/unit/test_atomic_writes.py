"""Writes that never lie: a full disk, a file-size limit, a short write to stdout and a target that is
not a regular file are each one OutputError line; the old file stays byte-identical and no temporary
is left behind. (The CLI's view of the same cases is in tests/end_to_end/test_full_disk.py.)"""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import REPOSITORY, small_session
from vadcli.atomic import TEMPORARY_MARK, check_replaceable, replace_with_bytes, write_stdout
from vadcli.errors import OutputError
from vadcli.session.io import read_session, write_session

LIMIT = 40 * 1024
"""RLIMIT_FSIZE in the children below: a session of 20 trajectories (~150 kB) does not fit."""

WRITE_UNDER_A_LIMIT = """
import resource, signal, sys
sys.path.insert(0, {root!r})
from tests.helpers import small_session
from vadcli.errors import OutputError
from vadcli.session.io import write_session
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # what reported_errors does for every command
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
try:
    write_session(small_session(20), {target!r})
except OutputError as error:
    print(error)
    sys.exit(4)
"""


def test_a_file_size_limit_is_one_error_and_keeps_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "labels.h5"
    write_session(small_session(2), target)
    before = target.read_bytes()
    code = WRITE_UNDER_A_LIMIT.format(root=str(REPOSITORY), limit=LIMIT, target=str(target))
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 4, result.stderr
    assert (
        result.stdout.strip() == f"{target}: cannot write (File too large: over the file-size limit "
        "(ulimit -f)); nothing was changed"
    )
    assert result.stderr == ""  # no HDF5 error stack, no traceback
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["labels.h5"]


def test_a_full_disk_is_one_error_and_keeps_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import errno

    import vadcli.atomic as atomic

    target = tmp_path / "model.h5"
    write_session(small_session(2), target)
    before = target.read_bytes()
    real_write = os.write
    calls = []

    def full_after_one_block(descriptor: int, data: bytes | memoryview) -> int:
        calls.append(len(data))
        if len(calls) > 1:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real_write(descriptor, bytes(data)[:4096])  # a short write first, as a nearly full disk does

    monkeypatch.setattr(atomic.os, "write", full_after_one_block)
    with pytest.raises(OutputError) as caught:
        write_session(small_session(5), target)
    assert str(caught.value) == f"{target}: cannot write (No space left on device); nothing was changed"
    assert len(calls) == 2
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.h5"]


@pytest.mark.parametrize(
    ("make", "kind"),
    [
        (lambda path: path.mkdir(), "a directory"),
        (lambda path: os.mkfifo(path), "a FIFO"),
    ],
)
def test_only_a_regular_file_is_replaced(tmp_path: Path, make: object, kind: str) -> None:
    target = tmp_path / "out.h5"
    make(target)  # type: ignore[operator]
    with pytest.raises(OutputError, match=f"out.h5: is {kind}, not a regular file"):
        write_session(small_session(1), target)
    assert not target.is_file()
    with pytest.raises(OutputError, match="/dev/null: is a character device, not a regular file"):
        check_replaceable("/dev/null")
    check_replaceable(tmp_path / "not-yet.h5")  # a new path is fine


def test_a_killed_writers_temporary_is_removed_by_the_next_write(tmp_path: Path) -> None:
    target = tmp_path / "q.h5"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".q.h5{TEMPORARY_MARK}{dead_pid}-0badcafe"
    alive = tmp_path / f".q.h5{TEMPORARY_MARK}{os.getppid()}-0badcafe"  # a writer still running
    other = tmp_path / f".other.h5{TEMPORARY_MARK}{dead_pid}-0badcafe"  # another target's
    for path in (stale, alive, other):
        path.write_bytes(b"half a file")
    replace_with_bytes(target, b"content")
    assert target.read_bytes() == b"content"
    assert not stale.exists() and alive.exists() and other.exists()


def test_stdout_gets_every_byte_or_an_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    data = os.urandom(200_000)
    sink = tmp_path / "stdout.bin"
    with sink.open("wb") as raw, io.TextIOWrapper(raw) as stream:
        monkeypatch.setattr(sys, "stdout", stream)
        write_stdout(data)
    assert sink.read_bytes() == data

    reader, writer = os.pipe()
    os.close(reader)  # the reader went away
    with os.fdopen(writer, "w") as stream:
        monkeypatch.setattr(sys, "stdout", stream)
        with pytest.raises(
            OutputError, match=r"^<stdout>: cannot write \(Broken pipe\); the output is incomplete$"
        ):
            write_stdout(data)
    monkeypatch.setattr(sys, "stdout", None)
    with pytest.raises(OutputError, match="standard output is closed"):
        write_stdout(data)


def test_a_written_session_reads_back_equal(tmp_path: Path) -> None:
    session = small_session(4)
    write_session(session, tmp_path / "s.h5")
    again = read_session(tmp_path / "s.h5")
    assert [t.uid for t in again.trajectories] == [t.uid for t in session.trajectories]
    assert [label.vad for label in again.labels] == [label.vad for label in session.labels]
    assert oct(os.stat(tmp_path / "s.h5").st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
