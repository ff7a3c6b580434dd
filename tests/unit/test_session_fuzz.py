"""Fuzzing the session reader: valid files made by the real commands (queries, labels, a model, all on
the toy robot with tiny settings), mutated, must each read as a valid Session or fail with one
SessionFileError line naming the file — never another exception, never a crash.

Structural mutations (attributes changed, removed or retyped; datasets of other dtypes and shapes;
datasets replaced by soft, external and hard links, external raw storage and virtual datasets) are read
in this process. Byte mutations (bit flips at random offsets, truncation), which could crash HDF5 itself,
are read in a child process that reports a verdict per file, so a segfault is a failure naming the file.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import REPOSITORY
from vadcli.commands import label, query, train
from vadcli.errors import SessionFileError
from vadcli.planning import PlanSettings
from vadcli.session import read_session, write_session

# Under CI every mutation family gets 250 draws; a local `make test` takes the first 80 of the same
# derandomised sequence (the structural fuzz is the suite's longest unit test).
FUZZ = settings(
    max_examples=250 if os.environ.get("CI") else 80,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
BYTES = settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
FILES_PER_CHILD = 12


@pytest.fixture(scope="module")
def bases(tmp_path_factory: pytest.TempPathFactory) -> list[bytes]:
    """Three valid files, made by the real commands: a query batch, its labels, a model."""
    plan = PlanSettings(base_iterations=5, style_iterations=5)
    queries = query.run([], query.QueryOptions(robot="toy", batch=3, seed=0, plan=plan))
    labels = label.run_simulated(queries, label.LabelOptions())
    model = train.run([labels], train.TrainOptions(seed=0, iterations=20))
    folder = tmp_path_factory.mktemp("bases")
    out = []
    for name, session in (("queries", queries), ("labels", labels), ("model", model)):
        path = folder / f"{name}.h5"
        write_session(session.with_history(name, seed=0), path)
        read_session(path)  # the bases themselves are valid
        out.append(path.read_bytes())
    return out


def members(handle: h5py.File) -> tuple[list[str], list[tuple[str, str]]]:
    """Every dataset path, and every (object path, attribute name), of a file."""
    datasets: list[str] = []
    attributes: list[tuple[str, str]] = [("/", name) for name in handle.attrs]

    def visit(name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Dataset):
            datasets.append("/" + name)
        attributes.extend(("/" + name, a) for a in obj.attrs)

    handle.visititems(visit)
    return sorted(datasets), sorted(attributes)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=8,
)
attribute_values = st.one_of(
    st.integers(-(2**63), 2**63 - 1),
    st.floats(),
    st.booleans(),
    st.text(max_size=20),
    st.binary(max_size=20),
    json_values.map(lambda v: json.dumps(v)),
    st.sampled_from(
        [np.array([1.0, 2.0]), np.array([1 + 2j]), np.zeros((2, 2)), np.array(["a", "b"], dtype="S1")]
    ),
)
dtypes = st.sampled_from(["f8", "f4", "f2", "i8", "u1", "c16", "?", "S4", h5py.string_dtype()])
shapes = st.lists(st.integers(0, 5), min_size=0, max_size=3).map(tuple)

mutation = st.one_of(
    st.tuples(st.just("del-attr"), st.integers(0, 10**6)),
    st.tuples(st.just("set-attr"), st.integers(0, 10**6), attribute_values),
    st.tuples(st.just("dataset"), st.integers(0, 10**6), dtypes, shapes),
    st.tuples(st.just("reshape"), st.integers(0, 10**6)),
    st.tuples(st.just("del-dataset"), st.integers(0, 10**6)),
    st.tuples(
        st.sampled_from(["soft", "external", "hard", "virtual", "external-storage"]), st.integers(0, 10**6)
    ),
)


def mutate(handle: h5py.File, change: tuple[Any, ...], folder: Path) -> None:
    datasets, attributes = members(handle)
    kind, index = change[0], change[1]
    if kind in ("del-attr", "set-attr"):
        path, name = attributes[index % len(attributes)]
        if kind == "del-attr":
            del handle[path].attrs[name]
        else:
            handle[path].attrs[name] = change[2]
        return
    path = datasets[index % len(datasets)]
    parent, name = handle[path].parent, path.rsplit("/", 1)[1]
    old = handle[path]
    shape, dtype = old.shape, old.dtype
    if kind == "reshape":
        data = np.asarray(old[()]).reshape(-1)
        del parent[name]
        parent.create_dataset(name, data=data)
        return
    del parent[name]
    if kind == "dataset":
        dtype, shape = change[2], change[3]
        parent.create_dataset(name, shape=shape, dtype=dtype)
    elif kind == "soft":
        parent[name] = h5py.SoftLink(datasets[(index + 1) % len(datasets)])
    elif kind == "external":
        parent[name] = h5py.ExternalLink(str(folder / "other.h5"), path)
    elif kind == "hard":
        target = datasets[(index + 1) % len(datasets)]
        if target != path:
            parent[name] = handle[target]
    elif kind == "virtual" and shape:
        layout = h5py.VirtualLayout(shape=shape, dtype=dtype)
        layout[...] = h5py.VirtualSource(str(folder / "other.h5"), path, shape=shape)
        parent.create_virtual_dataset(name, layout)
    elif kind == "external-storage" and shape and dtype.kind == "f":
        size = int(np.prod(shape)) * dtype.itemsize
        parent.create_dataset(name, shape=shape, dtype=dtype, external=[("/etc/passwd", 0, size)])


def assert_reads_or_one_line(path: Path) -> None:
    try:
        read_session(path)
    except SessionFileError as error:
        message = str(error)
        assert "\n" not in message and message.startswith(str(path)), message
        assert all(ch.isprintable() for ch in message), message


@FUZZ
@given(base=st.integers(0, 2), changes=st.lists(mutation, min_size=1, max_size=3))
def test_structural_mutations_read_or_fail_with_one_line(
    bases: list[bytes], tmp_path: Path, base: int, changes: list[tuple[Any, ...]]
) -> None:
    path = tmp_path / "mutated.h5"
    path.write_bytes(bases[base])
    (tmp_path / "other.h5").write_bytes(bases[(base + 1) % 3])
    with h5py.File(path, "a") as handle:
        for change in changes:
            mutate(handle, change, tmp_path)
    assert_reads_or_one_line(path)


CHILD = """
import sys
from vadcli.errors import SessionFileError
from vadcli.session import read_session
for path in sys.argv[1:]:
    print("START", path, flush=True)
    try:
        read_session(path)
        print("VALID", flush=True)
    except SessionFileError as error:
        message = str(error)
        good = "\\n" not in message and message.startswith(path) and message.isprintable()
        print("ONE-LINE" if good else "BAD-MESSAGE " + ascii(message), flush=True)
    except BaseException as error:
        print("OTHER", type(error).__name__, ascii(str(error)[:200]), flush=True)
