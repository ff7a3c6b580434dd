"""Reading (with validation) and atomic writing of session files; ``-`` means stdin / stdout.

Every problem with a file becomes one SessionFileError line naming the file and the HDF5 path.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import mmap
import os
import sys
import tempfile
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vadcli import __version__
from vadcli.atomic import replace_with_bytes, write_stdout
from vadcli.console import printable
from vadcli.errors import InvalidInputError, OutputError, PreconditionError, SessionFileError
from vadcli.session import schema as S
from vadcli.session.model import Label, ModelRecord, Session, StoredTrajectory, task_key
from vadcli.types import VAD, SolveRecord, Task, Trajectory

STDIO = "-"
_STR = h5py.string_dtype("utf-8")


@dataclass(frozen=True)
class LoadedSession:
    session: Session
    path: str
    sha256: str

    def parent_record(self) -> dict[str, str]:
        return {"path": self.path, "sha256": self.sha256, "session_id": self.session.session_id}

    def require_model(self) -> ModelRecord:
        """The model this file holds; a PreconditionError naming the file when it holds none."""
        if self.session.model is None:
            raise PreconditionError(f"{self.path}: holds no model (make one with `vad train`)")
        return self.session.model


# ------------------------------------------------------------------------------------- reading
# A session file may come from anyone. Reading opens it from disk (read-only; standard input is spooled
# to a temporary file of at most ``schema.MAX_FILE_BYTES``), first walks every link without following it
# (only hard links, groups and datasets stored in the file itself: no soft or external links, external
# raw storage, virtual datasets, references, or types outside the schema's), then checks each dataset's
# shape, dtype and size against the robot spec in the file and the limits of ``schema`` before it reads
# it, so memory stays bounded for any input. Every problem is one SessionFileError line naming the file
# and the HDF5 path, with the file's own text shown escaped (``console.printable``).
_READ_ERRORS = (OSError, LookupError, ValueError, TypeError, RecursionError, RuntimeError, OverflowError)
"""What h5py and numpy raise on a damaged file (truncation, bit rot); each becomes one line."""
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_SPOOL_CHUNK = 2**20
_STRING_ROWS = 4_096
"""Variable-length strings are read this many rows at a time, their sizes checked as they come."""
_MESSAGE_LIMIT = 1_000


def read_session(path: str | Path) -> Session:
    return load_session(path).session


def read_sessions(paths: Sequence[str | Path]) -> list[LoadedSession]:
    if sum(1 for p in paths if str(p) == STDIO) > 1:
        raise InvalidInputError("standard input ('-') can be read only once")
    return [load_session(p) for p in paths]


def load_session(path: str | Path) -> LoadedSession:
    """The session in ``path`` (``-``: standard input), validated, with the SHA-256 of its bytes."""
    name = str(path)
    try:
        if name == STDIO:
            return _load_spooled(sys.stdin.buffer, "<stdin>")
        label = printable(name, _MESSAGE_LIMIT)
        file = Path(name)
        if not file.exists():
            raise SessionFileError(f"{label}: no such file")
        if file.is_dir():
            raise SessionFileError(f"{label}: is a directory, expected a session file")
        if not file.is_file():  # a pipe or device (e.g. <(...)): copied like standard input, capped
            try:
                with file.open("rb") as stream:
                    return _load_spooled(stream, label)
            except OSError as error:
                raise SessionFileError(f"{label}: cannot read ({error.strerror})") from None
        try:
            size = file.stat().st_size
            if size > S.MAX_FILE_BYTES:
                raise SessionFileError(
                    f"{label}: {size:,} bytes, more than the {S.MAX_FILE_BYTES:,} a session file may hold"
                )
            with file.open("rb") as stream:
                digest = _sha256(stream, label)
        except OSError as error:
            raise SessionFileError(f"{label}: cannot read ({error.strerror})") from None
        return LoadedSession(session=_open_and_read(file, label), path=label, sha256=digest)
    except SessionFileError as error:
        # The one exit: whatever the file held is shown escaped (no raw control characters) and short.
        raise SessionFileError(printable(str(error), _MESSAGE_LIMIT)) from None


def _sha256(stream: Any, label: str) -> str:
    """The SHA-256 of a regular file's bytes, read in chunks; it must start as HDF5 does."""
    digest = hashlib.sha256()
    first = stream.read(_SPOOL_CHUNK)
    if not first.startswith(_HDF5_SIGNATURE):
        raise SessionFileError(f"{label}: not a vad session file (not HDF5)")
    while first:
        digest.update(first)
        first = stream.read(_SPOOL_CHUNK)
    return digest.hexdigest()


def _load_spooled(stream: Any, label: str) -> LoadedSession:
    """Copy ``stream`` to a temporary file (at most ``MAX_FILE_BYTES``), read it, delete it."""
    digest = hashlib.sha256()
    size = 0
    handle, temp_name = tempfile.mkstemp(prefix="vad-input-", suffix=".h5")
    temp = Path(temp_name)
    try:
        with os.fdopen(handle, "wb") as out:
            while chunk := stream.read(_SPOOL_CHUNK):
                if size == 0 and not chunk.startswith(_HDF5_SIGNATURE[: len(chunk)]):
                    raise SessionFileError(f"{label}: not a vad session file (not HDF5)")
                size += len(chunk)
                if size > S.MAX_FILE_BYTES:
                    raise SessionFileError(
                        f"{label}: more than the {S.MAX_FILE_BYTES:,} bytes a session file may hold"
                    )
                digest.update(chunk)
                out.write(chunk)
        if size == 0:
            raise SessionFileError(f"{label}: no data on standard input (expected a session file)")
        if size < len(_HDF5_SIGNATURE):
            raise SessionFileError(f"{label}: not a vad session file (not HDF5)")
        return LoadedSession(session=_open_and_read(temp, label), path=label, sha256=digest.hexdigest())
    except OSError as error:
        raise SessionFileError(f"{label}: cannot read or spool ({error.strerror})") from None
    finally:
        temp.unlink(missing_ok=True)


