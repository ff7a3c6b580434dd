"""The in-memory session: what a session file holds, as immutable values (numpy only).

Also the typed records of an experiment results file (``RunResult`` and its parts), with the small
checker that builds them from JSON (``record_from_dict``) and turns them back (``record_as_dict``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import types
import typing
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import Any, ClassVar, Self, TypeVar

import numpy as np

from vadcli import __version__
from vadcli.errors import InvalidInputError, SessionFileError
from vadcli.session import schema
from vadcli.types import VAD, FloatArray, Task, Trajectory

RecordT = TypeVar("RecordT")


def now_iso() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def trajectory_uid(trajectory: Trajectory) -> str:
    """A content hash (16 hex digits) that names a trajectory across files."""
    digest = hashlib.sha256()
    digest.update(trajectory.task.to_json().encode())
    for array in (trajectory.states, trajectory.controls, trajectory.dts):
        digest.update(np.ascontiguousarray(array, dtype=np.float64).tobytes())
    return digest.hexdigest()[:16]


@dataclass(frozen=True)
class StoredTrajectory:
    """A trajectory as kept in a session: the motion, its features and where it came from."""

    trajectory: Trajectory
    features: FloatArray
    """Shape (T, F): the style network's input."""
    origin: str = "query"
    round: int = -1
    seed: int = -1
    method: str = ""
    model_hash: str = ""
    target_name: str = ""
    uid: str = ""

    def __post_init__(self) -> None:
        if not self.uid:
            object.__setattr__(self, "uid", trajectory_uid(self.trajectory))
        features = np.asarray(self.features, dtype=np.float64)
        object.__setattr__(self, "features", features)
        if features.ndim != 2 or features.shape[0] != self.trajectory.steps:
            raise InvalidInputError(
                f"features must have one row per waypoint ({self.trajectory.steps}), got {features.shape}"
            )


@dataclass(frozen=True)
class Label:
    """One answer of a labeller for one trajectory."""

    trajectory: str
    """uid of the trajectory."""
    vad: VAD
    source: str = "simulated"
    labeller: str = "simulated-human"
    time: str = field(default_factory=now_iso)
    text: str = ""
    text_backend: str = ""

    def __post_init__(self) -> None:
        for name in ("trajectory", "source", "labeller", "time", "text", "text_backend"):
            value = getattr(self, name)
            if "\x00" in value:
                raise InvalidInputError(f"label {name} contains a NUL character")
            try:
                value.encode("utf-8")
            except UnicodeEncodeError:  # a lone surrogate: no UTF-8 file can hold it
                raise InvalidInputError(f"label {name} is not valid Unicode (a lone surrogate)") from None


@dataclass(frozen=True)
class ModelRecord:
    """A trained style model: one network (ours) or one per evaluation emotion (SEP, SEP-ALL)."""

    method: str
    """``"ours"``, ``"sep"`` or ``"sep-all"``."""
    robot: str
    architecture: Mapping[str, Any]
    networks: Mapping[str, Mapping[str, FloatArray]]
    """name -> parameter name -> array; name is "vad" for ours, an emotion for SEP."""
    training: Mapping[str, Any] = field(default_factory=dict)
    sha256: str = ""

    def __post_init__(self) -> None:
        if not self.sha256:
            object.__setattr__(self, "sha256", model_hash(self.networks))


def model_hash(networks: Mapping[str, Mapping[str, FloatArray]]) -> str:
    digest = hashlib.sha256()
    for name in sorted(networks):
        digest.update(name.encode())
        for parameter in sorted(networks[name]):
            array = np.ascontiguousarray(networks[name][parameter], dtype=np.float64)
            digest.update(parameter.encode())
            digest.update(str(array.shape).encode())
            digest.update(array.tobytes())
    return digest.hexdigest()


