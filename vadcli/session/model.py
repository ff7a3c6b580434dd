"""The in-memory session: what a session file holds, as immutable values (numpy only)."""

from __future__ import annotations

import hashlib
import json
import uuid
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from typing import Any

import numpy as np

from vadcli import __version__
from vadcli.errors import InvalidInputError
from vadcli.types import VAD, FloatArray, Task, Trajectory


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
            if "\x00" in getattr(self, name):
                raise InvalidInputError(f"label {name} contains a NUL character")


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
