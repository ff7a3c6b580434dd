"""Choosing the target emotions of a batch of queries (SPEC §5).

* ``uniform``: B targets uniform in E = [-1, 1]^3.
* ``kmeans``: the B k-means centres of the emotive distribution (lexicon entries with ||VAD|| > 0.7).
* ``active``: B targets S minimising sum_i min_{l in S ∪ L} ||e_i - l||^2 over the emotive distribution,
  previous labels L held fixed (Lloyd / hard-EM iterations from a k-means++ start that counts L as
  already chosen). With no previous labels, round 1 is ``uniform`` (as in the paper).
* ``eval``: the evaluation emotions sampled with replacement (the simulated experiments).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vadcli.errors import InvalidOptionError
from vadcli.types import VAD, FloatArray

STRATEGIES = ("uniform", "active", "kmeans", "eval")


@dataclass(frozen=True)
class QueryTarget:
    vad: VAD
    name: str = ""
    """The evaluation emotion's name (``eval``), else the nearest lexicon word (for display)."""


def coverage_cost(points: FloatArray, centres: FloatArray) -> float:
    """sum_i min_c ||p_i - c||^2 (the quantity ``active`` minimises)."""
    if centres.size == 0:
        return float("inf")
    d = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(-1)
    return float(d.min(1).sum())


def kmeans_plus_plus(
    points: FloatArray, count: int, fixed: FloatArray, rng: np.random.Generator
) -> FloatArray:
    """k-means++ seeding of ``count`` new centres given already-fixed centres."""
    chosen: list[FloatArray] = []
    if fixed.size:
        nearest = ((points[:, None, :] - fixed[None]) ** 2).sum(-1).min(1)
    else:
        first = points[rng.integers(len(points))]
        chosen.append(first)
        nearest = ((points - first) ** 2).sum(-1)
    while len(chosen) < count:
        total = nearest.sum()
        if total <= 0:
            index = int(rng.integers(len(points)))
        else:
            index = int(rng.choice(len(points), p=nearest / total))
        chosen.append(points[index])
        nearest = np.minimum(nearest, ((points - points[index]) ** 2).sum(-1))
    return np.array(chosen).reshape(count, 3)


def lloyd_with_fixed(
    points: FloatArray,
    centres: FloatArray,
    fixed: FloatArray,
    *,
    iterations: int = 100,
    tolerance: float = 1e-8,
) -> FloatArray:
    """Move ``centres`` to the means of the points nearest to them among centres ∪ fixed.

    A centre that wins no point stays where it is (the release sent such centres to the origin).
    """
    centres = centres.copy()
    count = len(centres)
    for _ in range(iterations):
        everything = np.concatenate([centres, fixed]) if fixed.size else centres
        owner = ((points[:, None, :] - everything[None]) ** 2).sum(-1).argmin(1)
        moved = centres.copy()
        for c in range(count):
            mine = points[owner == c]
            if len(mine):
                moved[c] = mine.mean(0)
        shift = float(((moved - centres) ** 2).sum(1).mean())
        centres = moved
        if shift < tolerance:
            break
    return centres


def select_targets(
    strategy: str,
    count: int,
    rng: np.random.Generator,
    *,
    emotive: FloatArray | None = None,
    previous_labels: FloatArray | None = None,
    evaluation: dict[str, VAD] | None = None,
    restarts: int = 4,
) -> list[QueryTarget]:
    if count <= 0:
        raise InvalidOptionError(f"--batch must be positive, got {count}")
    if strategy not in STRATEGIES:
        raise InvalidOptionError(f"unknown strategy {strategy!r}; choose one of {', '.join(STRATEGIES)}")
    previous = np.zeros((0, 3)) if previous_labels is None else np.asarray(previous_labels).reshape(-1, 3)
    if strategy == "eval":
        if not evaluation:
            raise InvalidOptionError("strategy 'eval' needs evaluation emotions")
        names = list(evaluation)
        picks = rng.integers(0, len(names), size=count)
        return [QueryTarget(vad=evaluation[names[i]], name=names[i]) for i in picks]
    if strategy == "uniform" or (strategy == "active" and len(previous) == 0):
        values = rng.uniform(-1.0, 1.0, size=(count, 3))
        return [QueryTarget(vad=VAD.from_array(v)) for v in values]
    if emotive is None or len(emotive) < count:
        raise InvalidOptionError(
            f"strategy {strategy!r} needs an emotive distribution of at least {count} points"
        )
    fixed = previous if strategy == "active" else np.zeros((0, 3))
    best: FloatArray | None = None
    best_cost = float("inf")
    for _ in range(restarts):
        start = kmeans_plus_plus(emotive, count, fixed, rng)
        centres = lloyd_with_fixed(emotive, start, fixed)
        cost = coverage_cost(emotive, np.concatenate([centres, fixed]) if fixed.size else centres)
        if cost < best_cost:
            best, best_cost = centres, cost
    assert best is not None
    return [QueryTarget(vad=VAD.from_array(np.clip(c, -1.0, 1.0))) for c in best]