def _check_global_heaps(file: Path, label: str) -> None:
    """Refuse a damaged HDF5 global heap (where variable-length strings live) that would make HDF5 loop
    forever: an object of size 0 inside a collection (HDF5 2.0 never advances past it), or a collection
    running past the end of the file. Collections are found by their signature, as HDF5 lays them out."""
    with file.open("rb") as stream, mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as data:
        size = len(data)
        at = data.find(b"GCOL")
        while at >= 0:
            if at + 16 <= size and data[at + 4] == 1 and data[at + 5 : at + 8] == bytes(3):
                length = int.from_bytes(data[at + 8 : at + 16], "little")
                if length >= 4096:  # H5HG_MINSIZE: anything smaller is not a collection
                    if at + length > size:
                        raise SessionFileError(
                            f"{label}: unreadable or truncated HDF5 file (global heap at byte {at} runs past "
                            "the end of the file)"
                        )
                    place, end = at + 16, at + length
                    while place + 16 <= end:
                        index = int.from_bytes(data[place : place + 2], "little")
                        object_size = int.from_bytes(data[place + 8 : place + 16], "little")
                        step = object_size if index == 0 else 16 + (object_size + 7) // 8 * 8
                        if step == 0:
                            raise SessionFileError(
                                f"{label}: unreadable or damaged HDF5 file (empty object in the global heap "
                                f"at byte {place})"
                            )
                        place += step
            at = data.find(b"GCOL", at + 4)


def _open_and_read(file: Path, label: str) -> Session:
    _check_global_heaps(file, label)
    try:
        with h5py.File(file, "r") as handle:
            reader = _Reader(label)
            reader.audit(handle)
            return reader.session(handle)
    except SessionFileError:
        raise
    except _READ_ERRORS as error:
        raise SessionFileError(f"{label}: unreadable or truncated HDF5 file ({_first_line(error)})") from None


def _first_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return text[0] if text else type(error).__name__


def _join(path: str, name: str) -> str:
    return f"{path.rstrip('/')}/{name}"


def _elements(shape: tuple[int, ...]) -> int:
    return math.prod(int(n) for n in shape)


def _numeric_kind(dtype: np.dtype) -> bool:
    return dtype.kind in "fiub" and dtype.itemsize <= 8 and h5py.check_string_dtype(dtype) is None


def _string_kind(dtype: np.dtype) -> bool:
    info = h5py.check_string_dtype(dtype)
    return info is not None and (info.length is None or info.length <= S.MAX_JSON_BYTES)


def audit_file(handle: h5py.File, label: str) -> None:
    """Refuse, before any data is read, a file that is not self-contained or not of the schema's types
    (links, external storage, virtual datasets, references, odd dtypes, huge chunks, deep nesting)."""
    _Reader(label).audit(handle)


