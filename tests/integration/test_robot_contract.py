"""The contract every registered robot keeps: built-in ones and any installed through ``vad.robots``.

Each test runs once per name in ``robot_names()``, so a robot registered later (a plug-in package in the
same environment) is checked too:
``pytest tests/integration/test_robot_contract.py -k pointmass`` runs the contract
on the robot called ``pointmass`` alone. A robot's parts are reached through its registry entry only
(the planner it names decides which protocol its mathematics must offer); no test knows a robot by name.

One planned trajectory per robot (the robot's untrained network, one sampled task, modest iteration
caps) is shared by the tests through a module-scoped fixture.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image, ImageChops

from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.exports import write_gif_for, write_strip_for, write_waypoints_csv
from vadcli.model.records import untrained_model
from vadcli.planning import PlanRequest, PlanSettings, plan, sample_tasks
from vadcli.queries import QueryTarget
from vadcli.registry import (
    RobotEntry,
    TaskOption,
    check_robot_name,
    entry_for,
    load_robot,
    resolve,
    robot_entry,
    robot_names,
)
from vadcli.render.common import STRIP_GAP
from vadcli.session.model import ModelRecord, StoredTrajectory
from vadcli.types import VAD, Task, Trajectory

SETTINGS = PlanSettings(base_iterations=30, style_iterations=30)
"""Caps that every built-in robot's plan meets (Cassie's IPOPT solve converges in about 28 iterations)."""
TASK_SEED = 3
MODEL_SEED = 0
TARGET = QueryTarget(VAD(0.5, -0.3, 0.4), "contract")
ORIGIN, ROUND = "generate", 2
"""Not the defaults of PlanRequest, so that the test sees them carried into the stored trajectory."""
BACKEND_OF_PLANNER = {"shooting": "torch", "collocation": "casadi"}
RENDERER_PARTS = ("draw_frame", "frames", "write_gif", "write_strip", "BAND_RGB", "BAND_SHARE")
"""What vad's pictures use from a renderer module (exports, the labeller's video and terminal views)."""


@dataclass(frozen=True)
class Planned:
    entry: RobotEntry
    robot: Any
    task: Task
    model: ModelRecord
    item: StoredTrajectory

    @property
    def trajectory(self) -> Trajectory:
        return self.item.trajectory


@pytest.fixture(scope="module", params=robot_names())
def name(request: pytest.FixtureRequest) -> str:
    robot_name: str = request.param
    return robot_name


@pytest.fixture(scope="module")
def planned(name: str) -> Planned:
    entry = entry_for(name)
    robot = entry.load()
    task = sample_tasks(robot, [TASK_SEED])[0]
    model = untrained_model(robot, MODEL_SEED)
    request = PlanRequest(task, TARGET, origin=ORIGIN, round=ROUND)
    [item] = plan(name, [request], model, SETTINGS)
    return Planned(entry, robot, task, model, item)


# ------------------------------------------------------------------------------------- registry
def test_the_registry_finds_the_robot_by_its_name(name: str) -> None:
    entry = entry_for(name)
    robot = load_robot(name)
    assert entry.name == name == robot.spec.name
    assert check_robot_name(name) == name
    assert robot_entry(robot) == entry
    assert load_robot(name) is robot, "one instance of a robot per process"
    assert BACKEND_OF_PLANNER[entry.planner] == robot.spec.backend


def test_the_style_weight_unit_is_positive(planned: Planned) -> None:
    unit = planned.entry.alpha_unit
    assert math.isfinite(unit) and unit > 0
    assert planned.trajectory.meta["alpha"] == pytest.approx(SETTINGS.alpha * unit)


def test_the_renderer_has_every_part_vad_draws_with(planned: Planned) -> None:
    module = planned.entry.renderer_module()
    if module is None:
        assert planned.entry.renderer is None
        return
    missing = [part for part in RENDERER_PARTS if not hasattr(module, part)]
    assert missing == [], f"renderer {planned.entry.renderer} lacks {missing}"
    assert len(tuple(module.BAND_RGB)) == 3 and 0 < float(module.BAND_SHARE) < 1


# ----------------------------------------------------------------------------------------- spec
def test_the_spec_is_consistent(name: str) -> None:
    spec = load_robot(name).spec
    for names in (spec.state_names, spec.control_names, spec.feature_names):
        assert len(names) > 0 and len(set(names)) == len(names), names
        assert all(isinstance(n, str) and n for n in names)
    low, high = spec.dt_bounds_s
    assert 0 < low <= spec.nominal_dt_s <= high
    assert len(spec.network_hidden) == 2
    assert all(isinstance(size, int) and size > 0 for size in spec.network_hidden)
    assert json.loads(json.dumps(spec.as_dict())) == spec.as_dict(), "stored verbatim in session files"
    # The widths on the robot's warm start (no planning needed to see a mismatch).
    robot = load_robot(name)
    warm_start = _unoptimised(entry_for(name), robot, sample_tasks(robot, [TASK_SEED])[0])
    assert warm_start.states.shape[1] == len(spec.state_names)
    assert warm_start.controls.shape[1] == len(spec.control_names)
    assert robot.features(warm_start).shape == (warm_start.steps, len(spec.feature_names))


def test_features_and_states_have_the_widths_the_spec_names(planned: Planned) -> None:
    spec = planned.robot.spec
    trajectory = planned.trajectory
    steps = trajectory.steps
    assert trajectory.states.shape == (steps + 1, len(spec.state_names))
    assert trajectory.controls.shape == (steps, len(spec.control_names))
    features = planned.robot.features(trajectory)
    assert features.shape == (steps, len(spec.feature_names))
    assert np.all(np.isfinite(features))


def test_the_feature_symmetries_keep_the_features_shape(planned: Planned) -> None:
    """A robot with ``feature_symmetries`` (optional) maps features to the same number of copies for
    every motion, each finite, as wide as the features, and leaves its input alone."""
    from robots.base import Symmetric

    symmetries = getattr(planned.robot, "feature_symmetries", None)
    assert isinstance(planned.robot, Symmetric) == (symmetries is not None)
    if symmetries is None:
        return  # the attribute is optional: such a robot trains without --augment
    motions = [planned.trajectory, _unoptimised(planned.entry, planned.robot, planned.task)]
    for name, transform in symmetries.items():
        counts = set()
        for motion in motions:
            features = planned.robot.features(motion)
            before = features.copy()
            copies = transform(features)
            np.testing.assert_array_equal(features, before)
            counts.add(len(copies))
            for copy in copies:
                assert copy.ndim == 2 and copy.shape[1] == features.shape[1] and len(copy) > 0, name
                assert np.all(np.isfinite(copy)), name
        assert len(counts) == 1 and counts.pop() > 0, name


# ---------------------------------------------------------------------------------------- tasks
def test_the_task_sampler_is_deterministic(name: str) -> None:
    robot = load_robot(name)
    first = robot.sample_task(np.random.default_rng(TASK_SEED))
    again = robot.sample_task(np.random.default_rng(TASK_SEED))
    other = robot.sample_task(np.random.default_rng(TASK_SEED + 1))
    assert first.robot == name
    assert first.to_json() == again.to_json()
    assert dict(first.params) != dict(other.params)
    assert Task.from_json(first.to_json()).params == first.params, "task params are JSON"
    [seeded] = sample_tasks(robot, [TASK_SEED])
    assert seeded.seed == TASK_SEED and dict(seeded.params) == dict(first.params)


def test_validate_task_accepts_sampled_tasks_and_rejects_others(name: str) -> None:
    robot = load_robot(name)
    rng = np.random.default_rng(7)
    for _ in range(5):
        robot.validate_task(robot.sample_task(rng))
    own = robot.sample_task(rng)
    with pytest.raises(InvalidInputError):
        robot.validate_task(Task(robot=f"not-{name}", params=own.params))
    for other in robot_names():
        if other == name:
            continue
        foreign = load_robot(other).sample_task(np.random.default_rng(0))
        with pytest.raises(InvalidInputError):
            robot.validate_task(foreign)


def _option_text(option: TaskOption, value: Any) -> str:
    """A task value as a person types it on the command line."""
    if option.kind == "number":
        return repr(float(value))
    return ",".join(repr(float(v)) for v in np.asarray(value, dtype=np.float64).reshape(-1))


def test_the_task_options_make_a_valid_task(planned: Planned) -> None:
    entry, robot, sampled = planned.entry, planned.robot, planned.task
    assert entry.make_task({}) is None
    with pytest.raises(InvalidOptionError, match="not a task option"):
        entry.make_task({"no-such-option": "1"})
    if not entry.task_options:
        return
    # Every task option's parameter is a parameter of the robot's tasks: a sampled task can be typed in.
    values = {o.flag: _option_text(o, sampled.params[o.parameter]) for o in entry.task_options}
    made = entry.make_task(values, seed=11)
    assert made is not None and made.robot == entry.name and made.seed == 11
    robot.validate_task(made)
    for option in entry.task_options:
        np.testing.assert_allclose(
            np.asarray(made.params[option.parameter], dtype=np.float64),
            np.asarray(sampled.params[option.parameter], dtype=np.float64),
        )
    if len(entry.task_options) > 1:
        first = entry.task_options[0].flag
        with pytest.raises(InvalidOptionError, match="missing"):
            entry.make_task({first: values[first]})


# ------------------------------------------------------------------------- dynamics and features
def test_the_dynamics_and_features_have_their_shapes(planned: Planned) -> None:
    if planned.entry.planner == "shooting":
        _check_torch_robot(planned)
    else:
        _check_collocation_robot(planned)


def _check_torch_robot(planned: Planned) -> None:
    import torch

    robot, task, entry = planned.robot, planned.task, planned.entry
    spec = robot.spec
    states_width, controls_width = len(spec.state_names), len(spec.control_names)
    assert len(robot.control_time_exponents) == controls_width
    assert len(robot.success_projection_weights) == controls_width
    steps = robot.horizon(task)
    controls = np.asarray(robot.initial_controls(task), dtype=np.float64)
    assert controls.shape == (steps, controls_width) and np.all(np.isfinite(controls))
    initial = torch.as_tensor(np.asarray(robot.initial_state(task), dtype=np.float64))[None]
    assert initial.shape == (1, states_width)
    dt = torch.tensor([spec.nominal_dt_s], dtype=torch.float64)
    # One padding step at the end: inactive steps leave the state unchanged.
    padded = torch.cat([torch.as_tensor(controls)[None], torch.ones(1, 1, controls_width)], 1)
    active = torch.ones(1, steps + 1, dtype=torch.bool)
    active[0, -1] = False
    states = robot.rollout(initial, padded.double(), dt, active)
    assert states.shape == (1, steps + 2, states_width)
    assert torch.equal(states[0, 0], initial[0])
    assert torch.equal(states[0, -1], states[0, -2])
    states = states[:, : steps + 1]

    trajectory = Trajectory(
        task=task, states=states[0].numpy(), controls=controls, dts=np.full(steps, spec.nominal_dt_s)
    )
    task_tensor = robot.task_tensor([task])
    torch_features = robot.torch_features(states, dt, task_tensor)
    assert torch_features.shape == (1, steps, len(spec.feature_names))
    np.testing.assert_allclose(torch_features[0].numpy(), robot.features(trajectory), atol=1e-9)
    error = robot.torch_success_error(states[:, -1], task_tensor)
    assert error.shape == (1,)
    assert float(error[0]) == pytest.approx(robot.success_error(trajectory), abs=1e-9)
    cost = robot.torch_base_cost(torch.as_tensor(controls)[None], active[:, :steps])
    assert cost.shape == (1,) and math.isfinite(float(cost[0]))

    # The planned trajectory: the torch features are the stored (numpy) ones.
    result = planned.trajectory
    result_states = torch.as_tensor(result.states)[None]
    result_dt = torch.tensor([result.dts[0]], dtype=torch.float64)
    np.testing.assert_allclose(
        robot.torch_features(result_states, result_dt, task_tensor)[0].numpy(),
        planned.item.features,
        atol=1e-9,
    )
    if entry.rollout is not None:  # the fast rollout computes the robot's own dynamics
        fast, _ = resolve(entry.rollout)(robot)
        np.testing.assert_allclose(
            fast(initial, torch.as_tensor(controls)[None], dt, active[:, :steps]).numpy(),
            states.numpy(),
            atol=1e-9,
        )


def _check_collocation_robot(planned: Planned) -> None:
    import casadi as ca

    robot, task = planned.robot, planned.task
    spec = robot.spec
    states_width, controls_width = len(spec.state_names), len(spec.control_names)
    intervals = robot.intervals(task)
    guess = robot.initial_guess(task)
    assert guess.states.shape == (intervals + 1, states_width)
    assert guess.controls.shape == (intervals, controls_width)
    vector = np.asarray(robot.task_vector(task))
    assert vector.shape == (len(robot.task_vector_names),)
    np.testing.assert_allclose(
        guess.states[0], vector[:states_width], err_msg="the task vector starts at X_0"
    )
    low, high = robot.time_bounds(task)
    assert 0 < low <= guess.duration_s <= high
    residual = np.asarray(
        robot.casadi_dynamics(ca.DM(guess.states.T), ca.DM(guess.controls.T), float(guess.dts[0]))
    )
    assert residual.shape == (states_width, intervals)

    # The planned trajectory keeps the transcription's dynamics, and its CasADi features are the numpy ones.
    result = planned.trajectory
    assert np.allclose(result.dts, result.dts[0]), "collocation uses equal intervals"
    dt = float(result.dts[0])
    residual = np.asarray(robot.casadi_dynamics(ca.DM(result.states.T), ca.DM(result.controls.T), dt))
    assert residual.shape == (states_width, result.steps)
    assert np.max(np.abs(residual)) < 1e-5
    features = np.asarray(robot.casadi_features(ca.DM(result.states[1:].T), dt))
    np.testing.assert_allclose(features, planned.item.features, atol=1e-9)
    assert robot.constraint_violation(result) < 1e-5


# -------------------------------------------------------------------------------- the human
def test_perceive_is_finite_and_inside_the_cube(planned: Planned) -> None:
    robot = planned.robot
    for trajectory in (planned.trajectory, _unoptimised(planned.entry, robot, planned.task)):
        vad = robot.perceive(trajectory)
        assert isinstance(vad, VAD)
        values = vad.as_array()
        assert values.shape == (3,) and np.all(np.isfinite(values))
        assert np.all(values >= -1.0) and np.all(values <= 1.0)
        assert robot.perceive(trajectory) == vad, "the simulated human is deterministic"


def _unoptimised(entry: RobotEntry, robot: Any, task: Task) -> Trajectory:
    """The robot's warm start as a trajectory (no optimisation)."""
    if entry.planner == "collocation":
        guess: Trajectory = robot.initial_guess(task)
        return guess
    import torch

    controls = np.asarray(robot.initial_controls(task), dtype=np.float64)
    steps, dt = controls.shape[0], robot.spec.nominal_dt_s
    states = robot.rollout(
        torch.as_tensor(np.asarray(robot.initial_state(task), dtype=np.float64))[None],
        torch.as_tensor(controls)[None],
        torch.tensor([dt], dtype=torch.float64),
        torch.ones(1, steps, dtype=torch.bool),
    )
    return Trajectory(task=task, states=states[0].numpy(), controls=controls, dts=np.full(steps, dt))


