"""``vad inspect``: what a trained model has learned, and where it is unsure, in one figure.

``view(model, files)`` is the pure part: every label of the files against the model's prediction for
its trajectory, split into the labels the model was trained on and held-out ones. The model's training
record stores a hash of the uids of the trajectories it was trained on (``trained_on_sha256``); the
label files whose union gives that hash are the training set, and labels of other trajectories are
held out. When no combination of the files gives the hash (or the model records none), the split is
unknown and every label is shown as one set. Leave-one-out error would need one training per label
(too slow for a glance), so held-out error is only shown for files the model did not see.

``draw(view, path)`` draws the figure (matplotlib's object API on the Agg canvas, no pyplot):
row 1, label against prediction per dimension with the identity line, r and RMSE; row 2, where the
labels lie (V-A, V-D, A-D projections) with the lexicon's emotive points faint behind and the six
evaluation emotions marked; row 3, the signed error per dimension, the size of the error over the V-A
plane (where the model is unsure), and the training record (the model stores no loss curve: per
network its labels, iterations and final losses, and the options).
"""

from __future__ import annotations

import hashlib
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from vadcli.atomic import replacing
from vadcli.errors import InvalidOptionError, PreconditionError
from vadcli.session.io import LoadedSession
from vadcli.session.model import ModelRecord

DIMENSIONS = ("valence", "arousal", "dominance")
FIGURE_SUFFIXES = (".png", ".pdf", ".svg")
SUBSET_SEARCH_LIMIT = 12
"""Up to this many label files every subset is tried against the training hash; beyond, only prefixes."""
TRAINED_COLOUR = "#1f77b4"
HELD_OUT_COLOUR = "#ff7f0e"
UNKNOWN_COLOUR = "#555555"


@dataclass(frozen=True)
class LabelSet:
    """Labels (N, 3) and the model's predictions (N, 3) for their trajectories; uids (N,)."""

    name: str
    labels: np.ndarray
    predictions: np.ndarray
    uids: tuple[str, ...] = ()

    @property
    def size(self) -> int:
        return int(self.labels.shape[0])

    def rmse(self) -> list[float | None]:
        if not self.size:
            return [None, None, None]
        return [float(v) for v in np.sqrt(((self.predictions - self.labels) ** 2).mean(0))]

    def correlation(self) -> list[float | None]:
        out: list[float | None] = []
        for d in range(3):
            x, y = self.labels[:, d], self.predictions[:, d]
            if self.size < 2 or x.std() == 0 or y.std() == 0:
                out.append(None)
            else:
                out.append(float(np.corrcoef(x, y)[0, 1]))
        return out

    def metrics(self) -> dict[str, Any]:
        rmse, r = self.rmse(), self.correlation()
        return {
            "labels": self.size,
            **{f"{name}_rmse": rmse[d] for d, name in enumerate(DIMENSIONS)},
            **{f"{name}_r": r[d] for d, name in enumerate(DIMENSIONS)},
        }


@dataclass(frozen=True)
class ModelView:
    model: ModelRecord
    model_path: str
    sets: tuple[LabelSet, ...]
    """"trained" and "held-out" when the split is known, else one "labels" set."""
    split_known: bool
    trained_files: tuple[str, ...] = ()
    files: tuple[str, ...] = ()
    notes: tuple[str, ...] = field(default=())

    def as_dict(self) -> dict[str, Any]:
        return {
            "model": {"path": self.model_path, "method": self.model.method, "sha256": self.model.sha256},
            "split_known": self.split_known,
            "files": list(self.files),
            "trained_files": list(self.trained_files),
            "sets": {s.name: s.metrics() for s in self.sets},
            "notes": list(self.notes),
        }


def uids_hash(uids: set[str]) -> str:
    """The training record's ``trained_on_sha256`` of a set of trajectory uids (``vad train``)."""
    return hashlib.sha256(",".join(sorted(uids)).encode()).hexdigest()


