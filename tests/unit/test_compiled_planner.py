"""VacuumBot's compiled planner loop (``_rollout.c``'s vb_objective and vb_optimise).

The kernel evaluates the shooting planner's whole objective (rollout, base cost, success penalty and the
style network's forward and backward pass) and runs its projected-Adam loop. These tests hold it to
torch: one evaluation against autograd to 1e-10, and whole plans against the planner's torch loop (the
path taken where the kernel was not built).
"""

from __future__ import annotations

import math
import os
import shutil

import numpy as np
import pytest
import torch

from robots.vacuumbot import VacuumBot, native
from robots.vacuumbot.fast_rollout import fast_rollout, stage_config
from vadcli.default_models import load_default_model
from vadcli.model.network import Architecture, stack_members
from vadcli.model.records import default_architecture, style_term, untrained_model
from vadcli.model.style_net import StyleNet, StyleTerm
from vadcli.optim.shooting import PlanOptions, plan
from vadcli.types import VAD


def require_kernel() -> None:
    """These tests need the compiled kernel wherever a C compiler is (``make install`` builds it)."""
    if native.available():
        return
    if os.environ.get("VAD_NATIVE_ROLLOUT") == "0":
        pytest.skip("VAD_NATIVE_ROLLOUT=0 turns the compiled kernel off")
    if not any(shutil.which(cc) for cc in ("cc", "gcc", "clang")):
        pytest.skip("no C compiler on this machine: the planner runs its torch loop")
    pytest.fail("_rollout.c was not compiled although a C compiler exists (run pip install -e .)")


FAST = PlanOptions(base_iterations=40, style_iterations=120)
OPTIONS = PlanOptions()


def settings(robot: VacuumBot, options: PlanOptions = OPTIONS) -> dict[str, float]:
    low, high = robot.spec.dt_bounds_s
    return {
        "nominal_dt": robot.spec.nominal_dt_s,
        "log_dt_low": math.log(low),
        "log_dt_high": math.log(high),
        "exponent_x": robot.control_time_exponents[0],
        "exponent_theta": robot.control_time_exponents[1],
        "exponent_y": robot.control_time_exponents[2],
        "projection_x": robot.success_projection_weights[0],
        "projection_theta": robot.success_projection_weights[1],
        "projection_y": robot.success_projection_weights[2],
        "learning_rate": options.learning_rate,
        "dt_learning_rate": options.dt_learning_rate,
        "penalty": options.penalty,
        "success_margin": options.success_margin,
        "relative_tolerance": options.relative_tolerance,
    }


def sep_network(robot: VacuumBot, seed: int) -> dict[str, np.ndarray]:
    torch.manual_seed(seed)
    return StyleNet(default_architecture(robot, "cost")).weights()


NETWORKS = ["trained", "untrained", "sep", "none", "ensemble-mean", "ensemble-expected"]


def network(robot: VacuumBot, which: str) -> tuple[native.LoopNetwork, Architecture | None]:
    """The kernel's network and the torch architecture of the same weights (None: no network)."""
    if which.startswith("ensemble-"):
        members = [
            dict(load_default_model("vacuumbot").networks["vad"]),
            dict(untrained_model(robot, seed=5).networks["vad"]),
            dict(untrained_model(robot, seed=6).networks["vad"]),
        ]
        combine = which.removeprefix("ensemble-")
        stacked, weights = stack_members(default_architecture(robot), members, combine)  # type: ignore[arg-type]
        return native.LoopNetwork("vad", weights, 3, combine), stacked
    if which == "trained":
        weights = dict(load_default_model("vacuumbot").networks["vad"])
        return native.LoopNetwork("vad", weights), default_architecture(robot)
    if which == "untrained":
        weights = dict(untrained_model(robot, seed=5).networks["vad"])
        return native.LoopNetwork("vad", weights), default_architecture(robot)
    if which == "sep":
        return native.LoopNetwork("cost", sep_network(robot, 7)), default_architecture(robot, "cost")
    return native.NO_NETWORK, None


