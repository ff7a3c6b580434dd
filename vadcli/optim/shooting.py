"""Batched single-shooting trajectory optimisation for torch robots (VacuumBot).

Decision variables per trajectory: controls u (T, U), kept inside [-1, 1] by projection after every
step (so the control box holds exactly), and one shared time step dt = exp(lerp(log lo, log hi,
sigmoid(l))) inside the robot's bounds. Objective (SPEC §1, §4):

    J = base_cost + alpha * style_cost + penalty * max(0, g_success + margin)

Two stages: a base solve (alpha = 0) from the robot's warm start, then the style solve warm-started from
it. Every trajectory of a batch is optimised at once (Adam's per-parameter steps keep them independent),
and each keeps the best iterate that satisfies the success constraint. A trajectory that never does is
returned flagged (``SolveRecord.success`` False, status ``"infeasible"``), never passed off as solved.
Iteration caps only; no wall-clock caps.

A robot's rollout may run a whole stage in compiled code (``CompiledStage``; VacuumBot's kernel does, with
the style network by hand): the same loop step for step, so results agree with ``_optimise`` here to
rounding (a test holds them equal), at microseconds per iteration instead of torch's milliseconds. A
stage with a style function from outside (``style_override``) always runs here.

Torch is imported only where it is used. The batch is set up in numpy (the restarts' perturbations are
torch's ``randn`` draws, emulated bit for bit by ``vadcli.torch_random``); when every stage ran in the
compiled loop and the robot has numpy twins (``robots.base.NumpyTwins``), the final evaluation is numpy
and the kernel's rollout too, so planning VacuumBot imports no torch at all. Without the kernel the
torch loop and a torch evaluation run as before. The two evaluations agree to rounding, not bit for bit:
the numpy one takes dt as the C library's exp of the logit (the dt the compiled loop evaluated its best
iterate at; torch's exp is MKL's, and differs in the last bit for about 0.5% of values), and its style
cost is the numpy network's (torch's is MKL's matrix products; they differ by about 1e-16).
"""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from robots.base import NumpyTwins, TorchRobot
from vadcli.errors import InvalidOptionError
from vadcli.model.network import Architecture, StyleTerm, term_key
from vadcli.model.network import style_cost as network_style_cost
from vadcli.torch_random import TorchGenerator
from vadcli.types import VAD, SolveRecord, Task, Trajectory

if TYPE_CHECKING:
    import torch

    from vadcli.model.style_net import StyleNet

Progress = Callable[[int, int], None]
"""progress(done_iterations, total_iterations)"""

StyleFunction = Callable[["torch.Tensor", "torch.Tensor", "torch.Tensor"], "torch.Tensor"]
"""style(states (B, T+1, S), dt (B,), active (B, T)) -> (B,) style cost."""


@dataclass(frozen=True)
class PlanOptions:
    """The optimiser's own settings; the style weight α comes with each StyleTerm (vadcli.planning)."""

    base_iterations: int = 100
    style_iterations: int = 300
    learning_rate: float = 0.01
    dt_learning_rate: float = 0.05
    projection_steps: int = 2
    success_margin: float = 0.5
    """The optimiser aims for g <= -margin (half the claim radius) to leave room for execution."""
    penalty: float = 100.0
    """Exact-penalty weight on the success constraint."""
    restarts: int = 1
    """Starts per trajectory: copies from a slower and a faster time step and perturbed controls,
    optimised in the same batch; the best feasible one is kept (the objective is not convex)."""
    check_every: int = 50
    relative_tolerance: float = 1e-3
    """Stop a stage when no trajectory improved its best objective by this fraction over check_every."""

    def __post_init__(self) -> None:
        if self.base_iterations < 0 or self.style_iterations < 0:
            raise InvalidOptionError("iteration limits must be non-negative")
        if not (self.learning_rate > 0 and math.isfinite(self.learning_rate)):
            raise InvalidOptionError(f"--learning-rate must be positive, got {self.learning_rate}")
        if self.check_every <= 0:
            raise InvalidOptionError("check_every must be positive")
        if self.restarts < 1:
            raise InvalidOptionError(f"restarts must be at least 1, got {self.restarts}")