# ------------------------------------------------------------------------------------- planning
def test_plan_solves_the_task_with_the_untrained_model(planned: Planned) -> None:
    trajectory = planned.trajectory
    solve = trajectory.solve
    assert solve is not None
    assert solve.success, solve
    assert solve.feasible and isinstance(solve.status, str) and solve.status
    assert 0 < solve.iterations <= SETTINGS.base_iterations + SETTINGS.style_iterations
    assert planned.robot.success_error(trajectory) <= 1e-9
    low, high = planned.robot.spec.dt_bounds_s
    assert np.all(trajectory.dts >= low * (1 - 1e-9)) and np.all(trajectory.dts <= high * (1 + 1e-9))
    # The control box: [-1, 1] for shooting robots, |u| <= control_bound for collocation robots.
    bound = 1.0 if planned.entry.planner == "shooting" else float(planned.robot.control_bound)
    assert np.max(np.abs(trajectory.controls)) <= bound * (1 + 1e-6)
    assert trajectory.task == planned.task
    assert trajectory.target is not None
    np.testing.assert_allclose(trajectory.target.as_array(), TARGET.vad.as_array())


def test_the_stored_trajectory_carries_its_provenance(planned: Planned) -> None:
    item = planned.item
    assert item.origin == ORIGIN and item.round == ROUND
    assert item.seed == TASK_SEED
    assert item.method == planned.model.method and item.model_hash == planned.model.sha256
    assert item.target_name == TARGET.name
    np.testing.assert_array_equal(item.features, planned.robot.features(item.trajectory))
    assert len(item.uid) > 0


