"""What a user sees when an output cannot be written: one ``error:`` line, exit 4, no traceback, the old
file byte-identical and no temporary left. The full disk is a file-size limit (RLIMIT_FSIZE) set in
the child, which needs neither root nor a tmpfs and fails the same way (EFBIG instead of ENOSPC)."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from pathlib import Path
from typing import IO

import pytest

from tests.helpers import one_line_error, small_session
from vadcli.session.io import write_session

LIMIT = 40 * 1024
"""Bytes a child may write to any file: less than the labels file of 20 trajectories (~150 kB)."""


def _vad_limited(*args: str, stdout: int | IO[bytes] = subprocess.PIPE) -> subprocess.CompletedProcess[bytes]:
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (LIMIT, LIMIT))

    return subprocess.run(
        [sys.executable, "-m", "vadcli", *args],
        stdout=stdout,
        stderr=subprocess.PIPE,
        preexec_fn=limit,
        timeout=120,
    )


@pytest.fixture
def queries(tmp_path: Path) -> Path:
    path = tmp_path / "q.h5"
    write_session(small_session(20, labelled=False), path)
    return path


def test_a_full_disk_under_label_is_one_line_and_keeps_the_old_file(queries: Path, tmp_path: Path) -> None:
    out = tmp_path / "l.h5"
    write_session(small_session(1), out)
    before = out.read_bytes()
    result = _vad_limited("label", "--simulated", str(queries), "-o", str(out))
    line = one_line_error(result, f"{out}: cannot write (File too large")
    assert result.returncode == 4, line
    assert len(result.stderr.decode().strip().splitlines()) == 1  # no HDF5 error stack either
    assert out.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["l.h5", "q.h5"]  # no temporary, no lock file


def test_a_short_write_to_stdout_is_an_error(queries: Path, tmp_path: Path) -> None:
    redirected = tmp_path / "x.h5"
    with redirected.open("wb") as stdout:
        result = _vad_limited("label", "--simulated", str(queries), "-o", "-", stdout=stdout)
    one_line_error(result, "<stdout>: cannot write (File too large)", "incomplete")
    assert result.returncode == 4
    assert b"labels" not in result.stderr  # no "6 labels -> -" success line
    assert redirected.stat().st_size <= LIMIT


def test_stdout_closed_or_a_reader_gone_is_one_line(queries: Path) -> None:
    closed = subprocess.run(
        [sys.executable, "-m", "vadcli", "label", "--simulated", str(queries), "-o", "-"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        pass_fds=(),
        preexec_fn=lambda: os.close(1),
        timeout=120,
    )
    one_line_error(closed, "standard output is closed")
    assert closed.returncode == 4

    reader, writer = os.pipe()
    os.close(reader)
    try:
        gone = subprocess.run(
            [sys.executable, "-m", "vadcli", "label", "--simulated", str(queries), "-o", "-"],
            stdout=writer,
            stderr=subprocess.PIPE,
            timeout=120,
        )
    finally:
        os.close(writer)
    one_line_error(gone, "<stdout>: cannot write (Broken pipe)")
    assert gone.returncode == 4


def test_outputs_that_are_not_regular_files_are_refused(queries: Path, tmp_path: Path) -> None:
    folder = tmp_path / "folder"
    folder.mkdir()
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for target, kind in (
        ("/dev/null", "a character device"),
        (str(folder), "a directory"),
        (str(fifo), "a FIFO"),
    ):
        result = subprocess.run(
            [sys.executable, "-m", "vadcli", "label", "--simulated", str(queries), "-o", target],
            capture_output=True,
            timeout=120,
        )
        one_line_error(result, f"{target}: is {kind}, not a regular file")
        assert result.returncode == 4
    assert folder.is_dir() and list(folder.iterdir()) == [] and fifo.is_fifo()


@pytest.mark.skipif(os.geteuid() != 0, reason="mounting a small tmpfs needs root")
def test_a_really_full_tmpfs_is_one_line_and_keeps_the_old_file(queries: Path, tmp_path: Path) -> None:
    disk = tmp_path / "disk"
    disk.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=128k", "tmpfs", str(disk)], capture_output=True
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        out = disk / "l.h5"
        write_session(small_session(1), out)
        before = out.read_bytes()
        with (disk / "filler").open("wb", buffering=0) as filler:  # fill the disk to the last block
            while True:
                try:
                    filler.write(bytes(4096))
                except OSError:
                    break
        result = subprocess.run(
            [sys.executable, "-m", "vadcli", "label", "--simulated", str(queries), "-o", str(out)],
            capture_output=True,
            timeout=120,
        )
        one_line_error(result, f"{out}: cannot write (No space left on device); nothing was changed")
        assert result.returncode == 4 and len(result.stderr.decode().strip().splitlines()) == 1
        assert out.read_bytes() == before
        assert sorted(p.name for p in disk.iterdir()) == ["filler", "l.h5"]
    finally:
        subprocess.run(["umount", str(disk)], check=True)
