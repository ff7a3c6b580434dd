"""Planning: per query a base solve, then a style solve, on NLPs built once and cached."""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Callable, Hashable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from typing import Any, NamedTuple

import numpy as np

from vadcli.errors import InvalidInputError
from vadcli.model import casadi_net
from vadcli.model.network import Architecture, StyleTerm
from vadcli.optim.collocation.problem import (
    TARGET_SIZE,
    CollocationRobot,
    evaluate_style_cost,
    style_target,
)
from vadcli.optim.collocation.solver import CollocationOptions, IpoptSolver, Solved, Stage
from vadcli.optim.collocation.transcription import Transcription
from vadcli.types import VAD, SolveRecord, Task, Trajectory


class NLPKey(NamedTuple):
    """What a built NLP depends on."""

    robot: str
    parameters: Hashable
    steps: int
    architecture: Architecture | None
    stage: Stage
    built_options: tuple[Any, ...]


@dataclass
class NLPCache:
    """Built solvers (transcription + IPOPT) by robot, its parameters, grid size, architecture, stage
    and the options that are built in.

    With ``compiled`` (the process-wide ``DEFAULT_CACHE``; off unless asked for, so tests and scripts
    that make their own cache never touch it), an NLP with the exact Hessian is taken from the
    compiled-NLP cache when a checked library exists (``loaded``), else built symbolically and, unless
    ``VAD_COMPILE=off``, compiled for later processes (``vadcli.optim.collocation.compiled``;
    ``VAD_NO_COMPILE=1`` turns all of it off).
    """

    solvers: dict[NLPKey, IpoptSolver] = field(default_factory=dict)
    builds: int = 0
    build_time_s: float = 0.0
    compiled: bool = False
    loaded: int = 0
    """Solvers built on compiled functions from the cache (counted in ``builds`` too)."""

    def get(
        self,
        robot: CollocationRobot,
        steps: int,
        architecture: Architecture | None,
        options: CollocationOptions,
        stage: Stage,
    ) -> IpoptSolver:
        key = NLPKey(type(robot).__name__, robot.parameters, steps, architecture, stage, options.built(stage))
        solver = self.solvers.get(key)
        if solver is None:
            start = time.perf_counter()
            exact = stage == "base" or options.hessian == "exact"
            transcription = Transcription(robot, steps, architecture, options.lifting, exact_hessian=exact)
            entry = None
            if self.compiled and exact:
                from vadcli.optim.collocation import compiled

                entry = (
                    compiled.entry(robot, steps, architecture, options.lifting) if compiled.active() else None
                )
            functions = None
            if entry is not None:
                functions = compiled.load(entry, transcription)
            solver = IpoptSolver(transcription, options, stage, functions)
            self.solvers[key] = solver
            self.builds += 1
            self.loaded += functions is not None
            self.build_time_s += time.perf_counter() - start
            if entry is not None and functions is None:
                compiled.schedule(entry)
        return solver

    def clear(self) -> None:
        self.solvers.clear()
        self.builds = 0
        self.loaded = 0
        self.build_time_s = 0.0


DEFAULT_CACHE = NLPCache(compiled=True)
"""The process-wide cache ``plan_collocation`` uses unless given another."""


def plan_collocation(
    robot: CollocationRobot,
    tasks: list[Task],
    styles: list[StyleTerm | None],
    options: CollocationOptions,
    *,
    progress: Callable[[int, int], None] | None = None,
    cache: NLPCache | None = None,
    processes: int | None = None,
) -> list[Trajectory]:
    """Optimise one trajectory per (task, style): base solve, then (if a style is given) style solve.

    Each returned Trajectory's ``solve`` is the final stage's record; ``meta["base_solve"]`` holds the
    base record as a dict (its ``style_cost`` scored under the query's style); ``target`` is the
    style's target VAD (kind "vad"); ``meta["alpha"]`` the style's alpha. Base solutions are shared
    between queries with the same task.

    ``processes`` (None: decide): a cold batch, the process-wide cache still empty, is split by grid
    size over forked processes, one core each (``parallel_processes``). Every NLP and every solve is
    the one the single process would make, so the trajectories are the same bit for bit; only the
    builds are lost with the children (the next call in this process builds again).
    """
    if len(tasks) != len(styles):
        raise InvalidInputError(f"got {len(tasks)} tasks but {len(styles)} styles; they must pair up")
    workers, costs = (
        (processes, None) if processes is not None else _split(robot, tasks, cache, styles, options)
    )
    if workers > 1:
        return _plan_in_processes(robot, tasks, styles, options, workers, progress, costs)
    return _plan_here(robot, tasks, styles, options, progress, DEFAULT_CACHE if cache is None else cache)


