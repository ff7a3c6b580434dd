"""A fast VacuumBot rollout for optimisation: a forward pass with a hand-written adjoint.

``VacuumBot.rollout`` (torch) is the reference definition of the dynamics. Backpropagating through its
Python loop of small torch ops costs about 15-20 ms per iteration for a batch. This module computes the
same states and the exact vector-Jacobian product, wrapped as a ``torch.autograd.Function`` so the rest
of the objective stays in torch, in one of two ways: ``_rollout.c`` (the same arithmetic compiled and
loaded with ctypes, see ``native.py``; used whenever it was built) or numpy (the fallback). Tests hold
both equal to the torch reference, values and gradients, and the optimiser's results are bitwise the
same with either.

The dynamics are piecewise smooth: which branch applies (airborne, landing, clipping, arm spring) is
recorded in the forward pass and the adjoint follows the same branches.

Where the kernel was built, the shooting planner hands it more than the rollout: ``Rollout.optimise_stage``
runs a whole stage of the planner (its projected-Adam loop, with the objective, the style network's
forward and backward pass and the success projection) in C, which removes torch's per-operation overhead
(milliseconds per iteration) from every iteration. Tests hold that loop to the planner's torch loop.
"""

from __future__ import annotations

from functools import cache
from typing import TYPE_CHECKING, Any

import numpy as np

from robots.vacuumbot import native
from robots.vacuumbot.model import (
    ARM_LENGTH,
    ARM_PIVOT_HEIGHT,
    CLAIM_RADIUS,
    CONTROL_SCALE,
    FLOOR_TOLERANCE,
    MAX_FLOOR_ANGLE,
    MIN_FLOOR_ANGLE,
    STATE_HIGH,
    STATE_LOW,
    WORLD_WIDTH,
    VacuumBotParameters,
)

if TYPE_CHECKING:
    import torch


