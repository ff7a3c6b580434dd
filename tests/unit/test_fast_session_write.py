"""The growing-session writer (``vad study``'s per-answer write) writes the file ``write_session`` writes:
the same groups, datasets and attributes in the same order, with the same dtypes, shapes and values."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

from tests.helpers import small_session
from vadcli.session import read_session, write_session
from vadcli.session.io import GrowingSessionWriter
from vadcli.session.model import Label, ModelRecord, Session
from vadcli.types import VAD


def _attributes(node: Any) -> list[tuple[str, str, Any]]:
    found = []
    for name in node.attrs:
        value = node.attrs[name]
        dtype = node.attrs.get_id(name).dtype
        shown = value.tolist() if isinstance(value, np.ndarray) else value
        found.append((name, str(dtype), shown))
    return found


def _describe(path: Path) -> list[Any]:
    """Everything in an HDF5 file, walked in its own order: for each member its path, kind, attributes
    (name, dtype, value), and for a dataset its dtype, shape, layout and values."""
    rows: list[Any] = []
    with h5py.File(path, "r") as handle:
        rows.append(("/", "group", _attributes(handle)))

        def walk(group: h5py.Group, where: str) -> None:
            for name in group:
                member = group[name]
                place = f"{where}/{name}"
                if isinstance(member, h5py.Group):
                    rows.append((place, "group", _attributes(member)))
                    walk(member, place)
                else:
                    values = member[()]
                    if member.dtype.kind == "O":
                        values = [v.decode() if isinstance(v, bytes) else v for v in np.ravel(values)]
                    else:
                        values = np.asarray(values).tolist()
                    layout = (member.chunks, member.compression, member.maxshape, member.fillvalue)
                    rows.append(
                        (
                            place,
                            "dataset",
                            str(member.dtype),
                            member.shape,
                            layout,
                            values,
                            _attributes(member),
                        )
                    )

        walk(handle, "")
    return rows


def _same_as_write_session(writer: GrowingSessionWriter, session: Session, folder: Path, name: str) -> None:
    fast, plain = folder / f"{name}.fast.h5", folder / f"{name}.plain.h5"
    writer.write(session, fast)
    write_session(session, plain)
    assert _describe(fast) == _describe(plain)
    back = read_session(fast)
    assert [t.uid for t in back.trajectories] == [t.uid for t in session.trajectories]
    assert [(label.trajectory, label.vad) for label in back.labels] == [
        (label.trajectory, label.vad) for label in session.labels
    ]


def _growing(count: int) -> list[Session]:
    """A participant's file after each answer: one more trajectory and one more label each time."""
    full = small_session(count, labelled=False)
    versions = []
    base = Session(robot=full.robot, robot_spec=full.robot_spec)
    labels: list[Label] = []
    for index, item in enumerate(full.trajectories):
        labels.append(
            Label(trajectory=item.uid, vad=VAD(0.1 * index, -0.2, 0.3), source="human", labeller="p0001")
        )
        session = base.with_trajectories(full.trajectories[: index + 1]).with_labels(labels)
        versions.append(session.with_history("study-label", options={"count": len(labels)}))
    return versions


def test_each_answer_writes_the_file_write_session_writes(tmp_path: Path) -> None:
    writer = GrowingSessionWriter()
    versions = _growing(5)
    for index, session in enumerate(versions):
        _same_as_write_session(writer, session, tmp_path, f"v{index}")
    assert writer.rebuilt == 1  # built once, then only the new trajectory added each time
    # A second label of a motion already in the file (an attention check's repeat): nothing to add.
    last = versions[-1]
    repeat = replace(last.labels[0], vad=VAD(-1.0, 1.0, 0.0))
    again = replace(last, labels=(*last.labels, repeat))
    _same_as_write_session(writer, again, tmp_path, "repeat")
    assert writer.rebuilt == 1
    assert len(read_session(tmp_path / "repeat.fast.h5").labels) == 6


def test_a_changed_file_is_built_afresh_and_still_equal(tmp_path: Path) -> None:
    writer = GrowingSessionWriter()
    versions = _growing(4)
    _same_as_write_session(writer, versions[2], tmp_path, "a")
    # Fewer trajectories than before, another session id, other trajectory objects: all rebuild.
    _same_as_write_session(writer, versions[1], tmp_path, "fewer")
    assert writer.rebuilt == 2
    _same_as_write_session(writer, replace(versions[3], session_id="another"), tmp_path, "other-id")
    assert writer.rebuilt == 3
    copied = replace(
        versions[3], trajectories=tuple(replace(t, origin="import") for t in versions[3].trajectories)
    )
    _same_as_write_session(writer, copied, tmp_path, "other-objects")
    assert writer.rebuilt == 4
    assert read_session(tmp_path / "other-objects.fast.h5").trajectories[0].origin == "import"


def test_model_evaluation_and_a_task_outside_the_sessions_tasks(tmp_path: Path) -> None:
    writer = GrowingSessionWriter()
    session = _growing(3)[-1]
    model = ModelRecord(
        method="ours",
        robot="vacuumbot",
        architecture={"feature_dim": 8, "waypoint_hidden": 8, "trajectory_hidden": 16, "kind": "vad"},
        networks={"vad": {"w": np.arange(16.0).reshape(4, 4), "b": np.ones(4)}},
        training={"labels": 3},
    )
    evaluated = session.with_model(model).with_evaluation({"summary": {"quality": 5.5}})
    _same_as_write_session(writer, evaluated, tmp_path, "model")
    # A trajectory whose task is not among the session's tasks goes through the plain writer.
    orphan = replace(session, tasks={})
    _same_as_write_session(writer, orphan, tmp_path, "orphan")
    _same_as_write_session(writer, session, tmp_path, "after-orphan")


def test_a_write_that_fails_leaves_the_old_file(tmp_path: Path) -> None:
    writer = GrowingSessionWriter()
    versions = _growing(2)
    target = tmp_path / "session.h5"
    writer.write(versions[0], target)
    from vadcli.errors import OutputError

    with pytest.raises(OutputError):
        writer.write(versions[1], tmp_path / "missing-folder" / "session.h5")
    assert len(read_session(target).labels) == 1


def test_prepared_trajectories_are_copied_in_and_the_file_is_the_same(tmp_path: Path) -> None:
    from vadcli.session.io import PreparedTrajectories

    versions = _growing(4)
    prepared = PreparedTrajectories()
    assert prepared.prepare(versions[-1].trajectories[:3]) == 3
    assert prepared.prepare(versions[-1].trajectories[:3]) == 0  # the same objects: kept
    writer = GrowingSessionWriter(prepared)
    for index, session in enumerate(versions):
        _same_as_write_session(writer, session, tmp_path, f"v{index}")
    assert writer.copied == 3 and writer.rebuilt == 1  # the fourth was not prepared: built
    # A prepared group is used only for the object it was made from.
    other = replace(versions[0].trajectories[0], origin="import")
    assert prepared.get(other, "any") is None
    assert prepared.get(versions[0].trajectories[0], "another task name") is None