def parallel_processes(
    robot: CollocationRobot,
    tasks: list[Task],
    cache: NLPCache | None,
    styles: list[StyleTerm | None] | None = None,
    options: CollocationOptions | None = None,
) -> int:
    """How many forked processes a batch is split over: 1 (plan here) unless the batch has at least
    two grid sizes (or, when the compiled-NLP cache holds every NLP the batch needs, at least two
    tasks: ``build_costs``), the process-wide cache is cold (a cold ``vad query`` or ``vad say``; a
    long-running process keeps its builds instead), this is not a daemonic worker (they may not
    fork) and the machine has more than one core free to this process. ``VAD_PROCESSES=1`` turns it
    off."""
    return _split(robot, tasks, cache, styles, options)[0]


def _split(
    robot: CollocationRobot,
    tasks: list[Task],
    cache: NLPCache | None,
    styles: list[StyleTerm | None] | None,
    options: CollocationOptions | None,
) -> tuple[int, dict[int, float] | None]:
    """``parallel_processes`` and the ``build_costs`` it looked at (None where it needed none), so
    that the split does not look them up again."""
    if cache is not None and cache is not DEFAULT_CACHE:
        return 1, None
    if DEFAULT_CACHE.solvers or "fork" not in multiprocessing.get_all_start_methods():
        return 1, None
    if multiprocessing.current_process().daemon:
        return 1, None
    limit = os.environ.get("VAD_PROCESSES", "")
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    most = 2 * cores
    if limit.strip().isdigit():
        cores = min(cores, int(limit))
        most = min(most, int(limit))
    units = len({robot.intervals(task) for task in tasks})
    costs = None
    if styles is not None and options is not None and cores > 1:
        costs = build_costs(robot, tasks, styles, options)
        if _all_cheap(costs):
            return _task_processes(robot, tasks, cores, most, costs), costs
    return max(1, min(cores, units)), costs


def _task_processes(
    robot: CollocationRobot, tasks: list[Task], cores: int, most: int, costs: dict[int, float]
) -> int:
    """How many processes a batch split by task should use: from one per core up to ``most`` (two per
    core, or ``VAD_PROCESSES``; never more than its tasks), the fewest whose split is expected to end
    first. Processes beyond the cores share them, so a split ends after its largest share or after all
    the work over the cores, whichever is later: three equal tasks on two cores end after 1.5 tasks'
    time in three processes, after two in two."""
    units = len({task.to_json() for task in tasks})
    best, best_end = 1, math.inf
    for workers in range(max(1, min(cores, units)), min(most, units) + 1):
        loads = _assign_by_task(robot, tasks, workers, costs)[1]
        end = max(max(loads), sum(loads) / cores)
        if end < best_end * (1 - 1e-9):
            best, best_end = workers, end
    return best


