"""`vad say`, `vad query` and `vad generate` for VacuumBot import no torch (issue "speed").

With the compiled kernel built, planning runs in numpy and C: the set-up and the restarts'
perturbations (vadcli.torch_random), the loop (_rollout.c) and the evaluation of each trajectory
(the kernel's rollout, the numpy network). Predictions and the untrained network are numpy too. These
tests hold the numpy network to StyleNet, the numpy evaluation to the torch one, and run the commands
in a fresh interpreter to see that torch (and transformers) stay out of it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from robots.vacuumbot import VacuumBot, native
from vadcli.default_models import load_default_model
from vadcli.model.network import Architecture, forward, pad_arrays, style_cost
from vadcli.model.records import member_predictions, predict, predict_with_spread, style_term, untrained_model
from vadcli.model.style_net import StyleNet, pad_features
from vadcli.optim import shooting
from vadcli.optim.shooting import PlanOptions, plan
from vadcli.session.model import ModelRecord
from vadcli.types import VAD

ROOT = Path(__file__).resolve().parents[2]


def random_weights(architecture: Architecture, rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {name: rng.normal(0, 0.7, shape) for name, shape in architecture.parameter_shapes().items()}


def random_features(rng: np.random.Generator, count: int, dim: int) -> list[np.ndarray]:
    return [rng.normal(0, 1.5, (int(rng.integers(1, 40)), dim)) for _ in range(count)]


@pytest.mark.parametrize("kind", ["vad", "cost"])
def test_the_numpy_network_is_stylenet(kind: str) -> None:
    rng = np.random.default_rng(5)
    for trial in range(20):
        architecture = Architecture(8, int(rng.integers(1, 12)), int(rng.integers(1, 20)), kind)  # type: ignore[arg-type]
        weights = random_weights(architecture, rng)
        features = random_features(rng, int(rng.integers(1, 9)), 8)
        net = StyleNet.from_weights(architecture, weights)
        batch, mask = pad_features(features)
        target = rng.uniform(-1, 1, (len(features), 3))
        with torch.no_grad():
            expected = net(batch, mask).numpy()
            expected_cost = net.style_cost(batch, mask, torch.from_numpy(target)).numpy()
        ours = forward(architecture, weights, *pad_arrays(features))
        assert ours.shape == expected.shape
        np.testing.assert_allclose(ours, expected, rtol=0, atol=1e-12, err_msg=str(trial))
        cost = style_cost(architecture, weights, *pad_arrays(features), target if kind == "vad" else None)
        np.testing.assert_allclose(cost, expected_cost, rtol=0, atol=1e-12)


def ensemble(members: int, seed: int) -> ModelRecord:
    rng = np.random.default_rng(seed)
    base = untrained_model(VacuumBot(), seed)
    architecture = Architecture.from_dict(dict(base.architecture))
    networks = {"vad": random_weights(architecture, rng)}
    for index in range(1, members):
        networks[f"vad.{index}"] = random_weights(architecture, rng)
    return ModelRecord(
        method="ours", robot="vacuumbot", architecture=base.architecture, networks=networks, training={}
    )


def test_predictions_are_stylenets_for_every_member() -> None:
    model = ensemble(4, 2)
    features = random_features(np.random.default_rng(3), 7, 8)
    architecture = Architecture.from_dict(dict(model.architecture))
    batch, mask = pad_features(features)
    expected = []
    for name in ["vad", "vad.1", "vad.2", "vad.3"]:
        with torch.no_grad():
            expected.append(
                StyleNet.from_weights(architecture, dict(model.networks[name]))(batch, mask).numpy()
            )
    members = member_predictions(model, features)
    assert members.shape == (4, 7, 3)
    np.testing.assert_allclose(members, np.stack(expected), rtol=0, atol=1e-12)
    np.testing.assert_allclose(predict(model, features), expected[0], rtol=0, atol=1e-12)
    mean, spread = predict_with_spread(model, features)
    np.testing.assert_allclose(mean, np.mean(expected, 0), rtol=0, atol=1e-12)
    np.testing.assert_allclose(spread, np.std(expected, 0, ddof=1), rtol=0, atol=1e-12)
    assert np.all(np.abs(members) <= 1.0)


def test_the_numpy_evaluation_is_the_torch_evaluation(monkeypatch: pytest.MonkeyPatch) -> None:
    if not native.available():
        pytest.skip("the compiled kernel is not built: planning evaluates in torch")
    robot = VacuumBot()
    model = load_default_model("vacuumbot")
    tasks = [robot.sample_task(np.random.default_rng(seed)) for seed in range(4)]
    targets = [VAD(0.8, 0.5, 0.2), VAD(-0.7, -0.6, -0.5), VAD(0.1, 0.9, -0.3), VAD(-0.2, 0.3, 0.9)]
    terms = [style_term(model, target, 1000.0 / 3.0) for target in targets]
    terms[3] = style_term(untrained_model(robot, 1), targets[3], 300.0)
    options = PlanOptions(base_iterations=60, style_iterations=150, restarts=3)
    numpy_result = plan(robot, tasks, terms, options)  # type: ignore[arg-type]
    monkeypatch.setattr(shooting, "_evaluate_numpy", lambda *args: None)
    torch_result = plan(robot, tasks, terms, options)  # type: ignore[arg-type]
    for ours, theirs in zip(numpy_result, torch_result, strict=True):
        assert ours.solve is not None and theirs.solve is not None
        # The loop's results are the same bits; the evaluation agrees to rounding (torch's exp is MKL's).
        assert np.array_equal(ours.controls, theirs.controls)
        assert (ours.solve.objective, ours.solve.iterations) == (
            theirs.solve.objective,
            theirs.solve.iterations,
        )
        assert ours.solve.success and theirs.solve.success
        np.testing.assert_allclose(ours.dts, theirs.dts, rtol=1e-15, atol=0)
        np.testing.assert_allclose(ours.states, theirs.states, rtol=1e-12, atol=1e-9)
        assert abs(ours.solve.style_cost - theirs.solve.style_cost) <= 1e-12
        assert dict(ours.meta) == dict(theirs.meta) | {"base_solve": ours.meta["base_solve"]}
        assert abs(ours.meta["base_solve"]["dt"] - theirs.meta["base_solve"]["dt"]) <= 1e-15


SCRIPT = """
import json, math, sys
import numpy as np
from robots.vacuumbot import native
from vadcli.commands import generate, query, say
from vadcli.default_models import load_default_model
from vadcli.queries import QueryTarget
from vadcli.types import VAD