def style_function_from_terms(
    robot: TorchRobot, tasks: Sequence[Task], terms: Sequence[StyleTerm | None]
) -> tuple[StyleFunction | None, torch.Tensor]:
    """One style function for a batch whose trajectories may use different networks and targets.

    Returns the function (None when no trajectory has a style term) and alpha per trajectory (B,).
    """
    import torch

    from vadcli.model.style_net import StyleNet

    alphas = torch.tensor([0.0 if t is None else t.alpha for t in terms], dtype=torch.float64)
    groups: dict[str, tuple[StyleNet, list[int]]] = {}
    targets = torch.zeros(len(terms), 3, dtype=torch.float64)
    for index, term in enumerate(terms):
        if term is None:
            continue
        key = term_key(term)
        if key not in groups:
            net = StyleNet.from_weights(term.architecture, term.weights)
            net.requires_grad_(False)
            groups[key] = (net, [])
        groups[key][1].append(index)
        if term.target is not None:
            targets[index] = torch.as_tensor(np.asarray(term.target, dtype=np.float64))
    if not groups:
        return None, alphas
    task_tensor = robot.task_tensor(list(tasks))

    def style(states: torch.Tensor, dt: torch.Tensor, active: torch.Tensor) -> torch.Tensor:
        features = robot.torch_features(states, dt, task_tensor)
        cost = torch.zeros(states.shape[0], dtype=states.dtype)
        for net, indices in groups.values():
            idx = torch.tensor(indices)
            group_cost = net.style_cost(features[idx], active[idx], targets[idx])
            cost = cost.index_put((idx,), group_cost)
        return cost

    return style, alphas


class _Setup:
    """The batch in numpy: padded warm-start controls, masks, starts and the time-step parameter.

    Controls are optimised in time-scaled form: the applied control is ``u = v * (dt0 / dt) ** e``
    with the robot's exponent e per channel (2 for channels whose path should not change when the motion
    is slowed down), so a change of dt changes the speed of a motion rather than where it goes. The box
    |u| <= 1 becomes |v| <= (dt / dt0) ** e, enforced by projection.

    ``active`` (B, T) bool, ``initial`` (B, S), ``initial_controls`` (B, T, U), ``initial_logit`` (B,).
    """

    def __init__(self, robot: TorchRobot, tasks: Sequence[Task]) -> None:
        self.robot = robot
        self.tasks = list(tasks)
        self.horizons = [robot.horizon(t) for t in tasks]
        steps = max(self.horizons)
        size = len(tasks)
        self.active = np.zeros((size, steps), dtype=bool)
        controls = np.zeros((size, steps, len(robot.spec.control_names)), dtype=np.float64)
        for i, (task, horizon) in enumerate(zip(tasks, self.horizons, strict=True)):
            self.active[i, :horizon] = True
            # The warm start is put inside the box |u| <= 1, so even an iterate of 0 iterations is a motion
            # the robot can make.
            controls[i, :horizon] = np.clip(np.asarray(robot.initial_controls(task), dtype=np.float64), -1, 1)
        self.initial = np.stack([np.asarray(robot.initial_state(t), dtype=np.float64) for t in tasks])
        self.initial_controls = controls
        low, high = robot.spec.dt_bounds_s
        self.nominal_dt = robot.spec.nominal_dt_s
        self.log_low, self.log_high = math.log(low), math.log(high)
        fraction = (math.log(self.nominal_dt) - self.log_low) / (self.log_high - self.log_low)
        self.initial_logit = np.full(size, math.log(fraction / (1.0 - fraction)), dtype=np.float64)
        self.exponents = np.asarray(robot.control_time_exponents, dtype=np.float64)
        self.projection_weights = np.asarray(robot.success_projection_weights, dtype=np.float64)

    def task_array(self) -> np.ndarray:
        """(B, P) the robot's task numbers (its numpy twin where it has one)."""
        if isinstance(self.robot, NumpyTwins):
            return self.robot.task_array(self.tasks)
        array: np.ndarray = self.robot.task_tensor(self.tasks).numpy()
        return array

    def diversify(self, start_indices: Sequence[int]) -> None:
        """Start k > 0 from a different time step and with perturbed controls (deterministic)."""
        for i, k in enumerate(start_indices):
            if k == 0:
                continue
            # The perturbation depends only on the task and the start, never on the rest of the batch.
            # It is torch.randn under torch.Generator().manual_seed(seed), drawn without torch.
            digest = hashlib.sha256(f"{self.tasks[i].to_json()}|{k}".encode()).digest()
            generator = TorchGenerator(int.from_bytes(digest[:8], "little") % 2**63)
            horizon = self.horizons[i]
            noise_i = np.zeros(self.initial_controls.shape[1:], dtype=np.float64)
            noise_i[:horizon] = generator.randn((horizon, self.initial_controls.shape[2]))
            factor = START_DT_FACTORS[k % len(START_DT_FACTORS)] if k < len(START_DT_FACTORS) else 1.0
            dt = min(
                max(self.nominal_dt * factor, math.exp(self.log_low) * 1.01), math.exp(self.log_high) * 0.99
            )
            fraction = (math.log(dt) - self.log_low) / (self.log_high - self.log_low)
            self.initial_logit[i] = math.log(fraction / (1.0 - fraction))
            scaled = self.initial_controls[i] * (self.nominal_dt / dt) ** 2 * (self.exponents > 0)
            scaled = scaled + self.initial_controls[i] * (self.exponents == 0)
            perturbed = scaled + 0.15 * noise_i * self.active[i, :, None]
            self.initial_controls[i] = np.clip(perturbed, -1.0, 1.0)

    def dt(self, logit: np.ndarray) -> np.ndarray:
        """(B,) time steps of logits, with the C library's exp as the compiled loop computes them."""
        span = self.log_high - self.log_low
        return np.array(
            [math.exp(self.log_low + (1.0 / (1.0 + math.exp(-value))) * span) for value in logit.tolist()],
            dtype=np.float64,
        )


