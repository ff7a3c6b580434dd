"""`make bench`: the speed targets of the issues, as tables with medians over several runs.

Run on an otherwise idle machine; every number is wall-clock seconds unless said otherwise. torch runs
on one thread (the optimiser's work is many small operations, where more threads only add overhead).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import platform
import statistics
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

RELEASE_SECONDS_PER_TRAJECTORY = 7.0
"""The authors' release, measured on one core of this kind of machine (anchor study §2.4)."""


def load_average() -> str:
    """The 1-minute load average (2 means both cores of the benchmark machine busy)."""
    try:
        with open("/proc/loadavg") as handle:
            return handle.read().split()[0]
    except OSError:
        return "unknown"


def timed(function: Callable[[], Any], repeats: int) -> tuple[list[float], Any]:
    times, result = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return times, result


def p90(values: list[float]) -> float:
    return float(np.percentile(values, 90))


def bench_vacuumbot(repeats: int, console: Console, pymunk_batches: int = 0) -> None:
    """``pymunk_batches`` > repeats checks that many batches (seeds 11, 12, ...) in pymunk; the batches
    beyond ``repeats`` are not timed."""
    from robots.vacuumbot import VacuumBot
    from tests.helpers import teach
    from vadcli.commands import query, train
    from vadcli.sim.vacuumbot_world import execute

    robot = VacuumBot()
    console.print("[dim]preparing: 4 rounds x 20 simulated labels (not timed)…[/dim]")
    sessions, trained = teach(rounds=4, batch=20, seed=0, base_iterations=100, style_iterations=300)
    model = trained.model
    table = Table(title="VacuumBot (batch of 20 queries; release: ~7 s per trajectory on one core)")
    for column in (
        "case",
        "median s",
        "p90 s",
        "runs",
        "s / trajectory",
        "vs release",
        "planned ok",
        "pymunk ok",
    ):
        table.add_column(column, justify="right")
    for name, chosen_model in (("untrained model", None), ("trained (80 labels)", model)):
        outcomes: list[tuple[int, int]] = []
        times = []
        for run in range(max(repeats, pymunk_batches)):
            # Timed: the query command's work (optimising 20 trajectories), not the pymunk check after it.
            options = query.QueryOptions(batch=20, strategy="uniform", seed=run + 11)
            start = time.perf_counter()
            result = query.run([], options, model=chosen_model)
            if run < repeats:
                times.append(time.perf_counter() - start)
            trajectories = [t.trajectory for t in result.trajectories]
            planned = sum(1 for t in trajectories if t.solve is not None and t.solve.success)
            executed = sum(1 for t in trajectories if execute(t).reached_dust)
            outcomes.append((planned, executed))
        median = statistics.median(times)
        planned = sum(p for p, _ in outcomes)
        executed = sum(e for _, e in outcomes)
        total = 20 * len(outcomes)
        table.add_row(
            name,
            f"{median:.2f}",
            f"{p90(times):.2f}",
            str(repeats),
            f"{median / 20:.3f}",
            f"{RELEASE_SECONDS_PER_TRAJECTORY * 20 / median:.0f}x faster",
            f"{planned}/{total} ({100 * planned / total:.0f}%)",
            f"{executed}/{total} ({100 * executed / total:.0f}%)",
        )
    console.print(table)

    train_table = Table(title="Training on 80 labels (full batch, iteration cap 3000 + convergence test)")
    for column in ("method", "median s", "p90 s", "runs", "iterations"):
        train_table.add_column(column, justify="right")
    for method in ("ours", "sep-all"):

        def train_once(method: str = method) -> Any:
            return train.run(sessions, train.TrainOptions(method=method))

        times, result = timed(train_once, repeats)
        nets = result.model.training["networks"]
        iterations = "/".join(str(n["iterations"]) for n in nets.values())
        train_table.add_row(
            method, f"{statistics.median(times):.2f}", f"{p90(times):.2f}", str(repeats), iterations
        )
    console.print(train_table)

    rollout_table = Table(title="One optimiser step's rollout + backward (batch 20, 1 thread)")
    for column in ("implementation", "median ms", "vs torch reference"):
        rollout_table.add_column(column, justify="right")
    from robots.vacuumbot.fast_rollout import fast_rollout

    rng = np.random.default_rng(0)
    tasks = [robot.sample_task(rng) for _ in range(20)]
    steps = max(robot.horizon(t) for t in tasks)
    active = torch.zeros(20, steps, dtype=torch.bool)
    for i, t in enumerate(tasks):
        active[i, : robot.horizon(t)] = True
    initial = torch.tensor(np.stack([robot.initial_state(t) for t in tasks]))
    controls = torch.rand(20, steps, 3, dtype=torch.float64) * 2 - 1
    dt = torch.full((20,), 0.2, dtype=torch.float64)
    from robots.vacuumbot import native

    def fast(initial: Any, controls: Any, dt: Any, active: Any) -> Any:
        return fast_rollout(initial, controls, dt, active, robot.parameters)

    compiled = native.LIBRARY
    cases: list[tuple[str, Any, Any]] = [
        ("torch reference (VacuumBot.rollout)", robot.rollout, compiled),
        ("numpy adjoint (fast_rollout, no kernel)", fast, None),
    ]
    if compiled is not None:
        cases.append(("compiled kernel (fast_rollout, _rollout.c)", fast, compiled))
    results = {}
    for label, function, library in cases:

        def step(function: Any = function) -> None:
            u = controls.clone().requires_grad_(True)
            function(initial, u, dt, active).sum().backward()

        native.LIBRARY = library  # which path fast_rollout takes
        try:
            step()
            times, _ = timed(step, 30)
        finally:
            native.LIBRARY = compiled
        results[label] = statistics.median(times)
    reference = results["torch reference (VacuumBot.rollout)"]
    for label, value in results.items():
        rollout_table.add_row(label, f"{1000 * value:.2f}", f"{reference / value:.1f}x")
    console.print(rollout_table)


