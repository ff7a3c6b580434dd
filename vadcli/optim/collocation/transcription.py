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

**Built small.** The lifted NLP's Jacobian and Hessian are MX functions over a few SX functions: the
rest of the NLP (differentiated by CasADi), one waypoint's pooling block ``map``-ped over the K
waypoints and assembled, and the style head's Hessian over [m, q] alone. Each entry is the same
arithmetic as when the K blocks were inlined into one SX expression (solves are bit for bit the
same), but nothing is built K times: a style NLP builds in a third to a half of the time.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from vadcli.model import casadi_net
from vadcli.model.network import Architecture
from vadcli.optim.collocation.problem import TARGET_SIZE, CollocationRobot, Dimensions
from vadcli.types import FloatArray, Task, Trajectory

Lifting = Literal["pool", "none"]

_POOL_BLOCKS = (1, 2)
"""Indices of the pooling equalities among the constraint blocks (after the dynamics)."""


def _row_sum(matrix: Any) -> Any:
    """Sum over columns (CasADi's sum2; typed loosely, the stubs' overloads confuse mypy)."""
    return ca.sum2(matrix)


@dataclass(frozen=True)
class _Pool:
    """Where the pooling equalities' derivatives read their inputs, and the two functions that make them.

    ``blocks``: the Jacobian (T and one waypoint's state (S + 1), c (H1), weights) -> (2 H1, S + 1)
    and the Lagrangian Hessian (the same, mu (H1), nu (H1), c, weights) -> (S + 1, S + 1) of that
    waypoint's terms (SX functions, or the same compiled: ``kernels``), mapped over the K waypoints;
    ``assemble_jacobian`` and ``assemble_hessian`` lay the K blocks out as the Jacobian rows (2 H1, n)
    and the Hessian (n, n) over the decision vector.
    """

    blocks: tuple[ca.Function, ca.Function]
    steps: int
    n_states: int
    multipliers: slice
    """lam_g's entries of the pooling equalities (mu, then nu)."""
    weights: slice
    shift: slice
    """The parameter vector's network weights and shift c."""

    def _local(self, x: ca.MX) -> ca.MX:
        steps, n_states = self.steps, self.n_states
        knots = ca.reshape(x[1 : 1 + n_states * steps], n_states, steps)
        return ca.vertcat(ca.repmat(x[0], 1, steps), knots)

    def jacobian(self, x: ca.MX, p: ca.MX) -> ca.MX:
        blocks = self.blocks[0].map(self.steps)(self._local(x), p[self.shift], p[self.weights])
        return assemble_jacobian(blocks, self.steps, self.n_states, int(x.numel()))

    def hessian(self, x: ca.MX, p: ca.MX, lam_g: ca.MX) -> ca.MX:
        multipliers = lam_g[self.multipliers]
        width = multipliers.numel() // 2
        blocks = self.blocks[1].map(self.steps)(
            self._local(x), multipliers[:width], multipliers[width:], p[self.shift], p[self.weights]
        )
        return assemble_hessian(blocks, self.steps, self.n_states, int(x.numel()))


def _columns(steps: int, span: int) -> tuple[list[int], list[int]]:
    """Of K blocks of ``span`` columns side by side: each block's first column, and all the others."""
    first = [n * span for n in range(steps)]
    return first, [n * span + j for n in range(steps) for j in range(1, span)]


def _column_sum(matrix: ca.MX) -> ca.MX:
    """The columns' sum, left to right (0 + c_1 + c_2 + ...: the order of Python's ``sum``)."""
    return ca.mtimes(matrix, ca.DM.ones(matrix.size2(), 1))


def assemble_jacobian(blocks: ca.MX, steps: int, n_states: int, size: int) -> ca.MX:
    """The pooling equalities' Jacobian rows (2 H1, n) from the K (2 H1, S + 1) blocks side by side:
    T's column is the blocks' first columns summed, each waypoint's state columns are its block's
    others, then the controls' (none) and [m, q]'s (the identity). Nonzeros are copied, not computed
    (an SX function of one assignment per entry took a seventh of the Jacobian's time)."""
    first, others = _columns(steps, n_states + 1)
    rows = blocks.size1()
    rest = size - 1 - n_states * steps - rows
    return ca.horzcat(_column_sum(blocks[:, first]), blocks[:, others], ca.MX(rows, rest), ca.MX.eye(rows))