class _Batch:
    """The batch as torch tensors, and the rollout, for the planner's torch loop and evaluation."""

    def __init__(
        self,
        setup: _Setup,
        rollout: Callable[..., torch.Tensor],
        probe_factory: Callable[[], Any] | None = None,
    ) -> None:
        import torch

        self.robot = setup.robot
        self.tasks = setup.tasks
        self.horizons = setup.horizons
        self.active = torch.from_numpy(setup.active)
        self.initial = torch.from_numpy(setup.initial)
        self.task_tensor = setup.robot.task_tensor(self.tasks)
        self.nominal_dt = setup.nominal_dt
        self.log_low, self.log_high = setup.log_low, setup.log_high
        self.exponents = torch.from_numpy(setup.exponents)
        self.projection_weights = torch.from_numpy(setup.projection_weights)
        self.rollout = rollout
        self.probe_factory = probe_factory

    def dt(self, logit: torch.Tensor) -> torch.Tensor:
        import torch

        return torch.exp(self.log_low + torch.sigmoid(logit) * (self.log_high - self.log_low))

    def scale(self, dt: torch.Tensor) -> torch.Tensor:
        """(B, 1, U): applied control = scaled variable * scale."""
        return ((self.nominal_dt / dt)[:, None, None]) ** self.exponents

    def clamp_(self, variables: torch.Tensor, dt: torch.Tensor) -> None:
        import torch

        limit = 1.0 / self.scale(dt)
        variables.copy_(torch.maximum(torch.minimum(variables, limit), -limit) * self.active[..., None])

    def make_probe(self) -> Any:
        return self.probe_factory() if self.probe_factory is not None else None

    def run(self, controls: torch.Tensor, dt: torch.Tensor, probe: Any) -> torch.Tensor:
        if probe is not None:
            return self.rollout(self.initial, controls, dt, self.active, probe)
        return self.rollout(self.initial, controls, dt, self.active)

    def constraint_gradient(
        self,
        states: torch.Tensor,
        g: torch.Tensor,
        controls: torch.Tensor,
        dt: torch.Tensor,
        probe: Any,
        loss: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """dg/d(controls), dg/d(dt). With a probe, only dg/ds_T is computed now (the rest comes in the
        loss's backward pass); without, a second autograd pass through the rollout."""
        import torch

        if probe is not None:
            final = states[:, -1].detach().requires_grad_(True)
            value = self.robot.torch_success_error(final, self.task_tensor)
            (cotangent,) = torch.autograd.grad(value.sum(), final)
            probe.final_cotangent = cotangent.numpy()
            return torch.zeros_like(controls), torch.zeros_like(dt)
        grad_controls, grad_dt = torch.autograd.grad(
            g.sum(), [controls, dt], retain_graph=True, allow_unused=True
        )
        return (
            torch.zeros_like(controls) if grad_controls is None else grad_controls,
            torch.zeros_like(dt) if grad_dt is None else grad_dt,
        )


START_DT_FACTORS = (1.0, 1.6, 0.7)
"""Time-step multipliers of the starts (restart k uses factor k mod 3)."""


def plan(
    robot: TorchRobot,
    tasks: Sequence[Task],
    styles: Sequence[StyleTerm | None],
    options: PlanOptions | None = None,
    *,
    progress: Progress | None = None,
    rollout: Callable[..., torch.Tensor] | None = None,
    style_override: tuple[StyleFunction, torch.Tensor] | None = None,
) -> list[Trajectory]:
    """Optimise one trajectory per (task, style term); returns them in order, each with its SolveRecord.

    ``style_override`` (a style function and alpha per trajectory) replaces the networks of ``styles``;
    benchmarks use it to optimise against the simulated human itself.
    """
    options = options or PlanOptions()
    if options.restarts == 1 or style_override is not None or not tasks:
        return _plan_once(
            robot, tasks, styles, options, progress=progress, rollout=rollout, style_override=style_override
        )
    count = len(tasks)
    starts = options.restarts
    results = _plan_once(
        robot,
        list(tasks) * starts,
        list(styles) * starts,
        options,
        progress=progress,
        rollout=rollout,
        start_indices=[k for k in range(starts) for _ in range(count)],
    )
    chosen = []
    for i in range(count):
        candidates = [results[k * count + i] for k in range(starts)]

        def rank(traj: Trajectory) -> tuple[int, float]:
            solve = traj.solve
            assert solve is not None
            return (
                0 if solve.success else 1,
                solve.objective if solve.success else solve.constraint_violation,
            )

        chosen_start = min(range(starts), key=lambda k: rank(candidates[k]))
        best = candidates[chosen_start]
        meta = dict(best.meta) | {"restarts": starts, "chosen_start": chosen_start}
        chosen.append(
            Trajectory(
                task=best.task,
                states=best.states,
                controls=best.controls,
                dts=best.dts,
                target=best.target,
                solve=best.solve,
                meta=meta,
            )
        )
    return chosen


def _plan_once(
    robot: TorchRobot,
    tasks: Sequence[Task],
    styles: Sequence[StyleTerm | None],
    options: PlanOptions,
    *,
    progress: Progress | None = None,
    rollout: Callable[..., torch.Tensor] | None = None,
    style_override: tuple[StyleFunction, torch.Tensor] | None = None,
    start_indices: Sequence[int] | None = None,
) -> list[Trajectory]:
    if len(tasks) != len(styles):
        raise InvalidOptionError(f"{len(tasks)} tasks but {len(styles)} style terms")
    if not tasks:
        return []
    for task in tasks:
        robot.validate_task(task)
    probe_factory = None
    if rollout is None:
        rollout, probe_factory = _default_rollout(robot)
    setup = _Setup(robot, tasks)
    if start_indices is not None:
        setup.diversify(start_indices)
    context = _Context(setup, rollout, probe_factory, styles, style_override)
    has_style = context.has_style()
    alphas = context.alphas()
    total = options.base_iterations + (options.style_iterations if has_style else 0)
    done = [0]

    def tick(n: int) -> None:
        done[0] += n
        if progress is not None:
            progress(done[0], total)

    start = time.perf_counter()
    compiled_terms = None if style_override is not None else styles
    controls, logit, base_stats, base_compiled = _stage(
        context,
        setup.initial_controls,
        setup.initial_logit,
        False,
        None,
        alphas,
        options,
        options.base_iterations,
        tick,
    )
    base_time = time.perf_counter() - start
    base_logit = logit
    style_stats = base_stats
    style_compiled = True
    if has_style:
        controls, logit, style_stats, style_compiled = _stage(
            context, controls, logit, True, compiled_terms, alphas, options, options.style_iterations, tick
        )
    wall = time.perf_counter() - start
    evaluation = None
    if base_compiled and style_compiled and style_override is None:
        evaluation = _evaluate_numpy(context, controls, logit, base_logit)
    if evaluation is None:
        evaluation = _evaluate_torch(context, controls, logit, base_logit)
    states, dt, base_dt, style_cost = evaluation
    trajectories = []
    for i, task in enumerate(tasks):
        horizon = setup.horizons[i]
        term = styles[i]
        traj_states = states[i, : horizon + 1].copy()
        traj_controls = controls[i, :horizon].copy()
        dts = np.full(horizon, float(dt[i]))
        styled = has_style and float(alphas[i]) > 0
        stats = style_stats if styled else base_stats
        success_value = float(stats["best_g"][i])
        solved = bool(stats["found"][i])
        record = SolveRecord(
            status=("converged" if stats["converged"][i] else "max_iterations") if solved else "infeasible",
            iterations=int(base_stats["iterations"][i])
            + (int(style_stats["iterations"][i]) if styled else 0),
            constraint_violation=max(0.0, success_value),
            wall_time_s=wall / len(tasks),
            success=solved and success_value <= 0.0,
            objective=float(stats["best"][i]),
            style_cost=float(style_cost[i]) if styled else float("nan"),
        )
        base_record = {
            "status": "converged" if base_stats["converged"][i] else "max_iterations",
            "iterations": int(base_stats["iterations"][i]),
            "success": bool(base_stats["found"][i]) and float(base_stats["best_g"][i]) <= 0.0,
            "constraint_violation": max(0.0, float(base_stats["best_g"][i])),
            "dt": float(base_dt[i]),
            "wall_time_s": base_time / len(tasks),
        }
        target = None
        if term is not None and term.target is not None:
            target = VAD.from_array(term.target)
        trajectories.append(
            Trajectory(
                task=task,
                states=traj_states,
                controls=traj_controls,
                dts=dts,
                target=target,
                solve=record,
                meta={
                    "base_solve": base_record,
                    "alpha": float(alphas[i]),
                    "network_kind": term.architecture.kind if term is not None else "none",
                },
            )
        )
    return trajectories


class _Context:
    """What the stages and the evaluation of one batch share: the numpy set-up, the rollout, the style
    terms, and (built on first use, since torch is imported only then) the torch batch and style."""

    def __init__(
        self,
        setup: _Setup,
        rollout: Callable[..., torch.Tensor],
        probe_factory: Callable[[], Any] | None,
        styles: Sequence[StyleTerm | None],
        style_override: tuple[StyleFunction, torch.Tensor] | None,
    ) -> None:
        self.setup = setup
        self.rollout = rollout
        self.probe_factory = probe_factory
        self.styles = list(styles)
        self.style_override = style_override
        self._torch: tuple[_Batch, StyleFunction | None] | None = None

    def has_style(self) -> bool:
        return self.style_override is not None or any(term is not None for term in self.styles)

    def alphas(self) -> np.ndarray:
        """(B,) the style weight of each trajectory."""
        if self.style_override is not None:
            return np.asarray(self.style_override[1].numpy(), dtype=np.float64)
        return np.array([0.0 if t is None else t.alpha for t in self.styles], dtype=np.float64)

    def torch_parts(self) -> tuple[_Batch, StyleFunction | None]:
        """The torch batch and style function (for the torch loop and the torch evaluation)."""
        if self._torch is None:
            batch = _Batch(self.setup, self.rollout, self.probe_factory)
            style: StyleFunction | None
            if self.style_override is not None:
                style = self.style_override[0]
            else:
                style, _ = style_function_from_terms(self.setup.robot, self.setup.tasks, self.styles)
            self._torch = (batch, style)
        return self._torch


Evaluation = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""states (B, T + 1, S), dt (B,), the base stage's dt (B,), style cost (B,)."""


def _evaluate_numpy(
    context: _Context, controls: np.ndarray, logit: np.ndarray, base_logit: np.ndarray
) -> Evaluation | None:
    """The optimised trajectories' states, time steps and style costs in numpy and the compiled rollout;
    None when the rollout or the robot has no numpy twin (the torch evaluation then runs)."""
    setup = context.setup
    forward = getattr(context.rollout, "forward_numpy", None)
    if forward is None or not isinstance(setup.robot, NumpyTwins):
        return None
    dt = setup.dt(logit)
    states = forward(setup.initial, controls, dt, setup.active)
    if states is None:
        return None
    groups: dict[str, tuple[StyleTerm, list[int]]] = {}
    for index, term in enumerate(context.styles):
        if term is not None:
            groups.setdefault(term_key(term), (term, []))[1].append(index)
    style_cost = np.zeros(len(setup.tasks))
    if groups:
        features = setup.robot.batch_features(states, dt, setup.task_array())
        for term, indices in groups.values():
            rows = np.asarray(indices)
            targets = np.zeros((len(indices), 3))
            for row, index in enumerate(indices):
                target = context.styles[index].target  # type: ignore[union-attr]
                if target is not None:
                    targets[row] = np.asarray(target, dtype=np.float64)
            architecture: Architecture = term.architecture
            style_cost[rows] = network_style_cost(
                architecture, term.weights, features[rows], setup.active[rows], targets
            )
    return states, dt, setup.dt(base_logit), style_cost


def _evaluate_torch(
    context: _Context, controls: np.ndarray, logit: np.ndarray, base_logit: np.ndarray
) -> Evaluation:
    """The evaluation in torch (after the torch loop, or for a style function from outside)."""
    import torch

    batch, style = context.torch_parts()
    with torch.no_grad():
        dt = batch.dt(torch.from_numpy(logit))
        # controls are applied ones
        states = batch.rollout(batch.initial, torch.from_numpy(controls), dt, batch.active)
        base_dt = batch.dt(torch.from_numpy(base_logit))
        style_cost = style(states, dt, batch.active) if style is not None else torch.zeros(len(batch.tasks))
    return states.numpy(), dt.numpy(), base_dt.numpy(), style_cost.numpy()


def _default_rollout(robot: TorchRobot) -> tuple[Callable[..., torch.Tensor], Callable[[], Any] | None]:
    """The robot's fastest differentiable rollout (its registry entry's), and a probe factory when it
    supports one."""
    from vadcli.registry import entry_for

    factory = entry_for(robot.spec.name).rollout
    if factory is None:
        return robot.rollout, None
    from vadcli.registry import resolve

    rollout, probe_factory = resolve(factory)(robot)
    return rollout, probe_factory


@runtime_checkable
class CompiledStage(Protocol):
    """A rollout that can also run a whole stage of the planner (``_optimise``'s loop, step for step) in
    compiled code; VacuumBot's does (``robots/vacuumbot/_rollout.c``). ``optimise_stage`` returns None
    when it cannot (kernel not built, a network it does not take); the planner then runs the loop here.
    A rollout with a ``forward_numpy(initial, controls, dt, active) -> states | None`` lets the planner
    evaluate the result without torch as well."""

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
    ) -> dict[str, np.ndarray] | None: ...