@dataclass(frozen=True)
class Session:
    """Everything one session file holds. Commands return new sessions; nothing is changed in place."""

    robot: str
    robot_spec: Mapping[str, Any]
    tasks: Mapping[str, Task] = field(default_factory=dict)
    trajectories: Sequence[StoredTrajectory] = ()
    labels: Sequence[Label] = ()
    model: ModelRecord | None = None
    evaluation: Mapping[str, Any] | None = None
    history: Sequence[Mapping[str, Any]] = ()
    session_id: str = field(default_factory=lambda: str(uuid.uuid4()))
    created_at: str = field(default_factory=now_iso)

    # ------------------------------------------------------------------------------ builders
    def renewed(self) -> Session:
        """The same contents under a new identity (a command's output is a new file)."""
        return replace(self, session_id=str(uuid.uuid4()), created_at=now_iso())

    def with_trajectories(self, items: Iterable[StoredTrajectory]) -> Session:
        items = list(items)
        tasks = dict(self.tasks)
        for item in items:
            tasks.setdefault(task_key(item.trajectory.task), item.trajectory.task)
        known = {t.uid for t in self.trajectories}
        fresh = [t for t in items if t.uid not in known]
        return replace(self, tasks=tasks, trajectories=(*self.trajectories, *fresh))

    def with_labels(self, labels: Iterable[Label]) -> Session:
        labels = list(labels)
        uids = {t.uid for t in self.trajectories}
        for label in labels:
            if label.trajectory not in uids:
                raise InvalidInputError(f"label for unknown trajectory {label.trajectory}")
        return replace(self, labels=(*self.labels, *labels))

    def with_model(self, model: ModelRecord) -> Session:
        return replace(self, model=model)

    def with_evaluation(self, evaluation: Mapping[str, Any]) -> Session:
        return replace(self, evaluation=evaluation)

    def with_history(
        self,
        command: str,
        *,
        argv: Sequence[str] = (),
        options: Mapping[str, Any] | None = None,
        seed: int | None = None,
        parents: Sequence[Mapping[str, Any]] = (),
    ) -> Session:
        entry = {
            "command": command,
            "argv": list(argv),
            "options": json.loads(json.dumps(options or {}, default=str)),
            "seed": seed,
            "tool_version": __version__,
            "time": now_iso(),
            "parents": [dict(p) for p in parents],
        }
        return replace(self, history=(*self.history, entry))

    # ------------------------------------------------------------------------------- queries
    def trajectory(self, uid: str) -> StoredTrajectory:
        for item in self.trajectories:
            if item.uid == uid:
                return item
        raise KeyError(uid)

    def labelled(self) -> list[tuple[StoredTrajectory, Label]]:
        """(trajectory, label) pairs, in label order."""
        by_uid = {t.uid: t for t in self.trajectories}
        return [(by_uid[label.trajectory], label) for label in self.labels if label.trajectory in by_uid]

    def unlabelled(self) -> list[StoredTrajectory]:
        done = {label.trajectory for label in self.labels}
        return [t for t in self.trajectories if t.uid not in done]

    @property
    def rounds(self) -> int:
        """Number of query rounds so far (1 + the largest round of any query)."""
        query_rounds = [t.round for t in self.trajectories if t.origin == "query"]
        return 1 + max(query_rounds) if query_rounds else 0


def task_key(task: Task) -> str:
    """A stable key for a task: its parameters' hash."""
    return "task_" + hashlib.sha256(task.to_json().encode()).hexdigest()[:12]


def merge_sessions(sessions: Sequence[Session]) -> Session:
    """One session holding every trajectory and label of the inputs (same robot), labels deduplicated."""
    if not sessions:
        raise InvalidInputError("no session files given")
    robot = sessions[0].robot
    for s in sessions[1:]:
        if s.robot != robot:
            raise InvalidInputError(f"cannot combine sessions of robots {robot!r} and {s.robot!r}")
    merged = Session(robot=robot, robot_spec=sessions[0].robot_spec)
    seen_labels: set[tuple[str, str, str, tuple[float, ...]]] = set()
    labels: list[Label] = []
    for s in sessions:
        merged = merged.with_trajectories(s.trajectories)
        for label in s.labels:
            signature = (label.trajectory, label.labeller, label.time, tuple(label.vad.as_array()))
            if signature not in seen_labels:
                seen_labels.add(signature)
                labels.append(label)
    return merged.with_labels(labels)


# ------------------------------------------------------------------------------- typed JSON records
# The experiment's results (and anything else kept as JSON) are frozen dataclasses whose fields are
# JSON types: bool, int, float, str, None, tuples (JSON lists), Mapping[str, ...] (JSON objects), Any
# (any JSON value) and other such records. ``record_from_dict`` checks every value against the field's
# annotation; ``record_as_dict`` gives the JSON-able dict back. A field whose default is None is an
# optional key: absent from the dict exactly when it is None. A float field keeps an int as it is, so
# that a dict survives the round trip unchanged (numbers are compared and printed as they were made).

