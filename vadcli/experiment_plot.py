"""The paper's figure for the simulated experiment: metric against number of queries.

A grid of panels, one row per metric (Quality, Top-1, Top-2) and one column per N; in each panel one
line per method (mean over seeds) with a standard-error band, and the chance level dotted. Drawn with
matplotlib's object API on the Agg canvas (no pyplot, no display, no global state).

``draw_comparison`` draws the same grid for several results files (one settings set each: another
teacher, query strategy, ensemble or a population prior), one line per file and method, labelled by the
settings in which the files differ.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from vadcli.atomic import replacing
from vadcli.console import printable
from vadcli.errors import PreconditionError

if TYPE_CHECKING:
    from vadcli.session.model import ExperimentResults, RunResult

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

    results = list(results)
    rows = aggregate(results)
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
                seeds_seen.update(row["seeds"] for row in curve)
                colour = METHOD_COLOURS[method]
                _plot_curve(ax, curve, colour=colour, label=METHOD_LABELS[method], band_alpha=0.18)
                chance = curve[0]["chance"]
            _dress_panel(ax, metric, count, chance, r, c, len(metrics), "number of queries")
    handles, labels = axes[0][0].get_legend_handles_labels()
    if handles:
        figure.legend(handles, labels, loc="outside lower center", ncols=len(handles), frameon=False)
    seeds = "/".join(str(s) for s in sorted(seeds_seen))
    settings = [dict(r.settings) for r in results]
    described = describe_settings(settings[0]) if settings and all(s == settings[0] for s in settings) else ""
    separator = "\n" if len(counts) == 1 else "; "
    default = f"Simulated human: mean ± standard error over {seeds} seeds"
    if described:
        default = f"{described}{separator}mean ± standard error over {seeds} seeds"
    figure.suptitle(title or default, fontsize=10 if len(counts) == 1 else None)
    return _save(figure, path, dpi)


def _plot_curve(
    ax: Any,
    curve: Sequence[Mapping[str, Any]],
    *,
    colour: str,
    label: str,
    band_alpha: float,
    style: str | None = None,
) -> None:
    """One line (mean over seeds against queries, sorted rows of ``aggregate``) and its ± SE band."""
    x = [row["queries"] for row in curve]
    mean = [row["mean"] for row in curve]
    se = [row["se"] or 0.0 for row in curve]
    line_format = () if style is None else (style,)
    ax.plot(x, mean, *line_format, marker="o", markersize=3.5, color=colour, label=label)
    ax.fill_between(
        x,
        [m - s for m, s in zip(mean, se, strict=True)],
        [m + s for m, s in zip(mean, se, strict=True)],
        color=colour,
        alpha=band_alpha,
        linewidth=0,
    )


def _dress_panel(
    ax: Any, metric: str, count: int, chance: float | None, row: int, column: int, rows: int, xlabel: str
) -> None:
    """A panel's chance line, limits, grid, and the titles and labels of the grid's edges."""
    if chance is not None:
        ax.axhline(chance, color="0.35", linestyle=":", linewidth=1.2, label="chance")
    ax.set_ylim(*METRIC_LIMITS[metric])
    ax.grid(True, alpha=0.25)
    if row == 0:
        ax.set_title(f"N = {count}")
    if column == 0:
        ax.set_ylabel(METRIC_LABELS[metric])
    if row == rows - 1:
        ax.set_xlabel(xlabel)


def _save(figure: Any, path: str | Path, dpi: int) -> Path:
    target = Path(path)
    with replacing(target) as temporary:  # the format comes from the target's suffix, not the temp file's
        figure.savefig(temporary, dpi=dpi, format=target.suffix[1:].lower() or "png")
    return target


COMPARISON_COLOURS = (
    "#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#7f7f7f",
)  # fmt: skip
METHOD_STYLES = {"ours": "-", "sep": "--", "sep-all": ":"}
COMPARED_SETTINGS = (
    "teacher",
    "strategy",
    "ensemble",
    "plan_with",
    "augment",
    "population",
    "adapt",
    "rounds",
    "batch",
    "first_round",
    "first_batch",
    "pool",
    "train_l1",
)
"""Settings that name a line of a comparison when the files differ in them (in this order)."""


def setting_label(name: str, value: Any) -> str:
    """One setting as a legend's words."""
    if name == "population":
        return f"prior from {len(value)} teachers" if value else "from scratch"
    if name == "ensemble":
        return f"K = {value}"
    if name == "plan_with":
        return {
            "first": "plans with member 0",
            "mean": "plans with the mean",
            "expected": "plans with the mean cost",
        }.get(str(value), f"plans with {value}")
    if name == "teacher":
        from vadcli.teachers import parse_teacher

        return f"teacher {parse_teacher(str(value)).short_name}"
    if name == "robot":  # a registry name, from a results file: escaped like any stranger's text
        return f"robot {printable(value, 40)}"
    if name == "augment":
        return f"trained with {', '.join(value)}" if value else "no symmetries"
    if name == "rounds":
        return f"{value} rounds"
    if name == "train_l1":
        return f"L1 {float(value):g}"
    if name == "first_batch":
        return f"first batch {value}" if value else "first batch = batch"
    return f"{name.replace('_', ' ')} {value}"


