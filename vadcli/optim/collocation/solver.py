"""The solver: IPOPT on a transcription, its options, and an honest ``SolveRecord`` per solve.

Every solve returns a ``SolveRecord``: IPOPT's return status (``"converged"`` only for
``Solve_Succeeded``), iterations, the largest constraint violation computed by the robot from the
returned trajectory, wall time, and success = IPOPT success and violation <= 1e-6 and the robot's
success constraint (Cassie: within 5 cm of the goal). A failed solve keeps IPOPT's last iterate (or,
if that is not finite, the warm start, noted in ``Solved.note``) and is flagged; it is never passed
off as a success. Iteration caps only, never CPU-time caps.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

import casadi as ca
import numpy as np

from vadcli.errors import InvalidInputError
from vadcli.model.network import StyleTerm
from vadcli.optim.collocation.problem import CollocationRobot, evaluate_style_cost
from vadcli.optim.collocation.transcription import Lifting, Transcription
from vadcli.types import FloatArray, SolveRecord, Task, Trajectory

Stage = Literal["base", "style"]

FEASIBILITY_TOLERANCE = 1e-6
"""Success needs every constraint of the returned trajectory to hold to this (robot's numpy check)."""

_STATUS = {
    "Solve_Succeeded": "converged",
    "Solved_To_Acceptable_Level": "acceptable",
    "Maximum_Iterations_Exceeded": "max_iterations",
    "Infeasible_Problem_Detected": "infeasible",
    "Restoration_Failed": "restoration_failed",
    "Invalid_Number_Detected": "invalid_number",
    "Search_Direction_Becomes_Too_Small": "step_too_small",
}


@dataclass(frozen=True)
class CollocationOptions:
    """Solver settings. Those marked (built) are part of the NLP cache key."""

    max_iter_base: int = 1000
    max_iter_style: int = 1000
    tolerance: float = 1e-6
    """IPOPT ``tol``, on the scaled NLP error (built)."""
    constraint_tolerance: float = 1e-8
    """IPOPT ``constr_viol_tol`` (unscaled) (built); success needs a violation <= 1e-6."""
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
        # No gradient of the Lagrangian w.r.t. the parameters (and no lam_p): nothing reads them, and
        # building that function was a third of the style NLP's build (the iterates are unchanged).
        "calc_lam_p": False,
        "no_nlp_grad": True,
        # MUMPS solves the KKT system directly; IPOPT's residual check and iterative refinement of its
        # solution cost 10-15 % of a base solve and 5-10 % of a style solve and changed nothing: on 160
        # solves (trained and random networks) the same iterations, states within 5e-9.
        "ipopt.fast_step_computation": "yes",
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


def status_name(return_status: str) -> str:
    """vad's name for an IPOPT return status (unknown ones lower-cased, never ``"converged"``)."""
    return _STATUS.get(return_status, return_status.lower())


def solve_record(
    robot: CollocationRobot,
    trajectory: Trajectory,
    stats: Mapping[str, Any],
    objective: float,
    wall_time_s: float,
    *,
    iterate_finite: bool,
    style_cost: float,
) -> SolveRecord:
    """The record of one solve from IPOPT's ``stats`` and the robot's checks of ``trajectory``.

    Success needs all three: IPOPT's own success (and a finite last iterate), every constraint within
    ``FEASIBILITY_TOLERANCE``, and the robot's success constraint.
    """
    violation = robot.constraint_violation(trajectory)
    reached = robot.success_error(trajectory) <= 0.0
    ipopt_success = bool(stats.get("success", False)) and iterate_finite
    return SolveRecord(
        status=status_name(str(stats.get("return_status", "unknown"))),
        iterations=int(stats.get("iter_count", 0)),
        constraint_violation=float(violation),
        wall_time_s=wall_time_s,
        success=bool(ipopt_success and violation <= FEASIBILITY_TOLERANCE and reached),
        objective=objective,
        style_cost=style_cost,
    )


@dataclass(frozen=True)
class Solved:
    """One solve's trajectory, record, and a note when the trajectory is not IPOPT's iterate."""

    trajectory: Trajectory
    record: SolveRecord
    note: str | None


class IpoptSolver:
    """IPOPT built on one transcription for one stage, with that stage's options."""

    def __init__(
        self,
        transcription: Transcription,
        options: CollocationOptions,
        stage: Stage,
        compiled: Mapping[str, ca.Function] | None = None,
    ) -> None:
        """IPOPT on the transcription's symbolic NLP, or on ``compiled`` functions (``compiled.FUNCTIONS``
        loaded from a library of the same NLP: IPOPT then calls no CasADi virtual machine)."""
        self.transcription = transcription
        self.stage = stage
        self.compiled = compiled is not None
        ipopt_options = _ipopt_options(options, stage)
        name = f"{stage}_{transcription.steps}"
        if compiled is None:
            ipopt_options.update(transcription.derivatives)
            self.solver = ca.nlpsol(name, "ipopt", transcription.nlp, ipopt_options)
            return
        x = ca.MX.sym("x", transcription.n_decision)
        p = ca.MX.sym("p", transcription.nlp["p"].sparsity())
        nlp = ca.Function(
            "nlp", [x, p], [compiled["nlp_f"](x, p), compiled["nlp_g"](x, p)], ["x", "p"], ["f", "g"]
        )
        ipopt_options.update(
            grad_f=compiled["nlp_grad_f"], jac_g=compiled["nlp_jac_g"], hess_lag=compiled["nlp_hess_l"]
        )
        self.solver = ca.nlpsol(name, "ipopt", nlp, ipopt_options)

    def solve(
        self,
        robot: CollocationRobot,
        task: Task,
        warm_start: FloatArray,
        parameters: FloatArray,
        style: StyleTerm | None,
        weights: FloatArray,
    ) -> Solved:
        """Solve from ``warm_start`` (clipped into the bounds) with ``parameters``; the style cost in
        the record is the plain network's at the returned trajectory (NaN without a style)."""
        transcription = self.transcription
        low, high = transcription.bounds(robot.time_bounds(task))
        x0 = np.clip(warm_start, low, high)
        start_time = time.perf_counter()
        result = self.solver(
            x0=x0, p=parameters, lbx=low, ubx=high, lbg=transcription.lbg, ubg=transcription.ubg
        )
        wall = time.perf_counter() - start_time
        stats = self.solver.stats()
        x = np.asarray(result["x"], dtype=np.float64).reshape(-1)
        note = None
        if np.all(np.isfinite(x)):
            trajectory = transcription.unpack(x, task, parameters)
        else:
            note = "IPOPT's last iterate was not finite; the trajectory is the warm start"
            trajectory = transcription.unpack(x0, task, parameters)
        style_cost = float("nan") if style is None else evaluate_style_cost(robot, trajectory, style, weights)
        record = solve_record(
            robot,
            trajectory,
            stats,
            float(result["f"]),
            wall,
            iterate_finite=note is None,
            style_cost=style_cost,
        )
        return Solved(trajectory=trajectory, record=record, note=note)
