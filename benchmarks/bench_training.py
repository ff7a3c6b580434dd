"""Training speed, the compiled trainer (``vadcli/model/_train.c``) against the torch reference.

Cases, on 80 labels (4 rounds x 20 ``eval`` queries with simulated labels, as the experiment makes
them): ``ours`` (one network), SEP-ALL (6 cost networks on all 80 labels, batched), an ensemble
K = 5 (batched, bootstrap) and ``ours`` trained with VacuumBot's symmetries (six copies of each
motion). For each: CPU and wall seconds of a whole ``train.run`` (medians of ``repeats``, the back
ends alternating run by run so that both see the same load), member-iterations run, CPU milliseconds
per member-iteration, and how far the two back ends' results are apart (final loss, predictions on
40 held-out trajectories). torch runs on one thread.

    python -m benchmarks.bench_training [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from benchmarks.run import load_average

CASES: tuple[tuple[str, str, int, tuple[str, ...]], ...] = (
    ("ours, 80 labels", "ours", 1, ()),
    ("SEP-ALL, 6 networks x 80 cost labels", "sep-all", 1, ()),
    ("ours, ensemble K = 5 (bootstrap)", "ours", 5, ()),
    ("ours, 80 labels, --augment mirror --augment shift (480 motions)", "ours", 1, ("mirror", "shift")),
)


def _labelled_rounds(rounds: int, seed: int) -> list[Any]:
    from tests.helpers import FAST
    from vadcli.commands import label, query
    from vadcli.planning import PlanSettings

    sessions: list[Any] = []
    for r in range(rounds):
        options = query.QueryOptions(batch=20, strategy="eval", seed=seed, round=r, plan=PlanSettings(**FAST))
        sessions.append(label.run_simulated(query.run(sessions, options), label.LabelOptions()))
    return sessions


def _predictions(model: Any, features: list[np.ndarray]) -> np.ndarray:
    """Every network's output on the held-out features, stacked (VAD for ours, o for SEP)."""
    from vadcli.model.network import Architecture, forward, pad_arrays

    architecture = Architecture.from_dict(dict(model.architecture))
    batch, mask = pad_arrays(features)
    return np.stack(
        [forward(architecture, dict(weights), batch, mask) for weights in model.networks.values()]
    )


def run(repeats: int = 3, console: Console | None = None) -> None:
    import torch

    from vadcli.commands import train
    from vadcli.model import native_train

    torch.set_num_threads(1)
    console = console or Console(width=150)
    if not native_train.available():
        console.print("[yellow]the compiled trainer is not built: nothing to compare[/yellow]")
        return
    console.print("[dim]preparing: 4 rounds x 20 eval queries and 2 x 20 held out, simulated labels…[/dim]")
    sessions = _labelled_rounds(4, seed=0)
    held = [item.features for s in _labelled_rounds(2, seed=7) for item in s.trajectories]
    table = Table(
        title=f"Training on 80 labels, compiled vs torch (load {load_average()} at start; "
        f"medians of {repeats}; CPU s = this process's CPU time)"
    )
    for column in (
        "case",
        "torch CPU s",
        "compiled CPU s",
        "speed-up (CPU)",
        "torch wall s",
        "compiled wall s",
        "member-iterations (torch / compiled)",
        "torch ms / it",
        "compiled ms / it",
        "final loss, max rel diff",
        "held-out prediction, max abs diff",
    ):
        table.add_column(column, justify="right")
    for name, method, ensemble, augment in CASES:
        cpu: dict[str, list[float]] = {"torch": [], "compiled": []}
        wall: dict[str, list[float]] = {"torch": [], "compiled": []}
        models: dict[str, Any] = {}
        for _ in range(repeats):
            for backend in ("torch", "compiled"):
                options = train.TrainOptions(
                    method=method, ensemble=ensemble, backend=backend, augment=augment
                )
                start, start_cpu = time.perf_counter(), time.process_time()
                models[backend] = train.run(sessions, options).model
                wall[backend].append(time.perf_counter() - start)
                cpu[backend].append(time.process_time() - start_cpu)
        iterations = {
            b: sum(int(n["iterations"]) for n in m.training["networks"].values()) for b, m in models.items()
        }
        losses = {
            b: np.array([n["final_loss"] for n in m.training["networks"].values()]) for b, m in models.items()
        }
        loss_diff = float(np.max(np.abs(losses["torch"] - losses["compiled"]) / np.abs(losses["torch"])))
        prediction_diff = float(
            np.max(np.abs(_predictions(models["torch"], held) - _predictions(models["compiled"], held)))
        )
        c = {b: statistics.median(v) for b, v in cpu.items()}
        w = {b: statistics.median(v) for b, v in wall.items()}
        table.add_row(
            name,
            f"{c['torch']:.2f}",
            f"{c['compiled']:.2f}",
            f"{c['torch'] / c['compiled']:.1f}x",
            f"{w['torch']:.2f}",
            f"{w['compiled']:.2f}",
            f"{iterations['torch']} / {iterations['compiled']}",
            f"{1e3 * c['torch'] / iterations['torch']:.3f}",
            f"{1e3 * c['compiled'] / iterations['compiled']:.3f}",
            f"{loss_diff:.1e}",
            f"{prediction_diff:.1e}",
        )
    console.print(table)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=3)
    run(parser.parse_args().repeats)
