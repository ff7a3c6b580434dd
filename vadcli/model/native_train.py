"""The compiled style-network trainer (``_train.c``), loaded with ctypes; ``available()`` is False when
it was not built (no C compiler at install time), and training then runs in torch.

``fit`` runs Adam for K stacked networks (members) on one padded batch, each member with its own
sample weights, targets, convergence test and iteration count, in chunks of iterations so that the
caller can show progress; ``loss_and_gradient`` evaluates one iterate (tests hold it equal to torch
autograd). Weights travel as one flat float64 vector per member, blocks in the order of
``Architecture.parameter_shapes()`` (see ``_train.c``). Set ``VAD_NATIVE_TRAIN=0`` to hide the library.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from robots.kernels import BYTE_P, DOUBLE_P, INT64_P, load, pointer
from vadcli.model.network import Architecture

BLOCKS = ("waypoint.weight", "waypoint.bias", "hidden.weight", "hidden.bias", "head.weight", "head.bias")
"""The kernel's six parameter blocks, in its order (a cost network has no head blocks)."""


def _load() -> ctypes.CDLL | None:
    library = load(__file__, "_train", "VAD_NATIVE_TRAIN")
    if library is None:
        return None
    i64, f64 = ctypes.c_int64, ctypes.c_double
    batch_arguments: list[Any] = [i64, INT64_P, i64, i64, DOUBLE_P, BYTE_P, DOUBLE_P, DOUBLE_P]
    library.vt_loss.argtypes = [
        *batch_arguments,
        DOUBLE_P,  # params
        DOUBLE_P,  # anchor
        f64,
        f64,
        BYTE_P,
        DOUBLE_P,
        DOUBLE_P,
        DOUBLE_P,
    ]
    library.vt_loss.restype = ctypes.c_int
    library.vt_fit.argtypes = [
        *batch_arguments,
        DOUBLE_P,  # anchor
        f64,
        f64,
        BYTE_P,
        f64,
        i64,
        i64,
        f64,
        i64,
        DOUBLE_P,
        DOUBLE_P,
        DOUBLE_P,
        INT64_P,
        DOUBLE_P,
        BYTE_P,
        DOUBLE_P,
        DOUBLE_P,
    ]
    library.vt_fit.restype = ctypes.c_int
    return library


LIBRARY = _load()


def available() -> bool:
    return LIBRARY is not None


BACKENDS = ("compiled", "torch")
DEFAULT_BACKEND = "compiled" if LIBRARY is not None else "torch"
"""The compiled trainer wherever it was built (or ``VAD_NATIVE_TRAIN=0`` hides it), else torch."""


def _check(code: int) -> None:
    if code == -2:
        raise MemoryError("the compiled trainer ran out of memory")
    if code != 0:
        raise ValueError(
            "the compiled trainer was given inconsistent sizes or a trajectory without waypoints"
        )


def flatten(architecture: Architecture, members: Sequence[Mapping[str, np.ndarray]]) -> np.ndarray:
    """(K, P) float64: each member's weights as one vector, blocks in ``parameter_shapes`` order."""
    names = list(architecture.parameter_shapes())
    return np.ascontiguousarray(
        [np.concatenate([np.asarray(m[n], dtype=np.float64).ravel() for n in names]) for m in members]
    )


def unflatten(architecture: Architecture, vector: np.ndarray) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    start = 0
    for name, shape in architecture.parameter_shapes().items():
        size = math.prod(shape)
        out[name] = vector[start : start + size].reshape(shape).copy()
        start += size
    return out


@dataclass(frozen=True)
class Batch:
    """The kernel's view of a training problem for K members over B padded trajectories:
    features (B, T, F) float64, mask (B, T) uint8, weights (K, B), targets (K, B, 3) or (K, B)."""

    features: np.ndarray
    mask: np.ndarray
    weights: np.ndarray
    targets: np.ndarray

    @classmethod
    def of(cls, features: np.ndarray, mask: np.ndarray, weights: np.ndarray, targets: np.ndarray) -> Batch:
        return cls(
            np.ascontiguousarray(features, dtype=np.float64),
            np.ascontiguousarray(mask, dtype=np.uint8),
            np.ascontiguousarray(weights, dtype=np.float64),
            np.ascontiguousarray(targets, dtype=np.float64),
        )

    def arguments(self, architecture: Architecture) -> list[object]:
        members = self.weights.shape[0]
        outputs = (3,) if architecture.kind == "vad" else ()
        batch, steps, dim = self.features.shape
        if (
            dim != architecture.feature_dim
            or self.mask.shape != (batch, steps)
            or self.weights.shape != (members, batch)
            or self.targets.shape != (members, batch, *outputs)
        ):
            raise ValueError("features, mask, weights and targets disagree in their sizes")
        return [
            members,
            pointer(_spec(architecture)),
            batch,
            steps,
            pointer(self.features),
            pointer(self.mask),
            pointer(self.weights),
            pointer(self.targets),
        ]


