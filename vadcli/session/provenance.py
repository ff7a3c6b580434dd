"""What wrote a session file: the software environment, stored beside the lineage at write time.

``environment()`` is a JSON object of the Python version, the versions of vad and the libraries whose
behaviour shapes a session (torch, casadi, numpy, h5py) and, when vad runs from a git checkout, the
commit. Versions come from the installed packages' metadata (``importlib.metadata``), never by
importing torch or casadi; the commit is read from ``.git`` directly (no ``git`` process), and a
missing or odd ``.git`` just leaves it ``None``. The writer stores it as the JSON attribute
``ENVIRONMENT_ATTR`` of ``/provenance``; ``read_environment`` reads it back (``None`` for files written
before it existed).
"""

from __future__ import annotations

import functools
import json
import platform
import re
from importlib import metadata
from pathlib import Path
from typing import Any

import h5py

from vadcli import __version__
from vadcli.session.schema import PROVENANCE

ENVIRONMENT_ATTR = "environment"
"""Attribute of ``/provenance``: JSON {python, platform, packages {name: version or null}, git_commit}."""

PACKAGES = ("torch", "casadi", "numpy", "h5py")
_SHA = re.compile(r"^[0-9a-f]{40}([0-9a-f]{24})?$")


def package_version(name: str) -> str | None:
    """The installed version of distribution ``name``, or None when it is not installed."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


@functools.cache
def environment() -> dict[str, Any]:
    """This process's environment (computed once: it cannot change while the process runs)."""
    packages = {"vad": __version__, **{name: package_version(name) for name in PACKAGES}}
    return {
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "platform": platform.platform(terse=True),
        "packages": packages,
        "git_commit": git_commit(Path(__file__).resolve().parents[2]),
    }


def git_commit(checkout: Path) -> str | None:
    """The commit checked out at ``checkout`` (HEAD, following one symbolic ref), else None."""
    try:
        git = checkout / ".git"
        if git.is_file():  # a worktree or submodule: "gitdir: PATH"
            pointer = git.read_text(encoding="utf-8").strip()
            if not pointer.startswith("gitdir:"):
                return None
            git = (checkout / pointer.removeprefix("gitdir:").strip()).resolve()
        if not git.is_dir():
            return None
        head = (git / "HEAD").read_text(encoding="utf-8").strip()
        if _SHA.match(head):
            return head
        if not head.startswith("ref:"):
            return None
        ref = head.removeprefix("ref:").strip()
        common = git
        if (git / "commondir").is_file():
            common = (git / (git / "commondir").read_text(encoding="utf-8").strip()).resolve()
        for folder in (git, common):
            loose = folder / ref
            if loose.is_file():
                value = loose.read_text(encoding="utf-8").strip()
                return value if _SHA.match(value) else None
        packed = common / "packed-refs"
        if packed.is_file():
            for line in packed.read_text(encoding="utf-8").splitlines():
                sha, _, name = line.partition(" ")
                if name.strip() == ref and _SHA.match(sha):
                    return sha
    except (OSError, UnicodeDecodeError):
        return None
    return None


def environment_json() -> str:
    """``environment()`` as the attribute's JSON text."""
    return json.dumps(environment(), sort_keys=True)


def read_environment(path: str | Path) -> dict[str, Any] | None:
    """The environment stored in session file ``path``; None when absent, unreadable or not an object."""
    try:
        with h5py.File(path, "r") as handle:
            group = handle.get(PROVENANCE)
            if not isinstance(group, h5py.Group) or ENVIRONMENT_ATTR not in group.attrs:
                return None
            raw = group.attrs[ENVIRONMENT_ATTR]
    except (OSError, KeyError, ValueError, TypeError):
        return None
    text = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else str(raw)
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        return None
    return value if isinstance(value, dict) else None