def random_problem(seed: int, which: str) -> tuple[VacuumBot, native.LoopProblem, np.ndarray]:
    """Six tasks of different horizons, controls with jumps and crouches, random time steps."""
    robot = VacuumBot()
    rng = np.random.default_rng(seed)
    tasks = [robot.sample_task(rng) for _ in range(6)]
    horizons = np.array([robot.horizon(t) for t in tasks])
    steps = int(horizons.max())
    variables = rng.uniform(-1.0, 1.0, (6, steps, 3))
    variables[:, :, 2] = np.where(rng.uniform(size=(6, steps)) > 0.7, 1.0, -0.4)
    for i, horizon in enumerate(horizons):
        variables[i, horizon:] = 0.0
    loop_network, _ = network(robot, which)
    problem = native.LoopProblem(
        horizons=horizons,
        initial=np.stack([robot.initial_state(t) for t in tasks]),
        controls=np.zeros_like(variables),
        logit=rng.normal(0.0, 1.5, 6),
        dust=robot.task_tensor(tasks).numpy()[:, 1].copy(),
        alpha=np.array([1000.0, 100.0, 1.0, 1000.0, 0.0, 30.0]),
        target=rng.uniform(-1.0, 1.0, (6, 3)),
        config=stage_config(settings(robot)),
        network=loop_network,
        parameters=robot.parameters,
    )
    return robot, problem, variables


def torch_objective(
    robot: VacuumBot,
    problem: native.LoopProblem,
    variables: np.ndarray,
    reference: bool,
    architecture: Architecture | None,
) -> dict[str, np.ndarray]:
    """The planner's loss by torch autograd, as shooting._optimise builds it (torch.optim-free)."""
    options = OPTIONS
    config = problem.config
    horizons = problem.horizons
    steps = variables.shape[1]
    active = torch.arange(steps)[None] < torch.as_tensor(horizons)[:, None]
    initial = torch.as_tensor(problem.initial)
    task = torch.stack([torch.zeros(len(horizons)), torch.as_tensor(problem.dust)], -1).double()
    var = torch.as_tensor(variables).clone().requires_grad_(True)
    ell = torch.as_tensor(problem.logit).clone().requires_grad_(True)
    dt = torch.exp(config[1] + torch.sigmoid(ell) * (config[2] - config[1]))
    exponents = torch.as_tensor(config[3:6])
    scale = ((config[0] / dt)[:, None, None]) ** exponents
    applied = var * scale

    def rollout(controls: torch.Tensor, step: torch.Tensor) -> torch.Tensor:
        if reference:
            return robot.rollout(initial, controls, step, active)
        return fast_rollout(initial, controls, step, active, robot.parameters)

    states = rollout(applied, dt)
    g = robot.torch_success_error(states[:, -1], task)
    objective = robot.torch_base_cost(applied, active)
    if architecture is not None:
        kind = architecture.kind
        net = StyleNet.from_weights(architecture, problem.network.weights)
        net.requires_grad_(False)
        target = None if kind == "cost" else torch.as_tensor(problem.target)
        features = robot.torch_features(states, dt, task)
        objective = objective + torch.as_tensor(problem.alpha) * net.style_cost(features, active, target)
    loss = (objective + options.penalty * torch.relu(g + options.success_margin)).sum()
    grad_var, grad_ell = torch.autograd.grad(loss, [var, ell])
    # g's gradient w.r.t. the applied controls and dt as independent inputs (the projection's).
    leaf_controls = applied.detach().clone().requires_grad_(True)
    leaf_dt = dt.detach().clone().requires_grad_(True)
    g_leaf = robot.torch_success_error(rollout(leaf_controls, leaf_dt)[:, -1], task)
    grad_g_controls, grad_g_dt = torch.autograd.grad(g_leaf.sum(), [leaf_controls, leaf_dt])
    return {
        "objective": objective.detach().numpy(),
        "g": g.detach().numpy(),
        "grad_variables": grad_var.numpy(),
        "grad_logit": grad_ell.numpy(),
        "grad_g_controls": grad_g_controls.numpy(),
        "grad_g_dt": grad_g_dt.numpy(),
    }