def _spec(architecture: Architecture) -> np.ndarray:
    kind = 1 if architecture.kind == "vad" else 2
    a = architecture
    return np.array([kind, a.feature_dim, a.waypoint_hidden, a.trajectory_hidden], dtype=np.int64)


def _trainable(architecture: Architecture, trainable: Sequence[str] | None) -> np.ndarray:
    names = set(architecture.parameter_shapes()) if trainable is None else set(trainable)
    return np.array([name in names for name in BLOCKS], dtype=np.uint8)


def _library() -> ctypes.CDLL:
    if LIBRARY is None:
        raise RuntimeError("the compiled trainer (vadcli/model/_train.c) was not built")
    return LIBRARY


def loss_and_gradient(
    architecture: Architecture,
    params: np.ndarray,
    batch: Batch,
    *,
    l1: float,
    anchor: np.ndarray | None = None,
    pull: float = 0.0,
    trainable: Sequence[str] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each member's loss (K,), data loss (K,) and gradient (K, P) at ``params`` (K, P) (zero on the
    blocks not in ``trainable``)."""
    params = np.ascontiguousarray(params, dtype=np.float64)
    members = params.shape[0]
    anchor_c = None if anchor is None else np.ascontiguousarray(anchor, dtype=np.float64)
    loss, data, grad = np.zeros(members), np.zeros(members), np.zeros_like(params)
    code = _library().vt_loss(
        *batch.arguments(architecture),
        pointer(params),
        pointer(anchor_c),
        float(pull),
        float(l1),
        pointer(_trainable(architecture, trainable)),
        pointer(loss),
        pointer(data),
        pointer(grad),
    )
    _check(code)
    return loss, data, grad


@dataclass
class FitState:
    """Adam's state for K members, advanced in place by ``fit_until``."""

    params: np.ndarray
    """(K, P)"""
    first: np.ndarray
    second: np.ndarray
    iterations: np.ndarray
    """(K,) int64: iterations run."""
    last_check: np.ndarray
    active: np.ndarray
    """(K,) uint8: still training."""
    loss: np.ndarray
    """(K,) loss and data loss of each member's last iteration (inf before the first)."""
    data: np.ndarray

    @classmethod
    def start(cls, params: np.ndarray) -> FitState:
        params = np.array(params, dtype=np.float64, order="C")
        members = params.shape[0]
        return cls(
            params=params,
            first=np.zeros_like(params),
            second=np.zeros_like(params),
            iterations=np.zeros(members, dtype=np.int64),
            last_check=np.full(members, math.inf),
            active=np.ones(members, dtype=np.uint8),
            loss=np.full(members, math.inf),
            data=np.full(members, math.inf),
        )


def fit_until(
    architecture: Architecture,
    state: FitState,
    batch: Batch,
    *,
    until: int,
    cap: int,
    learning_rate: float,
    l1: float,
    check_every: int,
    tolerance: float,
    anchor: np.ndarray | None = None,
    pull: float = 0.0,
    trainable: Sequence[str] | None = None,
) -> None:
    """Run every active member's Adam up to iteration ``until`` (<= ``cap``); see ``vt_fit``."""
    anchor_c = None if anchor is None else np.ascontiguousarray(anchor, dtype=np.float64)
    code = _library().vt_fit(
        *batch.arguments(architecture),
        pointer(anchor_c),
        float(pull),
        float(l1),
        pointer(_trainable(architecture, trainable)),
        float(learning_rate),
        int(cap),
        int(check_every),
        float(tolerance),
        int(until),
        pointer(state.params),
        pointer(state.first),
        pointer(state.second),
        pointer(state.iterations),
        pointer(state.last_check),
        pointer(state.active),
        pointer(state.loss),
        pointer(state.data),
    )
    _check(code)
