"""Choosing the target emotions of a batch of queries (SPEC §5).

* ``uniform``: B targets uniform in E = [-1, 1]^3.
* ``kmeans``: the B k-means centres of the emotive distribution (lexicon entries with ||VAD|| > 0.7).
* ``active``: B targets S minimising sum_i min_{l in S ∪ L} ||e_i - l||^2 over the emotive distribution,
  previous labels L held fixed (Lloyd / hard-EM iterations from a k-means++ start that counts L as
  already chosen). With no previous labels, round 1 is ``uniform`` (as in the paper).
* ``eval``: the evaluation emotions sampled with replacement (the simulated experiments).
* ``disagreement`` and ``info-gain``: ``active``'s coverage objective with each emotive point weighted
  by how unsure the model's ensemble is about motions that show it,
  sum_i w_i min_{l in S ∪ L} ||e_i - l||^2. The uncertainty is read in target space, without planning:
  the ensemble's mean and variance on every trajectory of the label files give, by kernel regression
  over the mean (``uncertainty_at``), a variance per dimension at any point of E, tending to
  ``prior_variance`` far from every trajectory seen. ``disagreement`` weights by the total variance
  sum_d var_d(e); ``info-gain`` by the information one label there carries about the model under
  Gaussian label noise of standard deviation sigma, 1/2 sum_d log(1 + var_d(e) / sigma^2).
  Without an ensemble (no model, or K = 1) both are ``active``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vadcli.errors import InvalidOptionError
from vadcli.types import VAD, FloatArray

STRATEGIES = ("uniform", "active", "kmeans", "eval", "disagreement", "info-gain")
UNCERTAINTY_STRATEGIES = ("disagreement", "info-gain")
"""Strategies that need the current model's ensemble (K > 1)."""
PRIOR_VARIANCE = 1.0 / 3.0
"""Per dimension, the variance of a label uniform in [-1, 1]: what nothing seen says about a point."""
BANDWIDTH = 0.25
"""The kernel's length scale in VAD space (E is 2 wide per dimension)."""
LABEL_NOISE = 0.1
"""info-gain's sigma: the standard deviation of a label's noise on each dimension."""


@dataclass(frozen=True)
class Uncertainty:
    """The model's ensemble on the trajectories seen so far: mean (J, 3) and variance (J, 3)."""

    means: FloatArray
    variances: FloatArray
    label_noise: float = LABEL_NOISE


@dataclass(frozen=True)
class QueryTarget:
    vad: VAD
    name: str = ""
    """The evaluation emotion's name (``eval``), else the nearest lexicon word (for display)."""


