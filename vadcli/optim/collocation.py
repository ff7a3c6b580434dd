"""Direct transcription with CasADi + IPOPT for collocation robots (Cassie), the style network inside.

One NLP is built per (robot, grid size, network architecture, solver options) and cached; the task
(start, goal, cones), alpha, the target VAD and the network weights are its *parameters*, so a new
query or a retrained network re-solves the same NLP. Two stages per query:

1. **base** (no style) from the robot's ``initial_guess`` (turn, then walk around the cones);
2. **style**, ``base + alpha * C_style``, from the base solution (primal warm start; IPOPT's
   ``warm_start_init_point`` with a small ``mu_init`` was measured 2-5x slower: the style gradient
   moves the optimum far, and iterates pinned to the old active bounds then crawl).

Decision vector ``w = [T, X_1..X_K (12 each), U_0..U_{K-1} (6 each), pool (2 H1, style only)]``; the
start state X_0 is a parameter. Constraints: exact zero-order-hold dynamics (equalities), leg length,
gait hull and cones (``g <= 0``), state/control/time bounds as variable bounds. Exact Hessians.

**Lifted pooling** (``lifting="pool"``). The network pools over all K waypoints, so the Hessian of the
plain composition is dense over every knot (about 1000 x 1000). We make the pooled quantities
variables: ``m = mean_n h_n`` and ``q = sum_n exp(h_n - c)``, with ``c`` a parameter (the warm start's
max over waypoints, so q lies in [1, K] and never overflows) and ``logsumexp_n h_n = c + log q``. The
2 H1 pooling equalities have a Hessian that is block-diagonal per waypoint; we build it per waypoint
(a 13 x 13 block over the waypoint's state and T) and assemble it, and only the small head
(2 H1 -> 3) is dense. The optimum is the same; the reported style cost is always the plain network's
(``casadi_net``) at the returned trajectory. ``lifting="none"`` keeps the plain composition.

Every solve returns a ``SolveRecord``: IPOPT's return status (``"converged"`` only for
``Solve_Succeeded``), iterations, the largest constraint violation computed by the robot from the
returned trajectory, wall time, and success = IPOPT success and violation <= 1e-6 and the robot's
success constraint (Cassie: within 5 cm of the goal). A failed solve keeps IPOPT's last iterate (or,
if that is not finite, the warm start, noted in ``meta``) and is flagged; it is never passed off as a
success. Iteration caps only, never CPU-time caps.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Hashable
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any, Literal, Protocol

import casadi as ca
import numpy as np

from vadcli.errors import InvalidInputError
from vadcli.model import casadi_net
from vadcli.model.style_net import Architecture, StyleTerm
from vadcli.types import VAD, FloatArray, SolveRecord, Task, Trajectory

if TYPE_CHECKING:
    from robots.base import RobotSpec

DEFAULT_ALPHA = 1e5
"""The release's style coefficient (the style cost ``mean_d (f - e)^2`` is at most 4)."""

Lifting = Literal["pool", "none"]
Stage = Literal["base", "style"]

_STATUS = {
    "Solve_Succeeded": "converged",
    "Solved_To_Acceptable_Level": "acceptable",
    "Maximum_Iterations_Exceeded": "max_iterations",
    "Infeasible_Problem_Detected": "infeasible",
    "Restoration_Failed": "restoration_failed",
    "Invalid_Number_Detected": "invalid_number",
    "Search_Direction_Becomes_Too_Small": "step_too_small",
}


