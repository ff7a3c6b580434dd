"""A fast VacuumBot rollout for optimisation: numpy forward pass with a hand-written adjoint.

``VacuumBot.rollout`` (torch) is the reference definition of the dynamics. Backpropagating through its
Python loop of small torch ops costs about 15-20 ms per iteration for a batch; this module computes the
same states (to float64 rounding) and the exact vector-Jacobian product with numpy in a fraction of
that, wrapped as a ``torch.autograd.Function`` so the rest of the objective stays in torch. A test holds
the two equal, values and gradients.

The dynamics are piecewise smooth: which branch applies (airborne, landing, clipping, arm spring) is
recorded in the forward pass and the adjoint follows the same branches.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch

from robots.vacuumbot.model import (
    CONTROL_SCALE,
    FLOOR_TOLERANCE,
    MIN_FLOOR_ANGLE,
    STATE_HIGH,
    STATE_LOW,
    VacuumBotParameters,
)

MAX_FLOOR_ANGLE = math.pi - MIN_FLOOR_ANGLE


def _forward(
    initial: np.ndarray, controls: np.ndarray, dt: np.ndarray, active: np.ndarray, p: VacuumBotParameters
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    batch, steps, _ = controls.shape
    accel = controls * CONTROL_SCALE
    decay = np.exp(-p.friction * dt)
    states = np.empty((batch, steps + 1, 6))
    states[:, 0] = initial
    tape = {
        name: np.zeros((steps, batch), dtype=bool)
        for name in ("air", "spring_low", "spring_high", "land_cap", "landed")
    }
    tape["vclip"] = np.zeros((steps, batch, 3), dtype=bool)
    tape["pclip"] = np.zeros((steps, batch, 3), dtype=bool)
    tape["vzero"] = np.zeros((steps, batch, 3), dtype=bool)
    tape["v3"] = np.zeros((steps, batch, 3))
    vmax = STATE_HIGH[3:]
    for k in range(steps):
        s = states[:, k]
        x, theta, y = s[:, 0], s[:, 1], s[:, 2]
        a = accel[:, k]
        air = y > FLOOR_TOLERANCE
        low = theta < MIN_FLOOR_ANGLE
        high = theta > MAX_FLOOR_ANGLE
        spring = p.arm_spring * (
            np.where(low, MIN_FLOOR_ANGLE - theta, 0.0) - np.where(high, theta - MAX_FLOOR_ANGLE, 0.0)
        )
        v1 = np.empty((batch, 3))
        v1[:, 0] = (s[:, 3] + a[:, 0] * dt) * decay
        v1[:, 1] = s[:, 4] + (a[:, 1] + spring) * dt
        v1[:, 2] = s[:, 5] + np.where(air, -p.gravity, a[:, 2]) * dt
        vclip = np.abs(v1) > vmax
        v2 = np.clip(v1, -vmax, vmax)
        landing_speed = -y / dt
        cap = air & (landing_speed > v2[:, 2])
        v3 = v2.copy()
        v3[:, 2] = np.where(cap, landing_speed, v2[:, 2])
        p1 = s[:, :3] + dt[:, None] * v3
        p2 = np.clip(p1, STATE_LOW[:3], STATE_HIGH[:3])
        pclip = p2 != p1
        landed = air & (p2[:, 2] <= 1e-9)
        vzero = ((p2 <= STATE_LOW[:3]) & (v3 < 0)) | ((p2 >= STATE_HIGH[:3]) & (v3 > 0))
        vzero[:, 2] |= landed
        v4 = np.where(vzero, 0.0, v3)
        new = np.concatenate([p2, v4], axis=1)
        act = active[:, k]
        states[:, k + 1] = np.where(act[:, None], new, s)
        tape["air"][k], tape["spring_low"][k], tape["spring_high"][k] = air, low, high
        tape["land_cap"][k], tape["landed"][k] = cap, landed
        tape["vclip"][k], tape["pclip"][k], tape["vzero"][k], tape["v3"][k] = vclip, pclip, vzero, v3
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
    grad_controls = np.zeros_like(controls)
    grad_dt = np.zeros(batch)
    lam = grad_states[:, steps].copy()  # adjoint of state k + 1
    for k in range(steps - 1, -1, -1):
        s = states[:, k]
        act = active[:, k]
        air, cap = tape["air"][k], tape["land_cap"][k]
        v3 = tape["v3"][k]
        lam_p = lam[:, :3] * ~tape["pclip"][k]
        lam_v3 = lam[:, 3:] * ~tape["vzero"][k]
        # p1 = pos + dt * v3
        lam_pos = lam_p.copy()
        lam_v3 = lam_v3 + dt[:, None] * lam_p
        g_dt = (lam_p * v3).sum(1)
        # v3_y = cap ? -y/dt : v2_y
        lam_y_extra = np.where(cap, -lam_v3[:, 2] / dt, 0.0)
        g_dt += np.where(cap, lam_v3[:, 2] * s[:, 2] / dt**2, 0.0)
        lam_v2 = lam_v3.copy()
        lam_v2[:, 2] = np.where(cap, 0.0, lam_v3[:, 2])
        lam_v1 = lam_v2 * ~tape["vclip"][k]
        # velocity updates
        a = accel[:, k]
        theta = s[:, 1]
        low, high = tape["spring_low"][k], tape["spring_high"][k]
        spring = p.arm_spring * (
            np.where(low, MIN_FLOOR_ANGLE - theta, 0.0) - np.where(high, theta - MAX_FLOOR_ANGLE, 0.0)
        )
        lam_prev = np.zeros((batch, 6))
        lam_prev[:, :3] = lam_pos
        lam_prev[:, 2] += lam_y_extra
        lam_prev[:, 3] = lam_v1[:, 0] * decay
        lam_prev[:, 4] = lam_v1[:, 1]
        lam_prev[:, 5] = lam_v1[:, 2]
        lam_prev[:, 1] += lam_v1[:, 1] * dt * (-p.arm_spring) * (low | high)
        g_a = np.zeros((batch, 3))
        g_a[:, 0] = lam_v1[:, 0] * decay * dt
        g_a[:, 1] = lam_v1[:, 1] * dt
        g_a[:, 2] = np.where(air, 0.0, lam_v1[:, 2] * dt)
        g_dt += lam_v1[:, 0] * (a[:, 0] * decay - p.friction * decay * (s[:, 3] + a[:, 0] * dt))
        g_dt += lam_v1[:, 1] * (a[:, 1] + spring)
        g_dt += lam_v1[:, 2] * np.where(air, -p.gravity, a[:, 2])
        grad_controls[:, k] = np.where(act[:, None], g_a * CONTROL_SCALE, 0.0)
        grad_dt += np.where(act, g_dt, 0.0)
        lam = np.where(act[:, None], lam_prev, lam) + grad_states[:, k]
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
        states, tape = _forward(initial.detach().numpy(), c, d, act, parameters)
        ctx.saved = (states, c, d, act, tape, parameters, probe)
        return torch.from_numpy(states)

    @staticmethod
    def backward(ctx: Any, grad_output: torch.Tensor) -> tuple[Any, ...]:  # type: ignore[override]
        states, c, d, act, tape, parameters, probe = ctx.saved
        grad = grad_output.numpy()
        if probe is None or probe.final_cotangent is None:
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


def fast_rollout(
    initial: torch.Tensor,
    controls: torch.Tensor,
    dt: torch.Tensor,
    active: torch.Tensor,
    parameters: VacuumBotParameters,
    probe: Probe | None = None,
) -> torch.Tensor:
    """Same contract as ``VacuumBot.rollout``; differentiable w.r.t. controls and dt (not the start)."""
    result: torch.Tensor = _Rollout.apply(initial, controls, dt, active, parameters, probe)
    return result