def _labelled_uids(loaded: LoadedSession) -> set[str]:
    return {item.uid for item, _ in loaded.session.labelled()}


def training_files(model: ModelRecord, files: Sequence[LoadedSession]) -> tuple[int, ...] | None:
    """Indices of the files whose labelled trajectories are exactly the model's training set, or None."""
    target = model.training.get("trained_on_sha256")
    if not isinstance(target, str) or not files:
        return None
    uid_sets = [_labelled_uids(f) for f in files]
    count = len(files)
    if count <= SUBSET_SEARCH_LIMIT:
        candidates: Any = (
            combo for size in range(count, 0, -1) for combo in itertools.combinations(range(count), size)
        )
    else:
        candidates = [tuple(range(size)) for size in range(count, 0, -1)]
    for combo in candidates:
        union: set[str] = set().union(*(uid_sets[i] for i in combo))
        if uids_hash(union) == target:
            return tuple(combo)
    return None


def view(model: ModelRecord, model_path: str, files: Sequence[LoadedSession]) -> ModelView:
    """Labels against predictions, split into trained and held-out where the files tell (see module)."""
    from vadcli.commands.predict import check_compatible
    from vadcli.model.records import predict

    if model.method != "ours":
        raise PreconditionError(
            f"{model_path}: a {model.method} model predicts one cost per emotion, not VAD; "
            "`vad inspect` draws VAD (see the costs with `vad predict`)"
        )
    if not files:
        raise InvalidOptionError("give at least one label file")
    seen: set[tuple[str, str, str, tuple[float, ...]]] = set()
    uids: list[str] = []
    labels: list[np.ndarray] = []
    features: list[np.ndarray] = []
    for loaded in files:
        check_compatible(model, loaded.session)
        for item, label in loaded.session.labelled():
            signature = (label.trajectory, label.labeller, label.time, tuple(label.vad.as_array()))
            if signature in seen:
                continue
            seen.add(signature)
            uids.append(item.uid)
            labels.append(label.vad.as_array())
            features.append(item.features)
    if not labels:
        raise PreconditionError("the label files hold no labels; run `vad label` first")
    label_array = np.array(labels, dtype=np.float64)
    predicted = np.asarray(predict(model, features), dtype=np.float64)
    chosen = training_files(model, files)
    names = tuple(f.path for f in files)
    if chosen is None:
        note = (
            "the model records no training set"
            if "trained_on_sha256" not in model.training
            else "no combination of these files is the model's training set: trained and held-out unknown"
        )
        one = LabelSet("labels", label_array, predicted, tuple(uids))
        return ModelView(model, model_path, (one,), False, (), names, (note,))
    trained_uids: set[str] = set().union(*(_labelled_uids(files[i]) for i in chosen))
    inside = np.array([u in trained_uids for u in uids])
    sets = (
        LabelSet("trained", label_array[inside], predicted[inside], tuple(np.array(uids)[inside])),
        LabelSet("held-out", label_array[~inside], predicted[~inside], tuple(np.array(uids)[~inside])),
    )
    return ModelView(model, model_path, sets, True, tuple(names[i] for i in chosen), names)


# ------------------------------------------------------------------------------------- the figure
def _colour(name: str) -> str:
    return {"trained": TRAINED_COLOUR, "held-out": HELD_OUT_COLOUR}.get(name, UNKNOWN_COLOUR)