def _forward(
    initial: np.ndarray, controls: np.ndarray, dt: np.ndarray, active: np.ndarray, p: VacuumBotParameters
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    batch, steps, _ = controls.shape
    accel = controls * CONTROL_SCALE
    decay = np.exp(-p.friction * dt)
    states = np.empty((batch, steps + 1, 6))
    states[:, 0] = initial
    tape = {
        "air": np.empty((steps, batch), dtype=bool),
        "spring": np.empty((steps, batch), dtype=bool),
        "land_cap": np.empty((steps, batch), dtype=bool),
        "vkeep": np.empty((steps, batch, 3), dtype=bool),
        "pkeep": np.empty((steps, batch, 3), dtype=bool),
        "vlive": np.empty((steps, batch, 3), dtype=bool),
        "v3": np.empty((steps, batch, 3)),
        "spring_value": np.empty((steps, batch)),
    }
    vmax = STATE_HIGH[3:]
    plow, phigh = STATE_LOW[:3], STATE_HIGH[:3]
    dt_col = dt[:, None]
    v1 = np.empty((batch, 3))
    new = np.empty((batch, 6))
    k_spring, gravity = p.arm_spring, p.gravity
    for k in range(steps):
        s = states[:, k]
        theta, y = s[:, 1], s[:, 2]
        a = accel[:, k]
        air = y > FLOOR_TOLERANCE
        spring = k_spring * (
            np.maximum(MIN_FLOOR_ANGLE - theta, 0.0) - np.maximum(theta - MAX_FLOOR_ANGLE, 0.0)
        )
        v1[:, 0] = (s[:, 3] + a[:, 0] * dt) * decay
        v1[:, 1] = s[:, 4] + (a[:, 1] + spring) * dt
        v1[:, 2] = s[:, 5] + np.where(air, -gravity, a[:, 2]) * dt
        v3 = np.minimum(np.maximum(v1, -vmax), vmax)
        vkeep = v3 == v1
        landing_speed = -2.0 * y / dt - s[:, 5]
        cap = air & (landing_speed > v3[:, 2])
        v3[cap, 2] = landing_speed[cap]
        p1 = s[:, :3] + 0.5 * dt_col * (s[:, 3:] + v3)
        p2 = np.minimum(np.maximum(p1, plow), phigh)
        pkeep = p2 == p1
        vlive = ~(((p2 <= plow) & (v3 < 0)) | ((p2 >= phigh) & (v3 > 0)))
        vlive[:, 2] &= ~(air & (p2[:, 2] <= 1e-9))
        new[:, :3] = p2
        np.multiply(v3, vlive, out=new[:, 3:])
        act = active[:, k]
        states[:, k + 1] = s
        states[act, k + 1] = new[act]
        tape["air"][k] = air
        tape["spring"][k] = (theta < MIN_FLOOR_ANGLE) | (theta > MAX_FLOOR_ANGLE)
        tape["spring_value"][k] = spring
        tape["land_cap"][k] = cap
        tape["vkeep"][k], tape["pkeep"][k], tape["vlive"][k], tape["v3"][k] = vkeep, pkeep, vlive, v3
    return states, tape


def _backward(
    grad_states: np.ndarray,
    states: np.ndarray,
    controls: np.ndarray,
    dt: np.ndarray,
    active: np.ndarray,
    tape: dict[str, np.ndarray],
    p: VacuumBotParameters,
) -> tuple[np.ndarray, np.ndarray]:
    batch, steps, _ = controls.shape
    accel = controls * CONTROL_SCALE
    decay = np.exp(-p.friction * dt)
    friction_term = -p.friction * decay
    grad_controls = np.zeros_like(controls)
    grad_dt = np.zeros(batch)
    dt_col = dt[:, None]
    lam = grad_states[:, steps].copy()  # adjoint of state k + 1
    lam_prev = np.empty((batch, 6))
    g_a = np.empty((batch, 3))
    for k in range(steps - 1, -1, -1):
        s = states[:, k]
        act = active[:, k]
        air, cap = tape["air"][k], tape["land_cap"][k]
        v3 = tape["v3"][k]
        lam_p = lam[:, :3] * tape["pkeep"][k]
        half = 0.5 * dt_col * lam_p
        lam_v3 = lam[:, 3:] * tape["vlive"][k] + half
        # p1 = pos + dt * (v_old + v3) / 2
        g_dt = 0.5 * (lam_p * (s[:, 3:] + v3)).sum(1)
        # v3_y = cap ? -2 y / dt - vy_old : v2_y
        lam_vy = lam_v3[:, 2]
        capped = np.where(cap, lam_vy, 0.0)
        g_dt += capped * 2.0 * s[:, 2] / dt**2
        lam_v3[:, 2] = lam_vy - capped
        lam_v1 = lam_v3 * tape["vkeep"][k]
        a = accel[:, k]
        lam_prev[:, :3] = lam_p
        lam_prev[:, 2] -= 2.0 * capped / dt
        lam_prev[:, 3] = lam_v1[:, 0] * decay + half[:, 0]
        lam_prev[:, 4] = lam_v1[:, 1] + half[:, 1]
        lam_prev[:, 5] = lam_v1[:, 2] + half[:, 2] - capped
        lam_prev[:, 1] -= lam_v1[:, 1] * dt * p.arm_spring * tape["spring"][k]
        g_a[:, 0] = lam_v1[:, 0] * decay * dt
        g_a[:, 1] = lam_v1[:, 1] * dt
        g_a[:, 2] = np.where(air, 0.0, lam_v1[:, 2] * dt)
        g_dt += lam_v1[:, 0] * (a[:, 0] * decay + friction_term * (s[:, 3] + a[:, 0] * dt))
        g_dt += lam_v1[:, 1] * (a[:, 1] + tape["spring_value"][k])
        g_dt += lam_v1[:, 2] * np.where(air, -p.gravity, a[:, 2])
        grad_controls[act, k] = g_a[act] * CONTROL_SCALE
        grad_dt[act] += g_dt[act]
        lam[act] = lam_prev[act]
        lam += grad_states[:, k]
    return grad_controls, grad_dt


class Probe:
    """A second cotangent to pull back in the same backward pass (the optimiser's constraint gradient).

    Set ``final_cotangent`` (B, 6) before ``backward()``; afterwards ``controls_gradient`` (B, T, 3)
    holds d(final_cotangent . s_T)/d(controls). Stacking it with the loss's cotangent costs little more
    than one pass, since the adjoint's numpy ops are vectorised over the batch.
    """

    def __init__(self) -> None:
        self.final_cotangent: np.ndarray | None = None
        self.controls_gradient: np.ndarray | None = None
        self.dt_gradient: np.ndarray | None = None


def _stack(tape: dict[str, np.ndarray], copies: int) -> dict[str, np.ndarray]:
    """The tape for a batch repeated ``copies`` times (batch is axis 1 of per-step arrays)."""
    return {name: np.concatenate([value] * copies, axis=1) for name, value in tape.items()}


@cache
def _autograd_function() -> Any:
    """The rollout as a ``torch.autograd.Function`` (defined on first use: torch is imported only by the
    planner's torch loop, never around the compiled one)."""
    import torch

    class _Rollout(torch.autograd.Function):
        @staticmethod
        def forward(  # type: ignore[override]
            ctx: Any,
            initial: torch.Tensor,
            controls: torch.Tensor,
            dt: torch.Tensor,
            active: torch.Tensor,
            parameters: VacuumBotParameters,
            probe: Probe | None,
        ) -> torch.Tensor:
            c = controls.detach().numpy()
            d = dt.detach().numpy()
            act = active.numpy()
            tape: dict[str, np.ndarray] | None
            if native.available():
                states, tape = native.forward(initial.detach().numpy(), c, d, act, parameters), None
            else:
                states, tape = _forward(initial.detach().numpy(), c, d, act, parameters)
            ctx.saved = (states, c, d, act, tape, parameters, probe)
            return torch.from_numpy(states)

        @staticmethod
        def backward(ctx: Any, grad_output: torch.Tensor) -> tuple[Any, ...]:  # type: ignore[override]
            states, c, d, act, tape, parameters, probe = ctx.saved
            grad = grad_output.numpy()
            if tape is None:  # the compiled kernel: both cotangents in one pass
                with_probe = probe is not None and probe.final_cotangent is not None
                cotangents = np.zeros((2 if with_probe else 1, *grad.shape))
                cotangents[0] = grad
                if with_probe:
                    cotangents[1, :, -1] = probe.final_cotangent
                stacked_controls, stacked_dt = native.backward(cotangents, states, c, d, act, parameters)
                grad_controls, grad_dt = stacked_controls[0], stacked_dt[0]
                if with_probe:
                    probe.controls_gradient, probe.dt_gradient = stacked_controls[1], stacked_dt[1]
            elif probe is None or probe.final_cotangent is None:
                grad_controls, grad_dt = _backward(grad, states, c, d, act, tape, parameters)
            else:
                extra = np.zeros_like(grad)
                extra[:, -1] = probe.final_cotangent
                stacked_controls, stacked_dt = _backward(
                    np.concatenate([grad, extra]),
                    np.concatenate([states, states]),
                    np.concatenate([c, c]),
                    np.concatenate([d, d]),
                    np.concatenate([act, act]),
                    _stack(tape, 2),
                    parameters,
                )
                size = grad.shape[0]
                grad_controls, grad_dt = stacked_controls[:size], stacked_dt[:size]
                probe.controls_gradient = stacked_controls[size:]
                probe.dt_gradient = stacked_dt[size:]
            return None, torch.from_numpy(grad_controls), torch.from_numpy(grad_dt), None, None, None

    return _Rollout


def fast_rollout(
    initial: torch.Tensor,
    controls: torch.Tensor,
    dt: torch.Tensor,
    active: torch.Tensor,
    parameters: VacuumBotParameters,
    probe: Probe | None = None,
) -> torch.Tensor:
    """Same contract as ``VacuumBot.rollout``; differentiable w.r.t. controls and dt (not the start)."""
    result: torch.Tensor = _autograd_function().apply(initial, controls, dt, active, parameters, probe)
    return result


STAGE_SETTINGS = (
    "nominal_dt",
    "log_dt_low",
    "log_dt_high",
    "exponent_x",
    "exponent_theta",
    "exponent_y",
    "projection_x",
    "projection_theta",
    "projection_y",
    "learning_rate",
    "dt_learning_rate",
    "penalty",
    "success_margin",
    "relative_tolerance",
)
"""The planner's settings of one stage, in the order of the compiled kernel's ``config`` block."""


def stage_config(settings: dict[str, float]) -> np.ndarray:
    """The kernel's config block: the planner's settings, then the robot's constants (see _rollout.c)."""
    missing = [name for name in STAGE_SETTINGS if name not in settings]
    if missing:
        raise ValueError(f"stage settings lack {missing}")
    planner = [float(settings[name]) for name in STAGE_SETTINGS]
    return np.array([*planner, CLAIM_RADIUS, ARM_LENGTH, ARM_PIVOT_HEIGHT, WORLD_WIDTH], dtype=np.float64)


class Rollout:
    """The shooting planner's rollout for a VacuumBot (its parameters bound), callable like
    ``VacuumBot.rollout``, and the whole stage of the planner compiled (``optimise_stage``)."""

    def __init__(self, parameters: VacuumBotParameters) -> None:
        self.parameters = parameters

    def __call__(
        self,
        initial: torch.Tensor,
        controls: torch.Tensor,
        dt: torch.Tensor,
        active: torch.Tensor,
        probe: Any = None,
    ) -> torch.Tensor:
        return fast_rollout(initial, controls, dt, active, self.parameters, probe)

    def forward_numpy(
        self, initial: np.ndarray, controls: np.ndarray, dt: np.ndarray, active: np.ndarray
    ) -> np.ndarray | None:
        """States (B, T + 1, 6) in numpy from the compiled kernel, bit for bit what ``__call__`` returns
        with it; None when the kernel was not built (the planner then evaluates in torch)."""
        if not native.available():
            return None
        return native.forward(initial, controls, dt, active, self.parameters)

    def optimise_stage(
        self,
        *,
        horizons: np.ndarray,
        initial: np.ndarray,
        controls: np.ndarray,
        logit: np.ndarray,
        task: np.ndarray,
        alpha: np.ndarray,
        target: np.ndarray,
        network_kind: str,
        network_weights: dict[str, np.ndarray],
        settings: dict[str, float],
        iterations: int,
        check_every: int,
        network_members: int = 1,
        network_combine: str = "mean",
    ) -> dict[str, np.ndarray] | None:
        """One stage of the shooting planner (its projected-Adam loop) in C for trajectories sharing one
        style network (kind "none": no style term); None when the kernel was not built or cannot take
        this network. ``task`` (B, 2) is ``VacuumBot.task_tensor``'s start and dust x; a stacked
        ensemble's ``network_members`` and ``network_combine`` as in ``Architecture``."""
        if not native.available():
            return None
        network = native.LoopNetwork(network_kind, network_weights, network_members, network_combine)
        if not network.compiled():
            return None
        problem = native.LoopProblem(
            horizons=horizons,
            initial=initial,
            controls=controls,
            logit=logit,
            dust=np.ascontiguousarray(task[:, 1]),
            alpha=alpha,
            target=target,
            config=stage_config(settings),
            network=network,
            parameters=self.parameters,
        )
        result = native.optimise(problem, iterations, check_every)
        return {
            "controls": result.controls,
            "logit": result.logit,
            "best": result.best,
            "best_g": result.best_g,
            "found": result.found,
            "iterations": result.iterations,
            "converged": result.converged,
        }


def default_rollout(robot: Any) -> tuple[Rollout, type[Probe]]:
    """The shooting planner's rollout for a VacuumBot (its parameters bound) and the probe class."""
    return Rollout(robot.parameters), Probe
