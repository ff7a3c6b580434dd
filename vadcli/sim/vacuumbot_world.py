"""A pymunk world that executes a planned VacuumBot trajectory and reports how well it was followed.

The planning model (``robots.vacuumbot.model``) is a discrete-time model (constant acceleration per
interval, positions from the mean velocity); this world
is continuous physics sub-stepped at ``substep_s``. A feedback controller tracks the plan.

Bodies (pymunk, y up, pixels, seconds, gravity 450 px/s^2 down; masses are relative, chassis = 1):

* a static floor segment at y = 0 and two static walls that stop the cart's box where its centre
  reaches the position bounds x = -72 and x = 1352;
* the cart's chassis: a dynamic 180 x 92.5 px box with infinite moment (it stays upright) whose base
  sits at height y; it collides with the walls only;
* the wheel carriage: a light body (two wheels) under the chassis that collides with the floor. It
  hangs on the chassis from a vertical groove joint 9.25 px long, so the chassis can sink into a
  crouch (y down to -9.25) while the wheels stay on the floor; airborne, the carriage hangs at the
  bottom of the groove and flies with the chassis. A landing stops the wheels at the floor;
* the arm: a light rotor on a pivot joint 70 px above the chassis base, driven by a torque motor,
  with a rotary limit joint at theta in [0.01, pi - 0.01] and the model's arm spring (stiffness 25
  1/s^2 outside [0.589, pi - 0.589]) as a passive torque. theta is the angle from horizontal with
  pi/2 straight down, i.e. minus the pymunk body angle. The telescoping extension is kinematic,
  ``min(126, (70 + y) / sin(theta))`` exactly as in the model's ``tip_position``.

Actuators have the model's limits: horizontal drive 300 px/s^2, arm motor 10 rad/s^2, vertical thruster
1000 px/s^2 (commanded acceleration of the supported cart; while it acts the thruster also carries the
cart's weight, as the model has no gravity on the floor). Drive and arm speeds are limited to 300 px/s
and 10 rad/s, the falling speed to 300 px/s, as in the model. The thruster acts

* whenever the wheels touch the floor (|y_wheels| <= 1 px, e.g. standing, crouching, just landed);
* through a whole planned interval in which the plan thrusts (the plan starts it on the floor or
  crouched) if the wheels stand on the floor at its start: like the model, which decides at the start
  of each interval whether the cart is on the floor and then holds the thrust, this is the push-off of
  a jump ("stand" means within 3 px: a landing leaves the wheels bouncing a px or two for a moment).
  If the plan is airborne after that interval (a take-off) the thrust is steered, every sub-step, to
  arrive at the plan's height and climb speed at the interval's end (the least-effort linear
  acceleration profile to that pair; re-solving it absorbs a landing's bounce or a crouch still
  sinking), since from then on the flight is ballistic in the model and the world alike. The climb
  speed is limited to 300 px/s as in the model;
* never otherwise.

Controller (every sub-step): the planned waypoints are joined by a C1 cubic Hermite reference per
coordinate (tangents from the plan's position differences, the plan's own velocities at both ends; the
height reference is monotone between waypoints so it does not dip below the floor before a jump). The
command is the reference acceleration (feedforward) plus a critically damped PD term, minus the passive
terms (arm spring), saturated at the actuator limits. The PD's position part is capped by a braking
curve using the actuator headroom the reference leaves over the next ``LOOKAHEAD_S``, so a lag caused
by saturation is recovered without overshoot. The planned controls themselves are not used.
Friction is horizontal viscous damping ``-friction * v`` (1/s, the model's friction parameter), which the
controller does not know about.

Plans that keep well inside the limits are tracked within a fraction of a pixel; with saturated
controls the controller's catch-up leaves a few pixels (about 5 px for u_x = 1 held 0.8 s), a jump's
apex matches within a few percent, and the wheels' landing shows as a few px of crouch. (An earlier
planning model used semi-implicit Euler steps, whose first interval of constant acceleration moved
``a dt^2`` instead of ``a dt^2 / 2``; plans then led the executed motion by up to 25 px.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

from robots.vacuumbot.model import (
    ARM_PIVOT_HEIGHT,
    CART_HEIGHT,
    CART_WIDTH,
    CLAIM_RADIUS,
    CONTROL_SCALE,
    FLOOR_TOLERANCE,
    MAX_FLOOR_ANGLE,
    MIN_FLOOR_ANGLE,
    STATE_HIGH,
    STATE_LOW,
    VacuumBot,
    VacuumBotParameters,
    tip_position,
)
from vadcli.errors import InvalidInputError
from vadcli.types import FloatArray, Trajectory

GRAVITY = VacuumBotParameters().gravity
ARM_SPRING = VacuumBotParameters().arm_spring
CROUCH_DEPTH = -float(STATE_LOW[2])
"""How far (px) the chassis can sink below the wheels' floor contact (9.25)."""
PUSH_OFF_TOLERANCE = 3.0
"""Wheels this close to the floor (px) at the start of a planned thrust count as standing: a landing
leaves them bouncing about 1-2 px above it (the crouch groove's end stop) for a moment."""
WHEEL_RADIUS = 14.0
WHEEL_OFFSET = 55.0
"""Horizontal distance (px) of each wheel from the cart's centre."""

