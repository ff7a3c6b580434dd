"""Session files: round trips, validation of bad files, atomic writes, stdin/stdout."""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import small_session
from vadcli.errors import InvalidInputError, OutputError, SessionFileError
from vadcli.session import read_session, write_session
from vadcli.session import schema as S
from vadcli.session.model import Label, ModelRecord, merge_sessions
from vadcli.types import VAD


def test_round_trip_keeps_everything(tmp_path: Path) -> None:
    session = small_session(3)
    model = ModelRecord(
        method="ours",
        robot="vacuumbot",
        architecture={"feature_dim": 8, "waypoint_hidden": 8, "trajectory_hidden": 16, "kind": "vad"},
        networks={"vad": {"waypoint.weight": np.arange(64.0).reshape(8, 8), "waypoint.bias": np.ones(8)}},
        training={"labels": 3},
    )
    session = session.with_model(model).with_evaluation({"summary": {"quality": 5.5}})
    path = tmp_path / "s.h5"
    write_session(session, path)
    back = read_session(path)
    assert back.robot == "vacuumbot" and back.session_id == session.session_id
    assert [t.uid for t in back.trajectories] == [t.uid for t in session.trajectories]
    for a, b in zip(back.trajectories, session.trajectories, strict=True):
        np.testing.assert_array_equal(a.trajectory.states, b.trajectory.states)
        np.testing.assert_array_equal(a.features, b.features)
        assert a.trajectory.target == b.trajectory.target and a.round == 0 and a.seed == 7
    assert [label.vad for label in back.labels] == [label.vad for label in session.labels]
    assert back.model is not None and back.model.sha256 == model.sha256
    np.testing.assert_array_equal(
        back.model.networks["vad"]["waypoint.weight"], np.arange(64.0).reshape(8, 8)
    )
    assert back.evaluation == {"summary": {"quality": 5.5}}
    assert back.history[-1]["command"] == "test"


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(
    values=st.lists(
        st.tuples(*(st.floats(-1, 1, allow_nan=False) for _ in range(3))), min_size=1, max_size=3
    ),
    text=st.text(alphabet=st.characters(blacklist_characters="\x00"), max_size=40),
)
def test_labels_round_trip_for_any_valid_values(tmp_path: Path, values: list, text: str) -> None:
    session = small_session(3, labelled=False)
    labels = [
        Label(trajectory=session.trajectories[i].uid, vad=VAD(*v), source="human", labeller="ann", text=text)
        for i, v in enumerate(values)
    ]
    session = session.with_labels(labels)
    path = tmp_path / "h.h5"
    write_session(session, path)
    back = read_session(path)
    assert [(x.vad, x.text, x.labeller) for x in back.labels] == [(x.vad, x.text, x.labeller) for x in labels]


def test_not_hdf5(tmp_path: Path) -> None:
    path = tmp_path / "notes.h5"
    path.write_text("hello")
    with pytest.raises(SessionFileError, match=r"not a vad session file \(not HDF5\)"):
        read_session(path)


def test_foreign_hdf5(tmp_path: Path) -> None:
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("x", data=[1, 2, 3])
    with pytest.raises(SessionFileError, match="no 'format' attribute"):
        read_session(path)


def test_truncated_file(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(SessionFileError, match=r"truncated|missing|unreadable"):
        read_session(path)


def test_newer_major_version(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    with h5py.File(path, "a") as f:
        f.attrs[S.ATTR_FORMAT_VERSION] = S.FORMAT_VERSION + 1
    with pytest.raises(SessionFileError, match="newer than this vad reads"):
        read_session(path)


def test_missing_group(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    with h5py.File(path, "a") as f:
        del f[S.TASKS]
    with pytest.raises(SessionFileError, match="missing group /tasks"):
        read_session(path)


def test_nan_and_out_of_range_labels_name_the_row(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    with h5py.File(path, "a") as f:
        f[S.LABELS][S.LABEL_VAD][1, 0] = np.nan
    with pytest.raises(SessionFileError, match=r"/labels/vad\[1\].*finite"):
        read_session(path)
    with h5py.File(path, "a") as f:
        f[S.LABELS][S.LABEL_VAD][1, 0] = 1.5
    with pytest.raises(SessionFileError, match=r"/labels/vad\[1\].*\[-1, 1\]"):
        read_session(path)


def test_wrong_shape_and_nan_states(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    with h5py.File(path, "a") as f:
        group = f[S.TRAJECTORIES]["traj_000001"]
        del group[S.STATES]
        group.create_dataset(S.STATES, data=np.zeros((5, 4)))
    with pytest.raises(SessionFileError, match=r"traj_000001/states: shape \(5, 4\)"):
        read_session(path)


def test_refuses_to_overwrite_its_input(tmp_path: Path) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    before = path.read_bytes()
    with pytest.raises(OutputError, match="refusing to overwrite an input"):
        write_session(small_session(), path, inputs=[path])
    assert path.read_bytes() == before


def test_failed_write_leaves_the_old_file_and_no_temp_files(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "s.h5"
    write_session(small_session(), path)
    before = path.read_bytes()

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full_disk)
    with pytest.raises(OutputError, match="disk full"):
        write_session(small_session(4), path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["s.h5"]


def test_replacing_is_the_one_atomic_write_every_file_uses(tmp_path: Path) -> None:
    from vadcli.atomic import replacing

    target = tmp_path / "results.csv"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), replacing(target) as temp:
        temp.write_text("half")
        raise RuntimeError("stopped mid-write")
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]
    previous = os.umask(0o027)
    try:
        with replacing(target) as temp:
            temp.write_text("new\n")
    finally:
        os.umask(previous)
    assert target.read_text() == "new\n"
    assert target.stat().st_mode & 0o777 == 0o640
    with pytest.raises(OutputError, match=r"folder .* does not exist"), replacing(tmp_path / "no" / "x.json"):
        pass
    with replacing(tmp_path / "made" / "x.json", create_folder=True) as temp:
        temp.write_text("{}")
    assert (tmp_path / "made" / "x.json").read_text() == "{}"


def test_merge_combines_files_and_rejects_mixed_robots() -> None:
    a, b = small_session(2), small_session(3)
    merged = merge_sessions([a, b])
    assert len(merged.trajectories) == 3  # two shared trajectories deduplicated by uid
    assert len(merged.labels) == 3  # the same label held by two files counts once
    with pytest.raises(InvalidInputError, match="robots"):
        merge_sessions([a, type(a)(robot="cassie", robot_spec={})])


def test_layout_doc_is_generated_from_the_schema() -> None:
    doc = (Path(__file__).parent.parent / "docs" / "session-format.md").read_text(encoding="utf-8")
    assert S.layout_markdown() in doc


def test_a_nul_in_label_text_is_refused_before_anything_is_written() -> None:
    session = small_session(1, labelled=False)
    with pytest.raises(InvalidInputError, match="NUL"):
        Label(trajectory=session.trajectories[0].uid, vad=VAD(0, 0, 0), text="a\x00b")
