"""Compiled NLP functions (vadcli.optim.collocation.compiled): equal to the symbolic ones, reused by a
second process, never trusted blindly (tampered libraries, wrong libraries, unsafe folders).

Cassie on one stance phase (6 intervals), base stage: its library compiles in seconds. The style
stage's library (over a minute to compile) is checked in the slow test at the end.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from robots.cassie import Cassie, CassieParameters
from vadcli.atomic import file_sha256
from vadcli.model import casadi_net
from vadcli.model.network import Architecture
from vadcli.optim.collocation import CollocationOptions, IpoptSolver, NLPCache, Transcription, compiled

pytestmark = pytest.mark.skipif(compiled.compiler() is None, reason="no C compiler")

STEPS = 6
REPOSITORY = Path(__file__).resolve().parents[2]


def _robot(**parameters: float) -> Cassie:
    return Cassie(CassieParameters(phases=1, **parameters))  # type: ignore[arg-type]


@pytest.fixture(autouse=True)
def _environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("VAD_NO_COMPILE", raising=False)
    monkeypatch.setenv("VAD_COMPILE", "now")
    compiled._WARNED.clear()


@pytest.fixture(scope="module")
def cache_folder(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """A cache with the base NLP of the one-phase grid compiled in it (by the same code a user runs)."""
    root = tmp_path_factory.mktemp("vad-cache")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("VAD_CACHE_DIR", str(root))
        patch.setenv("VAD_COMPILE", "now")
        patch.delenv("VAD_NO_COMPILE", raising=False)
        before = compiled.COUNTS.compiled
        NLPCache(compiled=True).get(_robot(), STEPS, None, CollocationOptions(), "base")
        assert compiled.COUNTS.compiled == before + 1
    yield root


def _entry() -> compiled.Entry:
    found = compiled.entry(_robot(), STEPS, None, "none")
    assert found is not None
    return found


def _random_arguments(function: ca.Function, rng: np.random.Generator) -> list[ca.DM]:
    arguments = [ca.DM(rng.uniform(0.5, 1.5, function.sparsity_in(i).shape)) for i in range(function.n_in())]
    return arguments


def test_compiled_functions_equal_the_symbolic_ones(
    cache_folder: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("VAD_CACHE_DIR", str(cache_folder))
    transcription = Transcription(_robot(), STEPS, None)
    functions = compiled.load(_entry(), transcription)
    assert functions is not None
    symbolic = IpoptSolver(transcription, CollocationOptions(), "base").solver
    rng = np.random.default_rng(3)
    for name in compiled.FUNCTIONS:  # values (f, g) and derivatives (gradient, Jacobian, Hessian)
        reference = symbolic.get_function(name)
        for _ in range(3):
            arguments = _random_arguments(reference, rng)
            for ours, theirs in zip(functions[name].call(arguments), reference.call(arguments), strict=True):
                assert ours.sparsity() == theirs.sparsity()
                np.testing.assert_allclose(ours.full(), theirs.full(), rtol=1e-12, atol=1e-12)


def test_a_second_process_reuses_the_library(cache_folder: Path) -> None:
    library = _entry().library(cache_folder / "casadi")
    stamp = library.stat().st_mtime_ns
    script = (
        "import json, numpy as np\n"
        "from robots.cassie import Cassie, CassieParameters\n"
        "from vadcli.optim.collocation import CollocationOptions, NLPCache, plan_collocation, compiled\n"
        "robot = Cassie(CassieParameters(phases=1))\n"
        "task = robot.sample_task(np.random.default_rng(0))\n"
        "cache = NLPCache(compiled=True)\n"
        "out = plan_collocation(robot, [task], [None], CollocationOptions(), cache=cache)\n"
        "print(json.dumps({'loaded': cache.loaded, 'compiled': compiled.COUNTS.compiled,"
        " 'scheduled': compiled.COUNTS.scheduled, 'status': out[0].solve.status}))\n"
    )
    env = dict(os.environ, VAD_CACHE_DIR=str(cache_folder), VAD_COMPILE="background")
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env, cwd=REPOSITORY, check=True
    )
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report == {"loaded": 1, "compiled": 0, "scheduled": 0, "status": "converged"}
    assert library.stat().st_mtime_ns == stamp
    assert "warning" not in result.stderr


def test_a_solve_on_compiled_functions_matches_the_virtual_machine(
    cache_folder: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("VAD_CACHE_DIR", str(cache_folder))
    robot = _robot()
    transcription = Transcription(robot, STEPS, None)
    functions = compiled.load(_entry(), transcription)
    assert functions is not None
    task = robot.sample_task(np.random.default_rng(1))
    parameters = transcription.parameters(robot.task_vector(task), 0.0, np.zeros(3), np.zeros(0), np.zeros(0))
    warm_start = transcription.pack(robot.initial_guess(task))
    solved = [
        IpoptSolver(transcription, CollocationOptions(), "base", library).solve(
            robot, task, warm_start, parameters, None, np.zeros(0)
        )
        for library in (None, functions)
    ]
    assert [s.record.status for s in solved] == ["converged", "converged"]
    assert solved[0].record.iterations == solved[1].record.iterations
    np.testing.assert_allclose(solved[1].trajectory.states, solved[0].trajectory.states, rtol=0, atol=1e-9)
    np.testing.assert_allclose(solved[1].record.objective, solved[0].record.objective, rtol=1e-12)


def test_a_tampered_library_is_detected_and_rebuilt(
    cache_folder: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    copy = tmp_path / "cache"
    shutil.copytree(cache_folder, copy)
    monkeypatch.setenv("VAD_CACHE_DIR", str(copy))
    found = _entry()
    library = found.library(copy / "casadi")
    data = bytearray(library.read_bytes())
    data[len(data) // 2] ^= 0xFF
    library.write_bytes(bytes(data))
    rejected, built = compiled.COUNTS.rejected, compiled.COUNTS.compiled
    cache = NLPCache(compiled=True)
    solver = cache.get(_robot(), STEPS, None, CollocationOptions(), "base")
    assert not solver.compiled and cache.loaded == 0
    assert compiled.COUNTS.rejected == rejected + 1
    assert "SHA-256" in capsys.readouterr().err
    assert compiled.COUNTS.compiled == built + 1  # rebuilt (VAD_COMPILE=now) ...
    record = json.loads(found.manifest(copy / "casadi").read_text())
    assert record["library_sha256"] == file_sha256(library)  # ... and its new hash recorded
    assert NLPCache(compiled=True).get(_robot(), STEPS, None, CollocationOptions(), "base").compiled


def test_a_library_of_another_nlp_fails_the_check_against_the_symbolic_one(
    cache_folder: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A library with a valid manifest but other maths (here: another goal weight) is refused."""
    copy = tmp_path / "cache"
    shutil.copytree(cache_folder, copy)
    monkeypatch.setenv("VAD_CACHE_DIR", str(copy))
    monkeypatch.setenv("VAD_NO_COMPILE", "1")
    folder = copy / "casadi"
    other = compiled.entry(_robot(goal_weight=2e6), STEPS, None, "none")
    assert other is not None
    shutil.copy(_entry().library(folder), other.library(folder))
    record = json.loads(_entry().manifest(folder).read_text())
    other.manifest(folder).write_text(json.dumps({**record, "key": other.key}))
    transcription = Transcription(_robot(goal_weight=2e6), STEPS, None)
    ours = compiled.load(_entry(), Transcription(_robot(), STEPS, None))
    assert ours is not None
    mismatch = compiled.verify(ours, transcription, np.random.default_rng(0))
    assert mismatch == "the objective differs from the symbolic NLP"
    assert compiled.load(other, transcription) is None
    assert not other.library(folder).exists()  # deleted