CHASSIS_MASS = 1.0
CARRIAGE_MASS = 0.05
ARM_MASS = 0.01
ARM_MOMENT = 1.0
TOTAL_MASS = CHASSIS_MASS + CARRIAGE_MASS + ARM_MASS

# PD gains (critically damped): natural frequency rad/s for (x, y) and theta.
POSITION_OMEGA = 30.0
ANGLE_OMEGA = 30.0
LOOKAHEAD_S = 0.3
"""How far ahead (s) the controller looks for actuator headroom before correcting a lag."""

_FLOOR_CATEGORY = 0b01
_WALL_CATEGORY = 0b10


@dataclass(frozen=True, eq=False)
class ExecutionReport:
    """What happened when a plan was executed in the pymunk world (arrays are read-only)."""

    executed_states: FloatArray
    """(T + 1, 6) states ``[x, theta, y, dx, dtheta, dy]`` at the plan's waypoint times."""
    times: FloatArray
    """(T + 1,) waypoint times (s), starting at 0."""
    reached_dust: bool
    """The executed arm tip ends within 20 px (L1) of the dust on the floor."""
    final_tip_error_px: float
    """L1 distance ``|tip_x - dust_x| + |tip_y|`` (px) at the final executed state."""
    max_deviation_px: float
    """Largest Euclidean distance (px) between executed and planned cart (x, y) over the waypoints."""
    rms_deviation_px: float
    """Root mean square of that distance over waypoints 1..T."""
    max_angle_deviation_rad: float
    """Largest |theta executed - theta planned| over the waypoints."""
    planned_reached_dust: bool
    """Whether the plan itself (by the model's criterion) ends within 20 px of the dust."""
    substeps: int
    """Number of pymunk steps taken."""

    @property
    def success(self) -> bool:
        """The executed plan still does the task (the registry's world contract)."""
        return self.reached_dust

    def to_trajectory(self, plan: Trajectory) -> Trajectory:
        """The executed motion as a Trajectory on the plan's task, controls and time grid."""
        return Trajectory(
            task=plan.task,
            states=self.executed_states,
            controls=plan.controls,
            dts=plan.dts,
            target=plan.target,
            meta={**dict(plan.meta), "executed": True},
        )


def _tangents(positions: FloatArray, dts: FloatArray, v0: float, v_end: float, monotone: bool) -> FloatArray:
    """Waypoint tangents for a C1 Hermite reference through ``positions`` (T + 1,)."""
    secants = np.diff(positions) / dts
    tangents = np.empty_like(positions)
    tangents[0] = v0
    tangents[-1] = v_end
    if positions.shape[0] > 2:
        left, right = secants[:-1], secants[1:]
        d_left, d_right = dts[:-1], dts[1:]
        tangents[1:-1] = (d_right * left + d_left * right) / (d_left + d_right)
        if monotone:
            flat = (left * right <= 0.0) | (np.abs(left) < 1e-9) | (np.abs(right) < 1e-9)
            tangents[1:-1] = np.where(flat, 0.0, tangents[1:-1])
    if monotone:
        # Fritsch-Carlson: keep each interval's tangents within 3x its secant so it cannot overshoot.
        for k, secant in enumerate(secants):
            if abs(secant) < 1e-9:
                if k > 0:
                    tangents[k] = 0.0
                if k + 1 < positions.shape[0] - 1:
                    tangents[k + 1] = 0.0
                continue
            for j in (k, k + 1):
                ratio = tangents[j] / secant
                if ratio > 3.0:
                    tangents[j] = 3.0 * secant
    return tangents


