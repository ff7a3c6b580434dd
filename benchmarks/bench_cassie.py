"""Cassie collocation speed: NLP builds, base and style solves, and batches of 20 queries.

Targets (the speed issue): median style solve <= 0.3 s with a trained model, a batch of 20 queries
<= 8 s with the NLP builds, and a cold ``vad query --robot cassie --batch 3`` of about 3 s on a quiet
2-core machine. The release: base 0.9-5.8 s, style 1.3-6.3 s of IPOPT CPU per solve, plus ~3 s to
build the NLP for every trajectory (anchor_cassie.md §6.3).

Each repeat plans the same 20 (task, target) queries (seeded tasks; targets cycle through the six
evaluation emotions) with one NLP cache: the first repeat builds the NLPs (one base and one style NLP
per grid size met), later repeats reuse them. The network is a random one (torch seed 0) or, with
``--model trained``, the shipped default Cassie model (80 simulated labels). Times are wall-clock
seconds (``SolveRecord.wall_time_s``; a batch's total also as process CPU time, which is what a loaded
machine inflates least).

Then, for one grid, the CPU seconds to build each stage's solver against CasADi's serialise and
load of it (what a cross-process NLP cache would pay instead of the build; ``--no-serialisation``
skips it), and a cold ``vad query --robot cassie --batch 3`` ``--cold N`` times (default 3) in new
processes: without compiled NLPs (``VAD_NO_COMPILE=1``), and with the compiled-NLP cache
(``vadcli.optim.collocation.compiled``) of a fresh folder, filled by one first run with
``VAD_COMPILE=now`` (its time, compiles included, is printed as "compiling"); with ``--baseline DIR``,
a copy of the code before a change, interleaved run by run under ``PYTHONPATH=DIR``. ``--compiled``
runs the batches on compiled NLPs from ``$VAD_CACHE_DIR`` (compiled first if missing, not timed).

The batches run twice, without the compiled pooling kernels (``VAD_NO_COMPILE=1``) and with them
(compiled first if missing, not timed); ``--kernels off|on`` runs one of the two.

``python -m benchmarks.bench_cassie [--repeats N] [--tasks 20] [--phases 15] [--model trained]
[--compiled] [--kernels both|off|on] [--no-serialisation] [--cold N [--baseline DIR]]``
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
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


def run(
    repeats: int,
    tasks: int = 20,
    phases: int | None = None,
    seed: int = 0,
    model: str = "random",
    compiled: bool = False,
    kernels: bool | None = None,
) -> list[dict[str, Any]]:
    """Rows of measurements (see the module docstring); ``repeats`` >= 1 batches of ``tasks`` queries
    with a ``model`` "random" or "trained" network; with ``compiled``, NLPs from the compiled-NLP
    cache (``$VAD_CACHE_DIR``; filled first if it lacks them, which is not timed); ``kernels`` True:
    the compiled pooling kernels (compiled first if missing, not timed), False: none
    (``VAD_NO_COMPILE=1``), None: as the environment says."""
    import torch

    from robots.cassie import Cassie, CassieParameters
    from vadcli.model.style_net import Architecture, StyleNet, StyleTerm
    from vadcli.optim.collocation import CollocationOptions, NLPCache

    torch.set_num_threads(1)
    robot = Cassie(CassieParameters(phases=phases))
    rng = np.random.default_rng(seed)
    batch = [robot.sample_task(rng) for _ in range(tasks)]
    architecture = Architecture(len(robot.spec.feature_names), *robot.spec.network_hidden)
    if model == "trained":
        from vadcli.default_models import load_default_model

        weights = dict(load_default_model("cassie").networks["vad"])
    else:
        torch.manual_seed(0)
        weights = StyleNet(architecture).weights()
    styles: list[StyleTerm | None] = [
        StyleTerm(architecture, weights, np.array(EVALUATION_TARGETS[i % 6][1]), 1e5) for i in range(tasks)
    ]
    options = CollocationOptions()
    if compiled:  # fill the compiled-NLP cache for these grids (a cold compile, not timed)
        with _environment(VAD_COMPILE="now"):
            filling = NLPCache(compiled=True)
            for task, style in zip(batch, styles, strict=True):
                steps = robot.intervals(task)
                filling.get(robot, steps, None, options, "base")
                filling.get(robot, steps, architecture if style else None, options, "style")
    if kernels:
        from vadcli.optim.collocation.transcription import Transcription

        with _environment(VAD_COMPILE="now", VAD_NO_COMPILE=None):
            for steps in sorted({robot.intervals(task) for task in batch}):
                Transcription(robot, steps, architecture).derivatives  # noqa: B018 (compiles the kernels)
    with _environment(**({} if kernels is None else {"VAD_NO_COMPILE": None if kernels else "1"})):
        return _batches(robot, batch, styles, options, NLPCache(compiled=compiled), repeats, tasks)


@contextlib.contextmanager
def _environment(**changes: str | None) -> Iterator[None]:
    """Set (a value) or remove (None) environment variables for a while, then restore them."""
    saved = {name: os.environ.get(name) for name in changes}

    def put(values: dict[str, str | None]) -> None:
        for name, value in values.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value

    put(changes)
    try:
        yield
    finally:
        put(saved)


def _batches(
    robot: Any, batch: list[Any], styles: list[Any], options: Any, cache: Any, repeats: int, tasks: int
) -> list[dict[str, Any]]:
    from vadcli.optim.collocation import plan_collocation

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
            "loaded": cache.loaded,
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


def serialisation(seed: int = 0) -> list[dict[str, Any]]:
    """CPU seconds per stage on one grid: build (transcription + nlpsol), CasADi serialise, load."""
    import casadi as ca

    from robots.cassie import Cassie
    from vadcli.model.style_net import Architecture
    from vadcli.optim.collocation import CollocationOptions, IpoptSolver, Stage, Transcription

    robot = Cassie()
    task = robot.sample_task(np.random.default_rng(seed))
    steps = robot.intervals(task)
    architecture = Architecture(len(robot.spec.feature_names), *robot.spec.network_hidden)
    rows = []
    stages: tuple[tuple[Stage, Architecture | None], ...] = (("base", None), ("style", architecture))
    for stage, network in stages:
        start = time.process_time()
        solver = IpoptSolver(Transcription(robot, steps, network), CollocationOptions(), stage)
        build = time.process_time() - start
        start = time.process_time()
        data = solver.solver.serialize()
        save = time.process_time() - start
        start = time.process_time()
        ca.Function.deserialize(data)
        load = time.process_time() - start
        rows.append(
            {
                "stage": stage,
                "steps": steps,
                "build_cpu_s": build,
                "serialise_cpu_s": save,
                "load_cpu_s": load,
                "megabytes": len(data) / 1e6,
            }
        )
    return rows


COLD_QUERY = ["query", "--robot", "cassie", "--batch", "3", "-q", "-o"]
REPOSITORY = Path(__file__).resolve().parent.parent


def cold(repeats: int, baseline: Path | None = None) -> dict[str, list[tuple[float, float]]]:
    """(wall, CPU) seconds of a cold ``vad query --robot cassie --batch 3``: this code without compiled
    NLPs (``VAD_NO_COMPILE=1``), this code with the compiled-NLP cache filled (a fresh cache folder,
    filled by a first run with ``VAD_COMPILE=now``, reported as "compiling"), and ``baseline``,
    interleaved; CPU is the child process's user + system time."""
    import resource

    times: dict[str, list[tuple[float, float]]] = {
        "this": [],
        "compiling": [],
        "compiled": [],
        "baseline": [],
    }
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VAD_NO_COMPILE", "VAD_COMPILE")}
    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder) / "q.h5"
        env["VAD_CACHE_DIR"] = str(Path(folder) / "cache")
        cases: list[tuple[str, Path | None, dict[str, str]]] = [
            ("this", None, dict(env, VAD_NO_COMPILE="1")),
            ("compiled", None, env),
        ]
        if baseline is not None:
            cases.append(("baseline", baseline, dict(env, PYTHONPATH=str(baseline))))
        runs = [[("compiling", None, dict(env, VAD_COMPILE="now"))]] + [cases] * repeats
        for batch in runs:
            for which, code, run_env in batch:
                out.unlink(missing_ok=True)
                used = resource.getrusage(resource.RUSAGE_CHILDREN)
                start = time.perf_counter()
                subprocess.run(  # from its own folder: ``-m`` looks in the working directory first
                    [sys.executable, "-m", "vadcli", *COLD_QUERY, str(out)],
                    check=True,
                    env=run_env,
                    cwd=code if code is not None else REPOSITORY,
                )
                wall = time.perf_counter() - start
                now = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = now.ru_utime + now.ru_stime - used.ru_utime - used.ru_stime
                times[which].append((wall, cpu))
    return times