class _Reader:
    """Reads one open file, checking each thing before it reads it; ``budget``: bytes it may still use."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.budget = S.MAX_DATA_BYTES

    def fail(self, path: str, text: str) -> SessionFileError:
        return SessionFileError(f"{self.label}:{path}: {text}")

    def charge(self, nbytes: int, path: str) -> None:
        self.budget -= nbytes
        if self.budget < 0:
            raise self.fail(
                path, f"the file's data exceed the {S.MAX_DATA_BYTES:,} bytes vad reads from one file"
            )

    # ----------------------------------------------------------------- structure, before any data
    def audit(self, handle: h5py.File) -> None:
        """Every member of the file, through its links (never followed): only hard links to groups and
        datasets stored in this file, of the schema's types, nested and numbered within the limits."""
        members = 0
        stack: list[tuple[h5py.Group, str, int]] = [(handle, "/", 0)]
        while stack:
            group, path, depth = stack.pop()
            if len(group) > S.MAX_MEMBERS - members:
                raise self.fail(path, f"more than the {S.MAX_MEMBERS:,} groups and datasets vad reads")
            for name in group:
                where = _join(path, name)
                link = group.get(name, getlink=True)
                if isinstance(link, h5py.SoftLink):
                    raise self.fail(
                        where, f"a soft link (to {link.path!r}); a session file holds its data itself"
                    )
                if isinstance(link, h5py.ExternalLink):
                    raise self.fail(
                        where,
                        f"an external link (to {link.filename!r}:{link.path!r}); a session file "
                        "holds its data itself",
                    )
                if not isinstance(link, h5py.HardLink):
                    raise self.fail(where, "a user-defined link; a session file holds its data itself")
                members += 1
                member = group.get(name)
                if isinstance(member, h5py.Group):
                    if depth + 1 > S.MAX_DEPTH:
                        raise self.fail(where, f"groups nested deeper than {S.MAX_DEPTH} (a hard-link loop?)")
                    stack.append((member, where, depth + 1))
                elif isinstance(member, h5py.Dataset):
                    self.audit_dataset(member, where)
                else:
                    raise self.fail(where, "a committed datatype, expected a group or a dataset")

    def audit_dataset(self, dataset: h5py.Dataset, where: str) -> None:
        if dataset.is_virtual:
            raise self.fail(where, "a virtual dataset (its data would come from other files); refused")
        if dataset.external:
            files = sorted({str(entry[0]) for entry in dataset.external})
            raise self.fail(where, f"external raw storage (in {', '.join(files)}); refused")
        dtype = dataset.dtype
        if not (_numeric_kind(dtype) or _string_kind(dtype)):
            raise self.fail(where, f"dtype {dtype} is not one of the schema's (numbers or UTF-8 strings)")
        if dataset.shape is None:
            raise self.fail(where, "an empty (null) dataspace, expected data")
        if dataset.chunks is not None and _elements(dataset.chunks) * dtype.itemsize > S.MAX_CHUNK_BYTES:
            raise self.fail(where, f"chunks {dataset.chunks} of more than {S.MAX_CHUNK_BYTES:,} bytes")

    def member(self, group: h5py.Group, name: str, path: str, kind: type, *, required: bool = True) -> Any:
        """``group[name]``, a ``kind`` (the audit has made sure it is a hard link)."""
        noun = "group" if kind is h5py.Group else "dataset"
        if group.get(name, getlink=True) is None:
            if not required:
                return None
            raise SessionFileError(f"{self.label}: missing {noun} {_join(path, name)}")
        member = group.get(name)
        if not isinstance(member, kind):
            raise self.fail(_join(path, name), f"expected a {noun}")
        return member

    # ------------------------------------------------------------------------- typed datasets
    def floats(self, group: h5py.Group, name: str, path: str, shape: tuple[int | None, ...]) -> np.ndarray:
        """A finite real dataset of ``shape`` (None: 1 to MAX_WAYPOINTS rows), checked before it is read."""
        where = _join(path, name)
        if group.get(name, getlink=True) is None:
            raise self.fail(path, f"missing dataset {name!r}")
        dataset = self.member(group, name, path, h5py.Dataset)
        found = dataset.shape
        fits = len(found) == len(shape) and all(
            (n == want) if want is not None else (1 <= n <= S.MAX_WAYPOINTS)
            for n, want in zip(found, shape, strict=True)
        )
        if not fits:
            expected = ", ".join(f"1..{S.MAX_WAYPOINTS:,}" if n is None else str(n) for n in shape)
            raise self.fail(where, f"shape {found}, expected ({expected}{',' if len(shape) == 1 else ''})")
        if dataset.dtype.kind != "f":
            raise self.fail(where, f"dtype {dataset.dtype}, expected float64")
        self.charge(_elements(found) * 8, where)
        array = np.asarray(dataset[()], dtype=np.float64)
        if not np.all(np.isfinite(array)):
            raise self.fail(where, "contains NaN or infinite values")
        return array

    def strings(self, group: h5py.Group, name: str, path: str, rows: int, limit: int) -> list[str]:
        """A (rows,) string column, each at most ``limit`` characters, read a slice at a time."""
        where = _join(path, name)
        dataset = self.member(group, name, path, h5py.Dataset)
        if dataset.shape != (rows,):
            raise self.fail(where, f"shape {dataset.shape}, expected ({rows},) (one per row)")
        if not _string_kind(dataset.dtype):
            raise self.fail(where, f"dtype {dataset.dtype}, expected UTF-8 strings")
        out: list[str] = []
        for start in range(0, rows, _STRING_ROWS):
            for offset, raw in enumerate(dataset[start : start + _STRING_ROWS]):
                out.append(self.text(raw, f"{where}[{start + offset}]", limit))
        return out

    def text(self, raw: Any, where: str, limit: int) -> str:
        if isinstance(raw, bytes):
            self.charge(len(raw), where)
            try:
                raw = raw.decode("utf-8")
            except UnicodeDecodeError:
                raise self.fail(where, "not UTF-8 text") from None
        if not isinstance(raw, str):
            raise self.fail(where, f"expected a string, got {type(raw).__name__}")
        if len(raw) > limit:
            raise self.fail(where, f"{len(raw):,} characters, more than the {limit:,} allowed")
        return raw

    def json_text(self, raw: Any, where: str, kind: type) -> Any:
        """JSON text holding a ``kind`` (dict or list); NaN, Infinity and huge numbers are refused."""
        text = self.text(raw, where, S.MAX_JSON_BYTES)
        try:
            value = json.loads(text, parse_constant=_refuse_constant)
        except json.JSONDecodeError as error:
            raise self.fail(where, f"not valid JSON ({error.msg} at character {error.pos})") from None
        except _NonFinite as error:
            raise self.fail(where, f"JSON holds {error}, expected finite numbers") from None
        except RecursionError:
            raise self.fail(where, "JSON nested too deeply") from None
        except ValueError as error:  # an integer of thousands of digits
            raise self.fail(where, f"invalid JSON number ({_first_line(error)})") from None
        if not isinstance(value, kind):
            expected = "an object" if kind is dict else "a list"
            raise self.fail(where, f"expected {expected}, got {_json_type(value)}")
        return value

    # -------------------------------------------------------------------------- attributes
    def attr(self, obj: h5py.HLObject, name: str, where: str, *, shape: tuple[int, ...] = ()) -> Any:
        if name not in obj.attrs:
            raise self.fail(where, f"missing attribute {name!r}")
        info = obj.attrs.get_id(name)
        found = info.shape
        if found is None or tuple(found) != shape:
            raise self.fail(f"{where}@{name}", f"shape {found}, expected {shape or 'one value'}")
        if not (_numeric_kind(info.dtype) or _string_kind(info.dtype)):
            raise self.fail(f"{where}@{name}", f"dtype {info.dtype} is not one of the schema's")
        return obj.attrs[name]

    def attr_str(self, obj: h5py.HLObject, name: str, where: str, default: str | None = None) -> str:
        if default is not None and name not in obj.attrs:
            return default
        value = self.attr(obj, name, where)
        if isinstance(value, np.ndarray):
            value = value.item()
        return self.text(value, f"{where}@{name}", S.MAX_STRING_CHARS)

    def attr_int(self, obj: h5py.HLObject, name: str, where: str, default: int | None = None) -> int:
        if default is not None and name not in obj.attrs:
            return default
        value = self.attr(obj, name, where)
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise self.fail(f"{where}@{name}", f"expected a whole number, got {_shown(value)}")
        return int(value)

    def attr_float(self, obj: h5py.HLObject, name: str, where: str, default: float) -> float:
        """A real number (NaN allowed: the solver record's "unknown")."""
        if name not in obj.attrs:
            return default
        value = self.attr(obj, name, where)
        if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, (int, float, np.integer, np.floating)
        ):
            raise self.fail(f"{where}@{name}", f"expected a number, got {_shown(value)}")
        return float(value)

    def attr_bool(self, obj: h5py.HLObject, name: str, where: str, default: bool) -> bool:
        if name not in obj.attrs:
            return default
        value = self.attr(obj, name, where)
        if not isinstance(value, (bool, np.bool_)):
            raise self.fail(f"{where}@{name}", f"expected true or false, got {_shown(value)}")
        return bool(value)

    def attr_json(self, obj: h5py.HLObject, name: str, where: str, kind: type, default: Any = None) -> Any:
        if default is not None and name not in obj.attrs:
            return default
        value = self.attr(obj, name, where)
        if isinstance(value, np.ndarray):
            value = value.item()
        return self.json_text(value, f"{where}@{name}", kind)

    # ------------------------------------------------------------------------------ the session
    def session(self, handle: h5py.File) -> Session:
        label = self.label
        if S.ATTR_FORMAT not in handle.attrs:
            raise SessionFileError(f"{label}: not a vad session file (no '{S.ATTR_FORMAT}' attribute at /)")
        found = self.attr_str(handle, S.ATTR_FORMAT, "/")
        if found != S.FORMAT_NAME:
            raise SessionFileError(f"{label}: not a vad session file (format {found[:40]!r})")
        if S.ATTR_FORMAT_VERSION not in handle.attrs:
            raise SessionFileError(f"{label}: missing or invalid '{S.ATTR_FORMAT_VERSION}' at /")
        version = self.attr_int(handle, S.ATTR_FORMAT_VERSION, "/")
        if version > S.FORMAT_VERSION:
            raise SessionFileError(
                f"{label}: format version {version} is newer than this vad reads ({S.FORMAT_VERSION}); "
                "upgrade vad"
            )
        if version < 1:
            raise SessionFileError(f"{label}: format version {version} is not supported")
        robot = self.attr_str(handle, S.ATTR_ROBOT, "/")
        spec = self.robot_spec(handle)
        for group_name in (S.TASKS, S.TRAJECTORIES, S.PROVENANCE):
            self.member(handle, group_name, "/", h5py.Group)
        tasks = self.tasks(handle[S.TASKS], robot)
        trajectories = self.trajectories(handle[S.TRAJECTORIES], tasks, spec)
        labels = self.labels(handle, {t.uid for t in trajectories})
        model = (
            self.model(handle[S.MODEL])
            if self.member(handle, S.MODEL, "/", h5py.Group, required=False)
            else None
        )
        evaluation = None
        group = self.member(handle, S.EVALUATION, "/", h5py.Group, required=False)
        if group is not None:
            where = f"/{S.EVALUATION}/results"
            raw = group.get("results", getlink=True) and group.get("results")
            if not isinstance(raw, h5py.Dataset):
                raise self.fail(where, "missing dataset")
            if raw.shape != () or not _string_kind(raw.dtype):
                raise self.fail(where, f"shape {raw.shape} dtype {raw.dtype}, expected one UTF-8 string")
            evaluation = self.json_text(raw[()], where, dict)
        return Session(
            robot=robot,
            robot_spec=spec,
            tasks=tasks,
            trajectories=tuple(trajectories),
            labels=tuple(labels),
            model=model,
            evaluation=evaluation,
            history=tuple(self.history(handle[S.PROVENANCE])),
            session_id=self.attr_str(handle, S.ATTR_SESSION_ID, "/", ""),
            created_at=self.attr_str(handle, S.ATTR_CREATED_AT, "/", ""),
        )

    def robot_spec(self, handle: h5py.File) -> dict[str, Any]:
        where = f"/@{S.ATTR_ROBOT_SPEC}"
        spec = self.attr_json(handle, S.ATTR_ROBOT_SPEC, "/", dict)
        for name in ("state_names", "control_names", "feature_names"):
            names = spec.get(name)
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                raise self.fail(where, f"{name}: expected a list of strings, got {_json_type(names)}")
            if len(names) > S.MAX_DIMENSION:
                raise self.fail(
                    where, f"{name}: {len(names):,} names, more than the {S.MAX_DIMENSION:,} allowed"
                )
        _check_fields(spec, _SPEC_FIELDS, lambda text: self.fail(where, text))
        return spec

    def tasks(self, group: h5py.Group, robot: str) -> dict[str, Task]:
        if len(group) > S.MAX_TASKS:
            raise self.fail(f"/{S.TASKS}", f"{len(group):,} tasks, more than the {S.MAX_TASKS:,} allowed")
        tasks: dict[str, Task] = {}
        for key in group:
            path = f"/{S.TASKS}/{key}"
            task = self.member(group, key, f"/{S.TASKS}", h5py.Group)
            params = self.attr_json(task, "params", path, dict)
            seed = self.attr_int(task, "seed", path, -1)
            tasks[key] = Task(robot=robot, params=params, seed=None if seed < 0 else seed)
        return tasks

    def trajectories(
        self, group: h5py.Group, tasks: dict[str, Task], spec: dict[str, Any]
    ) -> list[StoredTrajectory]:
        root = f"/{S.TRAJECTORIES}"
        if len(group) > S.MAX_TRAJECTORIES:
            raise self.fail(
                root, f"{len(group):,} trajectories, more than the {S.MAX_TRAJECTORIES:,} allowed"
            )
        n_states, n_controls = len(spec["state_names"]), len(spec["control_names"])
        n_features = len(spec["feature_names"])
        items: list[StoredTrajectory] = []
        seen: dict[str, str] = {}
        for key in sorted(group):
            path = f"{root}/{key}"
            where = f"{self.label}:{path}"
            traj = self.member(group, key, root, h5py.Group)
            states = self.floats(traj, S.STATES, path, (None, n_states))
            steps = states.shape[0] - 1
            if steps < 1:
                raise self.fail(f"{path}/{S.STATES}", f"shape {states.shape}, expected at least 2 states")
            controls = self.floats(traj, S.CONTROLS, path, (steps, n_controls))
            dts = self.floats(traj, S.DTS, path, (steps,))
            features = self.floats(traj, S.FEATURES, path, (steps, n_features))
            task_name = self.attr_str(traj, S.TRAJ_TASK, path)
            if task_name not in tasks:
                raise self.fail(path, f"refers to missing task {task_name!r}")
            target = None
            if S.TRAJ_TARGET in traj.attrs:
                values = self.attr(traj, S.TRAJ_TARGET, path, shape=(3,))
                if np.asarray(values).dtype.kind not in "fiu":
                    raise self.fail(
                        f"{path}@{S.TRAJ_TARGET}", f"dtype {np.asarray(values).dtype}, expected numbers"
                    )
                try:
                    target = VAD.from_array(np.asarray(values, dtype=np.float64))
                except InvalidInputError as error:
                    raise SessionFileError(f"{where}: {S.TRAJ_TARGET}: {error}") from None
            solve = None
            if S.TRAJ_SOLVER_STATUS in traj.attrs:
                solve = SolveRecord(
                    status=self.attr_str(traj, S.TRAJ_SOLVER_STATUS, path),
                    iterations=self.attr_int(traj, S.TRAJ_SOLVER_ITERATIONS, path, 0),
                    constraint_violation=self.attr_float(traj, S.TRAJ_CONSTRAINT_VIOLATION, path, np.nan),
                    wall_time_s=self.attr_float(traj, S.TRAJ_WALL_TIME, path, np.nan),
                    success=self.attr_bool(traj, S.TRAJ_SUCCESS, path, False),
                    objective=self.attr_float(traj, S.TRAJ_OBJECTIVE, path, np.nan),
                    style_cost=self.attr_float(traj, S.TRAJ_STYLE_COST, path, np.nan),
                )
            meta = self.attr_json(traj, S.TRAJ_META, path, dict, default={})
            origin = self.attr_str(traj, S.TRAJ_ORIGIN, path, "query")
            if origin not in S.ORIGINS:
                raise self.fail(
                    f"{path}@{S.TRAJ_ORIGIN}", f"{origin!r}, expected one of {', '.join(S.ORIGINS)}"
                )
            uid = self.attr_str(traj, S.TRAJ_UID, path)
            if not uid:
                raise self.fail(f"{path}@{S.TRAJ_UID}", "empty, expected the trajectory's content hash")
            if uid in seen:
                raise self.fail(
                    path, f"uid {uid!r} is also the uid of {seen[uid]} (one trajectory stored twice)"
                )
            seen[uid] = path
            try:
                trajectory = Trajectory(
                    task=tasks[task_name], states=states, controls=controls, dts=dts, target=target,
                    solve=solve, meta=meta,
                )  # fmt: skip
                item = StoredTrajectory(
                    trajectory=trajectory,
                    features=features,
                    origin=origin,
                    round=self.attr_int(traj, S.TRAJ_ROUND, path, -1),
                    seed=self.attr_int(traj, S.TRAJ_SEED, path, -1),
                    method=self.attr_str(traj, S.TRAJ_METHOD, path, ""),
                    model_hash=self.attr_str(traj, S.TRAJ_MODEL_HASH, path, ""),
                    target_name=self.attr_str(traj, S.TRAJ_TARGET_NAME, path, ""),
                    uid=uid,
                )
            except InvalidInputError as error:
                raise SessionFileError(f"{where}: {error}") from None
            items.append(item)
        return items

    def labels(self, handle: h5py.File, uids: set[str]) -> list[Label]:
        path = f"/{S.LABELS}"
        group = self.member(handle, S.LABELS, "/", h5py.Group, required=False)
        if group is None or self.member(group, S.LABEL_VAD, path, h5py.Dataset, required=False) is None:
            return []
        shape = group[S.LABEL_VAD].shape
        if shape is not None and len(shape) >= 1 and shape[0] == 0:
            return []
        if shape is None or len(shape) != 2 or shape[1] != 3 or shape[0] > S.MAX_LABELS:
            raise self.fail(
                f"{path}/{S.LABEL_VAD}", f"shape {shape}, expected (N, 3) with N <= {S.MAX_LABELS:,}"
            )
        n = shape[0]
        vad = self.floats_any(group, S.LABEL_VAD, path)
        columns = {
            name: (
                self.strings(group, name, path, n, S.MAX_STRING_CHARS)
                if self.member(group, name, path, h5py.Dataset, required=False) is not None
                else [""] * n
            )
            for name in (
                S.LABEL_TRAJECTORY, S.LABEL_SOURCE, S.LABEL_LABELLER, S.LABEL_TIME, S.LABEL_TEXT,
                S.LABEL_BACKEND,
            )
        }  # fmt: skip
        labels = []
        for i in range(n):
            where = f"{self.label}:{path}/{S.LABEL_VAD}[{i}]"
            try:
                value = VAD.from_array(vad[i])
            except InvalidInputError as error:
                raise SessionFileError(f"{where}: {error}") from None
            uid = columns[S.LABEL_TRAJECTORY][i]
            if uid not in uids:
                raise self.fail(f"{path}/{S.LABEL_TRAJECTORY}[{i}]", f"no trajectory with uid {uid!r}")
            try:
                labels.append(
                    Label(
                        trajectory=uid,
                        vad=value,
                        source=columns[S.LABEL_SOURCE][i],
                        labeller=columns[S.LABEL_LABELLER][i],
                        time=columns[S.LABEL_TIME][i],
                        text=columns[S.LABEL_TEXT][i],
                        text_backend=columns[S.LABEL_BACKEND][i],
                    )
                )
            except InvalidInputError as error:
                raise SessionFileError(f"{self.label}:{path}[{i}]: {error}") from None
        return labels

    def floats_any(self, group: h5py.Group, name: str, path: str) -> np.ndarray:
        """A real dataset whose shape the caller has checked; NaN is left for the caller to name."""
        where = _join(path, name)
        dataset = group[name]
        if dataset.dtype.kind != "f":
            raise self.fail(where, f"dtype {dataset.dtype}, expected float64")
        self.charge(_elements(dataset.shape) * 8, where)
        return np.asarray(dataset[()], dtype=np.float64)

    def model(self, group: h5py.Group) -> ModelRecord:
        path = f"/{S.MODEL}"
        where = f"{self.label}:{path}"
        networks_group = self.member(group, S.MODEL_NETWORKS, path, h5py.Group)
        if len(networks_group) > S.MAX_NETWORKS:
            raise self.fail(f"{path}/{S.MODEL_NETWORKS}", f"more than the {S.MAX_NETWORKS} networks allowed")
        networks: dict[str, dict[str, np.ndarray]] = {}
        for name in networks_group:
            net_path = f"{path}/{S.MODEL_NETWORKS}/{name}"
            net = self.member(networks_group, name, f"{path}/{S.MODEL_NETWORKS}", h5py.Group)
            networks[name] = {}
            for parameter in net:
                dataset = self.member(net, parameter, net_path, h5py.Dataset)
                shape = dataset.shape
                if len(shape) > 2 or _elements(shape) > S.MAX_NETWORK_VALUES:
                    raise self.fail(
                        _join(net_path, parameter),
                        f"shape {shape}, expected a vector or matrix of at most "
                        f"{S.MAX_NETWORK_VALUES:,} values",
                    )
                array = self.floats_any(net, parameter, net_path)
                if not np.all(np.isfinite(array)):
                    raise self.fail(_join(net_path, parameter), "NaN or infinite values")
                networks[name][parameter] = array
        architecture = self.attr_json(group, S.MODEL_ARCHITECTURE, path, dict)
        _check_fields(
            architecture, _ARCHITECTURE_FIELDS, lambda text: self.fail(f"{path}@{S.MODEL_ARCHITECTURE}", text)
        )
        for name in ("feature_dim", "waypoint_hidden", "trajectory_hidden"):
            if not 1 <= architecture.get(name, 0) <= S.MAX_DIMENSION:
                raise self.fail(
                    f"{path}@{S.MODEL_ARCHITECTURE}",
                    f"{name}: expected a whole number in 1..{S.MAX_DIMENSION}",
                )
        record = ModelRecord(
            method=self.attr_str(group, S.MODEL_METHOD, path),
            robot=self.attr_str(group, S.MODEL_ROBOT, path),
            architecture=architecture,
            networks=networks,
            training=self.attr_json(group, S.MODEL_TRAINING, path, dict, default={}),
        )
        stored = self.attr_str(group, S.MODEL_HASH, path, "")
        if stored and stored != record.sha256:
            raise SessionFileError(f"{where}: weights do not match their stored SHA-256 (file damaged?)")
        return record

    def history(self, provenance: h5py.Group) -> list[dict[str, Any]]:
        path = f"/{S.PROVENANCE}/{S.HISTORY}"
        dataset = self.member(provenance, S.HISTORY, f"/{S.PROVENANCE}", h5py.Dataset, required=False)
        if dataset is None:
            return []
        shape = dataset.shape
        if len(shape) != 1 or shape[0] > S.MAX_HISTORY:
            raise self.fail(path, f"shape {shape}, expected (K,) with K <= {S.MAX_HISTORY:,}")
        history = []
        for i, text in enumerate(
            self.strings(provenance, S.HISTORY, f"/{S.PROVENANCE}", shape[0], S.MAX_JSON_BYTES)
        ):
            entry = self.json_text(text, f"{path}[{i}]", dict)
            _check_fields(entry, _HISTORY_FIELDS, lambda problem, i=i: self.fail(f"{path}[{i}]", problem))
            for j, parent in enumerate(entry.get("parents", [])):
                _check_fields(
                    parent,
                    _PARENT_FIELDS,
                    lambda problem, i=i, j=j: self.fail(f"{path}[{i}]", f"parents[{j}]: {problem}"),
                )
            history.append(entry)
        return history


