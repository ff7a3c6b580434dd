"""`make bench`: the speed targets of the issues, as tables with medians over several runs.

Run on an otherwise idle machine; every number is wall-clock seconds unless said otherwise. torch runs
on one thread (the optimiser's work is many small operations, where more threads only add overhead).
"""

from __future__ import annotations

import argparse
import importlib
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from rich.console import Console
from rich.table import Table

RELEASE_SECONDS_PER_TRAJECTORY = 7.0
"""The authors' release, measured on one core of this kind of machine (anchor study §2.4)."""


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
        times, result = timed(
            lambda method=method: train.run(sessions, train.TrainOptions(method=method)), repeats
        )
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

    def fast(*args: Any) -> Any:
        return fast_rollout(*args, robot.parameters)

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
        "--only", choices=("cli", "labeller", "vacuumbot", "cassie", "language"), default=None
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    console = Console(width=150)
    console.print(
        f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, torch {torch.__version__}, 1 thread"
    )
    if args.only in (None, "cli"):
        bench_optional(console, "benchmarks.bench_cli", args.repeats)
    if args.only in (None, "labeller"):
        bench_optional(console, "benchmarks.bench_labeller", args.repeats)
    if args.only in (None, "vacuumbot"):
        bench_vacuumbot(args.repeats, console, args.pymunk_batches)
    if args.only in (None, "cassie"):
        bench_optional(console, "benchmarks.bench_cassie", args.repeats)
    if args.only in (None, "language"):
        bench_optional(console, "benchmarks.bench_language", args.repeats)


if __name__ == "__main__":
    main()