@contextlib.contextmanager
def _planner_loop(name: str) -> Iterator[None]:
    """Plan with one of the shooting planner's loops (``PLANNER_LOOPS``) inside the block."""
    from robots.vacuumbot import native
    from vadcli.optim import shooting

    compiled_stage, library = shooting._compiled_stage, native.LIBRARY
    try:
        if name != "compiled loop":
            shooting._compiled_stage = lambda *args, **kwargs: None  # type: ignore[assignment]
        if name == "torch loop, numpy rollout":
            native.LIBRARY = None
        yield
    finally:
        shooting._compiled_stage, native.LIBRARY = compiled_stage, library


PLANNER_LOOPS = ("compiled loop", "torch loop, compiled rollout", "torch loop, numpy rollout")
"""The whole projected-Adam loop in _rollout.c (the default since issue 16); the loop in torch around the
compiled rollout (before); and without any kernel (the fallback where _rollout.c was not built)."""


def _requests(robot: Any, model: Any, count: int, seed: int) -> tuple[list[Any], list[Any]]:
    """``count`` random tasks with uniform random targets (as a first round of queries)."""
    from vadcli import defaults
    from vadcli.model.records import style_term
    from vadcli.types import VAD

    rng = np.random.default_rng(seed)
    tasks = [robot.sample_task(rng) for _ in range(count)]
    terms = [style_term(model, VAD.from_array(rng.uniform(-1, 1, 3)), defaults.ALPHA) for _ in tasks]
    return tasks, terms


