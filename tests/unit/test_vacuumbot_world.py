"""The pymunk world executes plans of the VacuumBot planning model and reports what really happened."""

from __future__ import annotations

import math

import numpy as np
import pytest

from robots.vacuumbot import VacuumBot
from robots.vacuumbot.model import STATE_HIGH, STATE_LOW
from vadcli.errors import InvalidInputError
from vadcli.sim.vacuumbot_world import ExecutionReport, execute
from vadcli.types import Task, Trajectory

ROBOT = VacuumBot()


def plan(task: Task, controls: np.ndarray, dt: float = 0.2) -> Trajectory:
    """Roll ``controls`` out through the planning model's torch dynamics."""
    return ROBOT.simulate(task, controls, dt)


@pytest.fixture(scope="module")
def task() -> Task:
    return ROBOT.make_task(start_x=200, dust_x=700)


@pytest.fixture(scope="module")
def nominal(task: Task) -> Trajectory:
    return plan(task, ROBOT.initial_controls(task))


def test_planned_motion_reaches_the_dust_and_is_tracked_closely(nominal: Trajectory) -> None:
    report = execute(nominal)
    assert isinstance(report, ExecutionReport)
    assert report.executed_states.shape == (nominal.steps + 1, 6)
    np.testing.assert_allclose(report.executed_states[0], nominal.states[0])
    np.testing.assert_allclose(report.times, nominal.times)
    assert report.planned_reached_dust and report.reached_dust
    assert report.final_tip_error_px < 5.0
    assert report.max_deviation_px < 1.0
    assert report.rms_deviation_px <= report.max_deviation_px
    assert report.max_angle_deviation_rad < 0.01
    # The executed speed at a waypoint matches the centred difference of the planned positions.
    centred = (nominal.states[2:, 0] - nominal.states[:-2, 0]) / (2 * 0.2)
    np.testing.assert_allclose(report.executed_states[1:-1, 3], centred, atol=1.0)
    assert report.substeps == nominal.steps * 48


@pytest.mark.parametrize(("start", "dust"), [(1000.0, 300.0), (-50.0, 1150.0)])
def test_other_tasks_are_reached(start: float, dust: float) -> None:
    task = ROBOT.make_task(start_x=start, dust_x=dust)
    report = execute(plan(task, ROBOT.initial_controls(task)))
    assert report.reached_dust
    assert report.max_deviation_px < 1.0


def test_a_plan_that_stops_100_px_short_does_not_reach_the_dust(task: Task) -> None:
    short_task = ROBOT.make_task(start_x=200, dust_x=600)
    short = plan(short_task, ROBOT.initial_controls(short_task))
    on_real_task = Trajectory(task=task, states=short.states, controls=short.controls, dts=short.dts)
    report = execute(on_real_task)
    assert not report.planned_reached_dust
    assert not report.reached_dust
    assert report.final_tip_error_px == pytest.approx(100.0, abs=3.0)
    assert report.max_deviation_px < 1.0


def test_a_jump_shows_up_in_the_executed_height(task: Task) -> None:
    controls = ROBOT.initial_controls(task)
    controls[3, 2] = 1.0  # full thrust while standing on the floor
    jump = plan(task, controls)
    planned_peak = float(jump.states[:, 2].max())
    assert planned_peak > 50.0
    report = execute(jump)
    executed_peak = float(report.executed_states[:, 2].max())
    assert executed_peak == pytest.approx(planned_peak, rel=0.10)
    peak_index = int(np.argmax(report.executed_states[:, 2]))
    assert abs(peak_index - int(np.argmax(jump.states[:, 2]))) <= 1
    # It lands again and still reaches the dust; the horizontal motion is unaffected.
    assert abs(report.executed_states[-1, 2]) < 1.0
    assert report.reached_dust
    np.testing.assert_allclose(report.executed_states[:, 0], jump.states[:, 0], atol=1.0)


def test_jumps_in_a_row_at_a_coarse_time_step_follow_the_plan() -> None:
    # Take-offs straight after landings, dt 0.5 s: the landing leaves the wheels bouncing and the crouch
    # still sinking, and the model's climb is speed-limited; the executed jumps must still match.
    task = ROBOT.make_task(start_x=200, dust_x=700)
    controls = np.zeros((12, 3))
    controls[:, 0] = 0.15
    controls[[0, 5, 10], 2] = 0.8
    hops = plan(task, controls, dt=0.5)
    heights = hops.states[:, 2]
    assert heights.max() > 150.0 and heights.max() < STATE_HIGH[2]
    assert (np.abs(hops.states[1:, 5]) >= 299.0).any()  # the model's climb limit was active
    landings = [k for k in range(1, 12) if abs(heights[k]) < 1.0 and heights[k - 1] > 1.0]
    assert len(landings) >= 2
    report = execute(hops)
    executed = report.executed_states[:, 2]
    flying = heights > 1.0
    np.testing.assert_allclose(executed[flying], heights[flying], atol=12.0)
    # Each launch (the waypoint after a take-off, landing included) arrives at the planned height and speed.
    for k in (1, 6, 11):
        assert executed[k] == pytest.approx(heights[k], abs=2.0)
        assert report.executed_states[k, 5] == pytest.approx(hops.states[k, 5], abs=2.0)
    assert report.executed_states[:, 5].max() <= STATE_HIGH[5] + 1.0


