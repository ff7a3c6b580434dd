"""Cold ``vad`` processes that should answer at once: help and usage/option errors.

Each case is a fresh ``python -m vadcli`` process, as a user's shell starts it, timed from start to
exit (median and p90 of ``repeats`` runs, interleaved across cases). With ``VAD_BENCH_BASELINE`` set to
another checkout of vad, the same commands also run against that tree (``PYTHONPATH``) in the same loop,
and the table gives the ratio.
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
CASES: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("vad --help", ("--help",)),
    ("vad query --robot wall-e", ("query", "--robot", "wall-e", "-o", "x.h5")),
    ("vad say hi --robot wall-e", ("say", "hi", "--robot", "wall-e")),
    ("vad train --bogus", ("train", "--bogus")),
    ("vad query --batch 0", ("query", "--batch", "0", "-o", "x.h5")),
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


def run(repeats: int = 5, console: Console | None = None) -> None:
    console = console or Console(width=150)
    baseline = os.environ.get("VAD_BENCH_BASELINE")
    trees: list[str | None] = [None] + ([baseline] if baseline else [])
    times: dict[tuple[str, str | None], list[float]] = {(name, t): [] for name, _ in CASES for t in trees}
    with tempfile.TemporaryDirectory() as folder:
        for _ in range(max(3, repeats)):
            for name, arguments in CASES:
                for tree in trees:
                    times[name, tree].append(_once(arguments, folder, tree))
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    title = (
        f"cold CLI answers (fresh process each; target ≤ {TARGET_S} s on a quiet machine; load {load:.1f})"
    )
    table = Table(title=title)
    columns = ["case", "median s", "p90 s", "runs", "target met"]
    if baseline:
        columns += ["baseline median s", "speed-up"]
    for column in columns:
        table.add_column(column, justify="left" if column == "case" else "right")
    for name, _ in CASES:
        ours = times[name, None]
        median = statistics.median(ours)
        row = [name, f"{median:.3f}", f"{np.percentile(ours, 90):.3f}", str(len(ours))]
        row.append("yes" if median <= TARGET_S else "no")
        if baseline:
            other = statistics.median(times[name, baseline])
            row += [f"{other:.3f}", f"{other / median:.1f}x"]
        table.add_row(*row)
    console.print(table)


if __name__ == "__main__":
    run(int(sys.argv[1]) if len(sys.argv) > 1 else 5)
