"""Cassie: the model, the CasADi/IPOPT collocation with the style network inside, rendering and export.

The solves here are real IPOPT solves; one shared NLP cache keeps the builds to a handful.
"""

from __future__ import annotations

import csv
import json
import math

import casadi as ca
import numpy as np
import pytest
import torch
from PIL import Image

from robots.base import Robot, RobotSpec
from robots.cassie import Cassie, CassieParameters
from robots.cassie.model import (
    CONE_RADIUS,
    HULL_A,
    HULL_B,
    HULL_VERTICES,
    STATE_HIGH,
    STATE_LOW,
    _NumpyOps,
    hull_rows,
)
from vadcli.errors import InvalidInputError
from vadcli.model import casadi_net
from vadcli.model.style_net import Architecture, StyleNet, StyleTerm
from vadcli.optim.collocation import CollocationOptions, NLPCache, Transcription, plan_collocation
from vadcli.optim.collocation.solver import solve_record, status_name
from vadcli.registry import load_robot
from vadcli.render import cassie as render
from vadcli.types import Task, Trajectory

ROBOT = Cassie()
ARCHITECTURE = Architecture(feature_dim=12, waypoint_hidden=16, trajectory_hidden=32, kind="vad")
OPTIONS = CollocationOptions()


def random_network(seed: int = 0, kind: str = "vad") -> dict[str, np.ndarray]:
    torch.manual_seed(seed)
    return StyleNet(Architecture(12, 16, 32, kind)).weights()  # type: ignore[arg-type]


