"""Session files from strangers: every reproduction of the hardening issue, each refused with one line
naming the file and the HDF5 path, before any of the file's data is read.

A file must be self-contained (no external links, external raw storage, virtual datasets, soft links,
references, or types outside the schema's), its sizes are checked against the limits of ``schema`` before
anything is read, JSON attributes are typed, and leniencies of the old reader (complex states cast to
real, ``format_version`` 1.9 read as 1, one trajectory stored twice) are refused.
"""

from __future__ import annotations

import io
import json
import resource
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import h5py
import numpy as np
import pytest

from tests.helpers import REPOSITORY, one_line_error, small_session, vad
from vadcli.errors import SessionFileError
from vadcli.session import io as session_io
from vadcli.session import read_session, write_session
from vadcli.session import schema as S
from vadcli.session.model import ModelRecord

TRAJ = f"{S.TRAJECTORIES}/traj_000000"


def model_record(features: int) -> ModelRecord:
    rng = np.random.default_rng(0)
    shapes = {
        "waypoint.weight": (4, features), "waypoint.bias": (4,), "hidden.weight": (4, 4),
        "hidden.bias": (4,), "head.weight": (3, 4), "head.bias": (3,),
    }  # fmt: skip
    return ModelRecord(
        method="ours",
        robot="vacuumbot",
        architecture={"feature_dim": features, "waypoint_hidden": 4, "trajectory_hidden": 4, "kind": "vad"},
        networks={"vad": {name: rng.normal(size=shape) for name, shape in shapes.items()}},
        training={"labels": 3, "note": "test"},
    )