def _plan_in_processes(
    robot: CollocationRobot,
    tasks: list[Task],
    styles: list[StyleTerm | None],
    options: CollocationOptions,
    workers: int,
    progress: Callable[[int, int], None] | None,
    costs: dict[int, float] | None = None,
) -> list[Trajectory]:
    """The batch split into ``workers`` groups of about equal work (by grid size, each grid's builds and
    solves, the costliest first to the least loaded group; by task where ``costs``, the ``build_costs``
    looked up when absent, say the NLPs are cheap to make), each planned by ``_plan_here`` in a forked
    child with its own cache; results come back in the order of ``tasks``."""
    for task in tasks:
        robot.validate_task(task)
    if costs is None:
        costs = build_costs(robot, tasks, styles, options)
    if _all_cheap(costs):
        groups = _split_by_task(robot, tasks, workers, costs)
    else:
        by_grid: dict[int, list[int]] = {}
        for index, task in enumerate(tasks):
            by_grid.setdefault(robot.intervals(task), []).append(index)
        groups = _split_by_grid(by_grid, workers)
    out: list[Trajectory | None] = [None] * len(tasks)
    done = 0
    global _FORKED_BATCH
    _FORKED_BATCH = (robot, tasks, styles, options)  # the children inherit it: nothing to pickle in
    try:
        context = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=len(groups), mp_context=context) as pool:
            futures = {pool.submit(_plan_group, group): group for group in groups}
            for future in as_completed(futures):
                group = futures[future]
                for index, trajectory in zip(group, future.result(), strict=True):
                    out[index] = trajectory
                done += len(group)
                if progress is not None:
                    progress(done, len(tasks))
    finally:
        _FORKED_BATCH = None
    return [trajectory for trajectory in out if trajectory is not None]


BUILD_COST_IN_SOLVES = 2.0
"""A grid's base and style NLP builds, in units of one trajectory's base + style solves (measured on
the release grids with a trained model, quiet: medians 1.1 s for a grid's two builds, 0.6 s for a
trajectory's two solves)."""

COMPILED_BUILD_COST_IN_SOLVES = 0.2
"""The same for a grid whose NLPs are loaded from the compiled-NLP cache (each library opened, checked
against the symbolic NLP at a random point, IPOPT built on it)."""


def build_costs(
    robot: CollocationRobot, tasks: list[Task], styles: list[StyleTerm | None], options: CollocationOptions
) -> dict[int, float]:
    """Per grid size of the batch, what its NLPs cost to make, in units of one trajectory's solves:
    ``COMPILED_BUILD_COST_IN_SOLVES`` where the compiled-NLP cache holds a library for each of the
    grid's NLPs (its base NLP and a style NLP per network architecture of the batch; whether each is
    sound is checked when it is loaded, and a rejected one is built instead), else
    ``BUILD_COST_IN_SOLVES``."""
    from vadcli.optim.collocation import compiled

    grids = sorted({robot.intervals(task) for task in tasks})
    folder = None
    if options.hessian == "exact" and compiled.active():
        folder = compiled.cache_dir(create=False)
    architectures = list(dict.fromkeys(style.architecture for style in styles if style is not None))

    def stored(steps: int) -> bool:
        if folder is None:
            return False
        for architecture in (None, *architectures):
            found = compiled.entry(robot, steps, architecture, options.lifting)
            if found is None or not (found.library(folder).exists() and found.manifest(folder).exists()):
                return False
        return True

    return {
        steps: COMPILED_BUILD_COST_IN_SOLVES if stored(steps) else BUILD_COST_IN_SOLVES for steps in grids
    }


def _all_cheap(costs: dict[int, float]) -> bool:
    return bool(costs) and all(cost < BUILD_COST_IN_SOLVES for cost in costs.values())


def _split_by_grid(by_grid: dict[int, list[int]], workers: int) -> list[list[int]]:
    """Whole grids to processes, the costliest first to the least loaded (each grid's NLPs built once)."""

    def work(steps: int, indices: list[int]) -> float:
        # a grid's two NLP builds cost about what two trajectories' solves do; both grow with K
        return steps * (BUILD_COST_IN_SOLVES + len(indices))

    groups: list[list[int]] = [[] for _ in range(workers)]
    loads = [0.0] * workers
    for steps, indices in sorted(by_grid.items(), key=lambda item: (-work(*item), -item[0])):
        emptiest = loads.index(min(loads))
        groups[emptiest].extend(indices)
        loads[emptiest] += work(steps, indices)
    return [sorted(group) for group in groups if group]


def _split_by_task(
    robot: CollocationRobot, tasks: list[Task], workers: int, costs: dict[int, float]
) -> list[list[int]]:
    """Tasks to processes when NLPs are cheap to make (loaded from the compiled-NLP cache): the
    queries of one task stay together (they share its base solve), the costliest task first to the
    process where it adds least, counting a grid's NLPs once per process that needs them."""
    return _assign_by_task(robot, tasks, workers, costs)[0]