def bench_vacuumbot_loop(repeats: int, console: Console) -> None:
    """In-process optimisation time of one trajectory and of a batch of 20 (three starts each, as the
    commands plan), the planner's loops interleaved in one run; CPU seconds beside wall-clock seconds,
    since the machine is shared."""
    from robots.vacuumbot import VacuumBot, native
    from vadcli import defaults
    from vadcli.default_models import load_default_model
    from vadcli.optim.shooting import PlanOptions, plan

    robot: Any = VacuumBot()
    model = load_default_model("vacuumbot")
    options = PlanOptions(restarts=defaults.RESTARTS)
    loops = PLANNER_LOOPS[:2] if native.LIBRARY is not None else PLANNER_LOOPS[2:]
    table = Table(
        title="VacuumBot planner, in-process (trained default model, 3 starts, ≤ 100 + 300 iterations)"
    )
    for column in ("loop", "trajectories", "median s", "p90 s", "median CPU s", "runs", "ms / trajectory"):
        table.add_column(column, justify="right")
    times: dict[tuple[str, int], list[tuple[float, float]]] = {
        (name, n): [] for name in loops for n in (1, 20)
    }
    console.print(f"[dim]load average before: {load_average()}[/dim]")
    for run in range(repeats):
        for count in (1, 20):
            tasks, terms = _requests(robot, model, count, seed=11 + run)
            for name in loops:
                with _planner_loop(name):
                    start, cpu = time.perf_counter(), time.process_time()
                    plan(robot, tasks, terms, options)
                    times[(name, count)].append((time.perf_counter() - start, time.process_time() - cpu))
    for (name, count), values in times.items():
        wall = [w for w, _ in values]
        median = statistics.median(wall)
        table.add_row(
            name,
            str(count),
            f"{median:.3f}",
            f"{p90(wall):.3f}",
            f"{statistics.median(c for _, c in values):.3f}",
            str(len(values)),
            f"{1000 * median / count:.1f}",
        )
    console.print(table)
    console.print(f"[dim]load average after: {load_average()}[/dim]")


def bench_ensemble_planning(repeats: int, console: Console, sizes: tuple[int, ...] = (1, 5, 8, 16)) -> None:
    """In-process time of a batch of 20 planned with the mean of K members (``--plan-with mean``): the
    shipped model as member 0 and seeded untrained networks as the others (the planner's work depends
    on the network's size, not on its weights), K = 1 being today's single network; the sizes
    interleaved run by run."""
    from robots.vacuumbot import VacuumBot
    from vadcli import defaults
    from vadcli.default_models import load_default_model
    from vadcli.model.network import StyleTerm, stack_members
    from vadcli.model.records import default_architecture, initial_weights
    from vadcli.optim.shooting import PlanOptions, plan
    from vadcli.types import VAD

    robot: Any = VacuumBot()
    architecture = default_architecture(robot)
    first = dict(load_default_model("vacuumbot").networks["vad"])
    options = PlanOptions(restarts=defaults.RESTARTS)
    table = Table(title="VacuumBot, a batch of 20 planned with the mean of K members (in-process)")
    for column in ("K", "median s", "p90 s", "median CPU s", "runs", "vs K = 1", "planned"):
        table.add_column(column, justify="right")
    times: dict[int, list[tuple[float, float]]] = {k: [] for k in sizes}
    succeeded: dict[int, int] = {k: 0 for k in sizes}
    console.print(f"[dim]load average before: {load_average()}[/dim]")
    for run in range(repeats):
        rng = np.random.default_rng(31 + run)
        tasks = [robot.sample_task(rng) for _ in range(20)]
        targets = [VAD.from_array(rng.uniform(-1, 1, 3)).as_array() for _ in tasks]
        for k in sizes:
            members = [first, *(initial_weights(architecture, 100 + m) for m in range(1, k))]
            stacked, weights = stack_members(architecture, members) if k > 1 else (architecture, first)
            terms = [StyleTerm(stacked, weights, target, defaults.ALPHA) for target in targets]
            start, cpu = time.perf_counter(), time.process_time()
            out = plan(robot, tasks, terms, options)
            times[k].append((time.perf_counter() - start, time.process_time() - cpu))
            succeeded[k] += sum(bool(t.solve and t.solve.success) for t in out)
    reference = statistics.median(w for w, _ in times[sizes[0]])
    for k, values in times.items():
        wall = [w for w, _ in values]
        table.add_row(
            str(k),
            f"{statistics.median(wall):.3f}",
            f"{p90(wall):.3f}",
            f"{statistics.median(c for _, c in values):.3f}",
            str(len(values)),
            f"{statistics.median(wall) / reference:.1f}x",
            f"{succeeded[k]}/{20 * len(values)}",
        )
    console.print(table)
    console.print(f"[dim]load average after: {load_average()}[/dim]")


