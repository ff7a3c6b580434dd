"""Replacing a file atomically and durably: how every file vad writes reaches the disk.

The content goes to a temporary file beside the target, ``.<name>.vad-tmp-<pid>-<token>``, which is
fsynced, given the permissions of a newly created file (umask respected), renamed over the target and
the folder synced. A crash, a full disk, a file-size limit or Ctrl-C leaves the target as it was; the
temporary file is removed, and one left by a killed writer (its pid gone) is removed by the next write
to the same target. Only a regular file (or a path where nothing is yet) is replaced: ``/dev/null``, a
FIFO, a directory or a device is refused.

``replace_with_bytes`` writes content already in memory with plain ``os.write`` calls, so a full disk
is a clean OSError and never reaches a library's C code; ``write_stdout`` does the same for ``-o -``,
checking that every byte reached standard output.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import io
import os
import secrets
import stat
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from vadcli.errors import OutputError

TEMPORARY_MARK = ".vad-tmp-"
"""In the name of every temporary file: ``.<target name>.vad-tmp-<pid>-<token>``."""

_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISSOCK, "a socket"),
)


def check_replaceable(path: str | Path) -> None:
    """An OutputError naming ``path`` unless it is a regular file or nothing exists there yet."""
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        return
    except OSError as error:
        raise OutputError(f"{path}: cannot write ({error.strerror or error})") from None
    if stat.S_ISREG(mode):
        return
    kind = next((name for test, name in _KINDS if test(mode)), "not a file")
    raise OutputError(f"{path}: is {kind}, not a regular file; give a file path, or '-' for stdout")


@contextmanager
def replacing(path: str | Path, *, create_folder: bool = False) -> Iterator[Path]:
    """Yields the temporary path to write; on leaving the block it replaces ``path``.

    Without ``create_folder`` a missing folder is an error. Any OSError (the block's or the
    replacement's) becomes one OutputError line naming ``path``.
    """
    target = Path(path)
    folder = _folder(target, create_folder)
    check_replaceable(target)
    temp: Path | None = None
    try:
        temp = _new_temporary(target, folder)
        yield temp
        _install(temp, target, folder)
    except OSError as error:
        raise _write_error(target, error) from None
    finally:
        if temp is not None:
            _remove(temp)


def replace_with_bytes(path: str | Path, data: bytes, *, create_folder: bool = False) -> None:
    """Replace ``path`` by ``data`` (same guarantees as ``replacing``)."""
    with replacing(path, create_folder=create_folder) as temp:
        descriptor = os.open(temp, os.O_WRONLY | os.O_TRUNC | getattr(os, "O_CLOEXEC", 0))
        try:
            _write_all(descriptor, data)
        finally:
            os.close(descriptor)


def write_stdout(data: bytes) -> None:
    """Write ``data`` to standard output and flush it: every byte, or one OutputError line."""
    stream = sys.stdout
    if stream is None:
        raise OutputError("standard output is closed; give a file with -o")
    try:
        stream.flush()
        try:
            descriptor = stream.fileno()
        except (AttributeError, io.UnsupportedOperation):  # a captured stream (tests, notebooks)
            descriptor = -1
        if descriptor < 0:
            written = stream.buffer.write(data)
            stream.buffer.flush()
            if written is not None and written != len(data):
                raise OSError(errno.EIO, f"only {written} of {len(data)} bytes written")
            return
        _write_all(descriptor, data)
        if stat.S_ISREG(os.fstat(descriptor).st_mode):
            os.fsync(descriptor)  # a redirected file: make a late error (NFS, quota) show now
    except (OSError, ValueError) as error:  # ValueError: the stream was closed
        reason = os.strerror(error.errno) if isinstance(error, OSError) and error.errno else str(error)
        raise OutputError(f"<stdout>: cannot write ({reason}); the output is incomplete") from None


def remove_stale_temporaries(target: str | Path) -> None:
    """Remove ``target``'s temporary files whose writer (the pid in their name) is gone."""
    target = Path(target)
    folder = target.parent if str(target.parent) else Path(".")
    prefix = f".{target.name}{TEMPORARY_MARK}"
    try:
        names = [entry.name for entry in os.scandir(folder) if entry.name.startswith(prefix)]
    except OSError:
        return
    for name in names:
        pid_text = name[len(prefix) :].split("-", 1)[0]
        if pid_text.isdigit() and not process_alive(int(pid_text)):
            _remove(folder / name)


def process_alive(pid: int) -> bool:
    """Whether a process with this id runs on this host (True when unsure)."""
    if pid <= 0:
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # EPERM: it exists, under another user
        return True
    return True


def _folder(target: Path, create: bool) -> Path:
    folder = target.parent if str(target.parent) else Path(".")
    if create:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise OutputError(f"{target}: cannot create its folder ({error.strerror or error})") from None
    elif not folder.exists():
        raise OutputError(f"{target}: folder {folder} does not exist")
    return folder


def _new_temporary(target: Path, folder: Path) -> Path:
    remove_stale_temporaries(target)
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    while True:
        temp = folder / f".{target.name}{TEMPORARY_MARK}{os.getpid()}-{secrets.token_hex(4)}"
        try:
            os.close(os.open(temp, flags, 0o600))
        except FileExistsError:
            continue
        return temp


def _install(temp: Path, target: Path, folder: Path) -> None:
    with open(temp, "rb+") as written:
        os.fsync(written.fileno())
    os.chmod(temp, 0o666 & ~_umask())
    os.replace(temp, target)
    _fsync_folder(folder)


def _write_all(descriptor: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        count = os.write(descriptor, view)
        if count <= 0:  # never seen, but a loop that cannot end must not start
            raise OSError(errno.EIO, os.strerror(errno.EIO))
        view = view[count:]


def _write_error(target: Path, error: OSError) -> OutputError:
    reason = os.strerror(error.errno) if error.errno else (error.strerror or _first_line(error))
    if error.errno == errno.EFBIG:
        reason += ": over the file-size limit (ulimit -f)"
    return OutputError(f"{target}: cannot write ({reason}); nothing was changed")


def _remove(path: Path) -> None:
    with contextlib.suppress(OSError):  # gone already, or left for a later write to remove
        os.unlink(path)


def _first_line(error: Exception) -> str:
    text = str(error).strip().splitlines()
    return text[0] if text else type(error).__name__


def _fsync_folder(folder: Path) -> None:
    try:
        descriptor = os.open(folder, os.O_RDONLY)
    except OSError:  # some systems cannot open folders; the rename is still atomic
        return
    try:
        os.fsync(descriptor)
    except OSError:
        pass
    finally:
        os.close(descriptor)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes (hex), read a megabyte at a time."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