def tasks_with_equal_grid(count: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    first = ROBOT.sample_task(rng)
    found = [first]
    while len(found) < count:
        task = ROBOT.sample_task(rng)
        if ROBOT.intervals(task) == ROBOT.intervals(first):
            found.append(task)
    return found


@pytest.fixture(scope="module")
def cache() -> NLPCache:
    return NLPCache()


@pytest.fixture(scope="module")
def tasks() -> list:
    return tasks_with_equal_grid(2)


@pytest.fixture(scope="module")
def solved(cache: NLPCache, tasks: list) -> list[Trajectory]:
    """Task 0: base and style (sadness-like target); task 1: base only. One grid size."""
    style = StyleTerm(ARCHITECTURE, random_network(0), np.array([-0.972, -0.841, -0.964]), 1e5)
    return plan_collocation(ROBOT, [tasks[0], tasks[0], tasks[1]], [None, style, None], OPTIONS, cache=cache)


# ------------------------------------------------------------------------------------- model
def test_cassie_is_registered_and_is_a_robot() -> None:
    robot = load_robot("cassie")
    assert isinstance(robot, Cassie)
    assert isinstance(robot, Robot)
    assert robot.spec.backend == "casadi"
    assert robot.spec.network_hidden == (16, 32)
    assert len(robot.spec.feature_names) == 12
    assert len(robot.spec.state_names) == 12 and len(robot.spec.control_names) == 6


def test_hull_facets_describe_the_24_vertices() -> None:
    assert HULL_VERTICES.shape == (24, 3)
    assert np.all(HULL_VERTICES @ HULL_A.T - HULL_B <= 1e-9)
    centre = HULL_VERTICES.mean(axis=0)
    assert np.all(HULL_A @ centre - HULL_B < -0.01)

    def inside(forward: float, lateral: float, height: float) -> bool:
        state = np.zeros((12, 1))
        state[2], state[3], state[4] = height, forward, lateral
        return bool(np.all(np.concatenate(hull_rows(state, _NumpyOps)) <= 0))

    assert inside(1.0, 0.0, 0.95)
    assert not inside(1.2, 0.0, 0.9)  # faster than the library at that height
    assert not inside(0.2, 0.0, 0.68)  # below the lowest walking height
    assert not inside(0.0, 0.3, 1.0)  # sideways at full height


def test_sampler_follows_the_release_and_tasks_are_json() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        task = ROBOT.sample_task(rng)
        goal, cones = ROBOT.goal(task), ROBOT.cones(task)
        assert 1.5 <= np.linalg.norm(goal) <= 1.5 * math.sqrt(2) + 1e-9
        assert np.all(np.abs(cones) <= 1.5)
        assert np.all(np.linalg.norm(cones - goal, axis=1) >= 0.5625)
        assert np.all(np.linalg.norm(cones, axis=1) >= 0.75)
        assert np.linalg.norm(cones[0] - cones[1]) >= 1.5
        again = type(task).from_json(task.to_json())
        assert again == task and json.loads(task.to_json())["params"]["goal"] == list(goal)
        steps = ROBOT.intervals(task)
        assert steps % 6 == 0 and 78 <= steps <= 102
        t_min, t_max = ROBOT.time_bounds(task)
        assert t_min == pytest.approx(0.5 + np.linalg.norm(goal)) and t_max == pytest.approx(4 * t_min)


@pytest.mark.parametrize(
    "params",
    [
        {"goal": [1.0], "cones": [[0.0, 1.0], [1.0, 0.0]]},
        {"goal": [float("nan"), 1.0], "cones": [[0.0, 1.0], [1.0, 0.0]]},
        {"goal": [1.0, 1.0], "cones": [[0.0, 1.0]]},
        {"goal": [1.0, 1.0]},
        {"goal": [0.0, 0.0], "cones": [[0.0, 1.0], [1.0, 0.0]]},
    ],
)
def test_bad_tasks_are_rejected(params: dict) -> None:
    with pytest.raises(InvalidInputError):
        ROBOT.validate_task(Task(robot="cassie", params=params))


def test_initial_guess_is_dynamically_consistent_and_finite_in_the_nlp(cache: NLPCache, tasks: list) -> None:
    guess = ROBOT.initial_guess(tasks[0])
    values = ROBOT.constraint_values(guess)
    assert values["dynamics"].max() < 1e-9
    assert values["start"].max() == 0.0
    problem = cache.get(ROBOT, guess.steps, ARCHITECTURE, OPTIONS, "style").transcription
    weights = casadi_net.flatten_weights(ARCHITECTURE, random_network(0))
    lifted, shift = problem.lifted_start(ROBOT.features(guess), weights)
    parameters = problem.parameters(
        ROBOT.task_vector(tasks[0]), 1e5, np.array([0.5, -0.5, 0.2]), weights, shift
    )
    out = problem.evaluate(x=problem.pack(guess, lifted), p=parameters)
    for name in ("f", "g", "grad_f"):
        assert np.all(np.isfinite(np.asarray(out[name]))), name


def test_simulated_human_signs() -> None:
    task = tasks_with_equal_grid(1)[0]
    steps = 30
    slow = np.zeros((steps + 1, 12))
    slow[:, 2] = 0.8
    fast = slow.copy()
    fast[:, 2] = 0.95
    fast[:, 3] = 0.8
    lean = slow.copy()
    lean[:, 7] = math.radians(8)
    make = lambda s: Trajectory(task=task, states=s, controls=np.zeros((steps, 6)), dts=np.full(steps, 0.05))  # noqa: E731
    v_slow, v_fast, v_lean = (ROBOT.perceive(make(s)) for s in (slow, fast, lean))
    assert v_fast.dominance > v_slow.dominance and v_fast.arousal > v_slow.arousal
    assert v_slow.dominance == pytest.approx(-0.5) and v_slow.arousal == pytest.approx(-1.0)
    assert v_lean.valence == pytest.approx(-0.8) and v_slow.valence == 0.0


# -------------------------------------------------------------------------------- the solves
def test_base_solve_converges_reaches_the_goal_and_violates_nothing(solved: list[Trajectory]) -> None:
    for trajectory in (solved[0], solved[2]):
        record = trajectory.solve
        assert record is not None
        assert record.status == "converged" and record.success
        assert record.iterations > 0 and record.wall_time_s > 0
        assert ROBOT.success_error(trajectory) <= 0.0
        assert np.linalg.norm(trajectory.states[-1, :2] - ROBOT.goal(trajectory.task)) <= 0.05
        assert ROBOT.constraint_violation(trajectory) <= 1e-6 and record.constraint_violation <= 1e-6
        t_min, t_max = ROBOT.time_bounds(trajectory.task)
        assert t_min - 1e-9 <= trajectory.duration_s <= t_max + 1e-9
        assert trajectory.states.shape == (trajectory.steps + 1, 12) and trajectory.controls.shape[1] == 6
        assert np.allclose(trajectory.dts, trajectory.dts[0])
        assert np.all(trajectory.states[1:] >= STATE_LOW - 1e-6) and np.all(
            trajectory.states[1:] <= STATE_HIGH + 1e-6
        )
        cones = ROBOT.cones(trajectory.task)
        distances = np.linalg.norm(trajectory.states[:, None, :2] - cones[None], axis=2)
        assert distances.min() >= CONE_RADIUS - 1e-6
        assert trajectory.meta["base_solve"]["status"] == "converged"


def test_the_nlp_is_built_once_per_grid_size(cache: NLPCache, solved: list[Trajectory], tasks: list) -> None:
    steps = ROBOT.intervals(tasks[0])
    stages = [key.stage for key in cache.solvers if key.steps == steps]
    assert stages.count("base") == 1 and stages.count("style") == 1
    builds = cache.builds
    plan_collocation(ROBOT, [tasks[1]], [None], OPTIONS, cache=cache)
    assert cache.builds == builds


def test_style_solve_lowers_the_style_cost(solved: list[Trajectory]) -> None:
    styled = solved[1]
    record = styled.solve
    assert record is not None and record.success and record.status == "converged"
    base_cost = styled.meta["base_solve"]["style_cost"]
    assert record.style_cost < base_cost - 1e-3
    assert styled.target is not None and styled.target.valence == pytest.approx(-0.972)
    assert styled.meta["alpha"] == 1e5
    # The reported style cost is the torch network's at the returned trajectory.
    net = StyleNet.from_weights(ARCHITECTURE, random_network(0))
    features = torch.as_tensor(ROBOT.features(styled))[None]
    torch_cost = net.style_cost(
        features,
        torch.ones(features.shape[:2], dtype=torch.bool),
        torch.tensor([[-0.972, -0.841, -0.964]], dtype=torch.float64),
    )
    assert float(torch_cost.detach()) == pytest.approx(record.style_cost, rel=1e-9)
    assert not np.allclose(styled.states, solved[0].states)


def test_numpy_base_cost_matches_the_nlp_objective(solved: list[Trajectory]) -> None:
    record = solved[0].solve
    assert record is not None
    assert ROBOT.base_cost(solved[0]) == pytest.approx(record.objective, rel=1e-9)


def test_a_sep_cost_network_is_minimised_too(cache: NLPCache, tasks: list) -> None:
    architecture = Architecture(12, 16, 32, "cost")
    style = StyleTerm(architecture, random_network(1, "cost"), None, 1e5)
    result = plan_collocation(ROBOT, [tasks[1]], [style], OPTIONS, cache=cache)[0]
    assert result.solve is not None and result.solve.success and result.target is None
    assert result.solve.style_cost < result.meta["base_solve"]["style_cost"]


def test_features_are_normalised_and_match_the_casadi_expression(solved: list[Trajectory]) -> None:
    for trajectory in solved:
        features = ROBOT.features(trajectory)
        assert features.shape == (trajectory.steps, 12)
        assert np.abs(features).max() <= 1.5
        waypoints = ca.DM(trajectory.states[1:].T)
        symbolic = np.asarray(ROBOT.casadi_features(waypoints, ca.DM(trajectory.dts[0])))
        assert np.allclose(symbolic, features, atol=1e-12)


def test_an_infeasible_task_is_flagged_not_passed_off(cache: NLPCache, tasks: list) -> None:
    goal = ROBOT.goal(tasks[0])
    cones = [goal.tolist(), (-goal).tolist()]  # the goal is the centre of a cone
    impossible = ROBOT.make_task(goal, cones)
    result = plan_collocation(ROBOT, [impossible], [None], OPTIONS, cache=cache)[0]
    assert result.solve is not None and not result.solve.success
    assert ROBOT.success_error(result) > 0.0


def test_an_iteration_capped_solve_is_flagged(cache: NLPCache, tasks: list) -> None:
    capped = CollocationOptions(max_iter_base=1)
    result = plan_collocation(ROBOT, [tasks[1]], [None], capped, cache=cache)[0]
    assert result.solve is not None
    assert result.solve.status == "max_iterations" and not result.solve.success
    assert result.solve.iterations == 1


class LineRobot:
    """A point mass on a line (2 states, 1 control, task vector [start p, start v, goal]): a robot of
    other sizes than Cassie's, to show that the transcription reads its sizes from the robot."""

    spec = RobotSpec(
        name="line",
        backend="casadi",
        state_names=("p", "v"),
        control_names=("a",),
        feature_names=("v", "dt"),
        dt_bounds_s=(0.01, 1.0),
        nominal_dt_s=0.1,
        network_hidden=(4, 8),
    )
    parameters = ()
    task_vector_names = ("start_p", "start_v", "goal")
    state_low = np.array([-10.0, -2.0])
    state_high = np.array([10.0, 2.0])
    control_bound = 5.0
    steps = 10
    max_speed = 1.5

    def task(self, goal: float) -> Task:
        return Task(robot="line", params={"goal": goal})

    def validate_task(self, task: Task) -> None:
        if task.robot != "line":
            raise InvalidInputError(f"not a line task: {task}")

    def intervals(self, task: Task) -> int:
        return self.steps

    def time_bounds(self, task: Task) -> tuple[float, float]:
        return 1.0, 4.0

    def task_vector(self, task: Task) -> np.ndarray:
        return np.array([0.0, 0.0, float(task.params["goal"])])

    def initial_guess(self, task: Task) -> Trajectory:
        steps = self.steps
        return Trajectory(task, np.zeros((steps + 1, 2)), np.zeros((steps, 1)), np.full(steps, 0.2))

    def features(self, trajectory: Trajectory) -> np.ndarray:
        return np.stack([trajectory.states[1:, 1], trajectory.dts / 0.1], axis=1)

    def success_error(self, trajectory: Trajectory) -> float:
        return abs(float(trajectory.states[-1, 0]) - float(trajectory.task.params["goal"])) - 0.01

    def constraint_violation(self, trajectory: Trajectory) -> float:
        states, u, dt = trajectory.states, trajectory.controls[:, 0], trajectory.dts
        p, v = states[:-1, 0], states[:-1, 1]
        residual = np.concatenate([states[1:, 0] - p - dt * v - 0.5 * dt**2 * u, states[1:, 1] - v - dt * u])
        return max(0.0, float(np.abs(residual).max()), float(np.max(np.abs(states[1:, 1]) - self.max_speed)))

    def casadi_dynamics(self, knots: ca.SX, controls: ca.SX, dt: ca.SX) -> ca.SX:
        before, after = knots[:, :-1], knots[:, 1:]
        return ca.vertcat(
            after[0, :] - before[0, :] - dt * before[1, :] - 0.5 * dt**2 * controls,
            after[1, :] - before[1, :] - dt * controls,
        )

    def casadi_inequalities(self, knots: ca.SX, task_vector: ca.SX) -> dict[str, ca.SX]:
        return {"speed": knots[1, 1:] ** 2 - self.max_speed**2}

    def casadi_base_cost(self, duration: ca.SX, knots: ca.SX, controls: ca.SX, task_vector: ca.SX) -> ca.SX:
        dt = duration / controls.shape[1]
        return (
            dt * ca.sumsqr(controls)
            + 1e6 * (knots[0, -1] - task_vector[2]) ** 2
            + 1e2 * knots[1, -1] ** 2
            + duration
        )

    def casadi_features(self, waypoints: ca.SX, dt: ca.SX) -> ca.SX:
        return ca.vertcat(waypoints[1, :], ca.repmat(dt / 0.1, 1, waypoints.shape[1])).T


LINE = LineRobot()
LINE_ARCHITECTURE = Architecture(feature_dim=2, waypoint_hidden=4, trajectory_hidden=8, kind="vad")


@pytest.mark.parametrize(
    ("robot", "architecture"),
    [(Cassie(CassieParameters(phases=2)), ARCHITECTURE), (LINE, LINE_ARCHITECTURE)],
    ids=["cassie", "line"],
)
def test_the_transcription_takes_its_sizes_from_the_robot(robot, architecture: Architecture) -> None:
    states, controls = len(robot.spec.state_names), len(robot.spec.control_names)
    task = LINE.task(1.0) if robot is LINE else robot.sample_task(np.random.default_rng(0))
    task_vector = robot.task_vector(task)
    guess = robot.initial_guess(task)
    steps = guess.steps
    for network in (None, architecture):
        transcription = Transcription(robot, steps, network)
        width = network.waypoint_hidden if network else 0
        weights = np.zeros(casadi_net.weight_count(network) if network else 0)
        assert (transcription.dimensions.states, transcription.dimensions.controls) == (states, controls)
        assert transcription.dimensions.task == len(robot.task_vector_names) == task_vector.size
        assert transcription.n_decision == 1 + steps * (states + controls) + 2 * width
        assert transcription.n_equalities == steps * states + 2 * width
        low, high = transcription.bounds(robot.time_bounds(task))
        assert low.shape == high.shape == (transcription.n_decision,)
        parameters = transcription.parameters(task_vector, 0.0, np.zeros(3), weights, np.zeros(width))
        assert parameters.size == transcription.nlp["p"].numel()
        again = transcription.unpack(transcription.pack(guess), task, parameters)
        assert np.array_equal(again.states, guess.states) and np.array_equal(again.controls, guess.controls)
        assert np.allclose(again.dts, guess.dts)
    with pytest.raises(ValueError, match="task vector"):
        transcription.parameters(task_vector[:-1], 0.0, np.zeros(3), weights, np.zeros(width))


def test_a_robot_of_other_sizes_is_planned_base_and_style() -> None:
    torch.manual_seed(0)
    weights = StyleNet(LINE_ARCHITECTURE).weights()
    style = StyleTerm(LINE_ARCHITECTURE, weights, np.array([0.5, -0.5, 0.5]), 10.0)
    task = LINE.task(1.0)
    base, styled = plan_collocation(LINE, [task, task], [None, style], OPTIONS, cache=NLPCache())
    for trajectory in (base, styled):
        assert trajectory.solve is not None
        assert trajectory.solve.status == "converged" and trajectory.solve.success
        assert trajectory.states.shape == (LINE.steps + 1, 2) and trajectory.controls.shape == (LINE.steps, 1)
        assert np.array_equal(trajectory.states[0], LINE.task_vector(task)[:2])
    assert styled.solve is not None and styled.solve.style_cost < styled.meta["base_solve"]["style_cost"]


@pytest.mark.parametrize(
    ("robot", "steps", "feature_dim", "hidden"),
    [(ROBOT, 12, 12, (16, 32)), (LINE, 10, 2, (4, 8))],
    ids=["cassie", "line"],
)
def test_pool_derivatives_match_casadi_automatic_derivatives(
    robot, steps: int, feature_dim: int, hidden: tuple[int, int]
) -> None:
    for kind in ("vad", "cost"):
        architecture = Architecture(feature_dim, *hidden, kind)  # type: ignore[arg-type]
        transcription = Transcription(robot, steps, architecture)
        nlp = transcription.nlp
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", nlp["g"].numel())
        lagrangian = lam_f * nlp["f"] + ca.dot(lam_g, nlp["g"])
        reference = ca.Function(
            "h",
            [nlp["x"], nlp["p"], lam_f, lam_g],
            [ca.triu(ca.hessian(lagrangian, nlp["x"])[0]), ca.jacobian(nlp["g"], nlp["x"])],
        )
        rng = np.random.default_rng(1)
        x = 0.3 * rng.normal(size=transcription.n_decision)
        x[-hidden[0] :] = rng.uniform(1.0, 5.0, hidden[0])
        p = rng.normal(size=nlp["p"].numel())
        lam = rng.normal(size=nlp["g"].numel())
        hessian, jacobian = (np.asarray(value) for value in reference(x, p, 0.7, lam))
        ours = np.asarray(transcription.derivatives["hess_lag"](x, p, 0.7, lam))
        assert np.abs(ours - hessian).max() <= 1e-12 * max(1.0, np.abs(hessian).max())
        ours = np.asarray(transcription.derivatives["jac_g"](x, p)[1])
        assert np.abs(ours - jacobian).max() <= 1e-12 * max(1.0, np.abs(jacobian).max())


class _Checked:
    """A robot stand-in whose numpy checks of the returned trajectory give fixed values."""

    def __init__(self, violation: float = 0.0, success_error: float = -1.0) -> None:
        self.violation, self.error = violation, success_error

    def constraint_violation(self, trajectory: Trajectory) -> float:
        return self.violation

    def success_error(self, trajectory: Trajectory) -> float:
        return self.error


CONVERGED = {"return_status": "Solve_Succeeded", "success": True, "iter_count": 7}
CAPPED = {"return_status": "Maximum_Iterations_Exceeded", "success": False, "iter_count": 3}


@pytest.mark.parametrize(
    ("robot", "stats", "finite", "status"),
    [
        (_Checked(), CAPPED, True, "max_iterations"),
        (_Checked(), CONVERGED, False, "converged"),  # not finite: the warm start came back
        (_Checked(violation=2e-6), CONVERGED, True, "converged"),
        (_Checked(success_error=0.01), CONVERGED, True, "converged"),  # the goal was missed
        (_Checked(), {}, True, "unknown"),
    ],
    ids=["capped", "not-finite", "violated", "goal-missed", "no-stats"],
)
def test_the_solver_never_reports_a_failure_as_a_success(robot, stats, finite: bool, status: str) -> None:
    trajectory = LINE.initial_guess(LINE.task(1.0))
    record = solve_record(robot, trajectory, stats, 1.0, 0.1, iterate_finite=finite, style_cost=float("nan"))
    assert record.status == status and not record.success
    assert record.constraint_violation == robot.violation and record.iterations == stats.get("iter_count", 0)
    good = solve_record(_Checked(), trajectory, CONVERGED, 1.0, 0.1, iterate_finite=True, style_cost=0.5)
    assert good.success and good.status == "converged" and good.style_cost == 0.5


def test_only_solve_succeeded_is_called_converged() -> None:
    assert status_name("Solve_Succeeded") == "converged"
    others = ("Solved_To_Acceptable_Level", "Maximum_Iterations_Exceeded", "Infeasible_Problem_Detected")
    assert [status_name(s) for s in others] == ["acceptable", "max_iterations", "infeasible"]
    assert status_name("User_Requested_Stop") == "user_requested_stop"  # unknown: IPOPT's, lower-cased


# ------------------------------------------------------------------------ casadi-torch parity
@pytest.mark.parametrize("kind", ["vad", "cost"])
def test_casadi_network_matches_torch_values_and_gradients(kind: str) -> None:
    architecture = Architecture(12, 16, 32, kind)  # type: ignore[arg-type]
    rng = np.random.default_rng(7)
    net = StyleNet(architecture)
    weights = {name: 0.8 * rng.normal(size=shape) for name, shape in architecture.parameter_shapes().items()}
    net = StyleNet.from_weights(architecture, weights)
    flat = casadi_net.flatten_weights(architecture, weights)
    assert flat.size == casadi_net.weight_count(architecture)
    steps = 23
    function = casadi_net.casadi_style_function(architecture, steps)
    features_sym = ca.SX.sym("f", steps, 12)
    weights_sym = ca.SX.sym("w", flat.size)
    target_sym = ca.SX.sym("e", 3)
    cost = function(features_sym, weights_sym, target_sym)
    gradient = ca.Function(
        "g", [features_sym, weights_sym, target_sym], [ca.jacobian(cost, ca.vec(features_sym))]
    )
    for trial in range(3):
        features = 1.5 * rng.normal(size=(steps, 12)) + (
            5.0 if trial == 2 else 0.0
        )  # last: large activations
        target = rng.uniform(-1, 1, size=3)
        x = torch.tensor(features, requires_grad=True)
        value = net.style_cost(
            x[None],
            torch.ones(1, steps, dtype=torch.bool),
            torch.tensor(target)[None] if kind == "vad" else None,
        )
        value.sum().backward()
        ours = float(function(features, flat, target))
        assert ours == pytest.approx(float(value.detach()), rel=1e-9, abs=1e-9)
        jac = np.asarray(gradient(features, flat, target)).reshape(12, steps).T
        assert x.grad is not None
        assert np.abs(jac - x.grad.numpy()).max() <= 1e-9 * max(1.0, np.abs(x.grad.numpy()).max())
    output = casadi_net.casadi_output_function(architecture, steps)
    features = rng.normal(size=(steps, 12))
    expected = net(torch.tensor(features)[None], torch.ones(1, steps, dtype=torch.bool))[0].detach().numpy()
    assert np.allclose(np.asarray(output(features, flat)).reshape(-1), expected, atol=1e-12)


def test_flatten_weights_rejects_wrong_shapes() -> None:
    weights = random_network(0)
    weights["waypoint.weight"] = weights["waypoint.weight"][:, :5]
    with pytest.raises(InvalidInputError):
        casadi_net.flatten_weights(ARCHITECTURE, weights)


# ---------------------------------------------------------------------------- render, export
def test_csv_and_motion_csv_have_the_documented_layout(solved: list[Trajectory], tmp_path) -> None:
    trajectory = solved[1]
    path = render.export_csv(trajectory, tmp_path / "pelvis.csv")
    with path.open() as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == list(render.CSV_COLUMNS) and len(rows[0]) == 13
    assert len(rows) == trajectory.steps + 2
    assert np.allclose(np.array(rows[1:], dtype=float)[:, 1:], trajectory.states, atol=1e-6)

    path = render.export_motion_csv(trajectory, tmp_path / "motion.csv")
    with path.open() as handle:
        motion = np.array(list(csv.reader(handle)), dtype=float)
    assert motion.shape == (21, trajectory.steps + 1)
    assert np.allclose(motion[0], trajectory.times, atol=1e-8)
    assert np.allclose(motion[1:7].T, trajectory.states[:, [0, 1, 2, 6, 7, 8]], atol=1e-8)
    for leg in (7, 14):
        assert np.all(motion[leg + 4] == 0.0)  # knee-to-shin
        assert np.allclose(motion[leg + 5], math.radians(13) - motion[leg + 3])  # ankle = 13 deg - knee
        assert np.all((motion[leg + 3] < -0.3) & (motion[leg + 3] > -3.0))  # knee inside Cassie's range


def test_gif_and_strip_read_back(solved: list[Trajectory], tmp_path) -> None:
    trajectory = solved[1]
    gif = render.write_gif(trajectory, tmp_path / "walk.gif", caption="sad?", fps=4, size=(240, 120))
    with Image.open(gif) as image:
        assert getattr(image, "n_frames", 1) > 1
        assert image.size == (240, 120)
    strip = render.write_strip(trajectory, tmp_path / "walk.png", frames=3, caption="strip", size=(200, 100))
    with Image.open(strip) as image:
        assert image.size[0] == 200 and image.size[1] > 3 * 100
    frame = render.draw_frame(trajectory, 1.0, size=(160, 80))
    assert frame.size == (160, 80)
    gait = render.Gait(trajectory)
    for t in np.linspace(0.0, trajectory.duration_s, 15):
        pose = gait.pose(float(t))
        assert np.all(np.linalg.norm(pose.knees - pose.hips, axis=1) == pytest.approx(render.THIGH, abs=1e-6))
        assert np.all(pose.feet[:, 2] >= 0.0)