class CollocationRobot(Protocol):
    """What a robot offers this transcription (see robots.cassie.model.Cassie)."""

    @property
    def spec(self) -> RobotSpec: ...
    @property
    def parameters(self) -> Hashable:
        """Frozen, hashable settings of the robot (part of the NLP cache key)."""
        ...

    @property
    def state_low(self) -> FloatArray: ...
    @property
    def state_high(self) -> FloatArray: ...
    @property
    def control_bound(self) -> float: ...

    def validate_task(self, task: Task) -> None: ...
    def intervals(self, task: Task) -> int: ...
    def time_bounds(self, task: Task) -> tuple[float, float]: ...
    def task_vector(self, task: Task) -> FloatArray: ...
    def initial_guess(self, task: Task) -> Trajectory: ...
    def features(self, trajectory: Trajectory) -> FloatArray: ...
    def success_error(self, trajectory: Trajectory) -> float: ...
    def constraint_violation(self, trajectory: Trajectory) -> float: ...
    def casadi_dynamics(self, knots: ca.SX, controls: ca.SX, dt: ca.SX) -> ca.SX: ...
    def casadi_inequalities(self, knots: ca.SX, task_vector: ca.SX) -> dict[str, ca.SX]: ...
    def casadi_base_cost(
        self, duration: ca.SX, knots: ca.SX, controls: ca.SX, task_vector: ca.SX
    ) -> ca.SX: ...
    def casadi_features(self, waypoints: ca.SX, dt: ca.SX) -> ca.SX: ...


@dataclass(frozen=True)
class CollocationOptions:
    """Solver settings. Those marked (built) are part of the NLP cache key."""

    max_iter_base: int = 1000
    max_iter_style: int = 1000
    tolerance: float = 1e-6
    """IPOPT ``tol``, on the scaled NLP error (built)."""
    constraint_tolerance: float = 1e-8
    """IPOPT ``constr_viol_tol`` (unscaled) (built); success needs a violation <= 1e-6."""
    alpha: float | None = None
    """When set, overrides every StyleTerm's alpha (DEFAULT_ALPHA is the release's 1e5)."""
    print_level: int = 0
    """IPOPT output, 0 = silent (built)."""
    hessian: Literal["exact", "limited-memory"] = "exact"
    """Hessian of the style stage (built); the base stage always uses the exact Hessian."""
    lifting: Lifting = "pool"
    """Make the pooled vector a variable so the exact Hessian stays sparse (built)."""
    style_mu_init: float = 0.1
    """IPOPT ``mu_init`` of the style stage (built)."""
    linear_solver: str = "mumps"
    """(built)"""
    ipopt_base: tuple[tuple[str, Any], ...] = ()
    """Extra IPOPT options for the base stage, e.g. (("mu_strategy", "adaptive"),) (built)."""
    ipopt_style: tuple[tuple[str, Any], ...] = ()
    """Extra IPOPT options for the style stage (built)."""

    def __post_init__(self) -> None:
        if self.max_iter_base < 0 or self.max_iter_style < 0:
            raise InvalidInputError(
                f"iteration caps must be >= 0, got {self.max_iter_base} and {self.max_iter_style}"
            )
        if not (self.tolerance > 0 and self.constraint_tolerance > 0 and self.style_mu_init > 0):
            raise InvalidInputError("tolerances and mu_init must be positive")
        if self.alpha is not None and not (math.isfinite(self.alpha) and self.alpha >= 0):
            raise InvalidInputError(f"alpha must be a finite number >= 0, got {self.alpha!r}")

    def built(self, stage: Stage) -> tuple[Any, ...]:
        common = (self.tolerance, self.constraint_tolerance, self.print_level, self.linear_solver)
        if stage == "base":
            return (*common, self.max_iter_base, self.ipopt_base)
        return (
            *common,
            self.max_iter_style,
            self.hessian,
            self.lifting,
            self.style_mu_init,
            self.ipopt_style,
        )


def _ipopt_options(options: CollocationOptions, stage: Stage) -> dict[str, Any]:
    opts: dict[str, Any] = {
        "print_time": False,
        "ipopt.print_level": options.print_level,
        "ipopt.sb": "yes",
        "ipopt.tol": options.tolerance,
        "ipopt.constr_viol_tol": options.constraint_tolerance,
        "ipopt.linear_solver": options.linear_solver,
        "ipopt.max_iter": options.max_iter_base if stage == "base" else options.max_iter_style,
    }
    if options.linear_solver == "mumps":
        # AMD ordering: measured 10-25% faster than MUMPS's automatic choice on these KKT systems.
        opts["ipopt.mumps_pivot_order"] = 0
    if stage == "style":
        opts["ipopt.mu_init"] = options.style_mu_init
        opts["ipopt.hessian_approximation"] = options.hessian
    extra = options.ipopt_style if stage == "style" else options.ipopt_base
    opts.update({f"ipopt.{name}": value for name, value in extra})
    return opts