DEFAULT_SETTINGS = {"teacher": "paper", "strategy": "eval", "ensemble": 1, "population": []}
FILE_DEFAULTS = {
    "first_round": "model",
    "first_batch": 0,
    "pool": 1,
    "train_l1": 2e-4,
    "plan_with": "first",
    "augment": [],
}
"""Settings that results files written before they existed do not hold, with the value they had."""


def shared_title(settings: Sequence[Mapping[str, Any]]) -> str:
    """What every compared file shares, as a title: the robot (unless VacuumBot, the paper's experiment)
    and the teacher; empty where they differ."""
    parts = []
    robots = {str(entry.get("robot", "vacuumbot")) for entry in settings}
    if len(robots) == 1 and (robot := robots.pop()) != "vacuumbot":
        parts.append(setting_label("robot", robot))
    teachers = {str(entry.get("teacher", "paper")) for entry in settings}
    if len(teachers) == 1:
        parts.append(setting_label("teacher", teachers.pop()))
    return ", ".join(parts)


def describe_settings(settings: Mapping[str, Any]) -> str:
    """The settings of a results file that differ from the paper's protocol, as a title (empty if none)."""
    parts = []
    for key, default in DEFAULT_SETTINGS.items():
        value = settings.get(key, default)
        if isinstance(value, (list, tuple)):
            value = list(value)
        if value != default:
            parts.append(setting_label(key, value))
    return ", ".join(parts)


def _flat(settings: Mapping[str, Any]) -> dict[str, Any]:
    """A results file's settings with the planner's ``plan_with`` beside the others."""
    plan = settings.get("plan")
    plan_with = plan.get("plan_with", "first") if isinstance(plan, Mapping) else "first"
    return {**settings, "plan_with": plan_with}


def line_labels(settings: Sequence[Mapping[str, Any]], names: Sequence[str]) -> list[str]:
    """A label per results file: the compared settings in which the files differ, else the file's name."""
    defaults = {**DEFAULT_SETTINGS, **FILE_DEFAULTS}
    settings = [_flat(entry) for entry in settings]
    differing = [
        key for key in COMPARED_SETTINGS if len({repr(s.get(key, defaults.get(key))) for s in settings}) > 1
    ]
    if not differing:
        return list(names)
    labels = []
    for entry, name in zip(settings, names, strict=True):
        parts = []
        for key in differing:
            value = entry.get(key, defaults.get(key))
            if isinstance(value, (list, tuple)):
                value = list(value)
            personal = bool(entry.get("population"))
            if key == "adapt" and not personal:
                continue  # how a prior adapts says nothing about a run without one
            if key in ("strategy", "ensemble", "plan_with", "augment") and value == defaults[key]:
                continue
            parts.append(setting_label(key, value))
        if not parts:  # the defaults themselves, where only they tell this line from the others
            parts = [setting_label(k, entry.get(k, defaults.get(k))) for k in differing if k != "adapt"]
        labels.append(", ".join(parts) or name)
    return labels