def assert_close(ours: np.ndarray, theirs: np.ndarray, rtol: float, name: str) -> None:
    """Relative to the largest magnitude of the quantity (gradients span many orders of magnitude)."""
    scale = max(float(np.abs(theirs).max()), 1e-300)
    error = float(np.abs(ours - theirs).max()) / scale
    assert error <= rtol, f"{name}: relative error {error:.2e} > {rtol:.0e}"


@pytest.mark.parametrize("which", NETWORKS)
@pytest.mark.parametrize("seed", [0, 1])
def test_the_compiled_objective_and_gradients_equal_torch_autograd(seed: int, which: str) -> None:
    require_kernel()
    robot, problem, variables = random_problem(seed, which)
    _, architecture = network(robot, which)
    ours = native.objective(problem, variables)
    theirs = torch_objective(robot, problem, variables, reference=False, architecture=architecture)
    assert np.all(np.isfinite(ours["grad_variables"]))
    # The same rollout arithmetic on both sides: the rest (cost, penalty, network) agrees to 1e-10.
    for name in theirs:
        assert_close(ours[name], theirs[name], 1e-10, name)
    if which != "none":
        # The style term really moves the gradient (else the comparison above says little about it).
        without = native.objective(
            native.LoopProblem(**{**problem.__dict__, "network": native.NO_NETWORK}), variables
        )
        assert np.abs(without["grad_variables"] - ours["grad_variables"]).max() > 1e-3
    # Against the torch reference dynamics (VacuumBot.rollout) too, to the rollout tests' tolerance.
    reference = torch_objective(robot, problem, variables, reference=True, architecture=architecture)
    for name in reference:
        assert_close(ours[name], reference[name], 1e-8, name)


def mixed_terms(robot: VacuumBot, count: int) -> list[StyleTerm | None]:
    """A batch mixing two 'ours' networks, a SEP cost network, trajectories without a style term and a
    stacked ensemble of three (its members' mean)."""
    trained = load_default_model("vacuumbot")
    untrained = untrained_model(robot, seed=2)
    sep = StyleTerm(default_architecture(robot, "cost"), sep_network(robot, 3), None, 300.0)
    members = [
        dict(trained.networks["vad"]),
        *(dict(untrained_model(robot, s).networks["vad"]) for s in (4, 5)),
    ]
    stacked, weights = stack_members(default_architecture(robot), members)
    rng = np.random.default_rng(9)
    terms: list[StyleTerm | None] = []
    for i in range(count):
        target = VAD.from_array(rng.uniform(-1, 1, 3))
        ensemble = StyleTerm(stacked, weights, target.as_array(), 1000.0)
        terms.append(
            [style_term(trained, target, 1000.0), style_term(untrained, target, 1000.0), sep, None, ensemble][
                i % 5
            ]
        )
    return terms


@pytest.mark.parametrize("restarts", [1, 3])
def test_the_compiled_loop_plans_what_the_torch_loop_plans(
    restarts: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    require_kernel()
    robot = VacuumBot()
    rng = np.random.default_rng(21)
    tasks = [robot.sample_task(rng) for _ in range(8 if restarts == 1 else 3)]
    terms = mixed_terms(robot, len(tasks))
    options = PlanOptions(base_iterations=40, style_iterations=100, restarts=restarts, check_every=25)
    compiled = plan(robot, tasks, terms, options)
    monkeypatch.setattr(native, "LIBRARY", None)  # the planner's torch loop (numpy rollout)
    looped = plan(robot, tasks, terms, options)
    for a, b in zip(compiled, looped, strict=True):
        assert a.solve is not None and b.solve is not None
        assert (a.solve.status, a.solve.iterations, a.solve.success) == (
            b.solve.status,
            b.solve.iterations,
            b.solve.success,
        )
        assert a.solve.objective == pytest.approx(b.solve.objective, rel=1e-8)
        np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-6)
        np.testing.assert_allclose(a.controls, b.controls, rtol=0, atol=1e-9)
        assert a.dts[0] == pytest.approx(b.dts[0], rel=1e-10)
        base_a, base_b = a.meta["base_solve"], b.meta["base_solve"]
        for name in ("status", "iterations", "success"):
            assert base_a[name] == base_b[name], name
        assert base_a["dt"] == pytest.approx(base_b["dt"], rel=1e-10)
        assert base_a["constraint_violation"] == pytest.approx(base_b["constraint_violation"], abs=1e-9)
        assert a.meta.get("chosen_start") == b.meta.get("chosen_start")
    # The style really acted: styled trajectories moved away from the unstyled base solve.
    styled = [t for t, term in zip(compiled, terms, strict=True) if term is not None]
    assert any(t.solve is not None and t.solve.iterations > options.base_iterations for t in styled)