def _hermite(
    positions: FloatArray, tangents: FloatArray, interval: np.ndarray, phase: FloatArray, dts: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Position, velocity and acceleration of the Hermite reference at (interval, phase in [0, 1))."""
    d = dts[interval]
    p0, p1 = positions[interval], positions[interval + 1]
    m0, m1 = tangents[interval] * d, tangents[interval + 1] * d
    s = phase
    s2, s3 = s * s, s * s * s
    pos = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1
    vel = (
        (6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1 + (3 * s2 - 2 * s) * m1
    ) / d
    acc = ((12 * s - 6) * p0 + (6 * s - 4) * m0 + (-12 * s + 6) * p1 + (6 * s - 2) * m1) / (d * d)
    return pos, vel, acc


def _arm_spring(theta: float) -> float:
    if theta < MIN_FLOOR_ANGLE:
        return ARM_SPRING * (MIN_FLOOR_ANGLE - theta)
    if theta > MAX_FLOOR_ANGLE:
        return -ARM_SPRING * (theta - MAX_FLOOR_ANGLE)
    return 0.0


def _track(
    error: float, ref_speed: float, speed: float, ref_accel: float, omega: float, headroom: float
) -> float:
    """Tracking acceleration: feedforward plus a PD term whose position part follows a braking curve.

    For small errors this is a critically damped PD (natural frequency ``omega``). The position
    correction (a speed relative to the reference) is limited to the speed from which half the
    ``headroom`` (actuator acceleration the reference leaves unused over the look-ahead) can still brake,
    so a lag caused by saturation is recovered without overshoot, and not chased while the reference
    itself uses the whole actuator.
    """
    magnitude = abs(error)
    correction = min(0.5 * omega * magnitude, math.sqrt(headroom * magnitude))
    desired_speed = ref_speed + (correction if error >= 0.0 else -correction)
    return ref_accel + 2.0 * omega * (desired_speed - speed)


def _launch(height_to_go: float, target_speed: float, speed: float, time_to_go: float) -> float:
    """Acceleration now of the least-effort linear acceleration profile that reaches the height and speed
    targets in ``time_to_go`` (re-solved every sub-step, so bounces and saturation are corrected)."""
    tau = max(time_to_go, 1e-6)
    gap = height_to_go - speed * tau
    return 6.0 * gap / tau**2 - 2.0 * (target_speed - speed) / tau


def _headroom(spare: FloatArray, window: int) -> list[float]:
    """Smallest non-negative spare actuator acceleration over each sub-step's next ``window`` sub-steps."""
    padded = np.concatenate([np.maximum(spare, 0.0), np.full(window - 1, max(float(spare[-1]), 0.0))])
    return np.lib.stride_tricks.sliding_window_view(padded, window).min(axis=1).tolist()


def _clip(value: float, bound: float) -> float:
    return bound if value > bound else (-bound if value < -bound else value)


def _build_space(
    state: FloatArray,
) -> tuple[pymunk.Space, pymunk.Body, pymunk.Body, pymunk.Body]:
    x0, theta0, y0, dx0, dtheta0, dy0 = (float(v) for v in state)
    space = pymunk.Space()
    space.gravity = (0.0, -GRAVITY)
    space.iterations = 20

    floor_filter = pymunk.ShapeFilter(categories=_FLOOR_CATEGORY, mask=pymunk.ShapeFilter.ALL_MASKS())
    wall_filter = pymunk.ShapeFilter(categories=_WALL_CATEGORY, mask=pymunk.ShapeFilter.ALL_MASKS())
    half_w = CART_WIDTH / 2.0
    floor = pymunk.Segment(space.static_body, (STATE_LOW[0] - 400.0, 0.0), (STATE_HIGH[0] + 400.0, 0.0), 0.0)
    floor.filter = floor_filter
    walls = [
        pymunk.Segment(space.static_body, (wx, -50.0), (wx, 2000.0), 0.0)
        for wx in (STATE_LOW[0] - half_w, STATE_HIGH[0] + half_w)
    ]
    for shape in (floor, *walls):
        shape.friction = 0.0
        shape.elasticity = 0.0
    for wall in walls:
        wall.filter = wall_filter

    half_h = CART_HEIGHT / 2.0
    chassis = pymunk.Body(CHASSIS_MASS, math.inf)
    chassis.position = (x0, y0 + half_h)
    box = pymunk.Poly.create_box(chassis, (CART_WIDTH, CART_HEIGHT))
    box.filter = pymunk.ShapeFilter(categories=0b100, mask=_WALL_CATEGORY)
    box.friction = 0.0
    box.elasticity = 0.0

    carriage = pymunk.Body(CARRIAGE_MASS, math.inf)
    carriage.position = (x0, max(y0, 0.0))
    wheels = [pymunk.Circle(carriage, WHEEL_RADIUS, (sx * WHEEL_OFFSET, WHEEL_RADIUS)) for sx in (-1.0, 1.0)]
    for wheel in wheels:
        wheel.filter = pymunk.ShapeFilter(categories=0b1000, mask=_FLOOR_CATEGORY)
        wheel.friction = 0.0
        wheel.elasticity = 0.0
    # The carriage's origin (wheel bottoms) slides between the chassis base and 9.25 px above it.
    groove = pymunk.GrooveJoint(chassis, carriage, (0.0, -half_h), (0.0, -half_h + CROUCH_DEPTH), (0.0, 0.0))

    arm = pymunk.Body(ARM_MASS, ARM_MOMENT)
    arm.position = (x0, y0 + ARM_PIVOT_HEIGHT)
    arm.angle = -theta0
    pivot = pymunk.PivotJoint(chassis, arm, (0.0, ARM_PIVOT_HEIGHT - half_h), (0.0, 0.0))
    limit = pymunk.RotaryLimitJoint(chassis, arm, -float(STATE_HIGH[1]), -float(STATE_LOW[1]))

    for body in (chassis, carriage, arm):
        body.velocity = (dx0, dy0)
    carriage.velocity = (dx0, dy0 if y0 > 0.0 else 0.0)
    arm.angular_velocity = -dtheta0
    space.add(floor, *walls, chassis, box, carriage, *wheels, arm, groove, pivot, limit)
    return space, chassis, carriage, arm


def _state(chassis: pymunk.Body, arm: pymunk.Body) -> list[float]:
    px, py = chassis.position
    vx, vy = chassis.velocity
    return [px, -arm.angle, py - CART_HEIGHT / 2.0, vx, -arm.angular_velocity, vy]


def execute(
    trajectory: Trajectory, *, friction: float = 0.0, substep_s: float = 1.0 / 240.0
) -> ExecutionReport:
    """Execute ``trajectory`` (a VacuumBot plan) in the pymunk world; deterministic."""
    VacuumBot().validate_task(trajectory.task)
    if trajectory.states.shape[1] != 6 or trajectory.controls.shape[1] != 3:
        raise InvalidInputError(
            "execute() needs a vacuumbot trajectory: states of width 6, controls of width 3"
        )
    if not (math.isfinite(friction) and friction >= 0.0):
        raise InvalidInputError(f"friction must be a finite number >= 0, got {friction!r}")
    if not (math.isfinite(substep_s) and 0.0 < substep_s <= 0.05):
        raise InvalidInputError(f"substep_s must lie in (0, 0.05] s, got {substep_s!r}")
    dust_x = float(trajectory.task.params["dust_x"])
    plan = trajectory.states
    dts = trajectory.dts
    steps = trajectory.steps

    # Reference at the start of every sub-step.
    counts = np.maximum(1, np.round(dts / substep_s).astype(np.int64))
    interval = np.repeat(np.arange(steps), counts)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    phase = (np.arange(interval.shape[0]) - starts[interval]) / counts[interval]
    refs: list[tuple[list[float], list[float], list[float]]] = []
    for column, monotone in ((0, False), (2, True), (1, False)):
        tangents = _tangents(plan[:, column], dts, plan[0, column + 3], plan[-1, column + 3], monotone)
        pos, vel, acc = _hermite(plan[:, column], tangents, interval, phase, dts)
        refs.append((pos.tolist(), vel.tolist(), acc.tolist()))
    (rx, rvx, rax), (ry, rvy, ray), (rth, rvth, rath) = refs
    window = max(1, math.ceil(LOOKAHEAD_S / substep_s))
    spring_ref = np.array([_arm_spring(theta) for theta in rth])
    hx = _headroom(CONTROL_SCALE[0] - np.abs(np.asarray(rax)), window)
    hy = _headroom(CONTROL_SCALE[2] - np.abs(np.asarray(ray)), window)
    hth = _headroom(CONTROL_SCALE[1] - np.abs(np.asarray(rath) - spring_ref), window)

    omega, omega_arm = POSITION_OMEGA, ANGLE_OMEGA
    drive_max, arm_max, thrust_max = (float(c) for c in CONTROL_SCALE)
    speed_max, spin_max, fall_max = float(STATE_HIGH[3]), float(STATE_HIGH[4]), float(STATE_HIGH[5])
    half_h = CART_HEIGHT / 2.0

    plan_y = plan[:, 2].tolist()
    space, chassis, carriage, arm = _build_space(plan[0])
    executed = [_state(chassis, arm)]
    i = 0
    for k in range(steps):
        n = int(counts[k])
        h = float(dts[k]) / n
        # A push-off: the plan thrusts through this interval (it starts on the floor or crouched) and
        # the world's wheels stand on the floor at its start.
        planned_thrust = abs(plan_y[k]) <= FLOOR_TOLERANCE or plan_y[k] < 0.0
        push_off = planned_thrust and carriage.position.y <= PUSH_OFF_TOLERANCE
        # A take-off: the plan leaves the floor in this interval.
        take_off = push_off and plan_y[k + 1] > FLOOR_TOLERANCE
        # A take-off steers the thrust to arrive at the plan's height and climb speed at the interval's end
        # (after it the flight is ballistic, so that pair decides the whole jump).
        launch_y, launch_vy = float(plan[k + 1, 2]), float(plan[k + 1, 5])
        for substep in range(n):
            px, py = chassis.position
            vx, vy = chassis.velocity
            y = py - half_h
            # Horizontal drive, speed-limited.
            ax = _clip(_track(rx[i] - px, rvx[i], vx, rax[i], omega, hx[i]), drive_max)
            ax = min(ax, (speed_max - vx) / h) if ax > 0.0 else max(ax, (-speed_max - vx) / h)
            fx = TOTAL_MASS * (ax - friction * vx)
            # Vertical thruster, only with the wheels on the floor (or through a push-off interval).
            if push_off or carriage.position.y <= FLOOR_TOLERANCE:  # take_off implies push_off
                if take_off:
                    ay = _launch(launch_y - y, launch_vy, vy, (n - substep) * h)
                else:
                    ay = _track(ry[i] - y, rvy[i], vy, ray[i], omega, hy[i])
                ay = _clip(ay, thrust_max)
                ay = min(ay, (fall_max - vy) / h) if ay > 0.0 else ay  # the model's 300 px/s climb limit
                fy = TOTAL_MASS * (ay + GRAVITY)
            else:
                fy = 0.0
                if vy < -fall_max:
                    chassis.velocity = (vx, -fall_max)
                    carriage.velocity = (carriage.velocity.x, -fall_max)
            chassis.force = (fx, fy)
            # Arm motor plus the passive spring.
            theta, spin = -arm.angle, -arm.angular_velocity
            spring = _arm_spring(theta)
            motor = _track(rth[i] - theta, rvth[i], spin, rath[i], omega_arm, hth[i]) - spring
            alpha = spring + _clip(motor, arm_max)
            alpha = min(alpha, (spin_max - spin) / h) if alpha > 0.0 else max(alpha, (-spin_max - spin) / h)
            arm.torque = -ARM_MOMENT * alpha
            space.step(h)
            i += 1
        executed.append(_state(chassis, arm))

    states = np.asarray(executed, dtype=np.float64)
    states.setflags(write=False)
    times = trajectory.times
    times.setflags(write=False)
    tip_x, tip_y = tip_position(float(states[-1, 0]), float(states[-1, 1]), float(states[-1, 2]))
    tip_error = abs(tip_x - dust_x) + abs(tip_y)
    plan_tip_x, plan_tip_y = tip_position(float(plan[-1, 0]), float(plan[-1, 1]), float(plan[-1, 2]))
    deviation = np.hypot(states[1:, 0] - plan[1:, 0], states[1:, 2] - plan[1:, 2])
    return ExecutionReport(
        executed_states=states,
        times=times,
        reached_dust=bool(tip_error <= CLAIM_RADIUS),
        final_tip_error_px=float(tip_error),
        max_deviation_px=float(deviation.max()),
        rms_deviation_px=float(np.sqrt(np.mean(deviation**2))),
        max_angle_deviation_rad=float(np.max(np.abs(states[:, 1] - plan[:, 1]))),
        planned_reached_dust=bool(abs(plan_tip_x - dust_x) + abs(plan_tip_y) <= CLAIM_RADIUS),
        substeps=i,
    )