def _number(value: float | None, digits: int = 2) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def training_lines(model: ModelRecord) -> list[str]:
    """The training record as short lines of text (what the figure's last panel shows)."""
    training = dict(model.training)
    lines = [f"method {model.method}, {training.get('labels', '?')} labels"]
    if training.get("trajectories") is not None:
        lines[0] += f" on {training['trajectories']} trajectories"
    if training.get("note"):
        lines.append(f"note: {training['note']}")
    networks = training.get("networks")
    if isinstance(networks, dict):
        for name, record in list(networks.items())[:8]:
            if not isinstance(record, dict):
                continue
            parts = [f"{record.get('labels', '?')} labels", f"{record.get('iterations', '?')} iterations"]
            if isinstance(record.get("final_loss"), (int, float)):
                parts.append(f"loss {record['final_loss']:.4f}")
            if isinstance(record.get("data_loss"), (int, float)):
                parts.append(f"MSE {record['data_loss']:.4f}")
            if isinstance(record.get("seconds"), (int, float)):
                parts.append(f"{record['seconds']:.1f} s")
            lines.append(f"network {name}: " + ", ".join(parts[:2]))
            if parts[2:]:
                lines.append("  " + ", ".join(parts[2:]))
    options = training.get("options")
    if isinstance(options, dict):
        keys = ("iterations", "learning_rate", "l1", "seed", "tolerance")
        shown = [f"{k} {options[k]}" for k in keys if k in options]
        lines.append("options:")
        lines.extend(f"  {', '.join(shown[start : start + 2])}" for start in range(0, len(shown), 2))
    lines.append(f"sha256 {model.sha256[:16]}…")
    lines.append("(no loss curve recorded: final values only)")
    return lines