@pytest.fixture(scope="module")
def valid(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A valid file: 3 labelled trajectories, a model, an evaluation and a history."""
    session = small_session()
    features = session.trajectories[0].features.shape[1]
    session = session.with_model(model_record(features)).with_evaluation({"quality": 0.5, "records": []})
    path = tmp_path_factory.mktemp("valid") / "valid.h5"
    write_session(session, path)
    return path


def evil(valid: Path, tmp_path: Path, edit: Callable[[h5py.File], None], name: str = "evil.h5") -> Path:
    path = tmp_path / name
    path.write_bytes(valid.read_bytes())
    with h5py.File(path, "a") as f:
        edit(f)
    return path


def refused(path: Path, *fragments: str) -> str:
    """The one-line SessionFileError reading ``path`` gives; it names the file and each fragment."""
    with pytest.raises(SessionFileError) as caught:
        read_session(path)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(str(path)), message
    for fragment in fragments:
        assert fragment in message, message
    return message


def replace(group: h5py.Group, name: str, **kwargs: object) -> None:
    if name in group:
        del group[name]
    group.create_dataset(name, **kwargs)


def test_the_valid_file_reads(valid: Path) -> None:
    session = read_session(valid)
    assert len(session.trajectories) == 3 and len(session.labels) == 3 and session.model is not None


# ----------------------------------------------------------------------------- self-contained
def test_external_raw_storage_of_etc_passwd_is_refused(valid: Path, tmp_path: Path) -> None:
    def edit(f: h5py.File) -> None:
        states = f[TRAJ][S.STATES]
        shape = states.shape
        del f[TRAJ][S.STATES]
        f[TRAJ].create_dataset(
            S.STATES, shape=shape, dtype="f8", external=[("/etc/passwd", 0, 8 * int(np.prod(shape)))]
        )

    refused(evil(valid, tmp_path, edit), f"{TRAJ}/{S.STATES}", "external raw storage", "/etc/passwd")


def test_an_external_link_is_refused_not_followed(valid: Path, tmp_path: Path) -> None:
    other = tmp_path / "other.h5"
    other.write_bytes(valid.read_bytes())

    def edit(f: h5py.File) -> None:
        del f[TRAJ]
        f[TRAJ] = h5py.ExternalLink(str(other), f"/{TRAJ}")

    refused(evil(valid, tmp_path, edit), f"/{TRAJ}", "external link")


def test_a_soft_link_duplicating_a_trajectory_is_refused(valid: Path, tmp_path: Path) -> None:
    def edit(f: h5py.File) -> None:
        f[f"{S.TRAJECTORIES}/traj_000009"] = h5py.SoftLink(f"/{TRAJ}")

    refused(evil(valid, tmp_path, edit), f"/{S.TRAJECTORIES}/traj_000009", "soft link")


def test_a_soft_link_loop_is_refused(valid: Path, tmp_path: Path) -> None:
    def edit(f: h5py.File) -> None:
        f[f"{S.TASKS}/loop"] = h5py.SoftLink(f"/{S.TASKS}/loop")

    refused(evil(valid, tmp_path, edit), f"/{S.TASKS}/loop", "soft link")


def test_a_hard_link_loop_is_refused(valid: Path, tmp_path: Path) -> None:
    def edit(f: h5py.File) -> None:
        f[f"{S.MODEL}/{S.MODEL_NETWORKS}/vad/again"] = f[S.MODEL]

    refused(evil(valid, tmp_path, edit), "nested deeper")


def test_a_virtual_dataset_with_a_missing_source_is_refused(valid: Path, tmp_path: Path) -> None:
    def edit(f: h5py.File) -> None:
        shape = f[TRAJ][S.STATES].shape
        layout = h5py.VirtualLayout(shape=shape, dtype="f8")
        layout[:] = h5py.VirtualSource(str(tmp_path / "gone.h5"), "x", shape=shape)
        del f[TRAJ][S.STATES]
        f[TRAJ].create_virtual_dataset(S.STATES, layout, fillvalue=0.0)

    refused(evil(valid, tmp_path, edit), f"{TRAJ}/{S.STATES}", "virtual dataset")


def test_a_virtual_dataset_pointing_at_another_session_is_refused(valid: Path, tmp_path: Path) -> None:
    def edit(f: h5py.File) -> None:
        shape = (10**9, 4)
        layout = h5py.VirtualLayout(shape=shape, dtype="f8")
        for k in range(4):
            layout[k * 1000 : (k + 1) * 1000] = h5py.VirtualSource(
                str(valid), f"/{TRAJ}/{S.STATES}", shape=(1000, 4)
            )
        f[S.EVALUATION].create_virtual_dataset("table", layout, fillvalue=0.0)

    refused(evil(valid, tmp_path, edit), f"/{S.EVALUATION}/table", "virtual dataset")


def test_object_references_and_compound_types_are_refused(valid: Path, tmp_path: Path) -> None:
    def reference(f: h5py.File) -> None:
        f[S.EVALUATION].create_dataset("refs", data=[f[TRAJ].ref], dtype=h5py.ref_dtype)

    refused(evil(valid, tmp_path, reference), f"/{S.EVALUATION}/refs", "dtype")

    def compound(f: h5py.File) -> None:
        replace(f[S.LABELS], S.LABEL_VAD, data=np.zeros(3, dtype=[("v", "f8"), ("a", "f8"), ("d", "f8")]))

    refused(evil(valid, tmp_path, compound, "compound.h5"), f"/{S.LABELS}/{S.LABEL_VAD}", "dtype")


def test_complex_states_are_refused_not_cast(valid: Path, tmp_path: Path) -> None:
    def edit(f: h5py.File) -> None:
        states = f[TRAJ][S.STATES][()]
        replace(f[TRAJ], S.STATES, data=states.astype(np.complex128))

    refused(evil(valid, tmp_path, edit), f"{TRAJ}/{S.STATES}", "complex128")


# -------------------------------------------------------------------------- sizes, before reading
def declare_huge_states(f: h5py.File) -> None:
    """A tiny file declaring 10^9 waypoints: chunked and compressed, never written (all fill value)."""
    columns = f[TRAJ][S.STATES].shape[1]
    del f[TRAJ][S.STATES]
    f[TRAJ].create_dataset(
        S.STATES,
        shape=(10**9, columns),
        dtype="f8",
        chunks=(4096, columns),
        compression="gzip",
        fillvalue=1.0,
    )


def declare_huge_history(f: h5py.File) -> None:
    """10^8 history rows, each the same valid JSON object (the fill value of a fixed-length string)."""
    del f[S.PROVENANCE][S.HISTORY]
    entry = json.dumps({"command": "x"}).encode()
    f[S.PROVENANCE].create_dataset(
        S.HISTORY,
        shape=(10**8,),
        dtype=f"S{len(entry)}",
        chunks=(65536,),
        compression="gzip",
        fillvalue=entry,
    )


def test_a_tiny_file_declaring_a_billion_waypoints_is_refused_at_once(valid: Path, tmp_path: Path) -> None:
    path = evil(valid, tmp_path, declare_huge_states)
    assert path.stat().st_size < 200_000
    refused(path, f"{TRAJ}/{S.STATES}", "shape (1000000000,", f"1..{S.MAX_WAYPOINTS:,}")


def test_a_history_of_a_hundred_million_rows_is_refused_at_once(valid: Path, tmp_path: Path) -> None:
    path = evil(valid, tmp_path, declare_huge_history)
    refused(path, f"/{S.PROVENANCE}/{S.HISTORY}", "shape (100000000,)", f"{S.MAX_HISTORY:,}")


def test_huge_chunks_and_too_many_labels_are_refused(valid: Path, tmp_path: Path) -> None:
    def chunks(f: h5py.File) -> None:
        replace(
            f[S.EVALUATION], "table", shape=(1, 1), maxshape=(None, None), chunks=(2**14, 2**10), dtype="f8"
        )

    refused(evil(valid, tmp_path, chunks), f"/{S.EVALUATION}/table", "chunks")

    def labels(f: h5py.File) -> None:
        replace(
            f[S.LABELS],
            S.LABEL_VAD,
            shape=(S.MAX_LABELS + 1, 3),
            dtype="f8",
            chunks=(4096, 3),
            compression="gzip",
        )

    refused(evil(valid, tmp_path, labels, "labels.h5"), f"/{S.LABELS}/{S.LABEL_VAD}", "N <= ")


def test_a_file_larger_than_the_limit_is_refused_unread(tmp_path: Path) -> None:
    """An 8 GB sparse file: refused from its size alone (the old reader read it into memory)."""
    path = tmp_path / "sparse.h5"
    with path.open("wb") as out:
        out.write(b"\x89HDF\r\n\x1a\n")
        out.truncate(8 * 2**30)
    refused(path, "8,589,934,592 bytes", f"{S.MAX_FILE_BYTES:,}")


def test_standard_input_is_spooled_with_a_cap_and_deleted(
    valid: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    spool = tmp_path / "spool"
    spool.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(spool))
    data = valid.read_bytes()
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data)))
    loaded = session_io.load_session("-")
    assert len(loaded.session.trajectories) == 3
    assert loaded.sha256 == session_io.hashlib.sha256(data).hexdigest()
    assert list(spool.iterdir()) == []
    monkeypatch.setattr(S, "MAX_FILE_BYTES", len(data) - 1)
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(data)))
    with pytest.raises(SessionFileError, match=rf"^<stdin>: more than the {len(data) - 1:,} bytes"):
        session_io.load_session("-")
    assert list(spool.iterdir()) == []


def test_the_sha256_is_of_the_files_bytes(valid: Path) -> None:
    loaded = session_io.load_session(valid)
    assert loaded.sha256 == session_io.hashlib.sha256(valid.read_bytes()).hexdigest()


# ------------------------------------------------------------------------------ typed attributes
def set_json(path: str, name: str, value: object) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        f[path].attrs[name] = json.dumps(value)

    return edit


@pytest.mark.parametrize(
    ("where", "name", "value", "fragments"),
    [
        (TRAJ, S.TRAJ_META, [1, 2], (f"/{TRAJ}@meta", "expected an object, got a list")),
        ("tasks", None, ["a"], ("@params", "expected an object, got a list")),
        (S.MODEL, S.MODEL_TRAINING, [], (f"/{S.MODEL}@training", "expected an object")),
        (S.MODEL, S.MODEL_ARCHITECTURE, [16, 4], (f"/{S.MODEL}@architecture", "expected an object")),
        (
            S.MODEL,
            S.MODEL_ARCHITECTURE,
            {"feature_dim": "16"},
            ("@architecture", "feature_dim: expected int"),
        ),
        ("/", S.ATTR_ROBOT_SPEC, ["x"], ("/@robot_spec", "expected an object")),
        ("/", S.ATTR_ROBOT_SPEC, {"state_names": 3}, ("/@robot_spec", "state_names: expected a list")),
        (TRAJ, S.TRAJ_META, {"x": float("nan")}, (f"/{TRAJ}@meta", "NaN")),
    ],
)
def test_json_attributes_of_the_wrong_type_are_one_line(
    valid: Path, tmp_path: Path, where: str, name: str | None, value: object, fragments: tuple[str, ...]
) -> None:
    def edit(f: h5py.File) -> None:
        if name is None:  # the first task's params
            first = next(iter(f[S.TASKS]))
            f[S.TASKS][first].attrs["params"] = json.dumps(value)
        else:
            f[where].attrs[name] = json.dumps(value)

    refused(evil(valid, tmp_path, edit), *fragments)


@pytest.mark.parametrize(
    ("entry", "fragment"),
    [
        ([1, 2], "expected an object, got a list"),
        ({"command": "x", "argv": "vad label"}, "argv: expected list of string"),
        ({"command": "x", "parents": [["a"]]}, "parents: expected list of object"),
        ({"command": "x", "parents": [{"sha256": 5}]}, "parents[0]: sha256: expected string"),
        ({"seed": 1.5}, "seed: expected int or null"),
    ],
)
def test_history_entries_of_the_wrong_type_are_one_line(
    valid: Path, tmp_path: Path, entry: object, fragment: str
) -> None:
    def edit(f: h5py.File) -> None:
        replace(f[S.PROVENANCE], S.HISTORY, data=[json.dumps(entry)], dtype=h5py.string_dtype())

    refused(evil(valid, tmp_path, edit), f"/{S.PROVENANCE}/{S.HISTORY}[0]", fragment)


def test_evaluation_of_the_wrong_type_is_one_line(valid: Path, tmp_path: Path) -> None:
    def edit(f: h5py.File) -> None:
        replace(f[S.EVALUATION], "results", data=json.dumps([1]), dtype=h5py.string_dtype())

    refused(evil(valid, tmp_path, edit), f"/{S.EVALUATION}/results", "expected an object")


@pytest.mark.parametrize("version", [1.9, True, "1", np.array([1, 1])])
def test_format_version_must_be_one_whole_number(valid: Path, tmp_path: Path, version: object) -> None:
    def edit(f: h5py.File) -> None:
        f.attrs[S.ATTR_FORMAT_VERSION] = version

    refused(evil(valid, tmp_path, edit), "/@format_version")


def test_one_trajectory_stored_twice_is_refused_naming_both(valid: Path, tmp_path: Path) -> None:
    copied = f"/{S.TRAJECTORIES}/traj_000009"

    def copy(f: h5py.File) -> None:
        f.copy(f[TRAJ], copied)

    refused(evil(valid, tmp_path, copy), copied, f"/{TRAJ}", "uid")

    def hard_link(f: h5py.File) -> None:
        f[copied] = f[TRAJ]

    refused(evil(valid, tmp_path, hard_link, "hard.h5"), copied, f"/{TRAJ}", "uid")


def test_control_characters_from_the_file_are_escaped(valid: Path, tmp_path: Path) -> None:
    def edit(f: h5py.File) -> None:
        f[TRAJ].attrs[S.TRAJ_ORIGIN] = "\x1b[2J\x07evil"

    message = refused(evil(valid, tmp_path, edit), f"/{TRAJ}@origin", "\\x1b[2J\\x07evil")
    assert "\x1b" not in message and "\x07" not in message


def test_bit_rot_in_the_middle_of_the_file_is_one_line(valid: Path, tmp_path: Path) -> None:
    data = bytearray(valid.read_bytes())
    rng = np.random.default_rng(1)
    for attempt in range(20):
        damaged = bytearray(data)
        for offset in rng.integers(len(data) // 4, len(data), size=8):
            damaged[offset] ^= 0xFF
        path = tmp_path / f"rot{attempt}.h5"
        path.write_bytes(bytes(damaged))
        try:
            read_session(path)
        except SessionFileError as error:
            assert "\n" not in str(error) and str(error).startswith(str(path))


def test_an_empty_object_in_the_global_heap_is_refused_not_a_hang(valid: Path, tmp_path: Path) -> None:
    """HDF5 2.0 loops forever on a zeroed object inside a global heap collection (found by the fuzz
    test); the reader refuses it before HDF5 reads it. In a child process, so a hang is a failure."""
    data = bytearray(valid.read_bytes())
    heap = data.find(b"GCOL")
    assert heap > 0
    data[heap + 16 + 64 : heap + 16 + 64 + 278] = bytes(278)
    path = tmp_path / "heap.h5"
    path.write_bytes(bytes(data))
    code = "import sys; from vadcli.session import read_session; read_session(sys.argv[1])"
    result = subprocess.run(
        [sys.executable, "-c", code, str(path)], capture_output=True, text=True, cwd=REPOSITORY, timeout=60
    )
    assert "SessionFileError" in result.stderr and "global heap" in result.stderr, result.stderr


# ------------------------------------------------------------------------------------ the CLI
def limited_memory() -> None:
    """Run the child with at most 3 GiB of address space: the old reader needed 44.7 GiB."""
    resource.setrlimit(resource.RLIMIT_AS, (3 * 2**30, 3 * 2**30))


def test_vad_info_on_an_evil_file_is_one_error_line_exit_3(valid: Path, tmp_path: Path) -> None:
    path = evil(valid, tmp_path, declare_huge_states)
    result = subprocess.run(
        [sys.executable, "-m", "vadcli", "info", str(path)],
        capture_output=True, cwd=REPOSITORY, timeout=120, preexec_fn=limited_memory,
    )  # fmt: skip
    assert result.returncode == 3
    one_line_error(result, str(path), f"{TRAJ}/{S.STATES}", "shape")


def test_vad_label_refuses_an_evil_file_and_writes_nothing(valid: Path, tmp_path: Path) -> None:
    def edit(f: h5py.File) -> None:
        f[TRAJ].attrs[S.TRAJ_META] = json.dumps(["not", "an", "object"])

    path = evil(valid, tmp_path, edit)
    result = vad("label", "--simulated", str(path), "-o", str(tmp_path / "out.h5"), cwd=tmp_path)
    assert result.returncode == 3
    one_line_error(result, f"/{TRAJ}@meta", "expected an object")
    assert not (tmp_path / "out.h5").exists()


@pytest.mark.parametrize("attack", ["external", "soft", "virtual"])
def test_an_experiment_results_file_must_be_self_contained(tmp_path: Path, attack: str) -> None:
    from vadcli.session.experiment_io import read_experiment_results

    secret = tmp_path / "secret.bin"
    secret.write_bytes(b"\x01" * 48)
    path = tmp_path / "results.h5"
    with h5py.File(path, "w") as handle:
        handle.attrs["format"] = "vad-experiment"
        handle.attrs["format_version"] = 2
        run = handle.create_group("runs").create_group("ours__n2__s0")
        if attack == "external":
            run.create_dataset("queries", shape=(6,), dtype="<i8", external=[(str(secret), 0, 48)])
        elif attack == "soft":
            run["queries"] = h5py.SoftLink("/elsewhere")
        else:
            layout = h5py.VirtualLayout(shape=(6,), dtype="<i8")
            layout[:] = h5py.VirtualSource(str(tmp_path / "other.h5"), "data", shape=(6,))
            run.create_virtual_dataset("queries", layout)
    with pytest.raises(SessionFileError) as caught:
        read_experiment_results(path)
    message = str(caught.value)
    assert "/runs/ours__n2__s0/queries" in message and "\n" not in message
    assert {"external": "external raw storage", "soft": "soft link", "virtual": "virtual dataset"}[
        attack
    ] in message