def test_a_crouch_sinks_the_cart_to_the_crouch_limit(task: Task) -> None:
    controls = ROBOT.initial_controls(task)
    controls[4, 2] = -0.5
    crouch = plan(task, controls)
    assert crouch.states[:, 2].min() == pytest.approx(STATE_LOW[2])
    report = execute(crouch)
    executed = report.executed_states[:, 2]
    assert executed.min() == pytest.approx(STATE_LOW[2], abs=0.5)
    np.testing.assert_allclose(executed, crouch.states[:, 2], atol=1.0)
    assert report.reached_dust


def test_arm_swings_and_the_arm_spring_are_reproduced(task: Task) -> None:
    controls = ROBOT.initial_controls(task)
    controls[2:6, 1] = [0.5, -0.5, -0.5, 0.5]  # a swing out and back
    controls[8, 1] = 0.5  # then a long swing into the spring's range ...
    controls[16, 1] = -0.5  # ... and back down
    swing = plan(task, controls)
    assert swing.states[:, 1].max() > math.pi - 0.589  # the plan enters the spring's range
    report = execute(swing)
    assert report.max_angle_deviation_rad < 0.02
    assert report.max_deviation_px < 1.0


def test_saturated_controls_lag_but_do_not_overshoot(task: Task) -> None:
    controls = np.zeros((14, 3))
    controls[:4, 0] = 1.0
    controls[4:8, 0] = -1.0
    dash = plan(task, controls)
    report = execute(dash)
    # The plan integrates constant accelerations exactly, so only the controller's catch-up shows.
    assert report.max_deviation_px < 8.0
    assert report.executed_states[:, 0].max() <= dash.states[:, 0].max() + 6.0
    assert report.executed_states[-1, 0] == pytest.approx(dash.states[-1, 0], abs=1.0)


def test_a_plan_into_the_wall_is_stopped_at_the_position_bound() -> None:
    task = ROBOT.make_task(start_x=1200, dust_x=900)
    controls = np.zeros((12, 3))
    controls[:, 0] = 1.0
    into_wall = plan(task, controls)
    report = execute(into_wall)
    assert report.executed_states[-1, 0] == pytest.approx(STATE_HIGH[0], abs=1.0)
    assert abs(report.executed_states[-1, 3]) < 1.0


def test_execution_is_deterministic(task: Task) -> None:
    controls = ROBOT.initial_controls(task)
    controls[3, 2] = 1.0
    controls[10, 1] = 0.7
    trajectory = plan(task, controls)
    first, second = execute(trajectory), execute(trajectory)
    assert np.array_equal(first.executed_states, second.executed_states)
    assert first.final_tip_error_px == second.final_tip_error_px
    assert first.max_deviation_px == second.max_deviation_px


def test_friction_is_a_disturbance_the_controller_rejects(nominal: Trajectory) -> None:
    free = execute(nominal)
    rough = execute(nominal, friction=0.5)
    assert not np.array_equal(free.executed_states, rough.executed_states)
    assert rough.reached_dust
    assert rough.max_deviation_px < 2.0


def test_other_time_steps(task: Task) -> None:
    controls = ROBOT.initial_controls(task)
    fine = plan(task, np.repeat(controls, 2, axis=0), dt=0.1)
    report = execute(fine)
    assert report.reached_dust
    assert report.max_deviation_px < 1.0
    coarse = execute(plan(task, controls, dt=0.25), substep_s=1 / 120)
    assert coarse.max_deviation_px < 2.0


def test_a_40_step_plan_executes_faithfully() -> None:
    """Its speed is timed in `make bench` (benchmarks/bench_labeller.py), not here."""
    task = ROBOT.make_task(start_x=0, dust_x=1150)
    controls = np.zeros((40, 3))
    controls[:20, 0] = 0.3
    controls[20:, 0] = -0.3
    report = execute(plan(task, controls))
    assert report.max_deviation_px < 1.0


def test_executed_motion_as_a_trajectory(nominal: Trajectory) -> None:
    report = execute(nominal)
    executed = report.to_trajectory(nominal)
    assert executed.meta["executed"] is True
    assert np.array_equal(executed.states, report.executed_states)
    assert ROBOT.success_error(executed) <= 0.0
    with pytest.raises(ValueError):
        report.executed_states[0, 0] = 1.0  # read-only


def test_invalid_inputs_are_rejected(nominal: Trajectory) -> None:
    with pytest.raises(InvalidInputError):
        execute(nominal, friction=-1.0)
    with pytest.raises(InvalidInputError):
        execute(nominal, substep_s=0.0)
    other = Trajectory(
        task=Task(robot="cassie", params={}),
        states=nominal.states,
        controls=nominal.controls,
        dts=nominal.dts,
    )
    with pytest.raises(InvalidInputError):
        execute(other)
