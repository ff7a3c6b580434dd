"""The transcription: a robot's problem on K equal intervals as one parametric NLP, built once.

Decision vector ``w = [T, X_1..X_K (S each), U_0..U_{K-1} (U each), pool (2 H1, lifted style only)]``;
parameters ``p = [task vector (P), alpha, target (3), network weights, shift c (H1, lifted only)]``,
so a new task, alpha, target or retrained network re-solves the same NLP. The start state X_0 is the
task vector's first S entries (``CollocationRobot``). Constraints: the robot's exact dynamics
(equalities), the pooling equalities (lifted style only), the robot's ``g <= 0`` blocks;
state/control/time bounds are variable bounds.

**Lifted pooling** (``lifting="pool"``). The network pools over all K waypoints, so the Hessian of the
plain composition is dense over every knot (about 1000 x 1000 for Cassie). We make the pooled
quantities variables: ``m = mean_n h_n`` and ``q = sum_n exp(h_n - c)``, with ``c`` a parameter (the
warm start's max over waypoints, so q lies in [1, K] and never overflows) and
``logsumexp_n h_n = c + log q``. The 2 H1 pooling equalities have a Hessian that is block-diagonal per
waypoint; we build it per waypoint (an (S + 1) x (S + 1) block over the waypoint's state and T) and
assemble it, and only the small head (2 H1 -> 3) is dense. The optimum is the same; the reported style
cost is always the plain network's (``casadi_net``) at the returned trajectory. ``lifting="none"``
keeps the plain composition.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from vadcli.model import casadi_net
from vadcli.model.style_net import Architecture
from vadcli.optim.collocation.problem import TARGET_SIZE, CollocationRobot, Dimensions
from vadcli.types import FloatArray, Task, Trajectory

Lifting = Literal["pool", "none"]

_POOL_BLOCKS = (1, 2)
"""Indices of the pooling equalities among the constraint blocks (after the dynamics)."""


def _row_sum(matrix: Any) -> Any:
    """Sum over columns (CasADi's sum2; typed loosely, the stubs' overloads confuse mypy)."""
    return ca.sum2(matrix)


def _pool_derivatives(
    robot: CollocationRobot,
    architecture: Architecture,
    steps: int,
    states: ca.SX,
    duration: ca.SX,
    weights: ca.SX,
    shift: ca.SX,
    lam_mean: ca.SX,
    lam_sum: ca.SX,
    size: int,
) -> tuple[ca.SX, ca.SX]:
    """Jacobian rows and Lagrangian Hessian of the pooling equalities ``m - mean_n h_n`` and
    ``q - sum_n exp(h_n - c)`` over the decision vector (size ``size``; m and q are its last 2 H1).

    Each waypoint's h depends only on its own state and T, so the Jacobian is a row of
    2 H1 x (S + 1) blocks and the Hessian a sum of (S + 1) x (S + 1) blocks: derived once on a
    one-waypoint function and inlined per waypoint. (CasADi's own colouring of these dense rows takes
    ~10x longer to build.)
    """
    width = architecture.waypoint_hidden
    n_states = int(states.shape[0])
    state = ca.SX.sym("x", n_states)
    time_total = ca.SX.sym("T")
    mu = ca.SX.sym("mu", width)
    nu = ca.SX.sym("nu", width)
    c = ca.SX.sym("c", width)
    w = ca.SX.sym("w", weights.numel())
    hidden = casadi_net.waypoint_hidden(
        architecture,
        robot.casadi_features(state, time_total / steps),
        casadi_net.unflatten_weights(architecture, w),
    )
    terms = ca.vertcat(-hidden / steps, -ca.exp(hidden - c))
    local = ca.vertcat(time_total, state)
    lagrangian = ca.dot(ca.vertcat(mu, nu), terms)
    block = ca.Function(
        "pool_block", [local, mu, nu, c, w], [ca.jacobian(terms, local), ca.hessian(lagrangian, local)[0]]
    )
    jacobians, hessians = [], []
    for n in range(steps):
        jac_value, hess_value = block(ca.vertcat(duration, states[:, n]), lam_mean, lam_sum, shift, weights)
        jacobians.append(jac_value)
        hessians.append(hess_value)
    rest = size - 1 - n_states * steps - 2 * width  # the controls
    jacobian = ca.horzcat(
        sum(j[:, 0] for j in jacobians),
        *[j[:, 1:] for j in jacobians],
        ca.SX(2 * width, rest),
        ca.SX.eye(2 * width),
    )
    tail = size - 1 - n_states * steps
    top = ca.horzcat(sum(h[0, 0] for h in hessians), *[h[0, 1:] for h in hessians], ca.SX(1, tail))
    middle = ca.horzcat(ca.vertcat(*[h[1:, 0] for h in hessians]), ca.diagcat(*[h[1:, 1:] for h in hessians]))
    middle = ca.horzcat(middle, ca.SX(n_states * steps, tail))
    hessian = ca.vertcat(top, middle, ca.SX(tail, size))
    return jacobian, hessian


@dataclass(frozen=True)
class _Pieces:
    """The symbolic NLP before derivatives."""

    decision: ca.SX
    parameters: ca.SX
    objective: ca.SX
    equalities: list[ca.SX]
    inequalities: list[ca.SX]
    lam_f: ca.SX
    lam_g: ca.SX


def _jacobian_and_hessian(
    pieces: _Pieces, pool: tuple[ca.SX, ca.SX] | None, with_hessian: bool
) -> dict[str, ca.Function]:
    """Constraint Jacobian (and Lagrangian Hessian) assembled block by block.

    ``pool`` gives the pooling equalities' (equality blocks 1 and 2) Jacobian rows and Hessian; the
    other blocks are differentiated by CasADi, block by block (colouring the whole Jacobian at once,
    dense rows and the final time's dense column together, takes ~10 s).
    """
    blocks = [*pieces.equalities, *pieces.inequalities]
    g = ca.vertcat(*blocks)
    parts = [
        ca.SX(0, 0) if pool is not None and index in _POOL_BLOCKS else ca.jacobian(block, pieces.decision)
        for index, block in enumerate(blocks)
    ]
    lagrangian = pieces.lam_f * pieces.objective
    offset = 0
    for index, block in enumerate(blocks):
        rows = int(block.numel())
        if pool is None or index not in _POOL_BLOCKS:
            lagrangian = lagrangian + ca.dot(pieces.lam_g[offset : offset + rows], block)
        offset += rows
    if pool is not None:
        parts = [parts[0], pool[0], *parts[3:]]
    inputs = [pieces.decision, pieces.parameters]
    out = {"jac_g": ca.Function("nlp_jac_g", inputs, [g, ca.vertcat(*parts)], ["x", "p"], ["g", "jac_g_x"])}
    if with_hessian:
        hessian = ca.hessian(lagrangian, pieces.decision)[0]
        if pool is not None:
            hessian = hessian + pool[1]
        out["hess_lag"] = ca.Function(
            "nlp_hess_l",
            [*inputs, pieces.lam_f, pieces.lam_g],
            [ca.triu(hessian)],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )
    return out


class Transcription:
    """One robot's NLP on ``steps`` intervals, with the style network of ``architecture`` or none.

    ``nlp`` is CasADi's ``{x, p, f, g}`` with bounds ``lbg <= g <= ubg``; ``derivatives`` holds the
    hand-assembled ``jac_g`` (and, with ``exact_hessian``, ``hess_lag``) functions of the lifted style
    NLP for the solver (empty otherwise: the solver differentiates ``nlp`` itself). Packing a
    trajectory into a decision vector, unpacking it, the variable bounds and the parameter vector
    live here too.
    """

    def __init__(
        self,
        robot: CollocationRobot,
        steps: int,
        architecture: Architecture | None,
        lifting: Lifting = "pool",
        exact_hessian: bool = True,
    ) -> None:
        self.dimensions = size = Dimensions.of(robot)
        self.steps = steps
        self.architecture = architecture
        self.lifting: Lifting = lifting if architecture is not None else "none"
        duration = ca.SX.sym("T")
        states = ca.SX.sym("X", size.states, steps)
        controls = ca.SX.sym("U", size.controls, steps)
        task_vector = ca.SX.sym("task", size.task)
        alpha = ca.SX.sym("alpha")
        target = ca.SX.sym("target", TARGET_SIZE)
        weights = ca.SX.sym("weights", casadi_net.weight_count(architecture) if architecture else 0)
        width = architecture.waypoint_hidden if architecture and self.lifting == "pool" else 0
        shift = ca.SX.sym("shift", width)
        mean = ca.SX.sym("mean", width)
        sum_exp = ca.SX.sym("sum_exp", width)
        knots = ca.horzcat(task_vector[: size.states], states)
        dt = duration / steps

        equalities = [ca.vec(robot.casadi_dynamics(knots, controls, dt))]
        inequalities = [ca.vec(v) for v in robot.casadi_inequalities(knots, task_vector).values()]
        objective = robot.casadi_base_cost(duration, knots, controls, task_vector)
        if architecture is not None:
            features = robot.casadi_features(states, dt)
            if self.lifting == "pool":
                w = casadi_net.unflatten_weights(architecture, weights)
                hidden = casadi_net.waypoint_hidden(architecture, features, w)
                equalities.append(mean - _row_sum(hidden) / steps)
                equalities.append(sum_exp - _row_sum(ca.exp(hidden - ca.repmat(shift, 1, steps))))
                pooled = ca.vertcat(mean, shift + ca.log(sum_exp))
                output = casadi_net.output_from_pool(architecture, pooled, w)
                style = casadi_net.cost_from_output(architecture, output, target)
            else:
                style = casadi_net.style_cost_expression(architecture, features, weights, target)
            objective = objective + alpha * style

        decision = ca.vertcat(duration, ca.vec(states), ca.vec(controls), mean, sum_exp)
        parameters = ca.vertcat(task_vector, alpha, target, weights, shift)
        g = ca.vertcat(*equalities, *inequalities)
        self.n_decision = int(decision.numel())
        self.n_constraints = int(g.numel())
        self.n_equalities = int(sum(int(b.numel()) for b in equalities))
        self.n_lifted = 2 * width
        self.derivatives: dict[str, ca.Function] = {}
        if self.lifting == "pool":
            assert architecture is not None
            pieces = _Pieces(
                decision,
                parameters,
                objective,
                equalities,
                inequalities,
                ca.SX.sym("lam_f"),
                ca.SX.sym("lam_g", g.numel()),
            )
            n_dynamics = int(equalities[0].numel())
            lam_mean = pieces.lam_g[n_dynamics : n_dynamics + width]
            lam_sum = pieces.lam_g[n_dynamics + width : n_dynamics + 2 * width]
            pool = _pool_derivatives(
                robot,
                architecture,
                steps,
                states,
                duration,
                weights,
                shift,
                lam_mean,
                lam_sum,
                self.n_decision,
            )
            self.derivatives = _jacobian_and_hessian(pieces, pool, exact_hessian)
        self.nlp = {"x": decision, "p": parameters, "f": objective, "g": g}
        self.lbg = np.concatenate(
            [np.zeros(self.n_equalities), np.full(self.n_constraints - self.n_equalities, -np.inf)]
        )
        self.ubg = np.zeros(self.n_constraints)
        # (x, p) -> (f, g, grad f): the NLP's functions, for checks (e.g. finite at the warm start).
        self.evaluate = ca.Function(
            "evaluate",
            [decision, parameters],
            [objective, g, ca.gradient(objective, decision)],
            ["x", "p"],
            ["f", "g", "grad_f"],
        )
        self.activation_function: ca.Function | None = None
        if architecture is not None:
            features_in = ca.SX.sym("features", steps, architecture.feature_dim)
            w = casadi_net.unflatten_weights(architecture, weights)
            self.activation_function = ca.Function(
                "hidden", [features_in, weights], [casadi_net.waypoint_hidden(architecture, features_in, w)]
            )
        self.state_low = np.asarray(robot.state_low, dtype=np.float64)
        self.state_high = np.asarray(robot.state_high, dtype=np.float64)
        self.control_bound = float(robot.control_bound)

    # ------------------------------------------------------------------------------- packing
    def lifted_start(self, features: FloatArray, weights: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(pooled variables [m, q], shift c = max_n h_n) consistent with a trajectory's features."""
        if self.lifting == "none":
            return np.zeros(0), np.zeros(0)
        assert self.activation_function is not None
        hidden = np.asarray(self.activation_function(features, weights))
        shift = hidden.max(axis=1)
        return np.concatenate([hidden.mean(axis=1), np.exp(hidden - shift[:, None]).sum(axis=1)]), shift

    def pack(self, trajectory: Trajectory, lifted: FloatArray | None = None) -> FloatArray:
        """The decision vector of a trajectory on this grid (``lifted`` from ``lifted_start``)."""
        parts: list[FloatArray] = [
            np.array([trajectory.duration_s]),
            trajectory.states[1:].reshape(-1),
            trajectory.controls.reshape(-1),
        ]
        if self.n_lifted:
            parts.append(np.zeros(self.n_lifted) if lifted is None else lifted)
        return np.concatenate(parts)

    def unpack(self, x: FloatArray, task: Task, parameters: FloatArray) -> Trajectory:
        """The trajectory of a decision vector; its start X_0 is the parameters' (the task vector's)."""
        steps, n_states, n_controls = self.steps, self.dimensions.states, self.dimensions.controls
        duration = float(x[0])
        controls_at = 1 + n_states * steps
        states = np.vstack([parameters[:n_states], x[1:controls_at].reshape(steps, n_states)])
        controls = x[controls_at : controls_at + n_controls * steps].reshape(steps, n_controls)
        return Trajectory(task=task, states=states, controls=controls, dts=np.full(steps, duration / steps))

    def bounds(self, time_bounds: tuple[float, float]) -> tuple[FloatArray, FloatArray]:
        """(lower, upper) bounds of the decision vector for a task's (T_min, T_max)."""
        steps, width = self.steps, self.n_lifted // 2
        n_controls = self.dimensions.controls * steps
        low = np.concatenate(
            [
                [time_bounds[0]],
                np.tile(self.state_low, steps),
                np.full(n_controls, -self.control_bound),
                np.full(width, -np.inf),
                np.full(width, 1e-8),
            ]
        )
        high = np.concatenate(
            [
                [time_bounds[1]],
                np.tile(self.state_high, steps),
                np.full(n_controls, self.control_bound),
                np.full(2 * width, np.inf),
            ]
        )
        return low, high

    def parameters(
        self,
        task_vector: FloatArray,
        alpha: float,
        target: FloatArray,
        weights: FloatArray,
        shift: FloatArray,
    ) -> FloatArray:
        """The parameter vector ``p`` (see the module docstring)."""
        if task_vector.shape != (self.dimensions.task,):
            raise ValueError(
                f"the robot's task vector has shape {task_vector.shape}, its task_vector_names say "
                f"({self.dimensions.task},)"
            )
        return np.concatenate([task_vector, [alpha], target, weights, shift])
