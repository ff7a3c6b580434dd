"""Direct transcription with CasADi + IPOPT for collocation robots (Cassie), the style network inside.

One NLP is built per (robot, grid size, network architecture, solver options) and cached; the task
(start, goal, cones), alpha, the target VAD and the network weights are its *parameters*, so a new
query or a retrained network re-solves the same NLP. Two stages per query:

1. **base** (no style): warm-started from the robot's ``initial_guess`` (turn, then walk around the
   cones), exact Hessian;
2. **style**: ``base + alpha * C_style`` warm-started from the base solution (primal and dual,
   ``warm_start_init_point``, small ``mu_init``).

Decision vector ``w = [T, X_1..X_K (12 each), U_0..U_{K-1} (6 each), pool (2 H1, style only)]``; the
start state X_0 is a parameter. Constraints: exact zero-order-hold dynamics (equalities), leg length,
gait hull and cones (``g <= 0``), state/control/time bounds as variable bounds.

**Lifted pooling.** The network pools over all K waypoints, so the exact Hessian of the style cost is
dense over every knot (about 1000 x 1000). We make the pooled vector a variable: ``m = mean_n h_n``
and ``sum_n exp(h_n - s) = 1`` (i.e. ``s = logsumexp_n h_n``) are 2 H1 equality constraints whose
Hessians are block-diagonal per waypoint; only the small head (2 H1 -> 3) is dense. The optimum is
the same; the reported style cost is always the unlifted network's (``casadi_net``) at the returned
trajectory. ``CollocationOptions.lift_pooling=False`` keeps the plain composition.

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
from typing import Any, Literal, Protocol

import casadi as ca
import numpy as np

from vadcli.errors import InvalidInputError
from vadcli.model import casadi_net
from vadcli.model.style_net import Architecture, StyleTerm
from vadcli.types import VAD, FloatArray, SolveRecord, Task, Trajectory

DEFAULT_ALPHA = 1e5
"""The release's style coefficient (style cost ``mean_d (f - e)^2`` is at most 4)."""

Lifting = Literal["activations", "pool", "none"]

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

    parameters: Hashable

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
    max_iter_style: int = 500
    tolerance: float = 1e-6
    """IPOPT ``tol`` (scaled NLP error) (built)."""
    constraint_tolerance: float = 1e-8
    """IPOPT ``constr_viol_tol`` (unscaled) (built); success needs a violation <= 1e-6."""
    alpha: float | None = None
    """When set, overrides every StyleTerm's alpha (DEFAULT_ALPHA is the release's 1e5)."""
    print_level: int = 0
    """IPOPT output (0 = silent) (built)."""
    hessian: Literal["exact", "limited-memory"] = "exact"
    """Hessian of the style stage (built); the base stage always uses the exact Hessian."""
    lifting: Lifting = "activations"
    """Which network quantities become NLP variables so the exact Hessian stays sparse (built)."""
    warm_start_mu: float = 1e-4
    """IPOPT ``mu_init`` for the warm-started style stage (built)."""
    linear_solver: str = "mumps"
    """(built)"""
    ipopt_style: tuple[tuple[str, Any], ...] = ()
    """Extra IPOPT options for the style stage, e.g. (("mu_strategy", "adaptive"),) (built)."""
    ipopt_base: tuple[tuple[str, Any], ...] = ()
    """Extra IPOPT options for the base stage (built)."""

    def __post_init__(self) -> None:
        if self.max_iter_base < 0 or self.max_iter_style < 0:
            raise InvalidInputError("iteration caps must be >= 0")
        if not (self.tolerance > 0 and self.constraint_tolerance > 0):
            raise InvalidInputError("tolerances must be positive")

    def built(self) -> tuple[Any, ...]:
        return (
            self.tolerance,
            self.constraint_tolerance,
            self.print_level,
            self.hessian,
            self.lifting,
            self.warm_start_mu,
            self.linear_solver,
            self.ipopt_style,
            self.ipopt_base,
        )