@pytest.mark.parametrize("mode", [0o777, 0o770])
def test_an_insecure_cache_folder_is_refused_with_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], mode: int
) -> None:
    root = tmp_path / "shared"
    root.mkdir()
    root.chmod(mode)
    monkeypatch.setenv("VAD_CACHE_DIR", str(root))
    cache = NLPCache(compiled=True)
    solver = cache.get(_robot(), STEPS, None, CollocationOptions(), "base")
    err = capsys.readouterr().err
    assert not solver.compiled and cache.builds == 1
    assert err.count("\n") == 1 and "group- or world-writable" in err and err.startswith("vad: warning:")
    assert not (root / "casadi").exists() or not any((root / "casadi").iterdir())


@pytest.mark.parametrize("switch", [{"VAD_NO_COMPILE": "1", "VAD_COMPILE": "now"}, {"VAD_COMPILE": "off"}])
def test_without_compiling_the_nlp_is_built_symbolically_and_nothing_is_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, switch: dict[str, str]
) -> None:
    monkeypatch.setenv("VAD_CACHE_DIR", str(tmp_path))
    for name, value in switch.items():
        monkeypatch.setenv(name, value)
    solver = NLPCache(compiled=True).get(_robot(), STEPS, None, CollocationOptions(), "base")
    assert not solver.compiled
    assert not (tmp_path / "casadi").exists()