# ------------------------------------------------------------------------------ pictures, files
def test_the_motion_renders_as_a_gif_and_a_png_strip(planned: Planned, tmp_path: Path) -> None:
    trajectory = planned.trajectory
    gif_path, png_path = tmp_path / "motion.gif", tmp_path / "motion.png"
    write_gif_for(planned.entry.name, trajectory, gif_path)
    write_strip_for(planned.entry.name, trajectory, png_path)
    assert gif_path.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    assert png_path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(gif_path) as gif:
        count = int(getattr(gif, "n_frames", 1))
        assert gif.format == "GIF" and count >= 2
        width, height = gif.size
        durations = []
        for index in range(count):
            gif.seek(index)
            durations.append(int(gif.info["duration"]))
            if index == 0:
                first = gif.convert("RGB")
        last = gif.convert("RGB")
    assert ImageChops.difference(first, last).getbbox() is not None, "the motion moves"
    # Real time: every frame but the held last one together last as long as the motion.
    frame_ms = durations[0]
    assert abs(sum(durations[:-1]) - 1000 * trajectory.duration_s) <= frame_ms
    with Image.open(png_path) as png:
        assert png.format == "PNG"
        assert png.width == width
        frames, remainder = divmod(png.height + STRIP_GAP, height + STRIP_GAP)
        assert remainder == 0 and frames >= 2, (png.size, gif.size)