# ----------------------------------------------------------------------------- derivatives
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

    Each waypoint's h depends only on its own state and T, so the Jacobian is a row of 2 H1 x 13 blocks
    and the Hessian a sum of 13 x 13 blocks: derived once on a one-waypoint function and inlined per
    waypoint. (CasADi's own colouring of these dense rows takes ~10x longer to build.)
    """
    width = architecture.waypoint_hidden
    state = ca.SX.sym("x", 12)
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
    rest = size - 1 - 12 * steps - 2 * width  # the controls
    jacobian = ca.horzcat(
        sum(j[:, 0] for j in jacobians),
        *[j[:, 1:] for j in jacobians],
        ca.SX(2 * width, rest),
        ca.SX.eye(2 * width),
    )
    tail = size - 1 - 12 * steps
    top = ca.horzcat(sum(h[0, 0] for h in hessians), *[h[0, 1:] for h in hessians], ca.SX(1, tail))
    middle = ca.horzcat(ca.vertcat(*[h[1:, 0] for h in hessians]), ca.diagcat(*[h[1:, 1:] for h in hessians]))
    middle = ca.horzcat(middle, ca.SX(12 * steps, tail))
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
        ca.SX(0, 0) if pool is not None and index in (1, 2) else ca.jacobian(block, pieces.decision)
        for index, block in enumerate(blocks)
    ]
    lagrangian = pieces.lam_f * pieces.objective
    offset = 0
    for index, block in enumerate(blocks):
        rows = int(block.numel())
        if pool is None or index not in (1, 2):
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


class CollocationProblem:
    """One transcribed NLP (a grid size, optionally a network architecture) with its IPOPT solver."""

    def __init__(
        self,
        robot: CollocationRobot,
        steps: int,
        architecture: Architecture | None,
        options: CollocationOptions,
        stage: Stage,
    ) -> None:
        start = time.perf_counter()
        self.steps = steps
        self.architecture = architecture
        self.stage = stage
        self.lifting: Lifting = options.lifting if architecture is not None else "none"
        duration = ca.SX.sym("T")
        states = ca.SX.sym("X", 12, steps)
        controls = ca.SX.sym("U", 6, steps)
        task_vector = ca.SX.sym("task", 18)
        alpha = ca.SX.sym("alpha")
        target = ca.SX.sym("target", 3)
        weights = ca.SX.sym("weights", casadi_net.weight_count(architecture) if architecture else 0)
        width = architecture.waypoint_hidden if architecture and self.lifting == "pool" else 0
        shift = ca.SX.sym("shift", width)
        mean = ca.SX.sym("mean", width)
        sum_exp = ca.SX.sym("sum_exp", width)
        knots = ca.horzcat(task_vector[:12], states)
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
        solver_options = _ipopt_options(options, stage)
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
            n_dyn = 12 * steps
            lam_mean = pieces.lam_g[n_dyn : n_dyn + width]
            lam_sum = pieces.lam_g[n_dyn + width : n_dyn + 2 * width]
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
            solver_options.update(_jacobian_and_hessian(pieces, pool, options.hessian == "exact"))
        nlp = {"x": decision, "p": parameters, "f": objective, "g": g}
        self.nlp = nlp
        self.solver = ca.nlpsol(f"{stage}_{steps}", "ipopt", nlp, solver_options)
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
        self.build_time_s = time.perf_counter() - start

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
        parts: list[FloatArray] = [
            np.array([trajectory.duration_s]),
            trajectory.states[1:].reshape(-1),
            trajectory.controls.reshape(-1),
        ]
        if self.n_lifted:
            parts.append(np.zeros(self.n_lifted) if lifted is None else lifted)
        return np.concatenate(parts)

    def unpack(self, x: FloatArray, task: Task, start: FloatArray) -> Trajectory:
        steps = self.steps
        duration = float(x[0])
        states = np.vstack([start, x[1 : 1 + 12 * steps].reshape(steps, 12)])
        controls = x[1 + 12 * steps : 1 + 18 * steps].reshape(steps, 6)
        return Trajectory(task=task, states=states, controls=controls, dts=np.full(steps, duration / steps))

    def bounds(self, time_bounds: tuple[float, float]) -> tuple[FloatArray, FloatArray]:
        steps, width = self.steps, self.n_lifted // 2
        low = np.concatenate(
            [
                [time_bounds[0]],
                np.tile(self.state_low, steps),
                np.full(6 * steps, -self.control_bound),
                np.full(width, -np.inf),
                np.full(width, 1e-8),
            ]
        )
        high = np.concatenate(
            [
                [time_bounds[1]],
                np.tile(self.state_high, steps),
                np.full(6 * steps, self.control_bound),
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
        return np.concatenate([task_vector, [alpha], target, weights, shift])


@dataclass
class NLPCache:
    """Built problems keyed by (robot, its parameters, grid size, architecture, stage, built options)."""

    problems: dict[tuple[Any, ...], CollocationProblem] = field(default_factory=dict)
    builds: int = 0
    build_time_s: float = 0.0

    def get(
        self,
        robot: CollocationRobot,
        steps: int,
        architecture: Architecture | None,
        options: CollocationOptions,
        stage: Stage,
    ) -> CollocationProblem:
        key = (type(robot).__name__, robot.parameters, steps, architecture, stage, options.built(stage))
        problem = self.problems.get(key)
        if problem is None:
            problem = CollocationProblem(robot, steps, architecture, options, stage)
            self.problems[key] = problem
            self.builds += 1
            self.build_time_s += problem.build_time_s
        return problem

    def clear(self) -> None:
        self.problems.clear()
        self.builds = 0
        self.build_time_s = 0.0


DEFAULT_CACHE = NLPCache()
"""The process-wide cache ``plan_cassie`` uses unless given another."""


@dataclass(frozen=True)
class _Solved:
    trajectory: Trajectory
    record: SolveRecord
    note: str | None


_STYLE_FUNCTIONS: dict[tuple[Architecture, int], ca.Function] = {}


def evaluate_style_cost(
    robot: CollocationRobot, trajectory: Trajectory, style: StyleTerm, weights: FloatArray | None = None
) -> float:
    """The plain network's style cost of a trajectory (without alpha)."""
    key = (style.architecture, trajectory.steps)
    function = _STYLE_FUNCTIONS.get(key)
    if function is None:
        function = casadi_net.casadi_style_function(style.architecture, trajectory.steps)
        _STYLE_FUNCTIONS[key] = function
    flat = casadi_net.flatten_weights(style.architecture, style.weights) if weights is None else weights
    return float(function(robot.features(trajectory), flat, _style_target(style)))


def _style_target(style: StyleTerm) -> FloatArray:
    if style.architecture.kind == "cost":
        return np.zeros(3)
    if style.target is None:
        raise InvalidInputError("a style term of kind 'vad' needs a target VAD")
    target = np.asarray(style.target, dtype=np.float64).reshape(-1)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise InvalidInputError(f"a style target needs 3 finite values, got {style.target!r}")
    return target


def _solve(
    robot: CollocationRobot,
    problem: CollocationProblem,
    task: Task,
    x0: FloatArray,
    parameters: FloatArray,
    style: StyleTerm | None,
    weights: FloatArray,
) -> _Solved:
    low, high = problem.bounds(robot.time_bounds(task))
    x0 = np.clip(x0, low, high)
    start_time = time.perf_counter()
    result = problem.solver(x0=x0, p=parameters, lbx=low, ubx=high, lbg=problem.lbg, ubg=problem.ubg)
    wall = time.perf_counter() - start_time
    stats = problem.solver.stats()
    x = np.asarray(result["x"], dtype=np.float64).reshape(-1)
    note = None
    if np.all(np.isfinite(x)):
        trajectory = problem.unpack(x, task, parameters[:12])
    else:
        note = "IPOPT's last iterate was not finite; the trajectory is the warm start"
        trajectory = problem.unpack(x0, task, parameters[:12])
    return_status = str(stats.get("return_status", "unknown"))
    violation = robot.constraint_violation(trajectory)
    reached = robot.success_error(trajectory) <= 0.0
    ipopt_success = bool(stats.get("success", False)) and note is None
    record = SolveRecord(
        status=_STATUS.get(return_status, return_status.lower()),
        iterations=int(stats.get("iter_count", 0)),
        constraint_violation=float(violation),
        wall_time_s=wall,
        success=bool(ipopt_success and violation <= 1e-6 and reached),
        objective=float(result["f"]),
        style_cost=float("nan") if style is None else evaluate_style_cost(robot, trajectory, style, weights),
    )
    return _Solved(trajectory=trajectory, record=record, note=note)


def plan_cassie(
    robot: CollocationRobot,
    tasks: list[Task],
    styles: list[StyleTerm | None],
    options: CollocationOptions,
    *,
    progress: Callable[[int, int], None] | None = None,
    cache: NLPCache | None = None,
) -> list[Trajectory]:
    """Optimise one trajectory per (task, style): base solve, then (if a style is given) style solve.

    Each returned Trajectory's ``solve`` is the final stage's record; ``meta["base_solve"]`` holds the
    base record as a dict (its ``style_cost`` scored under the query's style); ``target`` is the
    style's target VAD (kind "vad"). Base solutions are shared between queries with the same task.
    """
    if len(tasks) != len(styles):
        raise InvalidInputError(f"got {len(tasks)} tasks but {len(styles)} styles; they must pair up")
    cache = DEFAULT_CACHE if cache is None else cache
    feature_count = len(robot.spec.feature_names)
    bases: dict[str, _Solved] = {}
    out: list[Trajectory] = []
    for index, (task, style) in enumerate(zip(tasks, styles, strict=True)):
        robot.validate_task(task)
        alpha = 0.0
        weights = np.zeros(0)
        target = np.zeros(3)
        if style is not None:
            alpha = float(options.alpha if options.alpha is not None else style.alpha)
            if not (math.isfinite(alpha) and alpha >= 0):
                raise InvalidInputError(f"alpha must be a finite number >= 0, got {alpha!r}")
            if style.architecture.feature_dim != feature_count:
                raise InvalidInputError(
                    f"the network expects {style.architecture.feature_dim} features per waypoint, "
                    f"the robot gives {feature_count}"
                )
            target = _style_target(style)
            weights = casadi_net.flatten_weights(style.architecture, style.weights)
        steps = robot.intervals(task)
        task_vector = robot.task_vector(task)
        key = task.to_json()
        base = bases.get(key)
        if base is None:
            problem = cache.get(robot, steps, None, options, "base")
            guess = robot.initial_guess(task)
            parameters = problem.parameters(task_vector, 0.0, np.zeros(3), np.zeros(0), np.zeros(0))
            base = _solve(robot, problem, task, problem.pack(guess), parameters, None, weights)
            bases[key] = base
        base_record = base.record
        if style is not None:
            base_record = SolveRecord(
                **{
                    **asdict(base.record),
                    "style_cost": evaluate_style_cost(robot, base.trajectory, style, weights),
                }
            )
        meta: dict[str, Any] = {"base_solve": asdict(base_record), "intervals": steps}
        if base.note:
            meta["base_note"] = base.note
        if style is None:
            final, record = base.trajectory, base_record
        else:
            problem = cache.get(robot, steps, style.architecture, options, "style")
            lifted, shift = problem.lifted_start(robot.features(base.trajectory), weights)
            parameters = problem.parameters(task_vector, alpha, target, weights, shift)
            solved = _solve(
                robot, problem, task, problem.pack(base.trajectory, lifted), parameters, style, weights
            )
            final, record = solved.trajectory, solved.record
            meta["alpha"] = alpha
            if solved.note:
                meta["note"] = solved.note
        vad = VAD.from_array(target) if style is not None and style.architecture.kind == "vad" else None
        out.append(
            Trajectory(
                task=task,
                states=final.states,
                controls=final.controls,
                dts=final.dts,
                target=vad,
                solve=record,
                meta=meta,
            )
        )
        if progress is not None:
            progress(index + 1, len(tasks))
    return out