def _ipopt_options(options: CollocationOptions, stage: Literal["base", "style"]) -> dict[str, Any]:
    opts: dict[str, Any] = {
        "print_time": False,
        "ipopt.print_level": options.print_level,
        "ipopt.sb": "yes",
        "ipopt.tol": options.tolerance,
        "ipopt.constr_viol_tol": options.constraint_tolerance,
        "ipopt.linear_solver": options.linear_solver,
        "ipopt.max_iter": options.max_iter_base if stage == "base" else options.max_iter_style,
    }
    if stage == "style":
        opts.update(
            {
                "ipopt.warm_start_init_point": "yes",
                "ipopt.mu_init": options.warm_start_mu,
                "ipopt.warm_start_bound_push": 1e-8,
                "ipopt.warm_start_bound_frac": 1e-8,
                "ipopt.warm_start_mult_bound_push": 1e-8,
                "ipopt.warm_start_slack_bound_push": 1e-8,
                "ipopt.warm_start_slack_bound_frac": 1e-8,
                "ipopt.hessian_approximation": options.hessian,
            }
        )
    extra = options.ipopt_style if stage == "style" else options.ipopt_base
    opts.update({f"ipopt.{name}": value for name, value in extra})
    return opts


def _network_terms(
    lifting: Lifting, architecture: Architecture, features: ca.SX, weights: ca.SX, target: ca.SX
) -> tuple[ca.SX, ca.SX, list[ca.SX], ca.SX]:
    """(lifted variables, shift parameters, extra equality blocks, style cost) for the network.

    "activations": variables a (H1 x K) = W_w x_n + b_w, m = mean_n elu(a_n), q = sum_n exp(elu(a_n) -
    c) with c a parameter (the warm start's max), pooled = [m, c + log q]; every nonlinearity then
    touches one variable or one waypoint, so the Hessian is (block-)diagonal except for the head.
    "pool": only m and q are variables. "none": the plain composition (dense Hessian over all knots).
    """
    steps = features.shape[0]
    width = architecture.waypoint_hidden
    w = casadi_net.unflatten_weights(architecture, weights)
    if lifting == "none":
        style = casadi_net.style_cost_expression(architecture, features, weights, target)
        return ca.SX.sym("lifted", 0), ca.SX.sym("shift", 0), [], style
    shift = ca.SX.sym("shift", width)
    mean = ca.SX.sym("mean", width)
    sum_exp = ca.SX.sym("sum_exp", width)
    extra = []
    if lifting == "activations":
        activation = ca.SX.sym("activation", width, steps)
        linear = ca.mtimes(w["waypoint.weight"], features.T) + ca.repmat(w["waypoint.bias"], 1, steps)
        extra.append(ca.vec(activation - linear))
        hidden = casadi_net.elu(activation)
        lifted = ca.vertcat(ca.vec(activation), mean, sum_exp)
    else:
        hidden = casadi_net.waypoint_hidden(architecture, features, w)
        lifted = ca.vertcat(mean, sum_exp)
    extra.append(mean - ca.sum2(hidden) / steps)
    extra.append(sum_exp - ca.sum2(ca.exp(hidden - ca.repmat(shift, 1, steps))))
    pooled = ca.vertcat(mean, shift + ca.log(sum_exp))
    style = casadi_net.cost_from_output(
        architecture, casadi_net.output_from_pool(architecture, pooled, w), target
    )
    return lifted, shift, extra, style


def _blockwise_derivatives(
    decision: ca.SX, parameters: ca.SX, objective: ca.SX, blocks_eq: list[ca.SX], blocks_le: list[ca.SX]
) -> dict[str, ca.Function]:
    """Constraint Jacobian and Lagrangian Hessian assembled block by block.

    CasADi colours the whole Jacobian at once; the pooling rows are dense over every knot and the
    final time's column is dense over every row, which makes that colouring take ~10 s. Per block it
    is well under a second (the dense rows go by reverse mode).
    """
    g = ca.vertcat(*blocks_eq, *blocks_le)
    jacobian = ca.vertcat(*[ca.jacobian(block, decision) for block in [*blocks_eq, *blocks_le]])
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", g.numel())
    blocks = [*blocks_eq, *blocks_le]
    offsets = np.cumsum([0, *(int(b.numel()) for b in blocks)])
    base_terms = lam_f * objective
    hessian = None
    for block, lo, hi in zip(blocks, offsets[:-1], offsets[1:], strict=True):
        term = ca.dot(lam_g[int(lo) : int(hi)], block)
        if int(hi) - int(lo) < 100:
            part = ca.hessian(term, decision)[0]
            hessian = part if hessian is None else hessian + part
        else:
            base_terms = base_terms + term
    full = ca.hessian(base_terms, decision)[0]
    hessian = full if hessian is None else full + hessian
    return {
        "jac_g": ca.Function(
            "nlp_jac_g", [decision, parameters], [g, jacobian], ["x", "p"], ["g", "jac_g_x"]
        ),
        "hess_lag": ca.Function(
            "nlp_hess_l",
            [decision, parameters, lam_f, lam_g],
            [ca.triu(hessian)],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        ),
    }


