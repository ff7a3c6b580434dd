"""VacuumBot's mathematics against SPEC §3.1, and the fast adjoint rollout against the torch reference."""

from __future__ import annotations

import math
import os
import shutil

import numpy as np
import pytest
import torch

from robots import kernels
from robots.vacuumbot import VacuumBot, native
from robots.vacuumbot.fast_rollout import Probe, fast_rollout
from robots.vacuumbot.model import perceive_states, tip_position
from vadcli.errors import InvalidInputError, UnknownRobotError
from vadcli.registry import load_robot, robot_names
from vadcli.types import Trajectory


def rollout(robot: VacuumBot, task, controls: np.ndarray, dt: float) -> Trajectory:
    return robot.simulate(task, controls, dt)


def test_registry_knows_vacuumbot_and_rejects_unknown_names() -> None:
    assert "vacuumbot" in robot_names()
    assert load_robot("vacuumbot").spec.name == "vacuumbot"
    with pytest.raises(UnknownRobotError, match="unknown robot 'wall-e'"):
        load_robot("wall-e")


def test_task_sampler_follows_the_spec() -> None:
    robot = VacuumBot()
    rng = np.random.default_rng(0)
    for _ in range(300):
        task = robot.sample_task(rng)
        start, dust = task.params["start_x"], task.params["dust_x"]
        assert -72 <= start < 1352
        assert dust == int(dust) and 128 <= dust <= 1151
        assert abs(dust - start) > 220


def test_horizon_matches_the_release_example() -> None:
    # |dx| = 600 px: T_exp = 6 s and int(1 + 6.0 // 0.2) = 30 (float floor of 29.999...).
    robot = VacuumBot()
    assert robot.horizon(robot.make_task(100, 700)) == 30
    assert robot.horizon(robot.make_task(700, 100)) == 30


def test_invalid_tasks_are_rejected() -> None:
    robot = VacuumBot()
    with pytest.raises(InvalidInputError, match="start_x"):
        robot.make_task(5000, 700)
    with pytest.raises(InvalidInputError, match="dust_x"):
        robot.make_task(100, float("nan"))


def test_initial_controls_stop_at_the_dust() -> None:
    robot = VacuumBot()
    task = robot.make_task(100, 700)
    traj = rollout(robot, task, robot.initial_controls(task), 0.2)
    assert traj.states[-1, 0] == pytest.approx(700, abs=1e-6)
    assert traj.states[-1, 3] == pytest.approx(0, abs=1e-9)
    assert robot.success_error(traj) <= -0.99
    # Slow, arm down, on the floor: the simulated human reads low dominance, neutral valence.
    vad = robot.perceive(traj)
    assert vad.dominance == -1.0 and vad.valence == 0.0


def test_a_jump_rises_lands_on_the_floor_and_stops() -> None:
    robot = VacuumBot()
    task = robot.make_task(100, 700)
    controls = np.zeros((20, 3))
    controls[0, 2] = 1.0
    traj = rollout(robot, task, controls, 0.2)
    y = traj.states[:, 2]
    assert y.max() > 50
    assert y[-1] == 0.0 and traj.states[-1, 5] == 0.0
    assert np.all(y >= 0.0)


def test_gravity_is_an_acceleration_so_flight_does_not_depend_on_the_step() -> None:
    # A cart already airborne at 200 px/s rises about v^2 / 2g = 44 px whatever the step (the release
    # removed 90 px/s per step, so its apex changed with the step length).
    robot = VacuumBot()
    peaks = []
    for dt in (0.05, 0.1):
        steps = int(1.0 / dt)
        initial = torch.tensor([[300.0, math.pi / 2, 1.5, 0.0, 0.0, 200.0]], dtype=torch.float64)
        states = robot.rollout(
            initial,
            torch.zeros(1, steps, 3, dtype=torch.float64),
            torch.tensor([dt], dtype=torch.float64),
            torch.ones(1, steps, dtype=torch.bool),
        )
        peaks.append(float(states[0, :, 2].max()) - 1.5)
    for peak in peaks:
        assert peak == pytest.approx(200**2 / (2 * 450), rel=0.25)
    assert abs(peaks[0] - peaks[1]) < 6.0


def test_tip_geometry() -> None:
    assert tip_position(0.0, math.pi / 2, 0.0) == pytest.approx((0.0, 0.0))
    tip_x, tip_y = tip_position(0.0, math.pi / 4, 0.0)
    assert tip_y == pytest.approx(0.0, abs=1e-9)
    assert tip_x == pytest.approx(70.0, abs=1e-9)
    # Arm nearly horizontal: the pole is at full extension and the tip is off the floor.
    tip_x, tip_y = tip_position(0.0, 0.2, 0.0)
    assert tip_x == pytest.approx(126 * math.cos(0.2)) and tip_y > 40