spoken, mapped = say.run("Great weather today!", say.SayOptions())
queried = query.run([], query.QueryOptions(batch=2, seed=0))
targets = [QueryTarget(vad=VAD(-0.8, -0.6, -0.5)), QueryTarget(vad=VAD(0.7, 0.8, 0.3))]
generated = generate.run(load_default_model("vacuumbot"), targets, generate.GenerateOptions(tasks=2))

def rows(session):
    out = []
    for item in session.trajectories:
        t = item.trajectory
        out.append({
            "success": t.solve.success, "status": t.solve.status, "style_cost": t.solve.style_cost,
            "dt": float(t.dts[0]), "finite": bool(np.all(np.isfinite(t.states))),
            "steps": int(t.steps), "model_hash": item.model_hash,
        })
    return out

print(json.dumps({
    "native": native.available(),
    "heavy": sorted(m for m in ("torch", "transformers", "casadi", "scipy", "pymunk") if m in sys.modules),
    "say": rows(spoken), "say_vad": list(mapped.vad.as_array()),
    "query": rows(queried), "generate": rows(generated),
}))
"""


def test_say_query_and_generate_import_no_torch() -> None:
    env = {key: value for key, value in os.environ.items() if key != "VAD_NATIVE_ROLLOUT"}
    env["PYTHONPATH"] = str(ROOT)
    done = subprocess.run(
        [sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads(done.stdout.strip().splitlines()[-1])
    if not result["native"]:
        pytest.skip("the compiled kernel is not built: planning runs its torch loop")
    assert result["heavy"] == []
    low, high = VacuumBot.spec.dt_bounds_s
    assert len(result["say"]) == 1 and len(result["query"]) == 2 and len(result["generate"]) == 4
    assert result["say_vad"][0] > 0  # great weather is pleasant
    for row in result["say"] + result["query"] + result["generate"]:
        assert row["success"] and row["finite"] and row["steps"] >= 2
        assert low <= row["dt"] <= high
        assert 0.0 <= row["style_cost"] < 4.0
    # The queries plan with the untrained network, drawn without torch as torch would draw it.
    expected = untrained_model(VacuumBot(), 0).sha256
    assert {row["model_hash"] for row in result["query"]} == {expected}