def draw_comparison(
    files: Sequence[tuple[str, ExperimentResults]],
    path: str | Path,
    *,
    title: str | None = None,
    dpi: int = 130,
) -> list[dict[str, Any]]:
    """The experiment figure with one line per (results file, method); returns each line's final row
    (``final_table``'s, with its ``label``). Bands are one standard error over seeds."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from vadcli.commands.experiment import aggregate, final_table

    if len(files) < 2:
        raise PreconditionError("a comparison needs at least two results files")
    labels = line_labels([dict(c.settings) for _, c in files], [Path(p).stem for p, _ in files])
    groups = []
    for (_, contents), label in zip(files, labels, strict=True):
        results = list(contents.results.values())
        if not results:
            raise PreconditionError(f"{label}: no finished runs to plot")
        methods = sorted({r.method for r in results}, key=lambda m: list(METHOD_LABELS).index(m))
        for method in methods:
            chosen = [r for r in results if r.method == method]
            name = label if len(methods) == 1 else f"{label} ({METHOD_LABELS.get(method, method)})"
            groups.append((name, method, aggregate(chosen), final_table(chosen)))
    counts = sorted({row["emotions"] for _, _, rows, _ in groups for row in rows})
    metrics = list(METRIC_LABELS)
    longest = max(len(name) for name, _, _, _ in groups)
    width = max(3.6 * len(counts) + 0.8, 0.075 * longest + 0.8)
    figure = Figure(figsize=(width, 2.7 * len(metrics) + 1.2), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(len(metrics), len(counts), squeeze=False, sharex=True)
    seeds_seen: set[int] = set()
    for r, metric in enumerate(metrics):
        for c, count in enumerate(counts):
            ax = axes[r][c]
            chance = None
            for index, (name, method, rows, _) in enumerate(groups):
                curve = sorted(
                    (
                        row
                        for row in rows
                        if row["emotions"] == count and row["metric"] == metric and row["mean"] is not None
                    ),
                    key=lambda row: row["queries"],
                )
                if not curve:
                    continue
                seeds_seen.update(row["seeds"] for row in curve)
                colour = COMPARISON_COLOURS[index % len(COMPARISON_COLOURS)]
                style = METHOD_STYLES.get(method, "-")
                _plot_curve(ax, curve, colour=colour, label=name, band_alpha=0.15, style=style)
                chance = curve[0]["chance"]
            _dress_panel(ax, metric, count, chance, r, c, len(metrics), "number of labels")
    handles, names = axes[0][0].get_legend_handles_labels()
    for row_axes in axes:
        for ax in row_axes:
            for handle, name in zip(*ax.get_legend_handles_labels(), strict=True):
                if name not in names:
                    handles.append(handle)
                    names.append(name)
    if handles:
        columns = 1 if len(counts) == 1 or longest > 45 else 2 if longest > 25 else 3
        figure.legend(
            handles, names, loc="outside lower center", ncols=min(columns, len(handles)), frameon=False
        )
    seeds = "/".join(str(s) for s in sorted(seeds_seen))
    shared = shared_title([dict(c.settings) for _, c in files])
    shared = f"{shared}\n" if shared else ""
    figure.suptitle(title or f"{shared}mean ± standard error over {seeds} seeds", fontsize=10)
    _save(figure, path, dpi)
    lines = []
    for name, _, _, final in groups:
        for row in final:
            lines.append({"label": name, **row})
    return lines