def uncertainty_at(
    points: FloatArray,
    uncertainty: Uncertainty,
    *,
    bandwidth: float = BANDWIDTH,
    prior_variance: float = PRIOR_VARIANCE,
) -> FloatArray:
    """(P, 3) variance per dimension at each point: a kernel-weighted mean of the variances of the
    trajectories whose ensemble mean lies near it, with the prior as one more trajectory of weight 1,
    var(e) = (sum_j k(e, m_j) v_j + prior) / (sum_j k(e, m_j) + 1), k = exp(-||e - m||^2 / 2h^2)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    means = np.asarray(uncertainty.means, dtype=np.float64).reshape(-1, 3)
    variances = np.asarray(uncertainty.variances, dtype=np.float64).reshape(-1, 3)
    out = np.empty_like(points)
    for start in range(0, len(points), 4096):  # (chunk, J) kernel matrices stay small
        chunk = points[start : start + 4096]
        squared = ((chunk[:, None, :] - means[None, :, :]) ** 2).sum(-1)
        kernel = np.exp(-squared / (2.0 * bandwidth**2))
        out[start : start + 4096] = (kernel @ variances + prior_variance) / (kernel.sum(1) + 1.0)[:, None]
    return out


def point_weights(strategy: str, points: FloatArray, uncertainty: Uncertainty) -> FloatArray:
    """(P,) weights of the emotive points for ``disagreement`` / ``info-gain``, mean 1."""
    variance = uncertainty_at(points, uncertainty)
    if strategy == "disagreement":
        weights = variance.sum(1)
    elif strategy == "info-gain":
        weights = 0.5 * np.log1p(variance / uncertainty.label_noise**2).sum(1)
    else:
        raise InvalidOptionError(f"strategy {strategy!r} does not weight by uncertainty")
    mean = float(weights.mean())
    return weights / mean if mean > 0 else np.ones(len(points))


def coverage_cost(points: FloatArray, centres: FloatArray, weights: FloatArray | None = None) -> float:
    """sum_i w_i min_c ||p_i - c||^2 (the quantity ``active`` minimises, w = 1)."""
    if centres.size == 0:
        return float("inf")
    d = ((points[:, None, :] - centres[None, :, :]) ** 2).sum(-1).min(1)
    return float(d.sum() if weights is None else (weights * d).sum())


def kmeans_plus_plus(
    points: FloatArray,
    count: int,
    fixed: FloatArray,
    rng: np.random.Generator,
    weights: FloatArray | None = None,
) -> FloatArray:
    """k-means++ seeding of ``count`` new centres given already-fixed centres (points drawn with
    probability proportional to weight x squared distance to the nearest centre)."""
    chosen: list[FloatArray] = []
    scale = np.ones(len(points)) if weights is None else weights
    if fixed.size:
        nearest = ((points[:, None, :] - fixed[None]) ** 2).sum(-1).min(1)
    else:
        if weights is None:
            first = points[rng.integers(len(points))]
        else:
            first = points[rng.choice(len(points), p=scale / scale.sum())]
        chosen.append(first)
        nearest = ((points - first) ** 2).sum(-1)
    while len(chosen) < count:
        odds = nearest if weights is None else scale * nearest
        total = odds.sum()
        index = int(rng.integers(len(points))) if total <= 0 else int(rng.choice(len(points), p=odds / total))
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
    weights: FloatArray | None = None,
) -> FloatArray:
    """Move ``centres`` to the (weighted) means of the points nearest to them among centres ∪ fixed.

    A centre that wins no point stays where it is (the release sent such centres to the origin).
    """
    centres = centres.copy()
    count = len(centres)
    for _ in range(iterations):
        everything = np.concatenate([centres, fixed]) if fixed.size else centres
        owner = ((points[:, None, :] - everything[None]) ** 2).sum(-1).argmin(1)
        moved = centres.copy()
        for c in range(count):
            mine = owner == c
            if mine.any():
                if weights is None:
                    moved[c] = points[mine].mean(0)
                else:
                    moved[c] = (weights[mine, None] * points[mine]).sum(0) / weights[mine].sum()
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
    uncertainty: Uncertainty | None = None,
) -> list[QueryTarget]:
    """The batch's ``count`` targets. ``disagreement`` / ``info-gain`` need ``uncertainty`` (without it
    they are ``active``)."""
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
    weighted = strategy in UNCERTAINTY_STRATEGIES
    if weighted and uncertainty is None:
        strategy, weighted = "active", False
    if strategy == "uniform" or (strategy in ("active", *UNCERTAINTY_STRATEGIES) and len(previous) == 0):
        values = rng.uniform(-1.0, 1.0, size=(count, 3))
        return [QueryTarget(vad=VAD.from_array(v)) for v in values]
    if emotive is None or len(emotive) < count:
        raise InvalidOptionError(
            f"strategy {strategy!r} needs an emotive distribution of at least {count} points"
        )
    fixed = previous if strategy != "kmeans" else np.zeros((0, 3))
    weights = point_weights(strategy, emotive, uncertainty) if weighted and uncertainty else None
    best: FloatArray | None = None
    best_cost = float("inf")
    for _ in range(restarts):
        start = kmeans_plus_plus(emotive, count, fixed, rng, weights)
        centres = lloyd_with_fixed(emotive, start, fixed, weights=weights)
        cost = coverage_cost(emotive, np.concatenate([centres, fixed]) if fixed.size else centres, weights)
        if cost < best_cost:
            best, best_cost = centres, cost
    assert best is not None
    return [QueryTarget(vad=VAD.from_array(np.clip(c, -1.0, 1.0))) for c in best]