def _assign_by_task(
    robot: CollocationRobot, tasks: list[Task], workers: int, costs: dict[int, float]
) -> tuple[list[list[int]], list[float]]:
    """``_split_by_task``'s groups and each one's expected work (grid size times solves and builds)."""
    by_task: dict[str, list[int]] = {}
    for index, task in enumerate(tasks):
        by_task.setdefault(task.to_json(), []).append(index)
    units = sorted(
        by_task.values(), key=lambda indices: (-robot.intervals(tasks[indices[0]]) * len(indices), indices[0])
    )
    groups: list[list[int]] = [[] for _ in range(workers)]
    loads = [0.0] * workers
    grids: list[set[int]] = [set() for _ in range(workers)]
    for indices in units:
        steps = robot.intervals(tasks[indices[0]])

        def added(worker: int, steps: int = steps, count: int = len(indices)) -> float:
            return steps * (count + (0.0 if steps in grids[worker] else costs[steps]))

        chosen = min(range(workers), key=lambda worker: (loads[worker] + added(worker), worker))
        loads[chosen] += added(chosen)
        grids[chosen].add(steps)
        groups[chosen].extend(indices)
    kept = [index for index, group in enumerate(groups) if group]
    return [sorted(groups[index]) for index in kept], [loads[index] for index in kept]


_FORKED_BATCH: tuple[CollocationRobot, list[Task], list[StyleTerm | None], CollocationOptions] | None = None
"""The batch being split, set by the parent just before it forks its children."""


def _plan_group(group: list[int]) -> list[Trajectory]:
    """A forked child's share of the batch: its own cache (compiled NLPs as the process-wide one
    would), no progress (the parent reports)."""
    assert _FORKED_BATCH is not None, "only a child forked by _plan_in_processes plans a group"
    robot, tasks, styles, options = _FORKED_BATCH
    chosen_tasks = [tasks[i] for i in group]
    return _plan_here(robot, chosen_tasks, [styles[i] for i in group], options, None, NLPCache(compiled=True))


def _plan_here(
    robot: CollocationRobot,
    tasks: list[Task],
    styles: list[StyleTerm | None],
    options: CollocationOptions,
    progress: Callable[[int, int], None] | None,
    cache: NLPCache,
) -> list[Trajectory]:
    feature_count = len(robot.spec.feature_names)
    no_target = np.zeros(TARGET_SIZE)
    bases: dict[str, Solved] = {}
    out: list[Trajectory] = []
    for index, (task, style) in enumerate(zip(tasks, styles, strict=True)):
        robot.validate_task(task)
        alpha = 0.0
        weights = np.zeros(0)
        target = no_target
        if style is not None:
            alpha = float(style.alpha)
            if not (math.isfinite(alpha) and alpha >= 0):
                raise InvalidInputError(f"alpha must be a finite number >= 0, got {alpha!r}")
            if style.architecture.feature_dim != feature_count:
                raise InvalidInputError(
                    f"the network expects {style.architecture.feature_dim} features per waypoint, "
                    f"the robot gives {feature_count}"
                )
            target = style_target(style)
            weights = casadi_net.flatten_weights(style.architecture, style.weights)
        steps = robot.intervals(task)
        task_vector = robot.task_vector(task)
        key = task.to_json()
        base = bases.get(key)
        if base is None:
            solver = cache.get(robot, steps, None, options, "base")
            transcription = solver.transcription
            parameters = transcription.parameters(task_vector, 0.0, no_target, np.zeros(0), np.zeros(0))
            warm_start = transcription.pack(robot.initial_guess(task))
            base = solver.solve(robot, task, warm_start, parameters, None, np.zeros(0))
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
            solver = cache.get(robot, steps, style.architecture, options, "style")
            transcription = solver.transcription
            lifted, shift = transcription.lifted_start(robot.features(base.trajectory), weights)
            parameters = transcription.parameters(task_vector, alpha, target, weights, shift)
            warm_start = transcription.pack(base.trajectory, lifted)
            solved = solver.solve(robot, task, warm_start, parameters, style, weights)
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