Stage = tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], bool]
"""best applied controls (B, T, U), best logit (B,), statistics, and whether it ran compiled."""


def _stage(
    context: _Context,
    controls: np.ndarray,
    logit: np.ndarray,
    styled: bool,
    terms: Sequence[StyleTerm | None] | None,
    alphas: np.ndarray,
    options: PlanOptions,
    iterations: int,
    tick: Callable[[int], None],
) -> Stage:
    """One stage: in the rollout's compiled loop where it has one, else ``_optimise`` here (torch).

    ``terms`` are the style terms of the stage (None for the base stage); a styled stage without
    ``terms`` (a style function given from outside) always runs here."""
    if isinstance(context.rollout, CompiledStage) and (not styled or terms is not None):
        result = _compiled_stage(
            context.setup, context.rollout, controls, logit, terms, alphas, options, iterations
        )
        if result is not None:
            tick(iterations)
            return (*result, True)
    import torch

    batch, style = context.torch_parts()
    best_controls, best_logit, stats = _optimise(
        batch,
        torch.from_numpy(controls),
        torch.from_numpy(logit),
        style if styled else None,
        torch.from_numpy(alphas),
        options,
        iterations,
        tick,
    )
    return best_controls.numpy(), best_logit.numpy(), stats, False


def _compiled_stage(
    setup: _Setup,
    rollout: CompiledStage,
    controls: np.ndarray,
    logit: np.ndarray,
    terms: Sequence[StyleTerm | None] | None,
    alphas: np.ndarray,
    options: PlanOptions,
    iterations: int,
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]] | None:
    """The stage in the rollout's kernel, one call per style network of the batch; None if it cannot."""
    size = controls.shape[0]
    groups: dict[str, tuple[Architecture | None, dict[str, np.ndarray], list[int]]] = {}
    targets = np.zeros((size, 3))
    alpha = alphas
    for index in range(size):
        term = None if terms is None else terms[index]
        if term is None or alpha[index] == 0.0:
            groups.setdefault("none", (None, {}, []))[2].append(index)
            continue
        groups.setdefault(term_key(term), (term.architecture, term.weights, []))[2].append(index)
        if term.target is not None:
            targets[index] = np.asarray(term.target, dtype=np.float64)
    low, high = setup.log_low, setup.log_high
    exponents, weights = setup.exponents.tolist(), setup.projection_weights.tolist()
    settings = {
        "nominal_dt": setup.nominal_dt,
        "log_dt_low": low,
        "log_dt_high": high,
        "exponent_x": exponents[0],
        "exponent_theta": exponents[1],
        "exponent_y": exponents[2],
        "projection_x": weights[0],
        "projection_theta": weights[1],
        "projection_y": weights[2],
        "learning_rate": options.learning_rate,
        "dt_learning_rate": options.dt_learning_rate,
        "penalty": options.penalty,
        "success_margin": options.success_margin,
        "relative_tolerance": options.relative_tolerance,
    }
    horizons = np.asarray(setup.horizons, dtype=np.int64)
    initial, start, start_logit = setup.initial, controls, logit
    task = setup.task_array()
    best_controls = np.zeros(start.shape)
    best_logit = np.empty(size)
    stats = {
        "best": np.empty(size),
        "best_g": np.empty(size),
        "found": np.zeros(size, dtype=bool),
        "iterations": np.zeros(size, dtype=np.int64),
        "converged": np.zeros(size, dtype=bool),
    }
    for architecture, network_weights, indices in groups.values():
        rows = np.asarray(indices)
        result = rollout.optimise_stage(
            horizons=horizons[rows],
            initial=initial[rows],
            controls=start[rows],
            logit=start_logit[rows],
            task=task[rows],
            alpha=alpha[rows],
            target=targets[rows],
            network_kind="none" if architecture is None else architecture.kind,
            network_weights=network_weights,
            network_members=1 if architecture is None else architecture.members,
            network_combine="mean" if architecture is None else architecture.combine,
            settings=settings,
            iterations=iterations,
            check_every=options.check_every,
        )
        if result is None:
            return None
        best_controls[rows] = result["controls"]
        best_logit[rows] = result["logit"]
        for name in stats:
            stats[name][rows] = result[name]
    return best_controls, best_logit, stats


