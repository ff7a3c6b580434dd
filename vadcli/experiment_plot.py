"""The paper's figure for the simulated experiment: metric against number of queries.

A grid of panels, one row per metric (Quality, Top-1, Top-2) and one column per N; in each panel one
line per method (mean over seeds) with a standard-error band, and the chance level dotted. Drawn with
matplotlib's object API on the Agg canvas (no pyplot, no display, no global state).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from vadcli.atomic import replacing
from vadcli.errors import PreconditionError

if TYPE_CHECKING:
    from vadcli.session.model import RunResult

METHOD_LABELS = {"ours": "Ours", "sep": "SEP", "sep-all": "SEP-ALL"}
METHOD_COLOURS = {"ours": "#1f77b4", "sep": "#d62728", "sep-all": "#2ca02c"}
METRIC_LABELS = {"quality": "Quality (1-7)", "top1": "Top-1 accuracy", "top2": "Top-2 accuracy"}
METRIC_LIMITS = {"quality": (3.0, 7.0), "top1": (0.0, 1.02), "top2": (0.0, 1.02)}


def draw_figure(
    results: Iterable[RunResult], path: str | Path, *, title: str | None = None, dpi: int = 130
) -> Path:
    """Draw the experiment figure from run results (``vadcli.commands.experiment.run_one``) into ``path``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from vadcli.commands.experiment import aggregate

    rows = aggregate(list(results))
    if not rows:
        raise PreconditionError("no finished runs to plot")
    counts = sorted({row["emotions"] for row in rows})
    methods = [m for m in METHOD_LABELS if any(row["method"] == m for row in rows)]
    metrics = list(METRIC_LABELS)
    figure = Figure(figsize=(3.6 * len(counts) + 0.8, 2.7 * len(metrics) + 0.9), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(len(metrics), len(counts), squeeze=False, sharex=True)
    seeds_seen: set[int] = set()
    for r, metric in enumerate(metrics):
        for c, count in enumerate(counts):
            ax = axes[r][c]
            chance = None
            for method in methods:
                curve = [
                    row
                    for row in rows
                    if row["method"] == method and row["emotions"] == count and row["metric"] == metric
                ]
                curve = [row for row in curve if row["mean"] is not None]
                if not curve:
                    continue
                curve.sort(key=lambda row: row["queries"])
                x = [row["queries"] for row in curve]
                mean = [row["mean"] for row in curve]
                se = [row["se"] or 0.0 for row in curve]
                seeds_seen.update(row["seeds"] for row in curve)
                colour = METHOD_COLOURS[method]
                ax.plot(x, mean, marker="o", markersize=3.5, color=colour, label=METHOD_LABELS[method])
                ax.fill_between(
                    x,
                    [m - s for m, s in zip(mean, se, strict=True)],
                    [m + s for m, s in zip(mean, se, strict=True)],
                    color=colour,
                    alpha=0.18,
                    linewidth=0,
                )
                chance = curve[0]["chance"]
            if chance is not None:
                ax.axhline(chance, color="0.35", linestyle=":", linewidth=1.2, label="chance")
            ax.set_ylim(*METRIC_LIMITS[metric])
            ax.grid(True, alpha=0.25)
            if r == 0:
                ax.set_title(f"N = {count}")
            if c == 0:
                ax.set_ylabel(METRIC_LABELS[metric])
            if r == len(metrics) - 1:
                ax.set_xlabel("number of queries")
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        figure.legend(handles, labels, loc="outside lower center", ncols=len(handles), frameon=False)
    seeds = "/".join(str(s) for s in sorted(seeds_seen))
    figure.suptitle(title or f"Simulated human: mean ± standard error over {seeds} seeds")
    target = Path(path)
    with replacing(target) as temporary:  # the format comes from the target's suffix, not the temp file's
        figure.savefig(temporary, dpi=dpi, format=target.suffix[1:].lower() or "png")
    return target
