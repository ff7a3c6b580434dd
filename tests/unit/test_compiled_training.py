"""The compiled trainer (vadcli/model/_train.c) against the torch reference: gradients, Adam's first
iterations, whole trainings, the torch-free initialisation and the back-end option."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.helpers import small_session
from vadcli.commands import train
from vadcli.errors import InvalidOptionError
from vadcli.model import native_train
from vadcli.model.batched import TRUNK, WEIGHT_MATRICES, FitSettings, fit_stacked, stack, stacked_forward
from vadcli.model.network import Architecture, pad_arrays
from vadcli.model.records import predict
from vadcli.model.style_net import StyleNet
from vadcli.session.io import write_session

pytestmark = pytest.mark.skipif(not native_train.available(), reason="the compiled trainer is not built")
ROOT = Path(__file__).resolve().parents[2]
VAD = Architecture(feature_dim=8, waypoint_hidden=8, trajectory_hidden=16, kind="vad")
COST = Architecture(feature_dim=8, waypoint_hidden=8, trajectory_hidden=16, kind="cost")


def _problem(architecture: Architecture, members: int, seed: int, scale: float = 1.0):  # type: ignore[no-untyped-def]
    """Random networks and a padded batch with holes in the mask, bootstrap-like weights (0, 1, 2)
    and targets; anchors near the networks."""
    rng = np.random.default_rng(seed)
    nets = [train.seeded_weights(architecture, seed * 10 + m) for m in range(members)]
    nets = [{k: v * rng.uniform(0.5, 3.0) for k, v in net.items()} for net in nets]  # larger, varied weights
    features = [rng.normal(size=(int(rng.integers(2, 15)), 8)) * scale for _ in range(9)]
    batch, mask = pad_arrays(features)
    mask[1, 0] = False  # a hole: a waypoint that takes part in neither pooling
    weights = rng.integers(0, 3, size=(members, len(features))).astype(float)
    weights[:, 0] = 1.0
    shape = (members, len(features), 3) if architecture.kind == "vad" else (members, len(features))
    targets = rng.uniform(-1, 1, size=shape) if architecture.kind == "vad" else rng.uniform(0, 2, size=shape)
    anchors = [{k: v + rng.normal(size=v.shape) * 0.1 for k, v in net.items()} for net in nets]
    return nets, batch, mask, weights, targets, anchors


def _torch_loss(architecture, nets, batch, mask, weights, targets, anchors, l1, pull, trainable):  # type: ignore[no-untyped-def]
    """fit_stacked's loss per member, by torch autograd: (loss, data, {name: grad (M, ...)})."""
    parameters = stack(architecture, nets)
    names = list(parameters) if trainable is None else list(trainable)
    for name in names:
        parameters[name].requires_grad_(True)
    out = stacked_forward(parameters, torch.as_tensor(batch), torch.as_tensor(mask))
    y, w = torch.as_tensor(targets), torch.as_tensor(weights)
    per = ((out - y) ** 2).mean(-1) if architecture.kind == "vad" else ((out**2).mean(-1) - y) ** 2
    data = (per * w).sum(1) / w.sum(1)
    loss = data + l1 * sum(parameters[n].abs().flatten(1).sum(1) for n in WEIGHT_MATRICES if n in parameters)
    if pull > 0:
        anchor = stack(architecture, anchors)
        loss = loss + pull * sum(((parameters[n] - anchor[n]) ** 2).flatten(1).sum(1) for n in names)
    loss.sum().backward()
    grads = {n: parameters[n].grad.numpy() for n in names}  # type: ignore[union-attr]
    return loss.detach().numpy(), data.detach().numpy(), grads


