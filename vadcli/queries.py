"""Choosing the target emotions of a batch of queries (SPEC §5).

* ``uniform``: B targets uniform in E = [-1, 1]^3.
* ``kmeans``: the B k-means centres of the emotive distribution (lexicon entries with ||VAD|| > 0.7).
* ``active``: B targets S minimising sum_i min_{l in S ∪ L} ||e_i - l||^2 over the emotive distribution,
  previous labels L held fixed (Lloyd / hard-EM iterations from a k-means++ start that counts L as
  already chosen). With no previous labels, round 1 is ``uniform`` (as in the paper).
* ``eval``: the evaluation emotions sampled with replacement (the simulated experiments).
* ``balanced``: the evaluation emotions in turn: each query goes to an emotion asked least often so far
  (the label files' queries counted by their target's name; ties in a seeded random order), so that
  20 queries over 6 emotions ask each 3 or 4 times where ``eval`` may ask one once or never.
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

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vadcli.errors import InvalidInputError, InvalidOptionError
from vadcli.types import VAD, FloatArray

STRATEGIES = ("uniform", "active", "kmeans", "eval", "balanced", "disagreement", "info-gain")
EVALUATION_STRATEGIES = ("eval", "balanced")
"""Strategies whose targets are the evaluation emotions."""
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


def squared_distances(points: FloatArray, centres: FloatArray) -> FloatArray:
    """(N, M) squared distances between (N, 3) points and (M, 3) centres, bit for bit
    ``((points[:, None, :] - centres[None]) ** 2).sum(-1)`` (which adds the three squares left to
    right) without its (N, M, 3) intermediate and strided reduction: 5-10x faster at the lexicon's
    size, the same numbers."""
    total: FloatArray = (points[:, None, 0] - centres[None, :, 0]) ** 2
    for axis in range(1, points.shape[1]):
        total += (points[:, None, axis] - centres[None, :, axis]) ** 2
    return total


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
        owner = squared_distances(points, everything).argmin(1)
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
    asked: dict[str, int] | None = None,
) -> list[QueryTarget]:
    """The batch's ``count`` targets. ``disagreement`` / ``info-gain`` need ``uncertainty`` (without it
    they are ``active``); ``balanced`` counts the queries ``asked`` so far per evaluation emotion."""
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
    if strategy == "balanced":
        if not evaluation:
            raise InvalidOptionError("strategy 'balanced' needs evaluation emotions")
        counts = {name: int((asked or {}).get(name, 0)) for name in evaluation}
        chosen = []
        for _ in range(count):
            order = [list(evaluation)[i] for i in rng.permutation(len(evaluation))]
            name = min(order, key=lambda n: counts[n])  # the first of the least asked, in a random order
            counts[name] += 1
            chosen.append(QueryTarget(vad=evaluation[name], name=name))
        return chosen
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


# ------------------------------------------------------------------------------- the first round
FIRST_ROUNDS = ("model", "diverse", "corners")
"""How a session with no labels picks its first batch: ``model``, the strategy's targets planned with
the one untrained network (as the paper); ``diverse``, a pool of candidates planned with several
untrained networks for uniform random targets, of which the most spread-out in feature space are kept
(``farthest_point_indices`` on ``trajectory_summaries``); ``corners``, the targets the corners and the
centre of E, planned with the untrained network."""
DIVERSE_NETWORKS = 8
"""``diverse``: untrained networks that plan candidates, ``batch`` candidates each."""


def trajectory_summaries(features: Sequence[FloatArray]) -> FloatArray:
    """(C, 4F) one row per trajectory: per feature, its mean, standard deviation, minimum and maximum
    over the waypoints of the trajectory's (T, F) features, each column z-scored over the C trajectories
    (a column that does not vary is 0). Robot-agnostic: only the style network's input is read."""
    rows = []
    for item in features:
        values = np.asarray(item, dtype=np.float64)
        if values.ndim != 2 or len(values) == 0:
            raise InvalidInputError(f"trajectory features must be (T, F) with T > 0, got {values.shape}")
        rows.append(np.concatenate([values.mean(0), values.std(0), values.min(0), values.max(0)]))
    if not rows:
        return np.zeros((0, 0))
    if len({len(r) for r in rows}) != 1:
        raise InvalidInputError("trajectory features must all have the same number of columns")
    table = np.array(rows)
    spread = table.std(0)
    centred = table - table.mean(0)
    return np.divide(centred, spread, out=np.zeros_like(centred), where=spread > 1e-12)


def farthest_point_indices(points: FloatArray, count: int, fixed: FloatArray | None = None) -> list[int]:
    """Greedy farthest-point selection of ``count`` rows of ``points`` (P, D): each pick is the row whose
    distance to the nearest row already picked (or of ``fixed``, (Q, D), e.g. trajectories already
    labelled) is largest; with nothing picked or fixed, the first pick is the row farthest from the
    points' mean. Deterministic (ties go to the lower index); indices in the order picked."""
    points = np.asarray(points, dtype=np.float64)
    if not 0 < count <= len(points):
        raise InvalidOptionError(f"cannot pick {count} of {len(points)} candidates")
    if fixed is not None and len(fixed):
        nearest = ((points[:, None, :] - np.asarray(fixed)[None]) ** 2).sum(-1).min(1)
    else:
        nearest = ((points - points.mean(0)) ** 2).sum(1)
    chosen: list[int] = []
    while len(chosen) < count:
        scores = nearest.copy()
        scores[chosen] = -np.inf
        pick = int(np.argmax(scores))
        chosen.append(pick)
        nearest = np.minimum(nearest, ((points - points[pick]) ** 2).sum(1))
    return chosen


def corner_targets(count: int, rng: np.random.Generator) -> list[QueryTarget]:
    """``count`` targets from the 8 corners of E and its centre, in a seeded random order (every one of
    the 9 once before any repeats)."""
    if count <= 0:
        raise InvalidOptionError(f"--batch must be positive, got {count}")
    corners = np.array(
        [[v, a, d] for v in (-1.0, 1.0) for a in (-1.0, 1.0) for d in (-1.0, 1.0)] + [[0.0, 0.0, 0.0]]
    )
    order = np.concatenate([rng.permutation(len(corners)) for _ in range(-(-count // len(corners)))])
    return [QueryTarget(vad=VAD.from_array(corners[i])) for i in order[:count]]


def most_uncertain_indices(variances: FloatArray, count: int) -> list[int]:
    """The ``count`` rows of ``variances`` (C, 3), an ensemble's variance per dimension on C planned
    candidates, with the largest total variance, most uncertain first (ties: the lower index first)."""
    total = np.asarray(variances, dtype=np.float64).reshape(-1, 3).sum(1)
    if not 0 < count <= len(total):
        raise InvalidOptionError(f"cannot pick {count} of {len(total)} candidates")
    return [int(i) for i in np.argsort(-total, kind="stable")[:count]]
