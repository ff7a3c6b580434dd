"""What the researcher sees: progress, labels and metrics per participant, agreement between people
(Krippendorff's alpha on the attention-check motions everyone labels) and each person's consistency
on the motions they label twice.

Krippendorff's alpha (interval metric), for units u each holding the values m_u >= 2 coders gave it
(units with fewer values are not pairable and are left out), n = sum of m_u:
``D_o = (1/n) sum_u 1/(m_u - 1) sum_{i != j in u} (v_i - v_j)^2``,
``D_e = 1/(n (n - 1)) sum_{i != j over all pairable values} (v_i - v_j)^2``, ``alpha = 1 - D_o / D_e``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from vadcli.study.engine import Study

DIMENSIONS = ("valence", "arousal", "dominance")


def krippendorff_alpha_interval(units: Sequence[Sequence[float]]) -> float | None:
    """Alpha for interval data; ``units``: the values given to each unit (missing ones left out).
    None when fewer than two pairable values exist or all values are equal (alpha is undefined)."""
    pairable = [np.asarray(u, dtype=np.float64) for u in units if len(u) >= 2]
    if not pairable:
        return None
    values = np.concatenate(pairable)
    n = values.size
    if n < 2:
        return None
    observed = 0.0
    for unit in pairable:
        differences = (unit[:, None] - unit[None, :]) ** 2
        observed += float(differences.sum()) / (unit.size - 1)
    observed /= n
    # sum over ordered pairs i != j of (v_i - v_j)^2 = 2 (n sum v^2 - (sum v)^2)
    expected = 2.0 * (n * float((values**2).sum()) - float(values.sum()) ** 2) / (n * (n - 1))
    if expected == 0.0:
        return None
    return 1.0 - observed / expected


def agreement(labels_by_person: Mapping[str, Mapping[str, Sequence[float]]]) -> dict[str, Any]:
    """Alpha per VAD dimension over the units everyone may label: ``{person: {unit: vad}}``."""
    units: dict[str, list[Sequence[float]]] = {}
    for person_labels in labels_by_person.values():
        for unit, vad in person_labels.items():
            units.setdefault(unit, []).append(vad)
    result: dict[str, Any] = {"units": len(units), "people": len(labels_by_person)}
    for index, name in enumerate(DIMENSIONS):
        result[name] = krippendorff_alpha_interval([[v[index] for v in values] for values in units.values()])
    return result


def consistency(pairs: Sequence[tuple[Sequence[float], Sequence[float]]]) -> dict[str, Any]:
    """How far a person's two labels of the same motion lie apart: mean |difference| per dimension and
    the mean Euclidean distance (0 = perfectly consistent; the VAD box's diagonal is 3.46)."""
    if not pairs:
        return {"repeats": 0, "distance": None, **{name: None for name in DIMENSIONS}}
    first = np.array([p[0] for p in pairs], dtype=np.float64)
    second = np.array([p[1] for p in pairs], dtype=np.float64)
    difference = np.abs(first - second)
    out: dict[str, Any] = {
        "repeats": len(pairs),
        "distance": float(np.linalg.norm(first - second, axis=1).mean()),
    }
    out.update({name: float(difference[:, i].mean()) for i, name in enumerate(DIMENSIONS)})
    return out


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def overview(study: Study) -> dict[str, Any]:
    """Everything the dashboard shows (JSON-able), read from the study's state."""
    checks = {t.uid for t in study.attention_items()}
    rows = []
    first_labels: dict[str, dict[str, Sequence[float]]] = {}
    for participant in study.registry.all():
        state = study.state(participant.id)
        with state.lock:
            stage = study._stage(state)
            labels = list(state.labels)
            answered = 0 if state.answers is None else len(state.answers.answers)
            questions = len(state.questions)
            result = state.metrics
        seen: dict[str, list[Sequence[float]]] = {}
        for label in labels:
            seen.setdefault(label.trajectory, []).append([float(v) for v in label.vad.as_array()])
        first_labels[participant.id] = {uid: values[0] for uid, values in seen.items() if uid in checks}
        repeats = [
            (values[0], values[1]) for uid, values in seen.items() if uid in checks and len(values) >= 2
        ]
        overall = (result or {}).get("overall", {})
        rows.append(
            {
                "id": participant.id,
                "stage": stage["stage"],
                "round": stage.get("round"),
                "labels": len(labels),
                "answers": answered,
                "questions": questions,
                "quality": _finite(overall.get("quality")),
                "top1": _finite(overall.get("top1")),
                "top2": _finite(overall.get("top2")),
                "consistency": consistency(repeats),
                "prolific": participant.prolific.get("PROLIFIC_PID", ""),
                "created": participant.created,
                "error": state.error,
            }
        )
    done = [r for r in rows if r["stage"] == "done"]
    return {
        "participants": rows,
        "counts": {
            "participants": len(rows),
            "done": len(done),
            "labels": sum(r["labels"] for r in rows),
            "answers": sum(r["answers"] for r in rows),
        },
        "agreement": agreement({p: v for p, v in first_labels.items() if v}),
        "background": {
            "pending": study.worker.pending(),
            "warm": study.worker.warm(),
            "pool_restarts": study.worker.restarts,
            "finished": len(study.worker.finished),
            "failed": sum(1 for job in study.worker.finished if job["error"]),
            "round_ready_median_s": float(np.median(study.round_ready_s)) if study.round_ready_s else None,
            "round_ready_max_s": max(study.round_ready_s) if study.round_ready_s else None,
            "jobs": job_times(study.worker.finished),
        },
    }


def job_times(finished: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Where the background time goes, per kind of job (``first round``: planned when someone joins;
    ``next round``: train + plan after a round's last answer; ``evaluation``): how many ended, and the
    median and max seconds queued (waiting for a free process), training, planning and in all (from
    being queued to the end)."""
    kinds: dict[str, list[Mapping[str, Any]]] = {}
    for job in finished:
        name = str(job.get("key", "")).split(":", 1)[-1]
        kind = (
            "drawing motions"
            if name.startswith("draw-")
            else "first round"
            if name == "round-1"
            else "evaluation"
            if name == "evaluation"
            else "next round"
        )
        kinds.setdefault(kind, []).append(job)
    out: dict[str, Any] = {}
    for kind, jobs in sorted(kinds.items()):
        row: dict[str, Any] = {"count": len(jobs)}
        for field in ("queued_s", "train_s", "plan_s", "seconds"):
            values = [float(j[field]) for j in jobs if isinstance(j.get(field), int | float)]
            row[field] = {"median": float(np.median(values)), "max": max(values)} if values else None
        out[kind] = row
    return out
