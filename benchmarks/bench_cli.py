"""Cold ``vad`` processes: help and usage/option errors that should answer at once, and the whole
commands a person waits for (``vad vad``, ``vad say``, ``vad query`` on both robots).

Each case is a fresh ``python -m vadcli`` process, as a user's shell starts it, timed from start to
exit (median and p90 of ``repeats`` runs, interleaved across cases). With ``VAD_BENCH_BASELINE`` set to
another checkout of vad, the same commands also run against that tree (``PYTHONPATH``) in the same loop,
and the table gives the ratio.

    python -m benchmarks.bench_cli [REPEATS] [--commands]
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from rich.console import Console
from rich.table import Table

TARGET_S = 0.3
Case = tuple[str, tuple[str, ...], float]
"""(name, arguments, target seconds)"""
CASES: tuple[Case, ...] = (
    ("vad --help", ("--help",), TARGET_S),
    ("vad query --robot wall-e", ("query", "--robot", "wall-e", "-o", "x.h5"), TARGET_S),
    ("vad say hi --robot wall-e", ("say", "hi", "--robot", "wall-e"), TARGET_S),
    ("vad train --bogus", ("train", "--bogus"), TARGET_S),
    ("vad query --batch 0", ("query", "--batch", "0", "-o", "x.h5"), TARGET_S),
)
COMMANDS: tuple[Case, ...] = (
    ('vad vad "Great weather today!"', ("vad", "Great weather today!"), 1.5),
    (
        'vad say "Great weather today!" -q -o out.h5',
        ("say", "Great weather today!", "-q", "-o", "out.h5"),
        2.0,
    ),
    ("vad query --batch 6 -q -o q6.h5", ("query", "--batch", "6", "-q", "-o", "q6.h5"), 3.0),
    (
        "vad query --robot cassie --batch 3 -q -o c3.h5",
        ("query", "--robot", "cassie", "--batch", "3", "-q", "-o", "c3.h5"),
        3.0,
    ),
)


def _once(arguments: tuple[str, ...], folder: str, tree: str | None) -> float:
    environment = dict(os.environ)
    if tree is not None:
        environment["PYTHONPATH"] = tree
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "vadcli", *arguments],
        cwd=folder,
        env=environment,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        check=False,
    )
    return time.perf_counter() - start


def run(repeats: int = 5, console: Console | None = None, cases: tuple[Case, ...] = CASES) -> None:
    console = console or Console(width=150)
    baseline = os.environ.get("VAD_BENCH_BASELINE")
    trees: list[str | None] = [None] + ([baseline] if baseline else [])
    times: dict[tuple[str, str | None], list[float]] = {(name, t): [] for name, _, _ in cases for t in trees}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(max(3, repeats)):
            for name, arguments, _ in cases:
                for tree in trees:
                    times[name, tree].append(_once(arguments, folder, tree))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    title = f"cold vad commands (fresh process each; targets on a quiet machine; load {load:.1f} at the end)"
    table = Table(title=title)
    columns = ["case", "median s", "p90 s", "runs", "target s", "target met"]
    if baseline:
        columns += ["baseline median s", "speed-up"]
    for column in columns:
        table.add_column(column, justify="left" if column == "case" else "right")
    for name, _, target in cases:
        ours = times[name, None]
        median = statistics.median(ours)
        row = [name, f"{median:.3f}", f"{np.percentile(ours, 90):.3f}", str(len(ours)), f"{target:g}"]
        row.append("yes" if median <= target else "no")
        if baseline:
            other = statistics.median(times[name, baseline])
            row += [f"{other:.3f}", f"{other / median:.1f}x"]
        table.add_row(*row)
    console.print(table)


if __name__ == "__main__":
    numbers = [a for a in sys.argv[1:] if a.isdigit()]
    run(int(numbers[0]) if numbers else 5, cases=COMMANDS if "--commands" in sys.argv else CASES)