def assemble_hessian(blocks: ca.MX, steps: int, n_states: int, size: int) -> ca.MX:
    """The pooling equalities' Lagrangian Hessian (n, n) from the K (S + 1, S + 1) blocks side by side:
    T's entry is the blocks' first entries summed, its row and column each waypoint's first row and
    column, and each waypoint's state block on the diagonal."""
    span = n_states + 1
    first, others = _columns(steps, span)
    tail = size - 1 - n_states * steps
    states = blocks[1:, others]  # (S, K S): the diagonal blocks side by side
    rows, columns = states.sparsity().get_triplet()
    shifted = [row + (column // n_states) * n_states for row, column in zip(rows, columns, strict=True)]
    diagonal = ca.Sparsity.triplet(n_states * steps, n_states * steps, shifted, columns)
    block_diagonal = ca.MX(diagonal, states.nz[:])  # the same nonzeros in the same (column) order
    top = ca.horzcat(_column_sum(blocks[0, first]), blocks[0, others], ca.MX(1, tail))
    middle = ca.horzcat(ca.vec(blocks[1:, first]), block_diagonal, ca.MX(n_states * steps, tail))
    return ca.vertcat(top, middle, ca.MX(tail, size))


def _pool_derivatives(
    robot: CollocationRobot,
    architecture: Architecture,
    steps: int,
    n_states: int,
    n_weights: int,
) -> tuple[ca.Function, ca.Function]:
    """The ``blocks`` of ``_Pool`` for the pooling equalities ``m - mean_n h_n`` and
    ``q - sum_n exp(h_n - c)`` on ``steps`` waypoints (m and q are the decision vector's last 2 H1).

    Each waypoint's h depends only on its own state and T, so the Jacobian is a row of
    2 H1 x (S + 1) blocks and the Hessian a sum of (S + 1) x (S + 1) blocks: derived once on a
    one-waypoint function, evaluated for every waypoint by ``map`` and assembled (``assemble_jacobian``,
    ``assemble_hessian``). (CasADi's own colouring of these dense rows takes ~10x longer to build;
    inlining the K blocks into one expression made the NLP's largest functions, slow to build and to
    load.)
    """
    width = architecture.waypoint_hidden
    state = ca.SX.sym("x", n_states)
    time_total = ca.SX.sym("T")
    mu = ca.SX.sym("mu", width)
    nu = ca.SX.sym("nu", width)
    c = ca.SX.sym("c", width)
    w = ca.SX.sym("w", n_weights)
    hidden = casadi_net.waypoint_hidden(
        architecture,
        robot.casadi_features(state, time_total / steps),
        casadi_net.unflatten_weights(architecture, w),
    )
    terms = ca.vertcat(-hidden / steps, -ca.exp(hidden - c))
    local = ca.vertcat(time_total, state)
    lagrangian = ca.dot(ca.vertcat(mu, nu), terms)
    blocks = (
        ca.Function("pool_jacobian_block", [local, c, w], [ca.jacobian(terms, local)]),
        ca.Function("pool_hessian_block", [local, mu, nu, c, w], [ca.hessian(lagrangian, local)[0]]),
    )
    return blocks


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
    style: tuple[ca.SX, ca.SX, ca.SX] | None = None
    """(the base cost, alpha C_style, the pooled variables [m, q] C_style depends on) when
    ``objective`` is their sum: the style term's Hessian is then derived over [m, q] alone (a dense
    2 H1 block; colouring it with the whole decision vector made half of the NLP's build)."""


def _jacobian_and_hessian(pieces: _Pieces, pool: _Pool | None, with_hessian: bool) -> dict[str, ca.Function]:
    """Constraint Jacobian (and Lagrangian Hessian) assembled block by block.

    ``pool`` gives the pooling equalities' (equality blocks 1 and 2) Jacobian rows and Hessian; the
    other blocks are differentiated by CasADi, block by block (colouring the whole Jacobian at once,
    dense rows and the final time's dense column together, takes ~10 s). With ``pool`` the functions
    are MX graphs over SX functions: the rest of the NLP, ``pool.blocks`` mapped over the waypoints
    and their assembly; every entry is computed by the same arithmetic as one inlined expression.
    """
    blocks = [*pieces.equalities, *pieces.inequalities]
    g = ca.vertcat(*blocks)
    parts = [
        ca.SX(0, 0) if pool is not None and index in _POOL_BLOCKS else ca.jacobian(block, pieces.decision)
        for index, block in enumerate(blocks)
    ]
    objective, style = pieces.objective, None
    if pool is not None and pieces.style is not None:
        objective, styled, pooled = pieces.style
        if with_hessian:
            style = ca.hessian(pieces.lam_f * styled, pooled)[0]
    lagrangian = pieces.lam_f * objective
    offset = 0
    for index, block in enumerate(blocks):
        rows = int(block.numel())
        if pool is None or index not in _POOL_BLOCKS:
            lagrangian = lagrangian + ca.dot(pieces.lam_g[offset : offset + rows], block)
        offset += rows
    inputs = [pieces.decision, pieces.parameters]
    names = ["x", "p"]
    hessian = ca.hessian(lagrangian, pieces.decision)[0] if with_hessian else None
    if pool is None:
        out = {"jac_g": ca.Function("nlp_jac_g", inputs, [g, ca.vertcat(*parts)], names, ["g", "jac_g_x"])}
        if hessian is not None:
            out["hess_lag"] = ca.Function(
                "nlp_hess_l",
                [*inputs, pieces.lam_f, pieces.lam_g],
                [ca.triu(hessian)],
                [*names, "lam_f", "lam_g"],
                ["triu_hess_gamma_x_x"],
            )
        return out
    x = ca.MX.sym("x", pieces.decision.sparsity())
    p = ca.MX.sym("p", pieces.parameters.sparsity())
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", pieces.lam_g.sparsity())
    rest = ca.Function("rest_jac_g", inputs, [g, parts[0], ca.vertcat(*parts[3:])])
    g_value, dynamics, others = rest(x, p)
    out = {
        "jac_g": ca.Function(
            "nlp_jac_g",
            [x, p],
            [g_value, ca.vertcat(dynamics, pool.jacobian(x, p), others)],
            names,
            ["g", "jac_g_x"],
        )
    }
    if hessian is not None:
        rest_hessian = ca.Function("rest_hess_l", [*inputs, pieces.lam_f, pieces.lam_g], [hessian])
        total = rest_hessian(x, p, lam_f, lam_g) + pool.hessian(x, p, lam_g)
        if style is not None:  # [m, q] are the decision vector's last entries
            before = int(pieces.decision.numel()) - int(style.shape[0])
            embedded = ca.diagcat(ca.SX(before, before), style)
            total = total + ca.Function("style_hess_l", [*inputs, pieces.lam_f], [embedded])(x, p, lam_f)
        out["hess_lag"] = ca.Function(
            "nlp_hess_l",
            [x, p, lam_f, lam_g],
            [ca.triu(total)],
            [*names, "lam_f", "lam_g"],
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
        compiled_kernels: bool | Literal["now"] = True,
    ) -> None:
        """``compiled_kernels``: evaluate the pooling blocks with compiled kernels when the cache has
        them (``kernels``; the same numbers, bit for bit), "now": compile them first if it has not."""
        self.dimensions = size = Dimensions.of(robot)
        self.steps = steps
        self.architecture = architecture
        self.lifting: Lifting = lifting if architecture is not None else "none"
        self.compiled_kernels = compiled_kernels
        self.kernel_blocks: tuple[ca.Function, ca.Function] | None = None
        """The SX blocks whose compiled kernels ``derivatives`` uses (None: it uses the SX blocks)."""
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
        objective = base_cost = robot.casadi_base_cost(duration, knots, controls, task_vector)
        styled = ca.SX(0, 0)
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
            styled = alpha * style
            objective = objective + styled

        decision = ca.vertcat(duration, ca.vec(states), ca.vec(controls), mean, sum_exp)
        parameters = ca.vertcat(task_vector, alpha, target, weights, shift)
        g = ca.vertcat(*equalities, *inequalities)
        self.n_decision = int(decision.numel())
        self.n_constraints = int(g.numel())
        self.n_equalities = int(sum(int(b.numel()) for b in equalities))
        self.n_lifted = 2 * width
        self._derivative_inputs: tuple[_Pieces, Any, tuple[Any, ...], bool] | None = None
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
                (base_cost, styled, ca.vertcat(mean, sum_exp)),
            )
            n_dynamics = int(equalities[0].numel())
            n_task = size.task + 1 + TARGET_SIZE
            n_weights = int(weights.numel())
            self._derivative_inputs = (
                pieces,
                functools.partial(
                    _Pool,
                    steps=steps,
                    n_states=size.states,
                    multipliers=slice(n_dynamics, n_dynamics + 2 * width),
                    weights=slice(n_task, n_task + n_weights),
                    shift=slice(n_task + n_weights, n_task + n_weights + width),
                ),
                (robot, architecture, steps, size.states, n_weights),
                exact_hessian,
            )
        self.nlp = {"x": decision, "p": parameters, "f": objective, "g": g}
        self.lbg = np.concatenate(
            [np.zeros(self.n_equalities), np.full(self.n_constraints - self.n_equalities, -np.inf)]
        )
        self.ubg = np.zeros(self.n_constraints)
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

    @functools.cached_property
    def derivatives(self) -> dict[str, ca.Function]:
        """The hand-assembled ``jac_g`` (and ``hess_lag``) of the lifted style NLP, built on first use
        (a solver on compiled functions never needs them); empty otherwise."""
        if self._derivative_inputs is None:
            return {}
        pieces, pool, pool_inputs, exact_hessian = self._derivative_inputs
        blocks = _pool_derivatives(*pool_inputs)
        if self.compiled_kernels:
            from vadcli.optim.collocation.kernels import kernels

            found = kernels(blocks, foreground=True if self.compiled_kernels == "now" else None)
            self.kernel_blocks, blocks = (blocks if found is not blocks else None), found
        return _jacobian_and_hessian(pieces, pool(blocks=blocks), exact_hessian)

    @functools.cached_property
    def evaluate(self) -> ca.Function:
        """(x, p) -> (f, g, grad f): the NLP's functions, for checks (e.g. finite at the warm start);
        built on first use (no solve needs it)."""
        decision, parameters = self.nlp["x"], self.nlp["p"]
        return ca.Function(
            "evaluate",
            [decision, parameters],
            [self.nlp["f"], self.nlp["g"], ca.gradient(self.nlp["f"], decision)],
            ["x", "p"],
            ["f", "g", "grad_f"],
        )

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