def test_simulated_human_formulas() -> None:
    waypoints = np.zeros((10, 6))
    waypoints[:, 1] = math.pi / 2
    waypoints[:, 3] = 130.0  # fast
    waypoints[:, 2] = 35.0  # jumping: mean 35 + 0.5 * 35 = 52.5 -> V = 0.75
    vad = perceive_states(waypoints)
    assert vad == pytest.approx([0.75, 1.0, -1.0])
    waypoints[:, 2] = -9.25 / 1.5  # crouched: -6.17 - 3.08 = -9.25 -> V = -1
    waypoints[:, 3] = 70.0
    waypoints[:, 1] = math.pi / 2 + math.pi / 5  # 36 degrees off vertical -> D = 0
    assert perceive_states(waypoints) == pytest.approx([-1.0, -0.5, 0.0])


def random_batch(seed: int):
    robot = VacuumBot()
    rng = np.random.default_rng(seed)
    tasks = [robot.sample_task(rng) for _ in range(6)]
    steps = max(robot.horizon(t) for t in tasks)
    active = torch.zeros(6, steps, dtype=torch.bool)
    for i, t in enumerate(tasks):
        active[i, : robot.horizon(t)] = True
    g = torch.Generator().manual_seed(seed)
    controls = torch.rand(6, steps, 3, generator=g, dtype=torch.float64) * 2 - 1
    jumps = torch.rand(6, steps, generator=g, dtype=torch.float64) > 0.7
    controls[:, :, 2] = torch.where(jumps, 1.0, -0.4)
    dt = torch.rand(6, generator=g, dtype=torch.float64) * 0.4 + 0.08
    initial = torch.tensor(np.stack([robot.initial_state(t) for t in tasks]))
    weights = torch.randn(6, steps + 1, 6, generator=g, dtype=torch.float64)
    return robot, initial, controls, dt, active, weights


IMPLEMENTATIONS = ["numpy", "compiled"]


HAVE_COMPILER = any(shutil.which(cc) for cc in ("cc", "gcc", "clang"))


def require_kernel() -> None:
    """The compiled kernel must be there wherever a C compiler is (``make install`` builds it)."""
    if native.available():
        return
    if os.environ.get("VAD_NATIVE_ROLLOUT") == "0":
        pytest.skip("VAD_NATIVE_ROLLOUT=0 turns the compiled kernel off")
    if not HAVE_COMPILER:
        pytest.skip("no C compiler on this machine: the optimiser runs on the numpy fallback")
    pytest.fail("_rollout.c was not compiled although a C compiler exists (run pip install -e .)")


def use(implementation: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Select fast_rollout's numpy path or the compiled kernel."""
    if implementation == "numpy":
        monkeypatch.setattr(native, "LIBRARY", None)
    else:
        require_kernel()


def test_the_compiled_rollout_kernel_was_built() -> None:
    # `make install` compiles it; without it every optimisation silently runs 2-3x slower.
    require_kernel()
    assert native.LIBRARY is not None and kernels.find(native.__file__, "_rollout") is not None


@pytest.mark.parametrize("implementation", IMPLEMENTATIONS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_rollout_equals_the_torch_reference_in_values_and_gradients(
    seed: int, implementation: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    use(implementation, monkeypatch)
    robot, initial, controls, dt, active, weights = random_batch(seed)
    results = []
    for fast in (False, True):
        u = controls.clone().requires_grad_(True)
        step = dt.clone().requires_grad_(True)
        states = (
            fast_rollout(initial, u, step, active, robot.parameters)
            if fast
            else robot.rollout(initial, u, step, active)
        )
        (states * weights).sum().backward()
        results.append((states.detach(), u.grad, step.grad))
    (s0, gu0, gd0), (s1, gu1, gd1) = results
    assert s0[..., 2].max() > 20 and s0[..., 2].min() < -5  # jumps and crouches happened
    torch.testing.assert_close(s1, s0, rtol=0, atol=1e-9)
    torch.testing.assert_close(gu1, gu0, rtol=1e-9, atol=1e-8)
    torch.testing.assert_close(gd1, gd0, rtol=1e-9, atol=1e-7)


@pytest.mark.parametrize("implementation", IMPLEMENTATIONS)
def test_probe_gives_the_final_state_gradient_in_the_same_pass(
    implementation: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    use(implementation, monkeypatch)
    robot, initial, controls, dt, active, _ = random_batch(5)
    cotangent = torch.randn(6, 6, dtype=torch.float64)
    probe = Probe()
    probe.final_cotangent = cotangent.numpy()
    u = controls.clone().requires_grad_(True)
    fast_rollout(initial, u, dt, active, robot.parameters, probe).sum().backward()
    u_ref = controls.clone().requires_grad_(True)
    (robot.rollout(initial, u_ref, dt, active)[:, -1] * cotangent).sum().backward()
    assert probe.controls_gradient is not None
    np.testing.assert_allclose(probe.controls_gradient, u_ref.grad.numpy(), rtol=1e-9, atol=1e-8)