class _NonFinite(ValueError):
    pass


def _refuse_constant(name: str) -> Any:
    raise _NonFinite(name)


def _json_type(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"the boolean {str(value).lower()}"
    names = {dict: "an object", list: "a list", str: "a string", int: "a whole number", float: "a number"}
    text = names.get(type(value), type(value).__name__)
    return text if isinstance(value, (dict, list)) else f"{text} {_shown(value)}"


def _shown(value: Any) -> str:
    text = repr(value.item() if isinstance(value, np.generic) else value)
    return text if len(text) <= 40 else text[:37] + "..."


# The expected JSON type of the fields of a JSON object: "object", "list", "list of str", "list of
# number", "str", "int", "number", "int or null". A field that is absent is fine (files of older minor
# versions); one of the wrong type is one line naming it. Unknown fields are kept (newer minor versions).
_SPEC_FIELDS = {
    "name": "str", "backend": "str", "dt_bounds_s": "list of number", "nominal_dt_s": "number",
    "network_hidden": "list of int",
}  # fmt: skip
_ARCHITECTURE_FIELDS = {
    "feature_dim": "int",
    "waypoint_hidden": "int",
    "trajectory_hidden": "int",
    "kind": "str",
}
_HISTORY_FIELDS = {
    "command": "str", "argv": "list of str", "options": "object", "seed": "int or null",
    "tool_version": "str", "time": "str", "parents": "list of object",
}  # fmt: skip
_PARENT_FIELDS = {"path": "str", "sha256": "str", "session_id": "str"}


def _fits(value: Any, kind: str) -> bool:
    if kind.endswith(" or null"):
        return value is None or _fits(value, kind.removesuffix(" or null"))
    if kind.startswith("list of "):
        return isinstance(value, list) and all(_fits(v, kind.removeprefix("list of ")) for v in value)
    if kind == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    return isinstance(value, {"str": str, "object": dict, "list": list}[kind])


def _check_fields(data: Any, fields: dict[str, str], fail: Any) -> None:
    if not isinstance(data, dict):
        raise fail(f"expected an object, got {_json_type(data)}")
    for name, kind in fields.items():
        if name in data and not _fits(data[name], kind):
            raise fail(f"{name}: expected {kind.replace('str', 'string')}, got {_json_type(data[name])}")


# ------------------------------------------------------------------------------------- writing
def write_session(session: Session, path: str | Path, *, inputs: Sequence[str | Path] = ()) -> None:
    """Write ``session`` to ``path`` atomically (temp file + rename), or to stdout for ``-``.

    Refuses to write over any of ``inputs`` and over anything but a regular file. A full disk, a
    file-size limit, a short write to stdout or an unwritable folder is one OutputError line, and the
    target keeps whatever it held before.
    """
    name = str(path)
    if name == STDIO:
        write_stdout(_file_image(session))
        return
    target = Path(name)
    for source in inputs:
        if str(source) == STDIO:
            continue
        if _same_file(Path(source), target):
            raise OutputError(f"{name}: refusing to overwrite an input file; choose another output path")
    replace_with_bytes(target, _file_image(session))


def _file_image(session: Session) -> bytes:
    """The HDF5 file's bytes, built in memory: HDF5 never writes to disk itself, so a full disk is a
    plain OSError of ``replace_with_bytes`` (HDF5 failing inside its own writes crashed the process)."""
    buffer = io.BytesIO()
    with h5py.File(buffer, "w", track_order=True) as handle:
        _write(handle, session)
    return buffer.getvalue()


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def _write(handle: h5py.File, session: Session) -> None:
    _write_header(handle, session)
    tasks = handle.create_group(S.TASKS)
    keys: dict[str, str] = {}
    for key, task in session.tasks.items():
        _write_task(tasks, key, task)
        keys[task.to_json()] = key
    trajectories = handle.create_group(S.TRAJECTORIES)
    for index, item in enumerate(session.trajectories):
        task_name = keys.get(item.trajectory.task.to_json())
        if task_name is None:
            task_name = task_key(item.trajectory.task)
            _write_task(tasks, task_name, item.trajectory.task, require=True)
            keys[item.trajectory.task.to_json()] = task_name
        _write_trajectory(trajectories, index, item, task_name)
    _write_rest(handle, session)


def _write_header(handle: h5py.File, session: Session) -> None:
    handle.attrs[S.ATTR_FORMAT] = S.FORMAT_NAME
    handle.attrs[S.ATTR_FORMAT_VERSION] = S.FORMAT_VERSION
    handle.attrs[S.ATTR_FORMAT_MINOR] = S.FORMAT_MINOR
    handle.attrs[S.ATTR_TOOL_VERSION] = __version__
    handle.attrs[S.ATTR_CREATED_AT] = session.created_at
    handle.attrs[S.ATTR_SESSION_ID] = session.session_id
    handle.attrs[S.ATTR_ROBOT] = session.robot
    handle.attrs[S.ATTR_ROBOT_SPEC] = json.dumps(dict(session.robot_spec))


def _write_task(tasks: h5py.Group, key: str, task: Task, *, require: bool = False) -> None:
    group = tasks.require_group(key) if require else tasks.create_group(key)
    group.attrs["params"] = json.dumps(dict(task.params), sort_keys=True)
    group.attrs["seed"] = -1 if task.seed is None else int(task.seed)


def _write_trajectory(trajectories: h5py.Group, index: int, item: StoredTrajectory, task_name: str) -> None:
    traj = item.trajectory
    group = trajectories.create_group(S.key(S.TRAJECTORY_PREFIX, index))
    group.create_dataset(S.STATES, data=traj.states)
    group.create_dataset(S.CONTROLS, data=traj.controls)
    group.create_dataset(S.DTS, data=traj.dts)
    group.create_dataset(S.FEATURES, data=item.features)
    attrs = group.attrs
    attrs[S.TRAJ_UID] = item.uid
    attrs[S.TRAJ_TASK] = task_name
    attrs[S.TRAJ_ORIGIN] = item.origin
    attrs[S.TRAJ_ROUND] = item.round
    attrs[S.TRAJ_SEED] = item.seed
    attrs[S.TRAJ_METHOD] = item.method
    attrs[S.TRAJ_MODEL_HASH] = item.model_hash
    attrs[S.TRAJ_TARGET_NAME] = item.target_name
    if traj.target is not None:
        attrs[S.TRAJ_TARGET] = traj.target.as_array()
    if traj.solve is not None:
        solve = traj.solve
        attrs[S.TRAJ_SOLVER_STATUS] = solve.status
        attrs[S.TRAJ_SOLVER_ITERATIONS] = solve.iterations
        attrs[S.TRAJ_CONSTRAINT_VIOLATION] = solve.constraint_violation
        attrs[S.TRAJ_WALL_TIME] = solve.wall_time_s
        attrs[S.TRAJ_SUCCESS] = solve.success
        attrs[S.TRAJ_OBJECTIVE] = solve.objective
        attrs[S.TRAJ_STYLE_COST] = solve.style_cost
    attrs[S.TRAJ_META] = json.dumps(dict(traj.meta), default=float)


def _write_rest(handle: h5py.File, session: Session) -> None:
    """Everything after the trajectories: labels, model, evaluation, provenance."""
    labels = handle.create_group(S.LABELS)
    rows = list(session.labels)
    labels.create_dataset(S.LABEL_VAD, data=np.array([r.vad.as_array() for r in rows]).reshape(-1, 3))
    for name, values in (
        (S.LABEL_TRAJECTORY, [r.trajectory for r in rows]),
        (S.LABEL_SOURCE, [r.source for r in rows]),
        (S.LABEL_LABELLER, [r.labeller for r in rows]),
        (S.LABEL_TIME, [r.time for r in rows]),
        (S.LABEL_TEXT, [r.text for r in rows]),
        (S.LABEL_BACKEND, [r.text_backend for r in rows]),
    ):
        labels.create_dataset(name, data=np.array(values, dtype=object), dtype=_STR)
    if session.model is not None:
        model = session.model
        group = handle.create_group(S.MODEL)
        group.attrs[S.MODEL_METHOD] = model.method
        group.attrs[S.MODEL_ROBOT] = model.robot
        group.attrs[S.MODEL_ARCHITECTURE] = json.dumps(dict(model.architecture))
        group.attrs[S.MODEL_TRAINING] = json.dumps(dict(model.training), default=float)
        group.attrs[S.MODEL_HASH] = model.sha256
        networks = group.create_group(S.MODEL_NETWORKS)
        for name, parameters in model.networks.items():
            net = networks.create_group(name)
            for parameter, array in parameters.items():
                net.create_dataset(parameter, data=np.asarray(array, dtype=np.float64))
    if session.evaluation is not None:
        evaluation = handle.create_group(S.EVALUATION)
        evaluation.create_dataset(
            "results", data=json.dumps(dict(session.evaluation), default=float), dtype=_STR
        )
    provenance = handle.create_group(S.PROVENANCE)
    from vadcli.session.provenance import ENVIRONMENT_ATTR, environment_json

    provenance.attrs[ENVIRONMENT_ATTR] = environment_json()
    provenance.create_dataset(
        S.HISTORY, data=np.array([json.dumps(h) for h in session.history], dtype=object), dtype=_STR
    )


# ------------------------------------------------------------------------------ a growing session
class GrowingSessionWriter:
    """Writes successive versions of one session file that grows, as ``vad study`` rewrites a
    participant's file after every answer: each version is written as ``write_session`` writes it (the
    same groups, datasets and attributes, in the same order), atomically and fsynced, but what did not
    change since the last version is not built again.

    The writer keeps, in memory, an HDF5 image holding the header, the tasks and the trajectories
    written so far. A new version whose header is the same and whose tasks and trajectories start with
    those already in the image (the same objects) only adds the new ones to the image; the labels, the
    model, the evaluation and the provenance, which change every time, are then written into a copy of
    the image. Anything else (another header, a trajectory removed or changed) builds the image afresh.
    One writer belongs to one file; it is not thread-safe (the caller serialises a file's writes).
    """

    def __init__(self, prepared: PreparedTrajectories | None = None) -> None:
        """``prepared``: trajectory groups built ahead, copied in instead of built when one is added."""
        self.prepared = prepared
        self._image: bytes | None = None
        self._header: tuple[Any, ...] = ()
        self._tasks: list[tuple[str, Task]] = []
        self._trajectories: list[StoredTrajectory] = []
        self._task_names: list[str] = []
        self.rebuilt = 0
        """How many times the image was built afresh (for tests and benchmarks)."""
        self.copied = 0
        """How many trajectories were copied in from ``prepared`` (for tests and benchmarks)."""

    def write(self, session: Session, path: str | Path) -> None:
        """Replace ``path`` by ``session`` (as ``write_session`` does, for a file path)."""
        replace_with_bytes(Path(path), self.image(session))

    def image(self, session: Session) -> bytes:
        """The file's bytes for ``session``."""
        keys: dict[str, str] = {}
        for key, task in session.tasks.items():
            keys[task.to_json()] = key
        names = [keys.get(item.trajectory.task.to_json()) for item in session.trajectories]
        if any(name is None for name in names):
            self._image = None  # a trajectory whose task is not among the session's: the plain path
            return _file_image(session)
        task_names = [name for name in names if name is not None]
        if not self._extends(session, task_names):
            self._start(session)
        assert self._image is not None
        with _open_image(self._image) as handle:
            tasks, trajectories = handle[S.TASKS], handle[S.TRAJECTORIES]
            fresh_tasks = list(session.tasks.items())[len(self._tasks) :]
            start = len(self._trajectories)
            sources: dict[int, h5py.File] = {}
            try:
                for index in range(start, len(session.trajectories)):
                    item = session.trajectories[index]
                    found = None if self.prepared is None else self.prepared.get(item, task_names[index])
                    if found is not None:
                        sources[index] = _open_image(found, writable=False)
                by_task = {
                    task_names[index]: source[S.TASKS][task_names[index]]
                    for index, source in sources.items()
                    if session.tasks[task_names[index]] == session.trajectories[index].trajectory.task
                }
                for key, task in fresh_tasks:
                    if key in by_task:
                        handle.copy(by_task[key], tasks, name=key)
                    else:
                        _write_task(tasks, key, task)
                for index in range(start, len(session.trajectories)):
                    name = S.key(S.TRAJECTORY_PREFIX, index)
                    if index in sources:
                        handle.copy(sources[index][S.TRAJECTORIES][PREPARED], trajectories, name=name)
                        self.copied += 1
                    else:
                        _write_trajectory(trajectories, index, session.trajectories[index], task_names[index])
            finally:
                for source in sources.values():
                    source.close()
            if fresh_tasks or start < len(session.trajectories):
                handle.flush()
                self._image = handle.id.get_file_image()
                self._tasks.extend(fresh_tasks)
                self._trajectories.extend(session.trajectories[start:])
                self._task_names = task_names
            _write_rest(handle, session)
            handle.flush()
            return bytes(handle.id.get_file_image())

    def _extends(self, session: Session, task_names: list[str]) -> bool:
        if self._image is None or self._header != _header_of(session):
            return False
        tasks = list(session.tasks.items())
        if len(tasks) < len(self._tasks) or len(session.trajectories) < len(self._trajectories):
            return False
        if any(a[0] != b[0] or a[1] != b[1] for a, b in zip(tasks, self._tasks, strict=False)):
            return False
        if any(a is not b for a, b in zip(session.trajectories, self._trajectories, strict=False)):
            return False
        # A new task may change which key an earlier trajectory's task is written under.
        return task_names[: len(self._task_names)] == self._task_names

    def _start(self, session: Session) -> None:
        self.rebuilt += 1
        with _new_image(track_order=True) as handle:
            _write_header(handle, session)
            handle.create_group(S.TASKS)
            handle.create_group(S.TRAJECTORIES)
            handle.flush()
            self._image = handle.id.get_file_image()
        self._header = _header_of(session)
        self._tasks, self._trajectories, self._task_names = [], [], []


PREPARED = "prepared"
"""The name of the one trajectory group in a prepared image."""


class PreparedTrajectories:
    """Trajectory groups built ahead of the answers that add them to a ``GrowingSessionWriter``'s file
    (``vad study`` prepares a round's motions when the round is ready, off the answers' path): adding one
    is then one copy inside HDF5 instead of some twenty attribute and dataset writes. A prepared group is
    used only for the very object it was made from and under the task name it was made with. Shared by
    many writers; thread-safe."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._images: dict[str, tuple[StoredTrajectory, str, bytes]] = {}

    def prepare(self, items: Sequence[StoredTrajectory]) -> int:
        """Build the groups of ``items`` not prepared yet (their task named as ``Session`` names it);
        returns how many were built."""
        built = 0
        for item in items:
            with self._lock:
                known = self._images.get(item.uid)
            if known is not None and known[0] is item:
                continue
            name = task_key(item.trajectory.task)
            with _new_image(track_order=False) as handle:
                _write_task(handle.create_group(S.TASKS), name, item.trajectory.task)
                _write_trajectory(handle.create_group(S.TRAJECTORIES), 0, item, name)
                handle[S.TRAJECTORIES].move(S.key(S.TRAJECTORY_PREFIX, 0), PREPARED)
                handle.flush()
                image = bytes(handle.id.get_file_image())
            with self._lock:
                self._images[item.uid] = (item, name, image)
            built += 1
        return built

    def get(self, item: StoredTrajectory, task_name: str) -> bytes | None:
        with self._lock:
            known = self._images.get(item.uid)
        if known is None or known[0] is not item or known[1] != task_name:
            return None
        return known[2]

    def __len__(self) -> int:
        with self._lock:
            return len(self._images)


def _header_of(session: Session) -> tuple[Any, ...]:
    return (session.created_at, session.session_id, session.robot, json.dumps(dict(session.robot_spec)))


_IMAGE_BLOCK = 1 << 20
_image_names = iter(range(1 << 62))


def _new_image(*, track_order: bool) -> h5py.File:
    """An empty HDF5 file in memory only (the core driver without a backing file)."""
    name = f"vad-image-{os.getpid()}-{next(_image_names)}"
    return h5py.File(name, "w", driver="core", backing_store=False, track_order=track_order)


def _open_image(image: bytes, *, writable: bool = True) -> h5py.File:
    """An in-memory HDF5 file starting as ``image`` (which is left as it was)."""
    access = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    access.set_fapl_core(_IMAGE_BLOCK, False)
    access.set_file_image(image)
    name = f"vad-image-{os.getpid()}-{next(_image_names)}".encode()
    mode = h5py.h5f.ACC_RDWR if writable else h5py.h5f.ACC_RDONLY
    return h5py.File(h5py.h5f.open(name, mode, access))