def test_compiling_is_in_the_background_by_default(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("VAD_COMPILE")
    assert compiled.mode() == "background"
    monkeypatch.setenv("VAD_COMPILE", "off")
    assert compiled.mode() == "off"
    monkeypatch.setenv("VAD_NO_COMPILE", "1")
    monkeypatch.setenv("VAD_COMPILE", "now")
    assert compiled.mode() == "off"


@pytest.mark.slow
def test_style_stage_library_equals_the_symbolic_functions(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("VAD_CACHE_DIR", str(tmp_path))
    robot = _robot()
    architecture = Architecture(len(robot.spec.feature_names), *robot.spec.network_hidden)
    NLPCache(compiled=True).get(robot, STEPS, architecture, CollocationOptions(), "style")
    found = compiled.entry(robot, STEPS, architecture, "pool")
    assert found is not None
    transcription = Transcription(robot, STEPS, architecture)
    functions = compiled.load(found, transcription)
    assert functions is not None
    symbolic = IpoptSolver(transcription, CollocationOptions(), "style").solver
    rng = np.random.default_rng(5)
    for name in compiled.FUNCTIONS:
        reference = symbolic.get_function(name)
        arguments = _random_arguments(reference, rng)
        for ours, theirs in zip(functions[name].call(arguments), reference.call(arguments), strict=True):
            np.testing.assert_allclose(ours.full(), theirs.full(), rtol=1e-12, atol=1e-12)
    # the library calls the pooling kernels, compiled at their flags and linked in; a style solve on it
    # is the virtual machine's
    folder = compiled.cache_dir()
    assert folder is not None
    assert json.loads(found.manifest(folder).read_text())["kernels"] is True
    assert transcription.kernel_blocks is not None
    import torch

    from vadcli.model.style_net import StyleNet

    torch.manual_seed(2)
    weights = casadi_net.flatten_weights(architecture, StyleNet(architecture).weights())
    task = robot.sample_task(np.random.default_rng(3))
    walk = Transcription(robot, STEPS, None)
    no_style = walk.parameters(robot.task_vector(task), 0.0, np.zeros(3), np.zeros(0), np.zeros(0))
    base = IpoptSolver(walk, CollocationOptions(), "base").solve(
        robot, task, walk.pack(robot.initial_guess(task)), no_style, None, np.zeros(0)
    )
    lifted, shift = transcription.lifted_start(robot.features(base.trajectory), weights)
    parameters = transcription.parameters(
        robot.task_vector(task), 1e5, np.array([0.9, 0.8, 0.7]), weights, shift
    )
    warm_start = transcription.pack(base.trajectory, lifted)
    solved = [
        IpoptSolver(
            Transcription(robot, STEPS, architecture, compiled_kernels=False),
            CollocationOptions(),
            "style",
            library,
        ).solve(robot, task, warm_start, parameters, None, weights)
        for library in (None, functions)
    ]
    assert [s.record.status for s in solved] == ["converged", "converged"]
    assert solved[0].record.iterations == solved[1].record.iterations
    np.testing.assert_array_equal(solved[1].trajectory.states, solved[0].trajectory.states)
