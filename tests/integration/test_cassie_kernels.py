"""Compiled pooling kernels: solves on them are the solves without them, bit for bit, and a library in
the cache is used only when it is safe, untampered and gives its SX function's outputs exactly."""

from __future__ import annotations

import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
import torch

from robots.cassie import Cassie, CassieParameters
from vadcli.model.style_net import Architecture, StyleNet, StyleTerm
from vadcli.optim.collocation import CollocationOptions, NLPCache, compiled, kernels, plan_collocation
from vadcli.optim.collocation.transcription import Transcription
from vadcli.types import Trajectory

ROBOT = Cassie(CassieParameters(phases=2))
"""12 intervals: a small NLP, quick to build (the kernels do not depend on the grid's size)."""
ARCHITECTURE = Architecture(feature_dim=12, waypoint_hidden=16, trajectory_hidden=32, kind="vad")

pytestmark = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler")


def _styles(count: int) -> list[StyleTerm | None]:
    torch.manual_seed(5)
    weights = StyleNet(ARCHITECTURE).weights()
    targets = ([0.9, 0.8, 0.7], [-0.9, -0.8, -0.9], [0.5, -0.9, 0.2])
    return [StyleTerm(ARCHITECTURE, weights, np.array(targets[i % 3]), 1e5) for i in range(count)]


def _plan() -> list[Trajectory]:
    rng = np.random.default_rng(7)
    tasks = [ROBOT.sample_task(rng) for _ in range(2)]
    return plan_collocation(ROBOT, tasks, _styles(2), CollocationOptions(), cache=NLPCache())


def _arrays(trajectories: list[Trajectory]) -> list[tuple]:
    out = []
    for t in trajectories:
        assert t.solve is not None
        out.append((t.states.tobytes(), t.controls.tobytes(), t.dts.tobytes(), t.solve.iterations))
    return out


def _library(folder: Path) -> Path:
    libraries = sorted(folder.glob(f"{kernels.PREFIX}*.so"))
    assert len(libraries) == 1
    return libraries[0]


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("VAD_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("VAD_NO_COMPILE", raising=False)
    monkeypatch.setenv("VAD_COMPILE", "now")
    return tmp_path / "casadi"


def test_solves_on_kernels_are_the_solves_without_them_bit_for_bit(cache: Path, monkeypatch) -> None:
    before = kernels.COUNTS.compiled, kernels.COUNTS.loaded
    with_kernels = _plan()
    assert kernels.COUNTS.compiled == before[0] + 1  # one library for both blocks, every grid
    assert kernels.COUNTS.loaded >= before[1] + 1
    assert _library(cache).stat().st_mode & 0o077 == 0
    monkeypatch.setenv("VAD_NO_COMPILE", "1")
    loaded = kernels.COUNTS.loaded
    without = _plan()
    assert kernels.COUNTS.loaded == loaded  # nothing compiled was used
    assert _arrays(with_kernels) == _arrays(without)
    assert all(t.solve is not None and t.solve.status == "converged" for t in with_kernels)


def test_a_tampered_or_unsafe_kernel_is_refused(cache: Path, capsys) -> None:
    def blocks_in_use() -> tuple:
        transcription = Transcription(ROBOT, 12, ARCHITECTURE)
        hessian = transcription.derivatives["hess_lag"]
        return hessian, transcription

    blocks_in_use()
    library = _library(cache)
    data = bytearray(library.read_bytes())
    data[len(data) // 2] ^= 0xFF
    library.write_bytes(bytes(data))
    rejected = kernels.COUNTS.rejected
    blocks_in_use()  # the SHA-256 differs: deleted, then compiled again (VAD_COMPILE=now)
    assert kernels.COUNTS.rejected == rejected + 1
    assert "rejected (its SHA-256 does not match the manifest)" in capsys.readouterr().err
    library = _library(cache)
    manifest = library.with_suffix(".json")
    kept = manifest.read_text()
    manifest.write_text("[]")  # valid JSON, but not a manifest: refused, never a crash
    assert kernels._load(cache, library.stem.removeprefix(kernels.PREFIX), _blocks()) is None
    assert kernels.COUNTS.rejected == rejected + 2 and not library.exists()
    assert "rejected (its manifest is not a JSON object)" in capsys.readouterr().err
    blocks_in_use()  # compiled again
    library = _library(cache)
    assert library.with_suffix(".json").read_text() != "[]" and kept
    library.chmod(0o666)
    loaded = kernels.COUNTS.loaded
    kernels._load(cache, library.stem.removeprefix(kernels.PREFIX), _blocks())
    assert kernels.COUNTS.loaded == loaded
    assert "group- or world-writable" in capsys.readouterr().err
    assert library.exists()  # refused, not deleted: it is the owner's to fix


def _blocks() -> tuple[ca.Function, ca.Function]:
    from vadcli.optim.collocation.transcription import _pool_derivatives

    transcription = Transcription(ROBOT, 12, ARCHITECTURE, compiled_kernels=False)
    assert transcription._derivative_inputs is not None
    return _pool_derivatives(*transcription._derivative_inputs[2])


def test_identical_tells_a_function_from_another() -> None:
    x = ca.SX.sym("x", 3)
    square = ca.Function("f", [x], [x * x])
    rng = np.random.default_rng(0)
    assert kernels.identical(square, ca.Function("g", [x], [x * x]), rng)
    assert not kernels.identical(square, ca.Function("g", [x], [x * x * (1 + 1e-15)]), rng)
    assert not kernels.identical(square, ca.Function("g", [x], [ca.sin(x)]), rng)
    y = ca.SX.sym("y", 2)
    assert not kernels.identical(square, ca.Function("g", [y], [y * y]), rng)


def test_a_source_that_is_not_its_key_is_not_compiled(cache: Path) -> None:
    folder = compiled.cache_dir()
    assert folder is not None
    source = kernels._source(_blocks())
    tool = compiled.compiler()
    assert tool is not None
    key = kernels._key(source, tool)
    library, _, source_path, _ = kernels._paths(folder, key)
    source_path.write_text(source.replace("casadi_real", "double", 1))
    source_path.chmod(0o600)
    assert not kernels.compile_kernel(folder, key)
    assert not library.exists() and not source_path.exists()


def test_a_missing_kernel_is_compiled_in_the_background_for_later(cache: Path, monkeypatch) -> None:
    monkeypatch.delenv("VAD_COMPILE")
    blocks = _blocks()
    scheduled = kernels.COUNTS.scheduled
    assert kernels.kernels(blocks) is blocks  # this process goes on with CasADi's functions
    assert kernels.COUNTS.scheduled == scheduled + 1
    deadline = time.monotonic() + 120
    while (
        not list(cache.glob(f"{kernels.PREFIX}*.json")) or list(cache.glob(f"{kernels.PREFIX}*.lock"))
    ) and (time.monotonic() < deadline):
        time.sleep(0.2)
    loaded = kernels.COUNTS.loaded
    found = kernels.kernels(blocks)
    assert kernels.COUNTS.loaded == loaded + 1
    assert found is not blocks and all(f.class_name() == "External" for f in found)
    assert not list(cache.glob(f"{kernels.PREFIX}*.lock")) and not list(cache.glob("*.c"))