@pytest.mark.parametrize(
    ("architecture", "pull", "trainable", "scale"),
    [
        (VAD, 0.0, None, 1.0),
        (VAD, 0.1, None, 1.0),
        (VAD, 0.0, ("head.weight", "head.bias"), 1.0),  # --adapt head: the trunk frozen
        (COST, 0.0, None, 1.0),
        (COST, 0.3, ("hidden.weight", "hidden.bias"), 1.0),
        (VAD, 0.0, None, 300.0),  # activations above 700: the shifted logsumexp
    ],
)
def test_gradients_equal_torch_autograd(architecture, pull, trainable, scale) -> None:  # type: ignore[no-untyped-def]
    nets, batch, mask, weights, targets, anchors = _problem(architecture, 3, seed=int(scale) + int(pull * 10))
    for net in nets:  # an exact zero: the L1 subgradient there is 0, as torch's sign(0)
        net["hidden.weight"][0, 0] = 0.0
    l1 = 2e-3
    loss, data, grads = _torch_loss(
        architecture, nets, batch, mask, weights, targets, anchors, l1, pull, trainable
    )
    c_loss, c_data, c_grad = native_train.loss_and_gradient(
        architecture,
        native_train.flatten(architecture, nets),
        native_train.Batch.of(batch, mask, weights, targets),
        l1=l1,
        anchor=native_train.flatten(architecture, anchors),
        pull=pull,
        trainable=trainable,
    )
    np.testing.assert_allclose(c_loss, loss, rtol=1e-12, atol=0)
    np.testing.assert_allclose(c_data, data, rtol=1e-12, atol=0)
    for m in range(3):
        ours = native_train.unflatten(architecture, c_grad[m])
        for name, value in ours.items():
            if name not in grads:  # frozen: no gradient
                assert np.all(value == 0.0), name
                continue
            reference = grads[name][m]
            assert np.abs(reference).max() > 0, name
            error = np.abs(value - reference).max() / np.abs(reference).max()
            assert error <= 1e-12, (name, m, error)


@pytest.mark.parametrize(
    ("architecture", "pull", "trainable"),
    [(VAD, 0.1, None), (VAD, 0.0, ("head.weight", "head.bias")), (COST, 0.0, None)],
)
def test_the_first_twenty_adam_iterations_equal_torch(architecture, pull, trainable) -> None:  # type: ignore[no-untyped-def]
    nets, batch, mask, weights, targets, anchors = _problem(architecture, 2, seed=5)
    features = [batch[i, : int(mask[i].nonzero()[0].max()) + 1] for i in range(len(batch))]
    trajectory_mask = pad_arrays(features)[1]
    state = native_train.FitState.start(native_train.flatten(architecture, nets))
    compiled_batch = native_train.Batch.of(pad_arrays(features)[0], trajectory_mask, weights, targets)
    for iteration in range(1, 21):
        native_train.fit_until(
            architecture,
            state,
            compiled_batch,
            until=iteration,
            cap=20,
            learning_rate=1e-2,
            l1=2e-4,
            check_every=100,
            tolerance=1e-4,
            anchor=native_train.flatten(architecture, anchors) if pull else None,
            pull=pull,
            trainable=trainable,
        )
        settings = FitSettings(
            iteration, 1e-2, 2e-4, 100, 1e-4, anchor=pull, trainable=trainable, backend="torch"
        )
        fits, _ = fit_stacked(
            architecture, nets, features, targets, weights, settings, anchor=anchors if pull else None
        )
        for m, fit in enumerate(fits):
            assert state.iterations[m] == fit.iterations == iteration
            assert abs(state.loss[m] - fit.final_loss) <= 1e-10 * abs(fit.final_loss)
            compiled = native_train.unflatten(architecture, state.params[m])
            for name, value in fit.weights.items():
                np.testing.assert_allclose(compiled[name], value, rtol=0, atol=1e-10)
                if trainable is not None and name in TRUNK:
                    np.testing.assert_array_equal(compiled[name], nets[m][name])  # frozen


@pytest.mark.parametrize(
    "case",
    [
        {"method": "ours", "iterations": 300},
        pytest.param({"method": "ours", "iterations": 400, "ensemble": 3}, marks=pytest.mark.slow),
        pytest.param(
            {"method": "sep-all", "iterations": 300, "evaluation_emotions": 2}, marks=pytest.mark.slow
        ),
    ],
)
def test_whole_trainings_agree_between_the_back_ends(case: dict[str, object]) -> None:
    """Training is chaotic at Adam's 1e-2 (rounding differences grow ~1e5 fold per 100 iterations once
    the loss oscillates, between two torch runs as much), so the comparison uses a problem whose runs
    end before the differences reach the weights' leading digits; both back ends stop at the same check."""
    session = small_session(4)
    held = [small_session(6).trajectories[i].features * 1.1 for i in range(6)]
    models = {
        backend: train.run([session], train.TrainOptions(seed=2, backend=backend, **case)).model  # type: ignore[arg-type]
        for backend in ("torch", "compiled")
    }
    torch_model, compiled_model = models["torch"], models["compiled"]
    assert torch_model is not None and compiled_model is not None
    for name, record in torch_model.training["networks"].items():
        other = compiled_model.training["networks"][name]
        assert other["iterations"] == record["iterations"], (case, name)
        assert abs(other["final_loss"] - record["final_loss"]) <= 1e-6 * abs(record["final_loss"]), (
            case,
            name,
        )
    if case["method"] == "ours":
        difference = np.abs(predict(torch_model, held) - predict(compiled_model, held)).max()
        assert difference <= 1e-6, (case, difference)
    for name, weights in torch_model.networks.items():
        for key, value in weights.items():
            np.testing.assert_allclose(compiled_model.networks[name][key], value, rtol=0, atol=1e-6)