_REPR_LIMIT = 40


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= _REPR_LIMIT else text[: _REPR_LIMIT - 3] + "..."


def _type_name(kind: Any) -> str:
    names = {bool: "true or false", int: "a whole number", float: "a number", str: "a string"}
    if kind in names:
        return names[kind]
    origin = typing.get_origin(kind)
    if origin is tuple:
        return "a list"
    if origin in (Mapping, dict) or dataclasses.is_dataclass(kind):
        return "an object"
    return "a JSON value"


def _problem(where: str, text: str) -> InvalidInputError:
    """``text`` about the value at ``where``, a field path like ``phases[1].evaluation`` ("": the top)."""
    return InvalidInputError(f"{where}: {text}" if where else text)


def _mismatch(kind: Any, value: Any, where: str, nullable: bool) -> InvalidInputError:
    expected = _type_name(kind) + (" or null" if nullable else "")
    return _problem(where, f"expected {expected}, got {type(value).__name__} {_shown(value)}")


def _json_value(value: Any, where: str) -> Any:
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, (list, tuple)):
        return [_json_value(v, f"{where}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                raise _problem(where, f"object key {_shown(k)} is not a string")
            out[k] = _json_value(v, f"{where}.{k}")
        return out
    raise _problem(where, f"{type(value).__name__} is not a JSON value")


def _load(value: Any, kind: Any, where: str, nullable: bool = False) -> Any:
    if kind is Any:
        return _json_value(value, where)
    origin = typing.get_origin(kind)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(kind)
        if value is None and type(None) in options:
            return None
        inner = [a for a in options if a is not type(None)]
        if len(inner) == 1:
            return _load(value, inner[0], where, nullable=True)
        raise TypeError(f"unsupported record field type {kind}")  # pragma: no cover - a coding error
    if kind is bool:
        if isinstance(value, bool):
            return value
        raise _mismatch(kind, value, where, nullable)
    if kind is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise _mismatch(kind, value, where, nullable)
    if kind is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return value
        raise _mismatch(kind, value, where, nullable)
    if kind is str:
        if isinstance(value, str):
            return value
        raise _mismatch(kind, value, where, nullable)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise _mismatch(kind, value, where, nullable)
        args = typing.get_args(kind)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_load(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise _problem(where, f"expected a list of {len(args)}, got {len(value)} items")
        return tuple(_load(v, a, f"{where}[{i}]") for i, (v, a) in enumerate(zip(value, args, strict=True)))
    if origin in (Mapping, dict):
        if not isinstance(value, Mapping):
            raise _mismatch(kind, value, where, nullable)
        key_type, value_type = typing.get_args(kind)
        out = {}
        for k, v in value.items():
            out[_load(k, key_type, f"{where} key")] = _load(v, value_type, f"{where}.{k}")
        return out
    if isinstance(kind, type) and dataclasses.is_dataclass(kind):
        return _record(kind, value, where, nullable)
    raise TypeError(f"unsupported record field type {kind}")  # pragma: no cover - a coding error


_FIELD_TYPES: dict[type, dict[str, Any]] = {}


def _field_types(cls: type) -> dict[str, Any]:
    if cls not in _FIELD_TYPES:
        _FIELD_TYPES[cls] = typing.get_type_hints(cls)
    return _FIELD_TYPES[cls]


def _record(cls: type[RecordT], data: Any, where: str, nullable: bool = False) -> RecordT:
    if not isinstance(data, Mapping):
        raise _mismatch(cls, data, where, nullable)
    known = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = [k for k in data if k not in known]
    if unknown:
        raise _problem(where, f"unknown field {_shown(unknown[0])}")
    hints = _field_types(cls)
    values = {}
    for name, spec in known.items():
        if name not in data:
            required = spec.default is dataclasses.MISSING and spec.default_factory is dataclasses.MISSING
            if required:
                raise _problem(where, f"missing field {name!r}")
            continue
        values[name] = _load(data[name], hints[name], f"{where}.{name}" if where else name)
    try:
        return cls(**values)
    except InvalidInputError as error:  # InvalidOptionError too: the record's own checks
        raise _problem(where, str(error)) from None


def record_from_dict(cls: type[RecordT], data: Any, where: str) -> RecordT:
    """``cls`` built from JSON data, every value checked against its field's type.

    A problem is one SessionFileError: ``where`` (the file and HDF5 path), the field and what was wrong.
    """
    try:
        return _record(cls, data, "")
    except InvalidInputError as error:
        raise SessionFileError(f"{where}: {error}") from None


def _dump(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return record_as_dict(value)
    if isinstance(value, (tuple, list)):
        return [_dump(v) for v in value]
    if isinstance(value, Mapping):
        return {k: _dump(v) for k, v in value.items()}
    return value


def record_as_dict(record: Any) -> dict[str, Any]:
    """A record as plain JSON data (lists and dicts); optional fields that are None are left out, unless
    the record keeps every field (``KEEP_NONE``, e.g. an evaluation's answers: every record the same keys)."""
    out = {}
    keep_none = bool(getattr(type(record), "KEEP_NONE", False))
    for spec in dataclasses.fields(record):
        value = getattr(record, spec.name)
        if value is None and spec.default is None and not keep_none:
            continue
        out[spec.name] = _dump(value)
    return out


class _JsonRecord:
    """``as_dict`` / ``from_dict`` for the records below."""

    def as_dict(self) -> dict[str, Any]:
        return record_as_dict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str = "record") -> Self:
        return record_from_dict(cls, data, where)


# ------------------------------------------------------------------------------ experiment results
@dataclass(frozen=True)
class AnswerRecord(_JsonRecord):
    """One evaluation trajectory: everything asked about it and every answer, for audit (the records of
    ``vadcli.evaluation`` and of experiment results)."""

    KEEP_NONE: ClassVar[bool] = True

    index: int
    uid: str
    emotion: str
    role: str
    """``likert``, ``choice`` or ``likert+choice``."""
    task_index: int
    task_seed: int
    success: bool
    """The trajectory meets the task's success constraint."""
    pair: tuple[str, str] | None = None
    rating: float | None = None
    quality: float | None = None
    offered: tuple[str, ...] = ()
    choices: tuple[str, ...] = ()
    top1: bool | None = None
    top2: bool | None = None
    perceived: tuple[float, float, float] | None = None
    """The simulated human's VAD label (simulated evaluator only)."""


@dataclass(frozen=True)
class MetricSummary(_JsonRecord):
    """Quality, Top-1 and Top-2 over some evaluation trajectories; None where nothing was asked."""

    quality: float | None
    top1: float | None
    top2: float | None
    quality_se: float | None
    top1_se: float | None
    top2_se: float | None
    likert_count: int
    choice_count: int
    success_rate: float | None = None
    """Overall only: the fraction of trajectories that reach the goal."""
    mean_perceived: tuple[float, float, float] | None = None
    """Per emotion, simulated evaluator only: the mean perceived VAD."""


@dataclass(frozen=True)
class EvaluatedModel(_JsonRecord):
    method: str
    sha256: str
    labels: int


@dataclass(frozen=True)
class EvaluationSummary(_JsonRecord):
    """One evaluation (``vadcli.evaluation.EvaluationResult.as_dict()``): settings, metrics, answers."""

    emotions: int
    emotion_names: tuple[str, ...]
    tasks_per_emotion: int
    seed: int
    evaluator: str
    options: Mapping[str, Any]
    """``EvaluationOptions`` as JSON."""
    model: EvaluatedModel
    chance: Mapping[str, float]
    overall: MetricSummary
    per_emotion: Mapping[str, MetricSummary]
    records: tuple[AnswerRecord, ...]


@dataclass(frozen=True)
class PhaseResult(_JsonRecord):
    """The evaluation before training (round 0) or after round ``round``."""

    round: int
    queries: int
    """Labels the model was trained on."""
    evaluation: EvaluationSummary


@dataclass(frozen=True)
class NetworkTraining(_JsonRecord):
    labels: int
    iterations: int
    final_loss: float | None = None
    data_loss: float | None = None
    seconds: float | None = None
    """The last three are absent for a network that had no labels (it stays untrained)."""


@dataclass(frozen=True)
class TrainingSummary(_JsonRecord):
    """One round's training: ``ModelRecord.training`` of the model it made, with the round and hash."""

    round: int
    sha256: str
    labels: int
    method: str
    networks: Mapping[str, NetworkTraining]
    trained_on_sha256: str
    trajectories: int
    options: Mapping[str, Any]
    """``TrainOptions`` as JSON."""


@dataclass(frozen=True)
class PlanTiming(_JsonRecord):
    """One phase's optimisation: its evaluation trajectories and (combined) next round's queries."""

    phase: int
    evaluation: int
    queries: int
    combined: bool
    seconds: float


@dataclass(frozen=True)
class RunTimings(_JsonRecord):
    """Seconds of one run by activity (``other_s``: the rest of ``total_s``)."""

    optimisation_s: float
    training_s: float
    labelling_s: float
    scoring_s: float
    total_s: float
    other_s: float
    plans: tuple[PlanTiming, ...] = ()


@dataclass(frozen=True)
class WorkerInfo(_JsonRecord):
    pid: int
    host: str


@dataclass(frozen=True)
class RunResult(_JsonRecord):
    """One (method, N, seed) run of ``vad experiment``: its curves, every evaluation and training, time.

    ``queries``, every curve and ``phases`` have one entry per phase (R = rounds + 1); ``per_emotion``
    is metric -> emotion -> curve for the metrics ``schema.EMOTION_METRICS`` and every emotion of
    ``emotion_names`` (N of them); ``metrics`` holds the curves of ``schema.CURVE_METRICS``. A curve's
    value is None where the metric is undefined.
    """

    key: str
    """``method/nN/sSEED`` (``schema.run_key``)."""
    method: str
    emotions: int
    seed: int
    settings: Mapping[str, Any]
    """The sweep's ``RunSettings.as_dict()`` (``vadcli.commands.experiment``)."""
    emotion_names: tuple[str, ...]
    queries: tuple[int, ...]
    chance: Mapping[str, float]
    metrics: Mapping[str, tuple[float | None, ...]]
    per_emotion: Mapping[str, Mapping[str, tuple[float | None, ...]]]
    phases: tuple[PhaseResult, ...]
    training: tuple[TrainingSummary, ...]
    timings: RunTimings
    worker: WorkerInfo
    tool_version: str

    def __post_init__(self) -> None:
        if self.key != schema.run_key(self.method, self.emotions, self.seed):
            raise InvalidInputError(
                f"key {self.key!r} does not name method {self.method!r}, N {self.emotions}, seed {self.seed}"
            )
        if len(self.emotion_names) != self.emotions:
            raise InvalidInputError(f"{len(self.emotion_names)} emotion names for N = {self.emotions}")
        phases = len(self.queries)
        if len(self.phases) != phases:
            raise InvalidInputError(f"{len(self.phases)} phases but {phases} entries in queries")
        if set(self.metrics) != set(schema.CURVE_METRICS):
            raise InvalidInputError(
                f"metrics holds {sorted(self.metrics)}, expected {list(schema.CURVE_METRICS)}"
            )
        if set(self.per_emotion) != set(schema.EMOTION_METRICS):
            raise InvalidInputError(
                f"per_emotion holds {sorted(self.per_emotion)}, expected {list(schema.EMOTION_METRICS)}"
            )
        for metric, by_emotion in self.per_emotion.items():
            if set(by_emotion) != set(self.emotion_names):
                raise InvalidInputError(f"per_emotion.{metric}: not one curve per emotion")
        curves = [(m, c) for m, c in self.metrics.items()]
        curves += [(f"{m}.{e}", c) for m, by in self.per_emotion.items() for e, c in by.items()]
        for name, curve in curves:
            if len(curve) != phases:
                raise InvalidInputError(f"curve {name} has {len(curve)} values, expected {phases}")
        for index, phase in enumerate(self.phases):
            if (phase.round, phase.queries) != (index, self.queries[index]):
                raise InvalidInputError(
                    f"phases[{index}] is round {phase.round} after {phase.queries} queries, "
                    f"expected round {index} after {self.queries[index]}"
                )


@dataclass(frozen=True)
class ExperimentResults:
    """What an experiment results file holds: the sweep's settings, every finished run, each sweep."""

    settings: Mapping[str, Any]
    """``RunSettings.as_dict()``, shared by every run."""
    results: Mapping[str, RunResult]
    """By run key, in key order."""
    sweeps: tuple[Mapping[str, Any], ...] = ()
    """One JSON object per ``vad experiment`` call that wrote the file (a log: executor, load, status)."""
    created_at: str = field(default_factory=now_iso)

    def __post_init__(self) -> None:
        for key, result in self.results.items():
            if key != result.key:
                raise InvalidInputError(f"run {result.key!r} is filed under {key!r}")