class _Adam:
    """Adam (Kingma & Ba) for a few tensors, step for step the arithmetic of ``torch.optim.Adam`` on CPU
    (its single-tensor path: betas 0.9 / 0.999, eps 1e-8, no weight decay), without going through
    ``torch.optim``, whose first use imports ``torch._dynamo`` (about a second of every cold command).
    A test holds the two equal bit for bit."""

    def __init__(
        self, parameters: Sequence[tuple[torch.Tensor, float]], betas: tuple[float, float] = (0.9, 0.999)
    ) -> None:
        import torch

        self.parameters = [(tensor, float(lr)) for tensor, lr in parameters]
        self.beta1, self.beta2 = betas
        self.eps = 1e-8
        self.moments = [(torch.zeros_like(t), torch.zeros_like(t)) for t, _ in self.parameters]
        self.steps = [0.0 for _ in self.parameters]

    def zero_grad(self) -> None:
        for tensor, _ in self.parameters:
            tensor.grad = None

    def step(self) -> None:
        import torch

        with torch.no_grad():
            beta1, beta2 = self.beta1, self.beta2
            for index, ((tensor, lr), (mean, square)) in enumerate(
                zip(self.parameters, self.moments, strict=True)
            ):
                grad = tensor.grad
                if grad is None:
                    continue
                self.steps[index] += 1.0
                step = self.steps[index]
                mean.lerp_(grad, 1 - beta1)
                square.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                bias_correction1 = 1 - beta1**step
                bias_correction2 = 1 - beta2**step
                denominator = (square.sqrt() / bias_correction2**0.5).add_(self.eps)
                tensor.addcdiv_(mean, denominator, value=-(lr / bias_correction1))


