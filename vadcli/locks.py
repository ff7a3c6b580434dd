"""One writer per output: an exclusive lock on a side file ``<output>.lock``, held for a whole run.

The lock is ``fcntl.flock`` on the side file (the output itself is replaced by every atomic write, so
it cannot carry a lock). The side file holds its holder as JSON (pid, host, labeller, command, since)
so that a refused second writer can say who holds it. The kernel drops a flock when its holder dies,
so a lock left by a killed run is taken over at once; one still held by an orphaned child of a dead
holder (same host, pid gone) is broken by replacing the side file. The side file is removed when the
lock is released.

Within one process, taking the same output's lock again is counted, not refused (the CLI claims the
output and the labeller's store then takes it with the labeller's name).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import socket
import sys
import threading
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

from vadcli.atomic import process_alive
from vadcli.errors import OutputBusyError, OutputError

SUFFIX = ".lock"


@dataclass(frozen=True)
class Holder:
    """Who holds a lock, as stored in the side file."""

    pid: int
    host: str
    since: str
    labeller: str = ""
    command: str = ""

    @classmethod
    def here(cls, labeller: str = "") -> Holder:
        return cls(
            pid=os.getpid(),
            host=socket.gethostname(),
            since=datetime.now().astimezone().isoformat(timespec="seconds"),
            labeller=labeller,
            command=" ".join(["vad", *sys.argv[1:]]) if sys.argv and sys.argv[0] else "",
        )

    @classmethod
    def from_json(cls, text: str) -> Holder | None:
        try:
            data = json.loads(text)
            return cls(
                pid=int(data["pid"]),
                host=str(data["host"]),
                since=str(data.get("since", "")),
                labeller=str(data.get("labeller", "")),
                command=str(data.get("command", "")),
            )
        except (ValueError, KeyError, TypeError):
            return None

    def to_json(self) -> str:
        return json.dumps(self.__dict__, sort_keys=True)

    def describe(self) -> str:
        who = f"labeller {self.labeller!r}" if self.labeller else "another vad process"
        command = self.command if len(self.command) <= 60 else self.command[:57] + "..."
        doing = f", `{command}`" if command else ""
        return f"{who} (pid {self.pid} on {self.host}, since {self.since}{doing})"

    @property
    def gone(self) -> bool:
        """Its process no longer runs on this host (unknown for another host: False)."""
        return self.host == socket.gethostname() and not process_alive(self.pid)


@dataclass
class _Held:
    descriptor: int
    count: int


_held: dict[str, _Held] = {}
_guard = threading.Lock()


def lock_path(output: str | Path) -> Path:
    output = Path(output)
    return output.with_name(output.name + SUFFIX)


class OutputLock:
    """This process's hold on ``output``'s lock; ``release`` gives it back (once)."""

    def __init__(self, output: Path, key: str) -> None:
        self.output = output
        self.path = lock_path(output)
        self._key = key
        self._released = False

    def release(self) -> None:
        with _guard:
            if self._released:
                return
            self._released = True
            held = _held[self._key]
            held.count -= 1
            if held.count > 0:
                return
            del _held[self._key]
            try:
                if _same_file(held.descriptor, self.path):
                    os.unlink(self.path)
            except OSError:
                pass
            finally:
                os.close(held.descriptor)  # closing drops the flock

    def __enter__(self) -> OutputLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def acquire(output: str | Path, *, labeller: str = "") -> OutputLock:
    """Take ``output``'s lock, or an OutputBusyError naming its holder at once.

    A labeller name given here is recorded in the side file (also when this process already held it).
    An OutputError when the side file cannot be created (missing or read-only folder).
    """
    import fcntl

    output = Path(output)
    path = lock_path(output)
    key = os.path.join(os.path.realpath(path.parent), path.name)
    with _guard:
        held = _held.get(key)
        if held is not None:
            held.count += 1
            if labeller:
                _record(held.descriptor, Holder.here(labeller))
            return OutputLock(output, key)
        broken = False
        while True:
            descriptor = _open(path, output)
            try:
                fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = Holder.from_json(_contents(descriptor))
                os.close(descriptor)
                if holder is not None and holder.gone and not broken:
                    broken = True  # an orphan of a dead holder keeps it: replace the side file
                    _unlink_quietly(path)
                    continue
                who = holder.describe() if holder is not None else "another vad process"
                raise OutputBusyError(
                    f"{output}: in use by {who}; wait for it to finish, or choose another output"
                ) from None
            except OSError as error:  # no flock on this file system: run unlocked, as before
                os.close(descriptor)
                if error.errno in (errno.ENOLCK, errno.EOPNOTSUPP, errno.EINVAL):
                    _held[key] = _Held(descriptor=os.open(os.devnull, os.O_RDONLY), count=1)
                    return OutputLock(output, key)
                raise OutputError(f"{output}: cannot lock {path} ({error.strerror})") from None
            if _same_file(descriptor, path):
                break
            os.close(descriptor)  # the side file was removed by its releasing holder: try again
        _record(descriptor, Holder.here(labeller))
        _held[key] = _Held(descriptor=descriptor, count=1)
        return OutputLock(output, key)


def holder_of(output: str | Path) -> Holder | None:
    """The holder recorded in ``output``'s side file, if any (it may be stale)."""
    try:
        return Holder.from_json(lock_path(output).read_text(encoding="utf-8"))
    except OSError:
        return None


def _open(path: Path, output: Path) -> int:
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0)
    try:
        return os.open(path, flags, 0o666)
    except OSError as error:
        raise OutputError(f"{output}: cannot create its lock file {path} ({error.strerror})") from None


def _contents(descriptor: int) -> str:
    try:
        return os.pread(descriptor, 4096, 0).decode("utf-8", "replace")
    except OSError:
        return ""


def _record(descriptor: int, holder: Holder) -> None:
    data = holder.to_json().encode("utf-8") + b"\n"
    try:
        os.ftruncate(descriptor, 0)
        os.pwrite(descriptor, data, 0)
    except OSError:  # the lock holds without its description (e.g. a full disk)
        pass


def _same_file(descriptor: int, path: Path) -> bool:
    try:
        mine, there = os.fstat(descriptor), os.stat(path)
    except OSError:
        return False
    return (mine.st_dev, mine.st_ino) == (there.st_dev, there.st_ino)


def _unlink_quietly(path: Path) -> None:
    with contextlib.suppress(OSError):
        os.unlink(path)
