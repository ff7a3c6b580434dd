"""The batched shooting optimiser: constraints hold, style moves the motion, failures are flagged."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from robots.toy import ToyRobot
from robots.vacuumbot import VacuumBot
from robots.vacuumbot.model import perceive_states, torch_perceive
from vadcli.model.records import style_term, untrained_model
from vadcli.optim.shooting import PlanOptions, plan
from vadcli.types import VAD

FAST = PlanOptions(base_iterations=40, style_iterations=120)


def tasks(count: int, seed: int = 0):
    robot = VacuumBot()
    rng = np.random.default_rng(seed)
    return robot, [robot.sample_task(rng) for _ in range(count)]


def test_every_planned_trajectory_meets_the_constraints() -> None:
    robot, batch = tasks(10, seed=4)
    model = untrained_model(robot, seed=1)
    rng = np.random.default_rng(2)
    terms = [style_term(model, VAD.from_array(rng.uniform(-1, 1, 3)), 100.0) for _ in batch]
    result = plan(robot, batch, terms, FAST)
    assert len(result) == 10
    for traj, task in zip(result, batch, strict=True):
        assert traj.task == task and traj.steps == robot.horizon(task)
        assert traj.solve is not None and traj.solve.success
        assert robot.success_error(traj) <= 0.0
        assert np.abs(traj.controls).max() <= 1.0 + 1e-12
        low, high = robot.spec.dt_bounds_s
        assert low - 1e-12 <= traj.dts[0] <= high + 1e-12
        assert traj.meta["base_solve"]["success"]


def test_style_against_the_simulated_human_reaches_opposite_targets() -> None:
    robot, batch = tasks(2, seed=5)
    targets = torch.tensor([[-0.97, -0.84, -0.96], [-0.97, 0.97, -0.84]], dtype=torch.float64)  # sad, afraid
    pairs = [batch[0], batch[0]]

    def oracle(states: torch.Tensor, dt: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        return ((torch_perceive(states, active) - targets) ** 2).mean(-1)

    alphas = torch.full((2,), 100.0, dtype=torch.float64)
    result = plan(robot, pairs, [None, None], PlanOptions(), style_override=(oracle, alphas))
    sad, afraid = (perceive_states(t.states[1:]) for t in result)
    assert all(t.solve is not None and t.solve.success for t in result)
    # Sad is slow and crouched; afraid is fast and crouched.
    assert sad[0] < -0.5 and afraid[0] < -0.5
    assert afraid[1] - sad[1] > 0.8
    base = [t.meta["base_solve"] for t in result]
    assert all(b["success"] for b in base)


def test_planning_is_deterministic() -> None:
    robot, batch = tasks(3, seed=6)
    model = untrained_model(robot, seed=3)
    terms = [style_term(model, VAD(0.5, -0.5, 0.2), 100.0) for _ in batch]
    a = plan(robot, batch, terms, FAST)
    b = plan(robot, batch, terms, FAST)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.states, y.states)


def test_a_trajectory_that_cannot_succeed_is_flagged_not_returned_as_solved() -> None:
    class Stuck(ToyRobot):
        def initial_controls(self, task):  # type: ignore[no-untyped-def]
            return np.zeros((10, 1))

    robot = Stuck()
    batch = [robot.sample_task(np.random.default_rng(0))]
    result = plan(robot, batch, [None], PlanOptions(base_iterations=0, style_iterations=0))
    solve = result[0].solve
    assert solve is not None
    assert solve.status == "infeasible" and not solve.success and solve.constraint_violation > 1.0


def test_a_warm_start_outside_the_control_box_is_projected_into_it() -> None:
    robot = ToyRobot()  # its warm start asks for |u| up to 2 (goal up to 1 in one second)
    task = robot.sample_task(np.random.default_rng(4))
    assert np.abs(robot.initial_controls(task)).max() > 1.0
    (unoptimised,) = plan(robot, [task], [None], PlanOptions(base_iterations=0, style_iterations=0))
    assert np.abs(unoptimised.controls).max() <= 1.0
    assert np.array_equal(np.abs(unoptimised.controls), np.ones_like(unoptimised.controls))


def test_toy_robot_plans_with_the_generic_autograd_path() -> None:
    robot = ToyRobot()
    rng = np.random.default_rng(1)
    batch = [robot.sample_task(rng) for _ in range(4)]
    result = plan(robot, batch, [None] * 4, PlanOptions(base_iterations=60))
    for traj in result:
        assert traj.solve is not None and traj.solve.success
        assert abs(traj.states[-1, 0] - traj.task.params["goal"]) <= 0.05


def test_style_terms_must_match_tasks() -> None:
    robot, batch = tasks(2)
    from vadcli.errors import InvalidOptionError

    with pytest.raises(InvalidOptionError, match="2 tasks but 1 style terms"):
        plan(robot, batch, [None], FAST)


def test_a_trajectory_does_not_depend_on_the_rest_of_its_batch() -> None:
    robot, batch = tasks(4, seed=3)
    model = untrained_model(robot, seed=1)
    terms = [style_term(model, VAD(0.5, -0.5, 0.3), 1000.0) for _ in batch]
    options = PlanOptions(restarts=3, base_iterations=30, style_iterations=60)
    together = plan(robot, batch, terms, options)
    alone = plan(robot, batch[:1], terms[:1], options)
    np.testing.assert_allclose(together[0].states, alone[0].states, atol=1e-8)
    assert together[0].meta["chosen_start"] == alone[0].meta["chosen_start"]


def test_the_planners_adam_is_torch_adam_bit_for_bit() -> None:
    from vadcli.optim.shooting import _Adam

    generator = torch.Generator().manual_seed(3)
    start = [
        torch.randn(4, 7, 3, generator=generator, dtype=torch.float64),
        torch.randn(4, dtype=torch.float64),
    ]
    ours = [t.clone().requires_grad_(True) for t in start]
    theirs = [t.clone().requires_grad_(True) for t in start]
    mine = _Adam([(ours[0], 0.01), (ours[1], 0.05)])
    reference = torch.optim.Adam([{"params": [theirs[0]], "lr": 0.01}, {"params": [theirs[1]], "lr": 0.05}])
    for step in range(60):
        for params, optimiser in ((ours, mine), (theirs, reference)):
            optimiser.zero_grad()
            loss = (params[0].sin() * (1 + step) ** 0.5).square().sum() + (params[1] ** 3).sum()
            loss.backward()
            optimiser.step()
        for a, b in zip(ours, theirs, strict=True):
            assert torch.equal(a, b), step