def test_the_waypoint_csv_holds_the_trajectory(planned: Planned, tmp_path: Path) -> None:
    spec, trajectory = planned.robot.spec, planned.trajectory
    path = tmp_path / "waypoints.csv"
    write_waypoints_csv(list(spec.state_names), list(spec.control_names), trajectory, path)
    with path.open(newline="", encoding="utf-8") as handle:
        header, *rows = list(csv.reader(handle))
    assert header == ["time_s", *spec.state_names, *spec.control_names]
    assert len(rows) == trajectory.steps + 1
    width = len(spec.state_names)
    numbers = np.array([[float(v) for v in row[: 1 + width]] for row in rows])
    np.testing.assert_allclose(numbers[:, 0], trajectory.times, atol=1e-6)
    np.testing.assert_allclose(numbers[:, 1:], trajectory.states, atol=1e-6)
    controls = np.array([[float(v) for v in row[1 + width :]] for row in rows[:-1]])
    np.testing.assert_allclose(controls, trajectory.controls, atol=1e-6)
    assert rows[-1][1 + width :] == [""] * len(spec.control_names)


def test_the_robot_s_own_exports_write_files(planned: Planned, tmp_path: Path) -> None:
    entry = planned.entry
    with pytest.raises(InvalidOptionError, match="no 'no-such-export' export"):
        entry.exporter("no-such-export")
    for export_name in entry.exporters:
        target = tmp_path / f"{export_name}.out"
        written = entry.exporter(export_name)(planned.trajectory, target)
        assert Path(written) == target
        content = target.read_bytes()
        assert len(content) > 0
        entry.exporter(export_name)(planned.trajectory, target)
        assert target.read_bytes() == content, "exports are deterministic"


# ---------------------------------------------------------------------------------------- world
def test_a_world_executes_a_successful_plan(planned: Planned) -> None:
    entry, trajectory = planned.entry, planned.trajectory
    if entry.world is None:
        assert entry.execute(trajectory) is None and entry.executes(trajectory) is None
        return
    report = entry.execute(trajectory)
    assert report is not None and isinstance(report.success, bool)
    assert report.success, "a plan that meets the success constraint still does the task when executed"
    assert entry.executes(trajectory) is True