def bench_vacuumbot_quality(console: Console, tasks_per_emotion: int = 8) -> None:
    """Style error on generated emotions: the six evaluation emotions on the same fixed tasks, with the
    trained default model and an untrained one, planned by each loop; mean squared distance between the
    target and what the simulated human perceives, planned success and pymunk execution."""
    from lexicon.emotions import EVALUATION_EMOTIONS
    from robots.vacuumbot import VacuumBot, native
    from vadcli import defaults
    from vadcli.default_models import load_default_model
    from vadcli.model.records import style_term, untrained_model
    from vadcli.optim.shooting import PlanOptions, plan
    from vadcli.sim.vacuumbot_world import execute

    robot: Any = VacuumBot()
    rng = np.random.default_rng(123)
    tasks = [robot.sample_task(rng) for _ in range(tasks_per_emotion)]
    models = (
        ("trained (default model)", load_default_model("vacuumbot")),
        ("untrained", untrained_model(robot, 1)),
    )
    options = PlanOptions(restarts=defaults.RESTARTS)
    table = Table(
        title=f"Generated emotions: 6 evaluation emotions x {tasks_per_emotion} fixed tasks "
        "(style error: mean squared distance target - perceived VAD)"
    )
    for column in (
        "model",
        "loop",
        "style error",
        "planned ok",
        "pymunk ok",
        "largest state difference to the first",
    ):
        table.add_column(column, justify="right")
    loops = PLANNER_LOOPS[:2] if native.LIBRARY is not None else PLANNER_LOOPS[2:]
    console.print(f"[dim]load average before: {load_average()}[/dim]")
    for model_name, model in models:
        batch = [task for task in tasks for _ in EVALUATION_EMOTIONS]
        terms = [
            style_term(model, vad, defaults.ALPHA) for _ in tasks for vad in EVALUATION_EMOTIONS.values()
        ]
        reference: list[Any] | None = None
        for loop_name in loops:
            with _planner_loop(loop_name):
                result = plan(robot, batch, terms, options)
                errors = [
                    float(np.mean((robot.perceive(t).as_array() - np.asarray(term.target)) ** 2))
                    for t, term in zip(result, terms, strict=True)
                ]
                planned = sum(1 for t in result if t.solve is not None and t.solve.success)
                executed = sum(1 for t in result if execute(t).reached_dust)
                difference = "-"
                if reference is not None:
                    pairs = zip(result, reference, strict=True)
                    difference = f"{max(float(np.abs(a.states - b.states).max()) for a, b in pairs):.1e}"
                reference = reference or result
                total = len(result)
                table.add_row(
                    model_name,
                    loop_name,
                    f"{np.mean(errors):.4f}",
                    f"{planned}/{total}",
                    f"{executed}/{total}",
                    difference,
                )
    console.print(table)


