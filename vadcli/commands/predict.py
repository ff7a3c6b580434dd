"""``vad predict``: what a trained model makes of every trajectory of a session (a pure function).

For an ``ours`` model, each trajectory's predicted VAD (``vadcli.model.records.predict``), the
evaluation emotions nearest to it and the nearest lexicon words. An ensemble (``vad train --ensemble
K``) adds the members' mean and spread (``vadcli.model.records.predict_with_spread``): ``vad`` stays
the prediction of member 0, the network that plans. A SEP / SEP-ALL model has no VAD
output: one cost network per evaluation emotion, whose cost is low where the trajectory shows that
emotion; for those each trajectory gets every emotion's cost and the emotion of lowest cost.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from vadcli.errors import InvalidInputError, InvalidOptionError, PreconditionError
from vadcli.session.model import ModelRecord, Session

if TYPE_CHECKING:
    from lexicon import Lexicon


@dataclass(frozen=True)
class PredictOptions:
    emotions: int = 3
    """How many nearest evaluation emotions to list (1 to 6)."""
    words: int = 3
    """How many nearest lexicon words to list (0: none, the lexicon is not loaded)."""
    lexicon: str | None = None
    """The lexicon of the nearest words (default: the bundled Warriner norms)."""

    def __post_init__(self) -> None:
        if not 1 <= self.emotions <= 6:
            raise InvalidOptionError(f"--emotions must be between 1 and 6, got {self.emotions}")
        if not 0 <= self.words <= 50:
            raise InvalidOptionError(f"--words must be between 0 and 50, got {self.words}")


def check_compatible(model: ModelRecord, session: Session) -> list[np.ndarray]:
    """The session's trajectory features, checked against the model (robot, feature width)."""
    if model.robot != session.robot:
        raise InvalidInputError(
            f"the model is for robot {model.robot!r}, the trajectories for {session.robot!r}"
        )
    if not session.trajectories:
        raise PreconditionError("the file holds no trajectories to score")
    width = int(model.architecture["feature_dim"])
    features = [item.features for item in session.trajectories]
    for index, feature in enumerate(features):
        if feature.shape[1] != width:
            raise InvalidInputError(
                f"trajectory {index}: {feature.shape[1]} features per waypoint, the model takes {width}"
            )
    return features


def emotion_costs(model: ModelRecord, features: list[np.ndarray]) -> dict[str, np.ndarray]:
    """SEP / SEP-ALL: emotion -> (B,) style cost mean(o^2) of that emotion's network (numpy, no torch)."""
    from vadcli.model.network import Architecture, check_weights, pad_arrays, style_cost

    architecture = Architecture.from_dict(dict(model.architecture))
    batch, mask = pad_arrays(features)
    costs = {}
    for name in sorted(model.networks):
        weights = dict(model.networks[name])
        check_weights(architecture, weights, name)
        costs[name] = style_cost(architecture, weights, batch, mask, None)
    return costs


def nearest_words(points: np.ndarray, lexicon: Lexicon, count: int) -> list[list[dict[str, Any]]]:
    """For each (3,) point, the ``count`` lexicon words nearest to it (Euclidean in VAD space)."""
    vad = np.asarray(lexicon.vad, dtype=np.float64)
    out = []
    for point in points:
        distances = np.linalg.norm(vad - point, axis=1)
        order = np.argsort(distances, kind="stable")[:count]
        out.append([{"word": lexicon.words[i], "distance": float(distances[i])} for i in order])
    return out


def run(model: ModelRecord, session: Session, options: PredictOptions) -> dict[str, Any]:
    """One row per trajectory of ``session``, in its order (JSON-able)."""
    from lexicon import EVALUATION_EMOTIONS
    from vadcli.model.records import ensemble_size, predict, predict_with_spread

    features = check_compatible(model, session)
    base = [
        {"index": index, "uid": item.uid, "origin": item.origin, "target_name": item.target_name}
        for index, item in enumerate(session.trajectories)
    ]
    if model.method != "ours":
        costs = emotion_costs(model, features)
        names = list(costs)
        table = np.stack([costs[name] for name in names], axis=1)
        for row, values in zip(base, table, strict=True):
            row["costs"] = {name: float(v) for name, v in zip(names, values, strict=True)}
            row["lowest_cost_emotion"] = names[int(np.argmin(values))]
        return {"model": _model_fields(model), "kind": "cost", "trajectories": base}
    predicted = np.asarray(predict(model, features), dtype=np.float64)
    targets = {name: vad.as_array() for name, vad in EVALUATION_EMOTIONS.items()}
    words: list[list[dict[str, Any]]] = [[] for _ in base]
    if options.words:
        from lexicon import load_lexicon

        words = nearest_words(predicted, load_lexicon(options.lexicon), options.words)
    for row, point, near in zip(base, predicted, words, strict=True):
        distances = {name: float(np.linalg.norm(point - target)) for name, target in targets.items()}
        ranked = sorted(distances, key=lambda name: distances[name])[: options.emotions]
        row["vad"] = [float(v) for v in point]
        row["nearest_emotions"] = [{"emotion": name, "distance": distances[name]} for name in ranked]
        row["nearest_words"] = near
    members = ensemble_size(model)
    if members > 1:
        mean, spread = predict_with_spread(model, features)
        for row, centre, std in zip(base, mean, spread, strict=True):
            row["ensemble_mean"] = [float(v) for v in centre]
            row["spread"] = [float(v) for v in std]
    return {"model": _model_fields(model), "kind": "vad", "trajectories": base}


def _model_fields(model: ModelRecord) -> dict[str, Any]:
    from vadcli.model.records import ensemble_size

    return {
        "method": model.method,
        "robot": model.robot,
        "sha256": model.sha256,
        "labels": model.training.get("labels"),
        "ensemble": ensemble_size(model) if model.method == "ours" else None,
    }


def render(result: dict[str, Any], title: str) -> Any:
    """A rich table of ``run``'s result; every string from a file is printable plain text."""
    from rich.table import Table
    from rich.text import Text

    from vadcli.console import printable

    rows = result["trajectories"]
    table = Table(title=Text(printable(title)), title_justify="left")
    table.add_column("#", justify="right")
    table.add_column("uid", no_wrap=True)
    table.add_column("target")
    if result["kind"] == "vad":
        for column in ("V", "A", "D"):
            table.add_column(column, justify="right")
        spread = bool(rows) and "spread" in rows[0]
        if spread:
            table.add_column("spread V A D", justify="right")
        table.add_column("nearest emotions")
        table.add_column("nearest words")
        for row in rows:
            emotions = ", ".join(f"{e['emotion']} ({e['distance']:.2f})" for e in row["nearest_emotions"])
            words = ", ".join(w["word"] for w in row["nearest_words"]) or "-"
            table.add_row(
                str(row["index"]),
                Text(printable(row["uid"])),
                Text(printable(row["target_name"] or "-")),
                *(f"{v:+.2f}" for v in row["vad"]),
                *([" ".join(f"{v:.2f}" for v in row["spread"])] if spread else []),
                Text(emotions),
                Text(printable(words)),
            )
        return table
    names = list(rows[0]["costs"]) if rows else []
    for name in names:
        table.add_column(Text(printable(name)), justify="right")
    table.add_column("lowest cost")
    for row in rows:
        table.add_row(
            str(row["index"]),
            Text(printable(row["uid"])),
            Text(printable(row["target_name"] or "-")),
            *(f"{row['costs'][name]:.3f}" for name in names),
            Text(printable(row["lowest_cost_emotion"])),
        )
    return table
