"""Replacing a file atomically and durably: how every file vad writes reaches the disk.

The content goes to a temporary file beside the target, which is fsynced, given the permissions of a
newly created file (umask respected), renamed over the target and the folder synced. A crash, a full
disk or Ctrl-C leaves the target as it was; the temporary file is always removed.
"""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from vadcli.errors import OutputError


@contextmanager
def replacing(path: str | Path, *, create_folder: bool = False) -> Iterator[Path]:
    """Yields the temporary path to write; on leaving the block it replaces ``path``.

    Without ``create_folder`` a missing folder is an error. Any OSError (the block's or the
    replacement's) becomes one OutputError line naming ``path``.
    """
    target = Path(path)
    folder = target.parent if str(target.parent) else Path(".")
    if create_folder:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise OutputError(f"{target}: cannot create its folder ({error.strerror or error})") from None
    elif not folder.exists():
        raise OutputError(f"{target}: folder {folder} does not exist")
    temp_name = ""
    try:
        descriptor, temp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
        os.close(descriptor)
        yield Path(temp_name)
        with open(temp_name, "rb+") as written:
            os.fsync(written.fileno())
        os.chmod(temp_name, 0o666 & ~_umask())
        os.replace(temp_name, target)
        _fsync_folder(folder)
    except OSError as error:
        reason = "disk full" if error.errno == errno.ENOSPC else (error.strerror or _first_line(error))
        raise OutputError(f"{target}: cannot write ({reason}); nothing was changed") from None
    finally:
        if temp_name and os.path.exists(temp_name):
            os.unlink(temp_name)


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