"""

byte_damage = st.one_of(
    st.tuples(
        st.just("flip"),
        st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 7)), min_size=1, max_size=6),
    ),
    st.tuples(st.just("truncate"), st.floats(0, 1, exclude_max=True)),
    st.tuples(st.just("zero"), st.floats(0, 1, exclude_max=True), st.integers(1, 512)),
)


def damage(data: bytes, how: tuple[Any, ...]) -> bytes:
    out = bytearray(data)
    if how[0] == "flip":
        for where, bit in how[1]:
            out[int(where * len(out))] ^= 1 << bit
    elif how[0] == "truncate":
        del out[max(8, int(how[1] * len(out))) :]
    else:
        start = int(how[1] * len(out))
        out[start : start + how[2]] = bytes(len(out[start : start + how[2]]))
    return bytes(out)


@BYTES
@given(
    base=st.integers(0, 2), damages=st.lists(byte_damage, min_size=FILES_PER_CHILD, max_size=FILES_PER_CHILD)
)
def test_bit_flips_and_truncation_never_crash_the_reader(
    bases: list[bytes], tmp_path: Path, base: int, damages: list[tuple[Any, ...]]
) -> None:
    paths = []
    for i, how in enumerate(damages):
        path = tmp_path / f"damaged{i}.h5"
        path.write_bytes(damage(bases[base], how))
        paths.append(str(path))
    result = subprocess.run(
        [sys.executable, "-c", CHILD, *paths], capture_output=True, text=True, cwd=REPOSITORY, timeout=20
    )
    lines = result.stdout.splitlines()
    assert result.returncode == 0, f"the reader crashed (signal {-result.returncode}) on {lines[-1:]}"
    verdicts = [line for line in lines if not line.startswith("START")]
    assert len(verdicts) == len(paths), result.stdout + result.stderr
    bad = [
        f"{paths[i]} ({damages[i]}): {v}" for i, v in enumerate(verdicts) if v not in ("VALID", "ONE-LINE")
    ]
    assert bad == []