def _format(value: Any) -> str:
    if isinstance(value, float):
        return "-" if value != value else f"{value:.3f}"
    return str(value)


def print_table(rows: list[dict[str, Any]], title: str) -> None:
    columns = ["case", "median_s", "p90_s", "count", "loaded", "total_s", "cpu_s", "iterations_median"]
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
    parser.add_argument("--model", choices=("random", "trained"), default=None, help="default: both")
    parser.add_argument(
        "--no-serialisation", dest="serialisation", action="store_false", help="skip build vs save/load"
    )
    parser.add_argument("--cold", type=int, default=3, help="cold vad query --batch 3 runs (0: none)")
    parser.add_argument("--baseline", type=Path, default=None, help="code before a change (--cold)")
    parser.add_argument(
        "--compiled", action="store_true", help="batches on compiled NLPs from $VAD_CACHE_DIR (filled first)"
    )
    parser.add_argument(
        "--kernels",
        choices=("both", "on", "off"),
        default="both",
        help="compiled pooling kernels (filled first) or CasADi's functions; both: off, then on",
    )
    args, _ = parser.parse_known_args(argv)
    load = os.getloadavg()[0]
    grid = "release grid" if args.phases is None else f"{args.phases} phases for every task"
    if args.repeats > 0:
        choices = {"both": (False, True), "on": (True,), "off": (False,)}[args.kernels]
        for model in (args.model,) if args.model else ("random", "trained"):
            medians = {}
            for kernels in choices:
                rows = run(
                    args.repeats,
                    tasks=args.tasks,
                    phases=args.phases,
                    model=model,
                    compiled=args.compiled,
                    kernels=kernels,
                )
                medians[kernels] = next(r["median_s"] for r in rows if r["case"] == "style solve")
                print_table(
                    rows,
                    f"Cassie collocation, {model} network ({grid}"
                    f"{', compiled NLPs' if args.compiled else ''}; "
                    f"pooling kernels {'on' if kernels else 'off'}; "
                    "release: base 0.9-5.8 s, style 1.3-6.3 s, + ~3 s build per trajectory)",
                )
            if len(medians) == 2:
                print(
                    f"style solve median, {model} network: kernels off {medians[False]:.3f} s, on "
                    f"{medians[True]:.3f} s ({medians[False] / medians[True]:.2f}x)"
                )
    if args.serialisation:
        for row in serialisation():
            print("  ".join(f"{k}={_format(v)}" for k, v in row.items()))
    if args.cold:
        times = cold(args.cold, args.baseline)
        for which, values in times.items():
            if values:
                walls, cpus = [v[0] for v in values], [v[1] for v in values]
                print(
                    f"cold vad query --robot cassie --batch 3 ({which}): wall median "
                    f"{statistics.median(walls):.2f} s, p90 {_p90(walls):.2f} s; CPU median "
                    f"{statistics.median(cpus):.2f} s; {len(values)} runs"
                )
    print(f"load average (1 min): {load:.2f} at the start, {os.getloadavg()[0]:.2f} at the end")


if __name__ == "__main__":
    main()