def test_one_compiled_trajectory_is_the_same_alone_and_in_a_batch() -> None:
    require_kernel()
    robot = VacuumBot()
    rng = np.random.default_rng(4)
    tasks = [robot.sample_task(rng) for _ in range(5)]
    terms = mixed_terms(robot, 5)
    together = plan(robot, tasks, terms, FAST)
    alone = plan(robot, tasks[2:3], terms[2:3], FAST)
    np.testing.assert_array_equal(together[2].states, alone[0].states)
    np.testing.assert_array_equal(together[2].controls, alone[0].controls)


def test_a_network_the_kernel_cannot_take_falls_back_to_the_torch_loop() -> None:
    robot = VacuumBot()
    wide = untrained_model(robot, seed=1)
    weights = {name: np.asarray(value) for name, value in wide.networks["vad"].items()}
    assert native.LoopNetwork("vad", weights).compiled()
    too_wide = dict(weights, **{"waypoint.weight": np.zeros((native.MAX_HIDDEN + 1, 8))})
    assert not native.LoopNetwork("vad", too_wide).compiled()
    assert not native.LoopNetwork("mystery", weights).compiled()
    assert native.NO_NETWORK.compiled()


def test_vacuumbot_plans_through_the_compiled_loop_where_it_was_built(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # A silent fallback to the torch loop would keep every result and lose the speed (~100x).
    require_kernel()
    from vadcli.optim.shooting import CompiledStage, _default_rollout

    robot = VacuumBot()
    rollout, _ = _default_rollout(robot)
    assert isinstance(rollout, CompiledStage)
    calls: list[tuple[str, int]] = []
    real = native.optimise

    def counted(problem: native.LoopProblem, iterations: int, check_every: int) -> native.LoopResult:
        calls.append((problem.network.kind, len(problem.horizons)))
        return real(problem, iterations, check_every)

    monkeypatch.setattr(native, "optimise", counted)
    tasks = [robot.sample_task(np.random.default_rng(8)) for _ in range(2)]
    terms = mixed_terms(robot, 4)[:2]  # the trained and the untrained network
    result = plan(robot, tasks, terms, FAST)
    assert all(t.solve is not None and t.solve.success for t in result)
    # The base stage in one call (no style), the style stage once per network.
    assert calls == [("none", 2), ("vad", 1), ("vad", 1)]


def test_the_kernel_reads_only_a_stacked_network_s_blocks_so_it_takes_only_block_diagonal_ones() -> None:
    robot = VacuumBot()
    loop_network, _ = network(robot, "ensemble-mean")
    assert loop_network.compiled()
    weights = {name: value.copy() for name, value in loop_network.weights.items()}
    weights["hidden.weight"][0, -1] = 0.5  # member 0's first unit reading member 2's logsumexp
    assert not native.LoopNetwork("vad", weights, 3, "mean").compiled()
    weights = {name: value.copy() for name, value in loop_network.weights.items()}
    weights["head.weight"][5, 0] = 0.5  # member 1's dominance reading member 0's unit
    assert not native.LoopNetwork("vad", weights, 3, "mean").compiled()
    assert not native.LoopNetwork("vad", loop_network.weights, 4, "mean").compiled()  # sizes do not split