def _optimise(
    batch: _Batch,
    controls: torch.Tensor,
    logit: torch.Tensor,
    style: StyleFunction | None,
    alphas: torch.Tensor,
    options: PlanOptions,
    iterations: int,
    tick: Callable[[int], None],
) -> tuple[torch.Tensor, torch.Tensor, dict[str, np.ndarray]]:
    """Adam on (controls, dt) with a success-constraint projection after every step.

    The projection is a Gauss-Newton step on the linearisation of g (weighted by the robot's projection
    weights) for every trajectory whose predicted success value is above -margin. It keeps iterates near
    the feasible set, which a penalty alone does not (one Adam step moves the cart's final position by
    tens of pixels). The constraint's gradient comes from the same backward pass as the objective's when
    the rollout supports a probe (VacuumBot's adjoint), else from a second autograd pass.
    """
    import torch

    size = controls.shape[0]
    variables = (controls / batch.scale(batch.dt(logit))).clone().requires_grad_(True)
    ell = logit.clone().requires_grad_(True)
    optimiser = _Adam([(variables, options.learning_rate), (ell, options.dt_learning_rate)])
    best = torch.full((size,), math.inf, dtype=torch.float64)
    best_g = torch.full((size,), math.inf, dtype=torch.float64)
    found = torch.zeros(size, dtype=torch.bool)
    best_controls = controls.clone()
    best_ell = logit.clone()
    last_check = best.clone()
    used = torch.zeros(size, dtype=torch.int64)
    running = torch.ones(size, dtype=torch.bool)
    converged = torch.zeros(size, dtype=torch.bool)
    probe = batch.make_probe()
    for iteration in range(iterations + 1):
        dt = batch.dt(ell)
        applied = variables * batch.scale(dt)
        states = batch.run(applied, dt, probe)
        g = batch.robot.torch_success_error(states[:, -1], batch.task_tensor)
        objective = batch.robot.torch_base_cost(applied, batch.active)
        if style is not None:
            objective = objective + alphas * style(states, dt, batch.active)
        with torch.no_grad():
            feasible = g <= 0.0
            # Rank iterates: feasible ones by objective; until one is feasible, by constraint value.
            better = (feasible & (~found | (objective < best))) | (~found & ~feasible & (g < best_g))
            better &= running
            best = torch.where(better & feasible, objective.detach(), best)
            best_g = torch.where(better, g.detach(), best_g)
            found |= better & feasible
            best_controls[better] = applied.detach()[better]
            best_ell[better] = ell.detach()[better]
        if iteration == iterations:
            break
        if iteration > 0 and iteration % options.check_every == 0:
            threshold = last_check - options.relative_tolerance * last_check.abs() - 1e-12
            improved = ~torch.isfinite(last_check) | (best < threshold)
            newly_done = running & found & ~improved
            converged |= newly_done
            running &= ~newly_done
            last_check = best.clone()
            if not bool(running.any()):
                break
        penalty = options.penalty * torch.relu(g + options.success_margin)
        loss = ((objective + penalty) * running).sum()
        grad_g_controls, grad_g_dt = batch.constraint_gradient(states, g, applied, dt, probe, loss)
        before_controls, before_dt = applied.detach(), dt.detach()
        g_before = g.detach()
        optimiser.zero_grad()
        loss.backward()
        if probe is not None:
            assert probe.controls_gradient is not None and probe.dt_gradient is not None
            grad_g_controls = torch.from_numpy(probe.controls_gradient)
            grad_g_dt = torch.from_numpy(probe.dt_gradient)
        optimiser.step()
        with torch.no_grad():
            new_dt = batch.dt(ell)
            batch.clamp_(variables, new_dt)
            new_controls = variables * batch.scale(new_dt)
            predicted = (
                g_before
                + (grad_g_controls * (new_controls - before_controls)).sum((1, 2))
                + grad_g_dt * (new_dt - before_dt)
            )
            needs = running & (predicted > -options.success_margin)
            if bool(needs.any()):
                direction = grad_g_controls * batch.projection_weights
                curvature = (grad_g_controls * direction).sum((1, 2)).clamp(min=1e-12)
                step = torch.where(
                    needs, (predicted + options.success_margin) / curvature, torch.zeros_like(g)
                )
                new_controls = new_controls - step[:, None, None] * direction
                variables.copy_(new_controls / batch.scale(new_dt))
                batch.clamp_(variables, new_dt)
        used += running.to(torch.int64)
        tick(1)
    remaining = iterations - int(used.max()) if iterations else 0
    if remaining > 0:
        tick(remaining)
    stats = {
        "best": best.numpy(),
        "best_g": best_g.numpy(),
        "found": found.numpy(),
        "iterations": used.numpy(),
        "converged": converged.numpy(),
    }
    return best_controls, best_ell, stats
