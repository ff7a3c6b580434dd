"""Planning with an ensemble: the stacked network, its two combinations, and what a plan records."""

from __future__ import annotations

import numpy as np
import pytest

from robots.vacuumbot import VacuumBot
from tests.helpers import WarningsReporter
from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.model.network import Architecture, StyleTerm, forward, stack_members, style_cost
from vadcli.model.records import default_architecture, initial_weights, style_term, untrained_model
from vadcli.planning import PlanRequest, PlanSettings, plan
from vadcli.queries import QueryTarget
from vadcli.session.model import ModelRecord
from vadcli.types import VAD

ARCH = Architecture(feature_dim=8, waypoint_hidden=8, trajectory_hidden=16)


def members(count: int) -> list[dict[str, np.ndarray]]:
    return [initial_weights(ARCH, seed) for seed in range(10, 10 + count)]


def ensemble_model(count: int) -> ModelRecord:
    robot = VacuumBot()
    base = untrained_model(robot, seed=3)
    networks = {"vad" if k == 0 else f"vad.{k}": w for k, w in enumerate(members(count))}
    return ModelRecord(
        method="ours",
        robot=base.robot,
        architecture=base.architecture,
        networks=networks,
        training={"labels": 0, "note": "test ensemble"},
    )


def batch(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    features = rng.normal(size=(4, 25, 8))
    mask = np.ones((4, 25), dtype=bool)
    mask[2, 11:] = False
    return features, mask, rng.uniform(-1.0, 1.0, (4, 3))


@pytest.mark.parametrize("count", [2, 5])
def test_the_stacked_network_computes_every_member(count: int) -> None:
    nets = members(count)
    stacked, weights = stack_members(ARCH, nets)
    assert (stacked.waypoint_hidden, stacked.trajectory_hidden, stacked.outputs) == (
        8 * count,
        16 * count,
        3 * count,
    )
    features, mask, _ = batch(count)
    together = forward(stacked, weights, features, mask).reshape(4, count, 3)
    for k, net in enumerate(nets):
        np.testing.assert_allclose(together[:, k], forward(ARCH, net, features, mask), rtol=0, atol=1e-14)


def test_the_two_combinations_are_the_mean_s_cost_and_the_mean_cost() -> None:
    nets = members(4)
    features, mask, target = batch(1)
    each = np.stack([forward(ARCH, net, features, mask) for net in nets], 1)  # (B, K, 3)
    mean_arch, mean_weights = stack_members(ARCH, nets, "mean")
    expected_arch, expected_weights = stack_members(ARCH, nets, "expected")
    of_mean = style_cost(mean_arch, mean_weights, features, mask, target)
    mean_of = style_cost(expected_arch, expected_weights, features, mask, target)
    np.testing.assert_allclose(of_mean, ((each.mean(1) - target) ** 2).mean(-1), rtol=1e-13)
    np.testing.assert_allclose(mean_of, ((each - target[:, None]) ** 2).mean((1, 2)), rtol=1e-13)
    # the mean cost is the mean's cost plus the members' variance (a third of its sum over V, A, D)
    np.testing.assert_allclose(mean_of - of_mean, each.var(1).mean(-1), rtol=1e-10)
    assert np.all(mean_of > of_mean)


def test_style_term_stacks_only_when_asked_and_only_an_ensemble() -> None:
    model = ensemble_model(3)
    target = VAD(0.5, -0.2, 0.1)
    first = style_term(model, target, 10.0)
    assert first.architecture.members == 1
    assert all(np.array_equal(first.weights[n], model.networks["vad"][n]) for n in first.weights)
    mean = style_term(model, target, 10.0, plan_with="mean")
    assert (mean.architecture.members, mean.architecture.combine) == (3, "mean")
    single = untrained_model(VacuumBot(), seed=1)
    alone = style_term(single, target, 10.0, plan_with="expected")
    assert alone.architecture.members == 1  # one network: nothing to combine
    with pytest.raises(InvalidInputError, match="plan with one of"):
        style_term(model, target, 10.0, plan_with="median")
    with pytest.raises(InvalidOptionError, match="--plan-with"):
        PlanSettings(plan_with="median")


def test_a_stored_architecture_is_always_one_network() -> None:
    stacked, _ = stack_members(ARCH, members(2))
    data = stacked.as_dict()
    assert data["members"] == 2
    assert Architecture.from_dict(data).members == 1  # files never declare a stacked network
    assert "members" not in ARCH.as_dict()  # single networks are stored as before
    with pytest.raises(ValueError, match="single kind 'vad'"):
        stack_members(default_architecture(VacuumBot(), "cost"), members(2))


def test_a_plan_with_the_ensemble_mean_differs_and_says_how_it_was_made() -> None:
    model = ensemble_model(3)
    robot = VacuumBot()
    task = robot.sample_task(np.random.default_rng(2))
    request = PlanRequest(task=task, target=QueryTarget(VAD(-0.9, 0.8, -0.7), "fear"))
    quick = {"base_iterations": 60, "style_iterations": 120}
    [alone] = plan("vacuumbot", [request], model, PlanSettings(**quick))
    [together] = plan("vacuumbot", [request], model, PlanSettings(plan_with="mean", **quick))
    assert "plan_with" not in alone.trajectory.meta
    assert together.trajectory.meta["plan_with"] == "mean"
    assert together.trajectory.meta["ensemble_members"] == 3
    assert together.trajectory.solve is not None and together.trajectory.solve.success
    assert np.abs(together.trajectory.controls - alone.trajectory.controls).max() > 1e-3
    # the recorded style cost is the ensemble mean's at the returned trajectory
    term = style_term(model, request.target.vad, 1.0, plan_with="mean")
    features = together.features[None]
    mask = np.ones(features.shape[:2], dtype=bool)
    recorded = together.trajectory.solve.style_cost
    cost = style_cost(term.architecture, term.weights, features, mask, term.target[None])[0]
    assert recorded == pytest.approx(cost, rel=1e-9)


@pytest.mark.slow  # two style NLPs on the release grid, one of them for a network twice as wide
def test_cassie_plans_with_an_ensemble_mean_inside_the_nlp() -> None:
    """The stacked network in CasADi (lifted pooling over its K H1 units) with a real IPOPT solve."""
    from robots.cassie import Cassie, CassieParameters
    from vadcli.optim.collocation import CollocationOptions, NLPCache, plan_collocation

    robot = Cassie(CassieParameters())
    architecture = default_architecture(robot)
    nets = [initial_weights(architecture, seed) for seed in (4, 5)]
    stacked, weights = stack_members(architecture, nets, "mean")
    target = np.array([0.8, -0.7, 0.6])
    task = robot.sample_task(np.random.default_rng(0))
    term = StyleTerm(stacked, weights, target, 1e5)
    cache = NLPCache()
    [together] = plan_collocation(robot, [task], [term], CollocationOptions(), cache=cache)
    [alone] = plan_collocation(
        robot, [task], [StyleTerm(architecture, nets[0], target, 1e5)], CollocationOptions(), cache=cache
    )
    assert together.solve is not None and together.solve.status == "converged" and together.solve.success
    # the recorded style cost is the stacked network's, which is the members' mean VAD's cost
    features = robot.features(together)[None]
    mask = np.ones(features.shape[:2], dtype=bool)
    each = np.stack([forward(architecture, net, features, mask)[0] for net in nets])
    assert together.solve.style_cost == pytest.approx(((each.mean(0) - target) ** 2).mean(), rel=1e-9)
    assert together.solve.style_cost < together.meta["base_solve"]["style_cost"]
    assert np.abs(together.states - alone.states).max() > 1e-4
    assert {key.architecture for key in cache.solvers if key.stage == "style"} == {stacked, architecture}


def test_comparison_lines_say_how_an_ensemble_planned() -> None:
    from vadcli.experiment_plot import line_labels

    older = {"teacher": "paper", "ensemble": 5, "plan": {"alpha": 1000.0}}  # written before plan_with
    first = {**older, "plan": {"alpha": 1000.0, "plan_with": "first"}}
    mean = {**older, "plan": {"alpha": 1000.0, "plan_with": "mean"}}
    assert line_labels([older, first], ["a", "b"]) == ["a", "b"]
    assert line_labels([first, mean], ["a", "b"]) == ["plans with member 0", "plans with the mean"]
    single = {"teacher": "paper", "ensemble": 1, "plan": {"plan_with": "first"}}
    assert line_labels([single, mean], ["a", "b"]) == [
        "K = 1, plans with member 0",
        "K = 5, plans with the mean",
    ]


def test_planning_with_the_mean_of_one_network_says_so_and_an_experiment_refuses_it() -> None:
    from vadcli.commands.experiment import RunSettings

    robot = VacuumBot()
    single = untrained_model(robot, seed=1)
    request = PlanRequest(
        task=robot.sample_task(np.random.default_rng(0)), target=QueryTarget(VAD(0.5, 0.5, 0.5), "")
    )
    report = WarningsReporter()
    quick = {"base_iterations": 10, "style_iterations": 10}
    [item] = plan("vacuumbot", [request], single, PlanSettings(plan_with="mean", **quick), report=report)  # type: ignore[arg-type]
    assert any("one network" in warning for warning in report.messages)
    assert "plan_with" not in item.trajectory.meta
    with pytest.raises(InvalidOptionError, match="add --ensemble K"):
        RunSettings(plan=PlanSettings(plan_with="mean"))
    assert RunSettings(plan=PlanSettings(plan_with="mean"), ensemble=3).plan.plan_with == "mean"
