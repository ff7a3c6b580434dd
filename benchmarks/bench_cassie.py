"""Cassie collocation speed: NLP builds, base and style solves, and batches of 20 queries.

Targets (the Cassie issue): median style solve <= 0.5 s with the NLP built once, and a batch of 20
queries in <= 20 s on the 2-core machine. The release: base 0.9-5.8 s, style 1.3-6.3 s of IPOPT CPU
per solve, plus ~3 s to build the NLP for every trajectory (anchor_cassie.md §6.3).

Each repeat plans the same 20 (task, target) queries (seeded tasks; targets cycle through the six
evaluation emotions; one random network, torch seed 0) with one NLP cache: the first repeat builds
the NLPs (one base and one style NLP per grid size met), later repeats reuse them. Times are
wall-clock seconds (``SolveRecord.wall_time_s``; a batch's total also as process CPU time, which is
what a loaded machine does not inflate).

``python -m benchmarks.bench_cassie [--repeats N] [--tasks 20] [--phases 15]``
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np

EVALUATION_TARGETS = (
    ("sadness", (-0.972, -0.841, -0.964)),
    ("joy", (0.979, 0.958, 0.939)),
    ("fear", (-0.966, 0.965, -0.843)),
    ("confidence", (0.975, -0.860, 0.989)),
    ("anger", (-0.918, 0.974, 0.727)),
    ("patience", (0.858, -0.975, -0.588)),
)


def _p90(values: list[float]) -> float:
    return float(np.percentile(values, 90)) if values else float("nan")


def _summary(case: str, values: list[float], **extra: Any) -> dict[str, Any]:
    return {
        "case": case,
        "median_s": statistics.median(values) if values else float("nan"),
        "p90_s": _p90(values),
        "count": len(values),
        **extra,
    }


def run(repeats: int, tasks: int = 20, phases: int | None = None, seed: int = 0) -> list[dict[str, Any]]:
    """Rows of measurements (see the module docstring); ``repeats`` >= 1 batches of ``tasks`` queries."""
    import torch

    from robots.cassie import Cassie, CassieParameters
    from vadcli.model.style_net import Architecture, StyleNet, StyleTerm
    from vadcli.optim.collocation import CollocationOptions, NLPCache, plan_collocation

    torch.set_num_threads(1)
    robot = Cassie(CassieParameters(phases=phases))
    rng = np.random.default_rng(seed)
    batch = [robot.sample_task(rng) for _ in range(tasks)]
    architecture = Architecture(len(robot.spec.feature_names), *robot.spec.network_hidden)
    torch.manual_seed(0)
    weights = StyleNet(architecture).weights()
    styles: list[StyleTerm | None] = [
        StyleTerm(architecture, weights, np.array(EVALUATION_TARGETS[i % 6][1]), 1e5) for i in range(tasks)
    ]
    options = CollocationOptions()
    cache = NLPCache()
    base_times: list[float] = []
    style_times: list[float] = []
    base_iterations: list[int] = []
    style_iterations: list[int] = []
    batch_wall: list[float] = []
    batch_cpu: list[float] = []
    converged = succeeded = lowered = solves = 0
    for _ in range(max(1, repeats)):
        wall, cpu = time.perf_counter(), time.process_time()
        out = plan_collocation(robot, batch, styles, options, cache=cache)
        batch_wall.append(time.perf_counter() - wall)
        batch_cpu.append(time.process_time() - cpu)
        for trajectory in out:
            record, base = trajectory.solve, trajectory.meta["base_solve"]
            assert record is not None
            base_times.append(float(base["wall_time_s"]))
            base_iterations.append(int(base["iterations"]))
            style_times.append(record.wall_time_s)
            style_iterations.append(record.iterations)
            solves += 1
            converged += record.status == "converged" and base["status"] == "converged"
            succeeded += record.success and bool(base["success"])
            lowered += record.style_cost < float(base["style_cost"])
    grids = sorted({key.steps for key in cache.solvers})
    builds_per_grid = cache.build_time_s / max(1, len(grids))
    rows = [
        {
            "case": f"NLP build, base + style ({len(grids)} grid sizes: {', '.join(map(str, grids))})",
            "median_s": builds_per_grid,
            "p90_s": float("nan"),
            "count": cache.builds,
            "total_s": cache.build_time_s,
        },
        _summary("base solve", base_times, iterations_median=statistics.median(base_iterations)),
        _summary("style solve", style_times, iterations_median=statistics.median(style_iterations)),
        {
            "case": f"batch of {tasks} queries, first (builds included)",
            "median_s": batch_wall[0],
            "p90_s": float("nan"),
            "count": 1,
            "cpu_s": batch_cpu[0],
        },
    ]
    if len(batch_wall) > 1:
        rows.append(
            _summary(
                f"batch of {tasks} queries, NLPs cached",
                batch_wall[1:],
                cpu_s=statistics.median(batch_cpu[1:]),
            )
        )
    rows.append(
        {
            "case": "outcomes",
            "converged": converged / solves,
            "success": succeeded / solves,
            "style_cost_lowered": lowered / solves,
            "count": solves,
        }
    )
    return rows


def _format(value: Any) -> str:
    if isinstance(value, float):
        return "-" if value != value else f"{value:.3f}"
    return str(value)


def print_table(rows: list[dict[str, Any]], title: str) -> None:
    columns = ["case", "median_s", "p90_s", "count", "total_s", "cpu_s", "iterations_median"]
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:  # plain text
        print(title)
        for row in rows:
            print("  ".join(f"{k}={_format(v)}" for k, v in row.items()))
        return
    table = Table(title=title)
    for column in columns:
        table.add_column(column, justify="left" if column == "case" else "right")
    for row in rows:
        if row["case"] == "outcomes":
            continue
        table.add_row(*(_format(row.get(column, "")) for column in columns))
    console = Console(width=150)
    console.print(table)
    outcome = next(row for row in rows if row["case"] == "outcomes")
    console.print(
        f"converged {outcome['converged']:.0%}, success (goal within 5 cm, violation <= 1e-6) "
        f"{outcome['success']:.0%}, style cost lowered {outcome['style_cost_lowered']:.0%} "
        f"of {outcome['count']} queries"
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--tasks", type=int, default=20)
    parser.add_argument("--phases", type=int, default=None, help="fixed stance phases for every task")
    args, _ = parser.parse_known_args(argv)
    rows = run(args.repeats, tasks=args.tasks, phases=args.phases)
    grid = "release grid" if args.phases is None else f"{args.phases} phases for every task"
    print_table(
        rows,
        f"Cassie collocation ({grid}; release: base 0.9-5.8 s, style 1.3-6.3 s, + ~3 s build per trajectory)",
    )


if __name__ == "__main__":
    main()