class CollocationProblem:
    """One transcribed NLP (a grid size, optionally a network architecture) with its IPOPT solver."""

    def __init__(
        self,
        robot: CollocationRobot,
        steps: int,
        architecture: Architecture | None,
        options: CollocationOptions,
        stage: Literal["base", "style"],
    ) -> None:
        start = time.perf_counter()
        self.steps = steps
        self.architecture = architecture
        self.stage = stage
        n_state, n_control = 12, 6
        duration = ca.SX.sym("T")
        states = ca.SX.sym("X", n_state, steps)
        controls = ca.SX.sym("U", n_control, steps)
        task_vector = ca.SX.sym("task", 18)
        alpha = ca.SX.sym("alpha")
        target = ca.SX.sym("target", 3)
        n_weights = casadi_net.weight_count(architecture) if architecture else 0
        weights = ca.SX.sym("weights", n_weights)
        knots = ca.horzcat(task_vector[:12], states)
        dt = duration / steps

        blocks_eq = [ca.vec(robot.casadi_dynamics(knots, controls, dt))]
        inequalities = robot.casadi_inequalities(knots, task_vector)
        blocks_le = [ca.vec(v) for v in inequalities.values()]
        objective = robot.casadi_base_cost(duration, knots, controls, task_vector)
        lifted = ca.SX.sym("lifted", 0)
        shift = ca.SX.sym("shift", 0)
        self.lifting = options.lifting if architecture is not None else "none"
        if architecture is not None:
            features = robot.casadi_features(states, dt)
            lifted, shift, extra, style = _network_terms(
                self.lifting, architecture, features, weights, target
            )
            blocks_eq += extra
            objective = objective + alpha * style

        self.n_equalities = int(sum(b.numel() for b in blocks_eq))
        g = ca.vertcat(*blocks_eq, *blocks_le)
        self.n_constraints = int(g.numel())
        decision = ca.vertcat(duration, ca.vec(states), ca.vec(controls), lifted)
        parameters = ca.vertcat(task_vector, alpha, target, weights, shift)
        self.n_decision = int(decision.numel())
        self.n_lifted = int(lifted.numel())
        self.n_dynamics = 12 * steps
        nlp = {"x": decision, "p": parameters, "f": objective, "g": g}
        solver_options = _ipopt_options(options, stage)
        if len(blocks_eq) > 1:
            solver_options.update(
                _blockwise_derivatives(decision, parameters, objective, blocks_eq, blocks_le)
            )
        self.solver = ca.nlpsol(f"cassie_{stage}_{steps}", "ipopt", nlp, solver_options)
        self.lbg = np.concatenate(
            [np.zeros(self.n_equalities), np.full(self.n_constraints - self.n_equalities, -np.inf)]
        )
        self.ubg = np.zeros(self.n_constraints)
        self.functions = ca.Function(
            "nlp", [decision, parameters], [objective, g, ca.gradient(objective, decision)]
        )
        self.activation_function: ca.Function | None = None
        if architecture is not None:
            features_in = ca.SX.sym("features", steps, architecture.feature_dim)
            w = casadi_net.unflatten_weights(architecture, weights)
            activation = ca.mtimes(w["waypoint.weight"], features_in.T) + ca.repmat(
                w["waypoint.bias"], 1, steps
            )
            self.activation_function = ca.Function("activation", [features_in, weights], [activation])
        self.build_time_s = time.perf_counter() - start

    # ------------------------------------------------------------------------------- packing
    def lifted_start(self, features: FloatArray, weights: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(lifted variables, shift parameter) consistent with a trajectory's features.

        shift = max_n h_n per hidden unit, so the lifted sums of exp(h - shift) lie in [1, K].
        """
        if self.lifting == "none":
            return np.zeros(0), np.zeros(0)
        assert self.activation_function is not None
        activation = np.asarray(self.activation_function(features, weights))
        hidden = np.where(activation > 0, activation, np.expm1(np.minimum(activation, 0.0)))
        shift = hidden.max(axis=1)
        pooled = [hidden.mean(axis=1), np.exp(hidden - shift[:, None]).sum(axis=1)]
        if self.lifting == "activations":
            pooled.insert(0, activation.T.reshape(-1))
        return np.concatenate(pooled), shift

    def pack(self, trajectory: Trajectory, pooled: FloatArray | None = None) -> FloatArray:
        parts = [
            [trajectory.duration_s],
            trajectory.states[1:].reshape(-1),
            trajectory.controls.reshape(-1),
        ]
        if self.n_lifted:
            parts.append(np.zeros(self.n_lifted) if pooled is None else pooled)
        return np.concatenate(parts)

    def unpack(self, x: FloatArray, task: Task, start: FloatArray) -> Trajectory:
        steps = self.steps
        duration = float(x[0])
        states = np.vstack([start, x[1 : 1 + 12 * steps].reshape(steps, 12)])
        controls = x[1 + 12 * steps : 1 + 18 * steps].reshape(steps, 6)
        return Trajectory(task=task, states=states, controls=controls, dts=np.full(steps, duration / steps))

    def bounds(self, robot: Any, task: Task) -> tuple[FloatArray, FloatArray]:
        from robots.cassie.model import CONTROL_BOUND, STATE_HIGH, STATE_LOW

        t_min, t_max = robot.time_bounds(task)
        steps = self.steps
        low = np.concatenate([[t_min], np.tile(STATE_LOW, steps), np.full(6 * steps, -CONTROL_BOUND)])
        high = np.concatenate([[t_max], np.tile(STATE_HIGH, steps), np.full(6 * steps, CONTROL_BOUND)])
        if self.n_lifted:
            assert self.architecture is not None
            width = self.architecture.waypoint_hidden
            low = np.concatenate([low, np.full(self.n_lifted - width, -np.inf), np.full(width, 1e-8)])
            high = np.concatenate([high, np.full(self.n_lifted, np.inf)])
        return low, high


@dataclass
class NLPCache:
    """Built problems keyed by (robot parameters, grid size, architecture, stage, built options)."""

    problems: dict[tuple[Any, ...], CollocationProblem] = field(default_factory=dict)
    builds: int = 0
    build_time_s: float = 0.0

    def get(
        self,
        robot: CollocationRobot,
        steps: int,
        architecture: Architecture | None,
        options: CollocationOptions,
        stage: Literal["base", "style"],
    ) -> CollocationProblem:
        key = (type(robot).__name__, robot.parameters, steps, architecture, stage, options.built())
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


@dataclass(frozen=True)
class _Solved:
    trajectory: Trajectory
    record: SolveRecord
    x: FloatArray
    lam_x: FloatArray
    lam_g: FloatArray
    note: str | None


def _record_dict(record: SolveRecord) -> dict[str, Any]:
    return asdict(record)


def _style_inputs(
    style: StyleTerm | None, options: CollocationOptions
) -> tuple[float, FloatArray, FloatArray]:
    if style is None:
        return 0.0, np.zeros(3), np.zeros(0)
    alpha = float(options.alpha if options.alpha is not None else style.alpha)
    if not (math.isfinite(alpha) and alpha >= 0):
        raise InvalidInputError(f"alpha must be a finite number >= 0, got {alpha!r}")
    if style.architecture.kind == "vad":
        if style.target is None:
            raise InvalidInputError("a style term of kind 'vad' needs a target VAD")
        target = np.asarray(style.target, dtype=np.float64).reshape(-1)
        if target.shape != (3,):
            raise InvalidInputError(f"style target must have 3 values, got {target.size}")
    else:
        target = np.zeros(3)
    return alpha, target, casadi_net.flatten_weights(style.architecture, style.weights)


def _solve(
    robot: CollocationRobot,
    problem: CollocationProblem,
    task: Task,
    x0: FloatArray,
    parameters: FloatArray,
    warm: _Solved | None,
    style: StyleTerm | None,
    weights: FloatArray,
    target: FloatArray,
) -> _Solved:
    low, high = problem.bounds(robot, task)
    x0 = np.clip(x0, low, high)
    arguments: dict[str, Any] = {
        "x0": x0,
        "p": parameters,
        "lbx": low,
        "ubx": high,
        "lbg": problem.lbg,
        "ubg": problem.ubg,
    }
    if warm is not None:
        lam_x = np.zeros(problem.n_decision)
        lam_x[: warm.lam_x.size] = warm.lam_x
        lam_g = np.zeros(problem.n_constraints)
        # The style NLP inserts the pooling equalities after the dynamics equalities.
        dynamics = problem.n_dynamics
        lam_g[:dynamics] = warm.lam_g[:dynamics]
        lam_g[problem.n_equalities :] = warm.lam_g[dynamics:]
        arguments["lam_x0"] = lam_x
        arguments["lam_g0"] = lam_g
    start_time = time.perf_counter()
    result = problem.solver(**arguments)
    wall = time.perf_counter() - start_time
    stats = problem.solver.stats()
    x = np.asarray(result["x"], dtype=np.float64).reshape(-1)
    start_state = parameters[:12]
    note = None
    if np.all(np.isfinite(x)):
        trajectory = problem.unpack(x, task, start_state)
    else:
        note = "IPOPT's last iterate was not finite; the trajectory is the warm start"
        trajectory = problem.unpack(x0, task, start_state)
        x = x0
    return_status = str(stats.get("return_status", "unknown"))
    status = _STATUS.get(return_status, return_status.lower())
    violation = robot.constraint_violation(trajectory)
    reached = robot.success_error(trajectory) <= 0.0
    ipopt_success = bool(stats.get("success", False)) and note is None
    style_cost = float("nan")
    if style is not None:
        style_cost = evaluate_style_cost(robot, trajectory, style, weights, target)
    record = SolveRecord(
        status=status,
        iterations=int(stats.get("iter_count", 0)),
        constraint_violation=float(violation),
        wall_time_s=wall,
        success=bool(ipopt_success and violation <= 1e-6 and reached),
        objective=float(result["f"]),
        style_cost=style_cost,
    )
    return _Solved(
        trajectory=trajectory,
        record=record,
        x=x,
        lam_x=np.asarray(result["lam_x"]).reshape(-1),
        lam_g=np.asarray(result["lam_g"]).reshape(-1),
        note=note,
    )


_STYLE_FUNCTIONS: dict[tuple[Architecture, int], ca.Function] = {}


def evaluate_style_cost(
    robot: CollocationRobot, trajectory: Trajectory, style: StyleTerm, weights: FloatArray, target: FloatArray
) -> float:
    """The (unlifted) network's style cost of a trajectory, without alpha."""
    key = (style.architecture, trajectory.steps)
    function = _STYLE_FUNCTIONS.get(key)
    if function is None:
        function = casadi_net.casadi_style_function(style.architecture, trajectory.steps)
        _STYLE_FUNCTIONS[key] = function
    return float(function(robot.features(trajectory), weights, target))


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
    base record as a dict; ``target`` is the style's target VAD (kind "vad"). Base solutions are
    shared between queries with the same task.
    """
    if len(tasks) != len(styles):
        raise InvalidInputError(f"got {len(tasks)} tasks but {len(styles)} styles; they must pair up")
    cache = DEFAULT_CACHE if cache is None else cache
    bases: dict[str, _Solved] = {}
    out: list[Trajectory] = []
    for index, (task, style) in enumerate(zip(tasks, styles, strict=True)):
        robot.validate_task(task)
        alpha, target, weights = _style_inputs(style, options)
        if style is not None and style.architecture.feature_dim != len(
            robot.features(robot.initial_guess(task))[0]
        ):
            raise InvalidInputError(
                f"the network expects {style.architecture.feature_dim} features per waypoint, "
                f"the robot gives {len(robot.features(robot.initial_guess(task))[0])}"
            )
        steps = robot.intervals(task)
        task_vector = robot.task_vector(task)
        key = task.to_json()
        base = bases.get(key)
        if base is None:
            problem = cache.get(robot, steps, None, options, "base")
            guess = robot.initial_guess(task)
            parameters = np.concatenate([task_vector, [0.0], np.zeros(3)])
            base = _solve(robot, problem, task, problem.pack(guess), parameters, None, None, weights, target)
            bases[key] = base
        base_record = base.record
        if style is not None:
            # The base record's style cost: how the base solution scores under this style.
            base_record = SolveRecord(
                **{
                    **asdict(base.record),
                    "style_cost": evaluate_style_cost(robot, base.trajectory, style, weights, target),
                }
            )
        meta: dict[str, Any] = {"base_solve": _record_dict(base_record)}
        if base.note:
            meta["base_note"] = base.note
        if style is None:
            final, record = base.trajectory, base_record
        else:
            problem = cache.get(robot, steps, style.architecture, options, "style")
            lifted, shift = problem.lifted_start(robot.features(base.trajectory), weights)
            x0 = problem.pack(base.trajectory, lifted)
            parameters = np.concatenate([task_vector, [alpha], target, weights, shift])
            solved = _solve(robot, problem, task, x0, parameters, base, style, weights, target)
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