def test_compiled_training_alone_or_batched_is_the_same_bit_for_bit() -> None:
    session = small_session(4)
    for case in ({"ensemble": 3}, {"method": "sep-all", "evaluation_emotions": 2}):
        batched = train.run([session], train.TrainOptions(seed=3, iterations=300, **case)).model  # type: ignore[arg-type]
        alone = train.run([session], train.TrainOptions(seed=3, iterations=300, batched=False, **case)).model  # type: ignore[arg-type]
        assert batched is not None and alone is not None
        assert batched.training["options"]["backend"] == "compiled"
        assert batched.sha256 == alone.sha256, case


@pytest.mark.parametrize("architecture", [VAD, COST])
def test_seeded_weights_are_torchs_initialisation(architecture: Architecture) -> None:
    for seed in (0, 1, 77, 2**31 - 2):
        torch.manual_seed(seed)
        reference = StyleNet(architecture).weights()
        ours = train.seeded_weights(architecture, seed)
        assert sorted(ours) == sorted(reference)
        for name, value in reference.items():
            # torch's x86-64 kernels round u * (high - low) + low once (a fused multiply-add), as
            # seeded_weights does; a build without it would differ in the last bit, hence the atol.
            np.testing.assert_allclose(ours[name], value, rtol=0, atol=2.0**-53)
            assert ours[name].dtype == np.float64 and ours[name].shape == value.shape


def test_the_back_end_option_is_checked() -> None:
    with pytest.raises(InvalidOptionError, match="back end"):
        train.TrainOptions(backend="cuda")
    assert train.TrainOptions().backend == "compiled"
    code = "from vadcli.commands.train import TrainOptions; print(TrainOptions().backend)"
    env = {**os.environ, "VAD_NATIVE_TRAIN": "0"}
    hidden = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=ROOT)
    assert hidden.stdout.strip() == "torch", hidden.stderr
    failed = subprocess.run(
        [
            sys.executable,
            "-c",
            "from vadcli.commands.train import TrainOptions; TrainOptions(backend='compiled')",
        ],
        env=env,
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert failed.returncode != 0 and "compiled trainer was not built" in failed.stderr


def test_the_trainer_modules_import_torch_only_inside_the_torch_path() -> None:
    for path in ("vadcli/commands/train.py", "vadcli/model/batched.py", "vadcli/model/native_train.py"):
        tree = ast.parse((ROOT / path).read_text())
        top_level = [
            alias.name
            for node in tree.body
            if isinstance(node, ast.Import | ast.ImportFrom)
            for alias in (node.names if isinstance(node, ast.Import) else [ast.alias(node.module or "")])
        ]
        assert not any(
            name == "torch" or name.startswith(("torch.", "vadcli.model.style_net")) for name in top_level
        ), (
            path,
            top_level,
        )


def test_training_with_the_compiled_back_end_never_imports_torch(tmp_path: Path) -> None:
    path = tmp_path / "labels.h5"
    write_session(small_session(3), str(path))
    code = (
        "import sys\n"
        "from vadcli.session.io import read_session\n"
        "from vadcli.commands import train\n"
        f"session = read_session({str(path)!r})\n"
        "for case in ({}, {'ensemble': 2}, {'method': 'sep-all', 'evaluation_emotions': 2}):\n"
        "    model = train.run([session], train.TrainOptions(iterations=50, **case)).model\n"
        "    assert model.training['options']['backend'] == 'compiled'\n"
        "print('torch' in sys.modules)\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False"