def draw(model_view: ModelView, path: str | Path, *, dpi: int = 110, lexicon: str | None = None) -> Path:
    """Draw the figure into ``path`` (PNG, PDF or SVG by suffix), atomically."""
    target = Path(path)
    if target.suffix.lower() not in FIGURE_SUFFIXES:
        raise InvalidOptionError(f"{target}: the figure must end in {', '.join(FIGURE_SUFFIXES)}")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from lexicon import EVALUATION_EMOTIONS, emotive_points, load_lexicon

    emotive = emotive_points(load_lexicon(lexicon))
    figure = Figure(figsize=(13.5, 12.5), layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.subplots(3, 3)
    sets = [s for s in model_view.sets if s.size]
    model = model_view.model
    title = f"{model.method} model {model.sha256[:12]} ({model.robot}) — {Path(model_view.model_path).name}"
    counts = ", ".join(f"{s.size} {s.name}" for s in model_view.sets)
    subtitle = f"{counts} labels from {len(model_view.files)} file(s)"
    if model_view.notes:
        subtitle += "; " + "; ".join(model_view.notes)
    figure.suptitle(f"{title}\n{subtitle}", fontsize=12, parse_math=False)  # paths are not mathtext

    # Row 1: label against prediction.
    for d, name in enumerate(DIMENSIONS):
        ax = axes[0][d]
        ax.plot([-1, 1], [-1, 1], color="#999999", linewidth=1, linestyle="--", zorder=1)
        stats = []
        for s in sets:
            ax.scatter(s.labels[:, d], s.predictions[:, d], s=18, alpha=0.75, color=_colour(s.name),
                       label=f"{s.name} ({s.size})", zorder=2, edgecolors="none")  # fmt: skip
            stats.append(f"{s.name}: r {_number(s.correlation()[d])}, RMSE {_number(s.rmse()[d])}")
        ax.set_xlim(-1.05, 1.05)
        ax.set_ylim(-1.05, 1.05)
        ax.set_aspect("equal")
        ax.set_xlabel(f"label {name}")
        ax.set_ylabel(f"predicted {name}")
        ax.set_title(name.capitalize() + "\n" + "\n".join(stats), fontsize=10)
        ax.grid(alpha=0.3)
        if d == 0:
            ax.legend(loc="upper left", fontsize=8)

    # Row 2: coverage of the label space.
    pairs = ((0, 1), (0, 2), (1, 2))
    for column, (i, j) in enumerate(pairs):
        ax = axes[1][column]
        ax.scatter(emotive[:, i], emotive[:, j], s=2, color="#bbbbbb", alpha=0.15, edgecolors="none",
                   label="lexicon emotive words", zorder=1)  # fmt: skip
        for s in sets:
            ax.scatter(s.labels[:, i], s.labels[:, j], s=16, alpha=0.8, color=_colour(s.name),
                       label=f"{s.name} labels", zorder=2, edgecolors="none")  # fmt: skip
        for emotion, vad in EVALUATION_EMOTIONS.items():
            point = vad.as_array()
            ax.scatter([point[i]], [point[j]], marker="*", s=110, color="black", zorder=3)
            ax.annotate(emotion, (point[i], point[j]), textcoords="offset points", xytext=(4, 4),
                        fontsize=8, zorder=4)  # fmt: skip
        ax.set_xlim(-1.1, 1.1)
        ax.set_ylim(-1.1, 1.1)
        ax.set_aspect("equal")
        ax.set_xlabel(DIMENSIONS[i])
        ax.set_ylabel(DIMENSIONS[j])
        plane = f"{DIMENSIONS[i][0].upper()}-{DIMENSIONS[j][0].upper()}"
        ax.set_title(f"Coverage: {plane} (★ evaluation emotions)", fontsize=10)
        ax.grid(alpha=0.3)
        if column == 0:
            ax.legend(loc="best", fontsize=8, markerscale=1.5, framealpha=0.9)

    # Row 3: error per dimension, error over the V-A plane, the training record.
    ax = axes[2][0]
    width = 0.8 / max(len(sets), 1)
    for k, s in enumerate(sets):
        errors = s.predictions - s.labels
        positions = [d + (k - (len(sets) - 1) / 2) * width for d in range(3)]
        parts = ax.boxplot([errors[:, d] for d in range(3)], positions=positions, widths=width * 0.9,
                           patch_artist=True, showfliers=True)  # fmt: skip
        for box in parts["boxes"]:
            box.set_facecolor(_colour(s.name))
            box.set_alpha(0.55)
        ax.plot([], [], color=_colour(s.name), linewidth=6, alpha=0.55, label=s.name)
    ax.axhline(0, color="#999999", linewidth=1, linestyle="--")
    ax.set_xticks(range(3), [d.capitalize() for d in DIMENSIONS])
    ax.set_ylabel("prediction − label")
    ax.set_title("Error per dimension", fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)

    ax = axes[2][1]
    everything = np.concatenate([s.labels for s in sets]) if sets else np.zeros((0, 3))
    error = (
        np.concatenate([np.linalg.norm(s.predictions - s.labels, axis=1) for s in sets])
        if sets
        else np.zeros(0)
    )
    ax.scatter(emotive[:, 0], emotive[:, 1], s=2, color="#dddddd", alpha=0.15, edgecolors="none", zorder=1)
    points = ax.scatter(everything[:, 0], everything[:, 1], c=error, cmap="viridis", s=28, zorder=2,
                        vmin=0.0, vmax=max(float(error.max()) if error.size else 1.0, 1e-6))  # fmt: skip
    for s in sets:
        if s.name == "held-out":
            ax.scatter(s.labels[:, 0], s.labels[:, 1], s=60, facecolors="none",
                       edgecolors=HELD_OUT_COLOUR, linewidths=1.2, zorder=3, label="held-out")  # fmt: skip
    figure.colorbar(points, ax=ax, label="|prediction − label| (VAD distance)", shrink=0.7)
    ax.set_xlim(-1.1, 1.1)
    ax.set_ylim(-1.1, 1.1)
    ax.set_aspect("equal")
    ax.set_xlabel("valence (label)")
    ax.set_ylabel("arousal (label)")
    ax.set_title("Where the model is unsure: error over V-A", fontsize=10)
    ax.grid(alpha=0.3)
    if any(s.name == "held-out" and s.size for s in sets):
        ax.legend(fontsize=8, loc="lower left")

    ax = axes[2][2]
    ax.axis("off")
    ax.set_title("Training record", fontsize=10)
    ax.text(0.0, 1.0, "\n".join(training_lines(model)), transform=ax.transAxes, va="top", ha="left",
            family="monospace", fontsize=9, parse_math=False)  # fmt: skip

    with replacing(target) as temp:
        figure.savefig(temp, dpi=dpi, format=target.suffix.lower().lstrip("."))
    return target
