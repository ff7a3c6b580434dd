"""The style network's description without PyTorch: its architecture, its weights as arrays (checked,
hashed), padded batches of trajectory features, and the style term an optimiser is given.

Everything that only reads or moves a trained network imports this module, not ``style_net`` (which
imports torch, about two seconds of a cold command): planning with the compiled VacuumBot loop, the
CasADi back end, reading and writing models.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vadcli.errors import SessionFileError

NetworkKind = Literal["vad", "cost"]
Combine = Literal["mean", "expected"]
"""How a stacked ensemble's style cost combines its members (``stack_members``): the cost of the
members' mean VAD, ``mean_d (mean_k f_k,d - e_d)^2``, or the members' mean cost,
``mean_k mean_d (f_k,d - e_d)^2`` (the first plus the members' variance about their mean)."""
COMBINES: tuple[Combine, ...] = ("mean", "expected")
PLAN_WITH = ("first", *COMBINES)
"""Which of an ensemble's networks a style cost uses (``records.style_term``): member 0 alone
(``first``, the default), the members' mean VAD (``mean``) or the members' mean cost (``expected``:
the mean's cost plus the members' variance, so the planner also avoids motions the members disagree
about)."""


@dataclass(frozen=True)
class Architecture:
    """The network's sizes. ``members`` > 1 only for a stacked ensemble (``stack_members``): K kind "vad"
    networks side by side as one network of K times the hidden units, whose head gives the K members'
    VADs (3 K outputs) and whose style cost ``combine``s them. Stored models are always one network."""

    feature_dim: int
    waypoint_hidden: int
    trajectory_hidden: int
    kind: NetworkKind = "vad"
    members: int = 1
    combine: Combine = "mean"

    def as_dict(self) -> dict[str, object]:
        out: dict[str, object] = {
            "feature_dim": self.feature_dim,
            "waypoint_hidden": self.waypoint_hidden,
            "trajectory_hidden": self.trajectory_hidden,
            "kind": self.kind,
        }
        if self.members != 1:
            out |= {"members": self.members, "combine": self.combine}
        return out

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> Architecture:
        kind = str(data.get("kind", "vad"))
        if kind not in ("vad", "cost"):
            raise SessionFileError(f"unknown network kind {kind!r}")
        return cls(
            feature_dim=int(data["feature_dim"]),  # type: ignore[call-overload]
            waypoint_hidden=int(data["waypoint_hidden"]),  # type: ignore[call-overload]
            trajectory_hidden=int(data["trajectory_hidden"]),  # type: ignore[call-overload]
            kind=kind,  # type: ignore[arg-type]
        )

    @property
    def outputs(self) -> int:
        """The network's outputs: 3 per member (kind "vad"), H2 (kind "cost")."""
        return 3 * self.members if self.kind == "vad" else self.trajectory_hidden

    def parameter_shapes(self) -> dict[str, tuple[int, ...]]:
        h1, h2 = self.waypoint_hidden, self.trajectory_hidden
        shapes: dict[str, tuple[int, ...]] = {
            "waypoint.weight": (h1, self.feature_dim),
            "waypoint.bias": (h1,),
            "hidden.weight": (h2, 2 * h1),
            "hidden.bias": (h2,),
        }
        if self.kind == "vad":
            shapes["head.weight"] = (3 * self.members, h2)
            shapes["head.bias"] = (3 * self.members,)
        return shapes


def check_weights(architecture: Architecture, weights: dict[str, np.ndarray], network: str = "") -> None:
    """The weights' names and shapes are the architecture's, every value finite."""
    where = f"network {network!r}: " if network else ""
    expected = architecture.parameter_shapes()
    if set(weights) != set(expected):
        raise SessionFileError(
            f"{where}network weights {sorted(weights)} do not match the architecture's {sorted(expected)}"
        )
    for name, shape in expected.items():
        if tuple(weights[name].shape) != shape:
            raise SessionFileError(f"{where}weight {name} has shape {weights[name].shape}, expected {shape}")
        if not np.all(np.isfinite(weights[name])):
            raise SessionFileError(f"{where}weight {name} contains NaN or infinite values")


def weights_hash(weights: dict[str, np.ndarray]) -> str:
    """SHA-256 over the parameter names, shapes and float64 bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(weights):
        array = np.ascontiguousarray(weights[name], dtype=np.float64)
        digest.update(name.encode())
        digest.update(str(array.shape).encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def term_key(term: StyleTerm) -> str:
    """What identifies a style term's network: its weights' hash, kind and (stacked) combination."""
    architecture = term.architecture
    key = weights_hash(term.weights) + architecture.kind
    if architecture.members != 1:
        key += f":{architecture.members}:{architecture.combine}"
    return key


def pad_arrays(features: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Stack variable-length (T_i, F) arrays into (B, T_max, F) float64 and a (B, T_max) bool mask."""
    longest = max(f.shape[0] for f in features)
    dim = features[0].shape[1]
    batch = np.zeros((len(features), longest, dim))
    mask = np.zeros((len(features), longest), dtype=bool)
    for i, f in enumerate(features):
        batch[i, : f.shape[0]] = f
        mask[i, : f.shape[0]] = True
    return batch, mask


@dataclass(frozen=True)
class StyleTerm:
    """The style part of one trajectory's objective: alpha * cost of ``network`` against ``target``.

    For kind "vad" the cost is mean_d (f(xi)_d - target_d)^2; for kind "cost" (SEP) it is mean(o^2)
    and ``target`` is None (it names the emotion only for the record).
    """

    architecture: Architecture
    weights: dict[str, np.ndarray]
    target: np.ndarray | None
    """Shape (3,) for kind "vad"."""
    alpha: float


# ------------------------------------------------------------------------------ forward pass in numpy
def _elu(x: np.ndarray) -> np.ndarray:
    result: np.ndarray = np.where(x > 0.0, x, np.expm1(np.minimum(x, 0.0)))
    return result


def forward(
    architecture: Architecture, weights: dict[str, np.ndarray], features: np.ndarray, mask: np.ndarray
) -> np.ndarray:
    """The network in numpy (float64), as ``StyleNet.forward``: features (B, T, F) and mask (B, T) bool
    -> (B, 3) VAD (kind "vad") or (B, H2) (kind "cost"). Equal to the torch network to rounding (a test
    holds them within 1e-12), not bit for bit: torch's matrix products and exponentials are MKL's."""
    features = np.asarray(features, dtype=np.float64)
    h = _elu(features @ np.asarray(weights["waypoint.weight"]).T + weights["waypoint.bias"])
    present = np.asarray(mask, dtype=bool)[..., None]
    count = np.maximum(present.sum(1), 1.0)
    mean = np.where(present, h, 0.0).sum(1) / count
    masked = np.where(present, h, -np.inf)
    peak = masked.max(1)
    finite_peak = np.where(np.isfinite(peak), peak, 0.0)
    with np.errstate(divide="ignore"):
        pooled = np.log(np.exp(masked - finite_peak[:, None]).sum(1)) + finite_peak
    z = np.concatenate([mean, pooled], -1) @ np.asarray(weights["hidden.weight"]).T + weights["hidden.bias"]
    if architecture.kind != "vad":
        return z
    out: np.ndarray = np.tanh(_elu(z) @ np.asarray(weights["head.weight"]).T + weights["head.bias"])
    return out


def style_cost(
    architecture: Architecture,
    weights: dict[str, np.ndarray],
    features: np.ndarray,
    mask: np.ndarray,
    target: np.ndarray | None,
) -> np.ndarray:
    """(B,) style cost, as ``StyleNet.style_cost``: mean_d (f - e)^2 for kind "vad" (target (B, 3)),
    mean(o^2) for kind "cost"."""
    out = forward(architecture, weights, features, mask)
    if architecture.kind != "vad":
        cost: np.ndarray = (out**2).mean(-1)
        return cost
    if target is None:
        raise ValueError("a vad network's style cost needs a target")
    if architecture.members == 1:
        cost = ((out - target) ** 2).mean(-1)
        return cost
    members = out.reshape(out.shape[0], architecture.members, 3)
    if architecture.combine == "mean":
        cost = ((members.mean(1) - target) ** 2).mean(-1)
    else:
        cost = ((members - np.asarray(target)[:, None, :]) ** 2).mean((1, 2))
    return cost


def stack_members(
    architecture: Architecture, members: list[dict[str, np.ndarray]], combine: Combine = "mean"
) -> tuple[Architecture, dict[str, np.ndarray]]:
    """K kind "vad" networks of one architecture as one network: the waypoint layers stacked (K H1
    units), the trajectory layer and the head block-diagonal (K H2 units, 3 K outputs, member k's VAD
    at outputs 3k..3k+2), so one forward pass computes every member's VAD exactly as the member would
    (the zero blocks add exact zeros). Its style cost combines the members (``Combine``)."""
    if architecture.kind != "vad" or architecture.members != 1:
        raise ValueError("only single kind 'vad' networks are stacked")
    if combine not in COMBINES:
        raise ValueError(f"combine must be one of {', '.join(COMBINES)}, got {combine!r}")
    count = len(members)
    h1, h2 = architecture.waypoint_hidden, architecture.trajectory_hidden
    stacked = Architecture(
        architecture.feature_dim, count * h1, count * h2, "vad", members=count, combine=combine
    )
    for index, weights in enumerate(members):
        check_weights(architecture, weights, f"member {index}")
    hidden = np.zeros((count * h2, 2 * count * h1))
    head = np.zeros((3 * count, count * h2))
    for k, weights in enumerate(members):
        w2 = np.asarray(weights["hidden.weight"], dtype=np.float64)
        rows = slice(k * h2, (k + 1) * h2)
        hidden[rows, k * h1 : (k + 1) * h1] = w2[:, :h1]  # the members' means come first
        hidden[rows, count * h1 + k * h1 : count * h1 + (k + 1) * h1] = w2[:, h1:]  # then logsumexps
        head[3 * k : 3 * k + 3, rows] = weights["head.weight"]

    def joined(name: str) -> np.ndarray:
        return np.concatenate([np.asarray(weights[name], dtype=np.float64) for weights in members])

    return stacked, {
        "waypoint.weight": joined("waypoint.weight"),
        "waypoint.bias": joined("waypoint.bias"),
        "hidden.weight": hidden,
        "hidden.bias": joined("hidden.bias"),
        "head.weight": head,
        "head.bias": joined("head.bias"),
    }
