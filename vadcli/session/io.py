"""Reading (with validation) and atomic writing of session files; ``-`` means stdin / stdout.

Every problem with a file becomes one SessionFileError line naming the file and the HDF5 path.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from vadcli import __version__
from vadcli.atomic import replacing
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
def read_session(path: str | Path) -> Session:
    return load_session(path).session


def read_sessions(paths: Sequence[str | Path]) -> list[LoadedSession]:
    if sum(1 for p in paths if str(p) == STDIO) > 1:
        raise InvalidInputError("standard input ('-') can be read only once")
    return [load_session(p) for p in paths]


def load_session(path: str | Path) -> LoadedSession:
    name = str(path)
    if name == STDIO:
        data = sys.stdin.buffer.read()
        if not data:
            raise SessionFileError("<stdin>: no data on standard input (expected a session file)")
        label = "<stdin>"
    else:
        file = Path(name)
        if not file.exists():
            raise SessionFileError(f"{name}: no such file")
        if file.is_dir():
            raise SessionFileError(f"{name}: is a directory, expected a session file")
        try:
            data = file.read_bytes()
        except OSError as error:
            raise SessionFileError(f"{name}: cannot read ({error.strerror})") from None
        label = name
    digest = hashlib.sha256(data).hexdigest()
    if not data.startswith(b"\x89HDF\r\n\x1a\n"):
        raise SessionFileError(f"{label}: not a vad session file (not HDF5)")
    try:
        with h5py.File(io.BytesIO(data), "r") as handle:
            session = _read(handle, label)
    except SessionFileError:
        raise
    except (OSError, KeyError, ValueError, TypeError) as error:
        raise SessionFileError(f"{label}: unreadable or truncated HDF5 file ({_first_line(error)})") from None
    return LoadedSession(session=session, path=label, sha256=digest)


def _first_line(error: Exception) -> str:
    text = str(error).strip().splitlines()
    return text[0] if text else type(error).__name__


def _attr_str(obj: h5py.HLObject, name: str, where: str, default: str | None = None) -> str:
    if name not in obj.attrs:
        if default is not None:
            return default
        raise SessionFileError(f"{where}: missing attribute {name!r}")
    value = obj.attrs[name]
    if isinstance(value, bytes):
        return value.decode("utf-8")
    return str(value)


def _json_attr(obj: h5py.HLObject, name: str, where: str, default: Any = None) -> Any:
    if name not in obj.attrs:
        if default is not None:
            return default
        raise SessionFileError(f"{where}: missing attribute {name!r}")
    try:
        return json.loads(_attr_str(obj, name, where))
    except json.JSONDecodeError:
        raise SessionFileError(f"{where}: attribute {name!r} is not valid JSON") from None


def _array(group: h5py.Group, name: str, where: str, ndim: int, columns: int | None = None) -> np.ndarray:
    if name not in group:
        raise SessionFileError(f"{where}: missing dataset {name!r}")
    dataset = group[name]
    if not isinstance(dataset, h5py.Dataset):
        raise SessionFileError(f"{where}/{name}: expected a dataset")
    array = np.asarray(dataset[()], dtype=np.float64)
    if array.ndim != ndim or (columns is not None and array.shape[-1] != columns):
        expected = f"{ndim}-D" + (f" with {columns} columns" if columns is not None else "")
        raise SessionFileError(f"{where}/{name}: shape {array.shape}, expected {expected}")
    if not np.all(np.isfinite(array)):
        raise SessionFileError(f"{where}/{name}: contains NaN or infinite values")
    return array


def _strings(group: h5py.Group, name: str, where: str, length: int) -> list[str]:
    if name not in group:
        return [""] * length
    values = group[name][()]
    out = [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in np.atleast_1d(values)]
    if len(out) != length:
        raise SessionFileError(f"{where}/{name}: {len(out)} rows, expected {length}")
    return out


def _read(handle: h5py.File, label: str) -> Session:
    if S.ATTR_FORMAT not in handle.attrs:
        raise SessionFileError(f"{label}: not a vad session file (no '{S.ATTR_FORMAT}' attribute at /)")
    if _attr_str(handle, S.ATTR_FORMAT, label) != S.FORMAT_NAME:
        raise SessionFileError(f"{label}: not a vad session file (format {handle.attrs[S.ATTR_FORMAT]!r})")
    try:
        version = int(handle.attrs[S.ATTR_FORMAT_VERSION])
    except (KeyError, ValueError, TypeError):
        raise SessionFileError(f"{label}: missing or invalid '{S.ATTR_FORMAT_VERSION}' at /") from None
    if version > S.FORMAT_VERSION:
        raise SessionFileError(
            f"{label}: format version {version} is newer than this vad reads ({S.FORMAT_VERSION}); "
            "upgrade vad"
        )
    if version < 1:
        raise SessionFileError(f"{label}: format version {version} is not supported")
    robot = _attr_str(handle, S.ATTR_ROBOT, label + ":/")
    spec = _json_attr(handle, S.ATTR_ROBOT_SPEC, label + ":/")
    for group_name in (S.TASKS, S.TRAJECTORIES, S.PROVENANCE):
        if group_name not in handle:
            raise SessionFileError(f"{label}: missing group /{group_name}")
    n_states, n_controls = len(spec["state_names"]), len(spec["control_names"])
    n_features = len(spec["feature_names"])

    tasks: dict[str, Task] = {}
    for key, group in handle[S.TASKS].items():
        where = f"{label}:/{S.TASKS}/{key}"
        params = _json_attr(group, "params", where)
        seed = int(group.attrs.get("seed", -1))
        tasks[key] = Task(robot=robot, params=params, seed=None if seed < 0 else seed)

    trajectories: list[StoredTrajectory] = []
    for key in sorted(handle[S.TRAJECTORIES]):
        group = handle[S.TRAJECTORIES][key]
        where = f"{label}:/{S.TRAJECTORIES}/{key}"
        states = _array(group, S.STATES, where, 2, n_states)
        controls = _array(group, S.CONTROLS, where, 2, n_controls)
        dts = _array(group, S.DTS, where, 1)
        features = _array(group, S.FEATURES, where, 2, n_features)
        task_name = _attr_str(group, S.TRAJ_TASK, where)
        if task_name not in tasks:
            raise SessionFileError(f"{where}: refers to missing task {task_name!r}")
        target = None
        if S.TRAJ_TARGET in group.attrs:
            values = np.asarray(group.attrs[S.TRAJ_TARGET], dtype=np.float64)
            try:
                target = VAD.from_array(values)
            except InvalidInputError as error:
                raise SessionFileError(f"{where}: {S.TRAJ_TARGET}: {error}") from None
        solve = None
        if S.TRAJ_SOLVER_STATUS in group.attrs:
            solve = SolveRecord(
                status=_attr_str(group, S.TRAJ_SOLVER_STATUS, where),
                iterations=int(group.attrs.get(S.TRAJ_SOLVER_ITERATIONS, 0)),
                constraint_violation=float(group.attrs.get(S.TRAJ_CONSTRAINT_VIOLATION, np.nan)),
                wall_time_s=float(group.attrs.get(S.TRAJ_WALL_TIME, np.nan)),
                success=bool(group.attrs.get(S.TRAJ_SUCCESS, False)),
                objective=float(group.attrs.get(S.TRAJ_OBJECTIVE, np.nan)),
                style_cost=float(group.attrs.get(S.TRAJ_STYLE_COST, np.nan)),
            )
        meta = _json_attr(group, S.TRAJ_META, where, default={})
        try:
            trajectory = Trajectory(
                task=tasks[task_name],
                states=states,
                controls=controls,
                dts=dts,
                target=target,
                solve=solve,
                meta=meta,
            )
            item = StoredTrajectory(
                trajectory=trajectory,
                features=features,
                origin=_attr_str(group, S.TRAJ_ORIGIN, where, "query"),
                round=int(group.attrs.get(S.TRAJ_ROUND, -1)),
                seed=int(group.attrs.get(S.TRAJ_SEED, -1)),
                method=_attr_str(group, S.TRAJ_METHOD, where, ""),
                model_hash=_attr_str(group, S.TRAJ_MODEL_HASH, where, ""),
                target_name=_attr_str(group, S.TRAJ_TARGET_NAME, where, ""),
                uid=_attr_str(group, S.TRAJ_UID, where),
            )
        except InvalidInputError as error:
            raise SessionFileError(f"{where}: {error}") from None
        trajectories.append(item)

    labels = _read_labels(handle, label, {t.uid for t in trajectories})
    model = _read_model(handle, label) if S.MODEL in handle else None
    evaluation = None
    if S.EVALUATION in handle:
        where = f"{label}:/{S.EVALUATION}/results"
        raw = handle[S.EVALUATION].get("results")
        if not isinstance(raw, h5py.Dataset):
            raise SessionFileError(f"{where}: missing dataset")
        value = raw[()]
        try:
            evaluation = json.loads(value.decode("utf-8") if isinstance(value, bytes) else str(value))
        except json.JSONDecodeError:
            raise SessionFileError(f"{where}: not valid JSON") from None
    history_ds = handle[S.PROVENANCE].get(S.HISTORY)
    history: list[dict[str, Any]] = []
    if history_ds is not None:
        for i, line in enumerate(np.atleast_1d(history_ds[()])):
            text = line.decode("utf-8") if isinstance(line, bytes) else str(line)
            try:
                history.append(json.loads(text))
            except json.JSONDecodeError:
                raise SessionFileError(f"{label}:/{S.PROVENANCE}/{S.HISTORY}[{i}]: not valid JSON") from None
    return Session(
        robot=robot,
        robot_spec=spec,
        tasks=tasks,
        trajectories=tuple(trajectories),
        labels=tuple(labels),
        model=model,
        evaluation=evaluation,
        history=tuple(history),
        session_id=_attr_str(handle, S.ATTR_SESSION_ID, label, ""),
        created_at=_attr_str(handle, S.ATTR_CREATED_AT, label, ""),
    )


def _read_labels(handle: h5py.File, label: str, uids: set[str]) -> list[Label]:
    if S.LABELS not in handle:
        return []
    group = handle[S.LABELS]
    where = f"{label}:/{S.LABELS}"
    if S.LABEL_VAD not in group:
        return []
    vad = np.asarray(group[S.LABEL_VAD][()], dtype=np.float64)
    if vad.size == 0:
        return []
    if vad.ndim != 2 or vad.shape[1] != 3:
        raise SessionFileError(f"{where}/{S.LABEL_VAD}: shape {vad.shape}, expected (N, 3)")
    n = vad.shape[0]
    columns = {
        name: _strings(group, name, where, n)
        for name in (
            S.LABEL_TRAJECTORY,
            S.LABEL_SOURCE,
            S.LABEL_LABELLER,
            S.LABEL_TIME,
            S.LABEL_TEXT,
            S.LABEL_BACKEND,
        )
    }
    labels = []
    for i in range(n):
        try:
            value = VAD.from_array(vad[i])
        except InvalidInputError as error:
            raise SessionFileError(f"{where}/{S.LABEL_VAD}[{i}]: {error}") from None
        uid = columns[S.LABEL_TRAJECTORY][i]
        if uid not in uids:
            raise SessionFileError(f"{where}/{S.LABEL_TRAJECTORY}[{i}]: no trajectory with uid {uid!r}")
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
    return labels


def _read_model(handle: h5py.File, label: str) -> ModelRecord:
    group = handle[S.MODEL]
    where = f"{label}:/{S.MODEL}"
    networks: dict[str, dict[str, np.ndarray]] = {}
    if S.MODEL_NETWORKS not in group:
        raise SessionFileError(f"{where}: missing group {S.MODEL_NETWORKS!r}")
    for name, net in group[S.MODEL_NETWORKS].items():
        networks[name] = {}
        for parameter, dataset in net.items():
            array = np.asarray(dataset[()], dtype=np.float64)
            if not np.all(np.isfinite(array)):
                raise SessionFileError(
                    f"{where}/{S.MODEL_NETWORKS}/{name}/{parameter}: NaN or infinite values"
                )
            networks[name][parameter] = array
    record = ModelRecord(
        method=_attr_str(group, S.MODEL_METHOD, where),
        robot=_attr_str(group, S.MODEL_ROBOT, where),
        architecture=_json_attr(group, S.MODEL_ARCHITECTURE, where),
        networks=networks,
        training=_json_attr(group, S.MODEL_TRAINING, where, default={}),
    )
    stored = _attr_str(group, S.MODEL_HASH, where, "")
    if stored and stored != record.sha256:
        raise SessionFileError(f"{where}: weights do not match their stored SHA-256 (file damaged?)")
    return record


# ------------------------------------------------------------------------------------- writing
def write_session(session: Session, path: str | Path, *, inputs: Sequence[str | Path] = ()) -> None:
    """Write ``session`` to ``path`` atomically (temp file + rename), or to stdout for ``-``.

    Refuses to write over any of ``inputs``. A full disk or unwritable folder is one OutputError line,
    and the target keeps whatever it held before.
    """
    name = str(path)
    if name == STDIO:
        buffer = io.BytesIO()
        with h5py.File(buffer, "w", track_order=True) as handle:
            _write(handle, session)
        sys.stdout.buffer.write(buffer.getvalue())
        sys.stdout.buffer.flush()
        return
    target = Path(name)
    for source in inputs:
        if str(source) == STDIO:
            continue
        if _same_file(Path(source), target):
            raise OutputError(f"{name}: refusing to overwrite an input file; choose another output path")
    if target.is_dir():
        raise OutputError(f"{name}: is a directory")
    with replacing(target) as temp, h5py.File(temp, "w", track_order=True) as handle:
        _write(handle, session)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return a.resolve() == b.resolve()


def _write(handle: h5py.File, session: Session) -> None:
    handle.attrs[S.ATTR_FORMAT] = S.FORMAT_NAME
    handle.attrs[S.ATTR_FORMAT_VERSION] = S.FORMAT_VERSION
    handle.attrs[S.ATTR_FORMAT_MINOR] = S.FORMAT_MINOR
    handle.attrs[S.ATTR_TOOL_VERSION] = __version__
    handle.attrs[S.ATTR_CREATED_AT] = session.created_at
    handle.attrs[S.ATTR_SESSION_ID] = session.session_id
    handle.attrs[S.ATTR_ROBOT] = session.robot
    handle.attrs[S.ATTR_ROBOT_SPEC] = json.dumps(dict(session.robot_spec))
    tasks = handle.create_group(S.TASKS)
    keys: dict[str, str] = {}
    for key, task in session.tasks.items():
        group = tasks.create_group(key)
        group.attrs["params"] = json.dumps(dict(task.params), sort_keys=True)
        group.attrs["seed"] = -1 if task.seed is None else int(task.seed)
        keys[task.to_json()] = key
    trajectories = handle.create_group(S.TRAJECTORIES)
    for index, item in enumerate(session.trajectories):
        traj = item.trajectory
        group = trajectories.create_group(S.key(S.TRAJECTORY_PREFIX, index))
        group.create_dataset(S.STATES, data=traj.states)
        group.create_dataset(S.CONTROLS, data=traj.controls)
        group.create_dataset(S.DTS, data=traj.dts)
        group.create_dataset(S.FEATURES, data=item.features)
        task_name = keys.get(traj.task.to_json())
        if task_name is None:
            task_name = task_key(traj.task)
            group_task = tasks.require_group(task_name)
            group_task.attrs["params"] = json.dumps(dict(traj.task.params), sort_keys=True)
            group_task.attrs["seed"] = -1 if traj.task.seed is None else int(traj.task.seed)
            keys[traj.task.to_json()] = task_name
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
    provenance.create_dataset(
        S.HISTORY, data=np.array([json.dumps(h) for h in session.history], dtype=object), dtype=_STR
    )