def bench_training(repeats: int, console: Console) -> None:
    """Training 80 labels (4 rounds x 20 ``eval`` queries, as the experiment makes them): each way of
    training, one network at a time against batched (``vadcli.model.batched``), medians of ``repeats``."""
    from tests.helpers import FAST
    from vadcli.commands import label, query, train
    from vadcli.planning import PlanSettings

    console.print("[dim]preparing: 4 rounds x 20 eval queries, simulated labels (not timed)…[/dim]")
    sessions: list[Any] = []
    for r in range(4):
        options = query.QueryOptions(batch=20, strategy="eval", seed=0, round=r, plan=PlanSettings(**FAST))
        sessions.append(label.run_simulated(query.run(sessions, options), label.LabelOptions()))
    with open("/proc/loadavg") as handle:
        load = handle.read().split()[0]
    table = Table(
        title=f"Training on 80 labels: one network at a time vs batched (load {load} at start; "
        "the two alternate run by run, so both see the same load; CPU s = this process's CPU time)"
    )
    for column in (
        "case",
        "networks",
        "sequential s",
        "batched s",
        "speed-up",
        "sequential CPU s",
        "batched CPU s",
        "iterations (seq / batched)",
    ):
        table.add_column(column, justify="right")
    for name, method, ensemble in (
        ("SEP, N = 6", "sep", 1),
        ("SEP-ALL, N = 6", "sep-all", 1),
        ("ours, ensemble K = 5", "ours", 5),
        ("ours, K = 1 (one network: never batched)", "ours", 1),
    ):
        wall: dict[bool, list[float]] = {False: [], True: []}
        cpu: dict[bool, list[float]] = {False: [], True: []}
        iterations: dict[bool, str] = {}
        for _ in range(repeats):
            for batched in (False, True):
                settings = train.TrainOptions(method=method, ensemble=ensemble, batched=batched)
                start, start_cpu = time.perf_counter(), time.process_time()
                model = train.run(sessions, settings).model
                wall[batched].append(time.perf_counter() - start)
                cpu[batched].append(time.process_time() - start_cpu)
                assert model is not None
                nets = model.training["networks"]
                iterations[batched] = "/".join(str(n["iterations"]) for n in nets.values())
        medians = {b: statistics.median(wall[b]) for b in wall}
        cpu_medians = {b: statistics.median(cpu[b]) for b in cpu}
        table.add_row(
            name,
            str(len(iterations[False].split("/"))),
            f"{medians[False]:.2f}",
            f"{medians[True]:.2f}",
            f"{medians[False] / medians[True]:.1f}x",
            f"{cpu_medians[False]:.2f}",
            f"{cpu_medians[True]:.2f}",
            f"{iterations[False]} / {iterations[True]}",
        )
    console.print(table)


def bench_optional(console: Console, module_name: str, repeats: int) -> None:
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        console.print(f"[yellow]{module_name} not available: {error}[/yellow]")
        return
    runner = getattr(module, "main", None) or getattr(module, "run", None)
    if runner is None:
        return
    try:
        runner(repeats) if runner.__name__ == "run" else runner()
    except TypeError:
        runner()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--pymunk-batches",
        type=int,
        default=0,
        help="VacuumBot: batches checked in pymunk (more than --repeats)",
    )
    parser.add_argument(
        "--only", choices=("cli", "labeller", "vacuumbot", "training", "cassie", "language"), default=None
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    console = Console(width=150)
    console.print(
        f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, torch {torch.__version__}, 1 thread"
    )
    if args.only in (None, "cli"):
        bench_optional(console, "benchmarks.bench_cli", args.repeats)
        from benchmarks import bench_cli

        bench_cli.run(args.repeats, console, cases=bench_cli.COMMANDS)
    if args.only in (None, "labeller"):
        bench_optional(console, "benchmarks.bench_labeller", args.repeats)
    if args.only in (None, "vacuumbot"):
        bench_vacuumbot_loop(args.repeats, console)
        bench_ensemble_planning(args.repeats, console)
        bench_vacuumbot_quality(console)
        bench_vacuumbot(args.repeats, console, args.pymunk_batches)
    if args.only in (None, "training"):
        bench_training(args.repeats, console)
        bench_optional(console, "benchmarks.bench_training", args.repeats)
    if args.only in (None, "cassie"):
        bench_optional(console, "benchmarks.bench_cassie", args.repeats)
    if args.only in (None, "language"):
        bench_optional(console, "benchmarks.bench_language", args.repeats)


if __name__ == "__main__":
    main()
