"""The compiled VacuumBot kernel (``_rollout.c``), loaded with ctypes; None when it was not built.

It holds the rollout and its adjoint (``forward``, ``backward``), and the shooting planner's whole
projected-Adam stage for VacuumBot with the style network by hand (``optimise``; ``objective`` evaluates
one iterate's loss and gradients, for tests against torch autograd).

``pip install`` (and so ``make install``) compiles it when a C compiler is present. Set
``VAD_NATIVE_ROLLOUT=0`` to force the numpy rollout and the planner's torch loop (tests compare them).
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from robots.kernels import BYTE_P, DOUBLE_P, INT64_P, load, pointer
from robots.vacuumbot.model import (
    CONTROL_SCALE,
    FLOOR_TOLERANCE,
    MAX_FLOOR_ANGLE,
    MIN_FLOOR_ANGLE,
    STATE_HIGH,
    STATE_LOW,
    VacuumBotParameters,
)

MAX_COTANGENTS = 8


def _load() -> ctypes.CDLL | None:
    library = load(__file__, "_rollout", "VAD_NATIVE_ROLLOUT")
    if library is None:
        return None
    i64 = ctypes.c_int64
    library.vb_forward.argtypes = [i64, i64, *[DOUBLE_P] * 4, BYTE_P, DOUBLE_P, DOUBLE_P]
    library.vb_forward.restype = None
    library.vb_backward.argtypes = [i64, i64, i64, *[DOUBLE_P] * 5, BYTE_P, *[DOUBLE_P] * 3]
    library.vb_backward.restype = None
    library.vb_objective.argtypes = [
        i64,
        i64,
        INT64_P,
        *[DOUBLE_P] * 8,
        INT64_P,
        *[DOUBLE_P] * 7,
    ]
    library.vb_objective.restype = ctypes.c_int
    library.vb_optimise.argtypes = [
        i64,
        i64,
        i64,
        i64,
        INT64_P,
        *[DOUBLE_P] * 8,
        INT64_P,
        *[DOUBLE_P] * 5,
        BYTE_P,
        INT64_P,
        BYTE_P,
    ]
    library.vb_optimise.restype = ctypes.c_int
    return library


LIBRARY = _load()


def available() -> bool:
    return LIBRARY is not None


@lru_cache(maxsize=8)
def _params(p: VacuumBotParameters) -> np.ndarray:
    """The kernel's constant block (see _rollout.c), built once per parameter set; read-only."""
    block = np.concatenate(
        [
            [p.arm_spring, p.gravity, p.friction, FLOOR_TOLERANCE, MIN_FLOOR_ANGLE, MAX_FLOOR_ANGLE],
            CONTROL_SCALE,
            STATE_LOW,
            STATE_HIGH,
        ]
    ).astype(np.float64)
    block.setflags(write=False)
    return block


def _c(array: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    return np.ascontiguousarray(array, dtype=dtype)


def forward(
    initial: np.ndarray, controls: np.ndarray, dt: np.ndarray, active: np.ndarray, p: VacuumBotParameters
) -> np.ndarray:
    """States (B, T + 1, 6) of the rollout; same contract as fast_rollout's numpy forward."""
    assert LIBRARY is not None
    batch, steps, _ = controls.shape
    initial, controls, dt = _c(initial), _c(controls), _c(dt)
    decay = np.exp(-p.friction * dt)
    mask = _c(active, np.uint8)
    params = _params(p)
    states = np.empty((batch, steps + 1, 6))
    LIBRARY.vb_forward(
        batch,
        steps,
        pointer(initial),
        pointer(controls),
        pointer(dt),
        pointer(decay),
        pointer(mask),
        pointer(params),
        pointer(states),
    )
    return states


def backward(
    grad_states: np.ndarray,
    states: np.ndarray,
    controls: np.ndarray,
    dt: np.ndarray,
    active: np.ndarray,
    p: VacuumBotParameters,
) -> tuple[np.ndarray, np.ndarray]:
    """Vector-Jacobian products for C stacked cotangents: grad_states (C, B, T + 1, 6) ->
    (grad_controls (C, B, T, 3), grad_dt (C, B))."""
    assert LIBRARY is not None
    cotangents = grad_states.shape[0]
    if cotangents > MAX_COTANGENTS:
        raise ValueError(f"at most {MAX_COTANGENTS} cotangents per pass, got {cotangents}")
    batch, steps, _ = controls.shape
    grad_states, states, controls, dt = _c(grad_states), _c(states), _c(controls), _c(dt)
    decay = np.exp(-p.friction * dt)
    mask = _c(active, np.uint8)
    params = _params(p)
    grad_controls = np.empty((cotangents, batch, steps, 3))
    grad_dt = np.empty((cotangents, batch))
    LIBRARY.vb_backward(
        cotangents,
        batch,
        steps,
        pointer(grad_states),
        pointer(states),
        pointer(controls),
        pointer(dt),
        pointer(decay),
        pointer(mask),
        pointer(params),
        pointer(grad_controls),
        pointer(grad_dt),
    )
    return grad_controls, grad_dt


# ------------------------------------------------------------------------------- the whole loop
NETWORK_KINDS = {"none": 0, "vad": 1, "cost": 2}
"""The kernel's codes of the style network kinds (kind "none": no style term)."""
WEIGHT_ORDER = (
    "waypoint.weight",
    "waypoint.bias",
    "hidden.weight",
    "hidden.bias",
    "head.weight",
    "head.bias",
)
MAX_HIDDEN = 256
MAX_MEMBERS = 16
COMBINE_CODES = {"mean": 0, "expected": 1}


@dataclass(frozen=True)
class LoopNetwork:
    """A style network for the kernel: its kind, sizes and weights (the StyleNet parameter names);
    ``members`` > 1 for a stacked ensemble (``vadcli.model.network.stack_members``), whose cost
    ``combine``s the members' VADs."""

    kind: str
    weights: dict[str, np.ndarray]
    members: int = 1
    combine: str = "mean"

    def _shapes(self) -> dict[str, tuple[int, ...]] | None:
        """The parameter shapes the kernel expects for these weights' sizes; None if it cannot take them."""
        if self.kind not in ("vad", "cost") or "waypoint.weight" not in self.weights:
            return None
        if "hidden.weight" not in self.weights:
            return None
        hidden, features = np.shape(self.weights["waypoint.weight"])
        outer = np.shape(self.weights["hidden.weight"])[0]
        if features != 8 or not (1 <= hidden <= MAX_HIDDEN and 1 <= outer <= MAX_HIDDEN):
            return None
        if not 1 <= self.members <= MAX_MEMBERS or self.combine not in COMBINE_CODES:
            return None
        if self.members != 1 and self.kind != "vad":
            return None
        shapes: dict[str, tuple[int, ...]] = {
            "waypoint.weight": (hidden, 8),
            "waypoint.bias": (hidden,),
            "hidden.weight": (outer, 2 * hidden),
            "hidden.bias": (outer,),
        }
        if self.kind == "vad":
            outputs = 3 * self.members
            shapes |= {"head.weight": (outputs, outer), "head.bias": (outputs,)}
        return shapes

    def compiled(self) -> bool:
        """Whether the kernel takes this network (8 features, at most MAX_HIDDEN units a layer and
        MAX_MEMBERS members; a stacked ensemble's trajectory layer and head block-diagonal, since the
        kernel reads only their blocks)."""
        if self.kind == "none":
            return True
        shapes = self._shapes()
        return (
            shapes is not None
            and all(
                name in self.weights and np.shape(self.weights[name]) == shape
                for name, shape in shapes.items()
            )
            and self._block_diagonal()
        )

    def _block_diagonal(self) -> bool:
        """For M > 1: every entry outside the members' blocks of W2 and W3 is zero (and the sizes split)."""
        members = self.members
        if members == 1:
            return True
        hidden = np.asarray(self.weights["hidden.weight"])
        head = np.asarray(self.weights["head.weight"])
        outer, pooled = hidden.shape
        if outer % members or pooled % (2 * members):
            return False
        h1, h2 = pooled // (2 * members), outer // members
        mask2 = np.zeros(hidden.shape, dtype=bool)
        mask3 = np.zeros(head.shape, dtype=bool)
        for k in range(members):
            rows = slice(k * h2, (k + 1) * h2)
            mask2[rows, k * h1 : (k + 1) * h1] = True
            mask2[rows, members * h1 + k * h1 : members * h1 + (k + 1) * h1] = True
            mask3[3 * k : 3 * k + 3, rows] = True
        return not (np.any(hidden[~mask2]) or np.any(head[~mask3]))

    def spec(self) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's network block: [kind, features, H1, H2, members, combine] and the weights
        flattened in its order."""
        if self.kind == "none":
            return np.array([0, 8, 0, 0, 1, 0], dtype=np.int64), np.zeros(1)
        if not self.compiled():
            raise ValueError(
                f"the compiled loop takes 8 features, at most {MAX_HIDDEN} hidden units a layer and "
                f"{MAX_MEMBERS} members"
            )
        hidden, outer = (
            np.shape(self.weights["waypoint.weight"])[0],
            np.shape(self.weights["hidden.weight"])[0],
        )
        names = WEIGHT_ORDER if self.kind == "vad" else WEIGHT_ORDER[:4]
        flat = np.concatenate([np.asarray(self.weights[name], dtype=np.float64).ravel() for name in names])
        code = [NETWORK_KINDS[self.kind], 8, hidden, outer, self.members, COMBINE_CODES[self.combine]]
        return np.array(code, dtype=np.int64), flat


NO_NETWORK = LoopNetwork("none", {})


@dataclass(frozen=True)
class LoopProblem:
    """One stage of the shooting planner for a batch (numpy, float64; see _rollout.c's vb_optimise).

    ``horizons`` (B,) active steps of each trajectory (a prefix of the padded T); ``initial`` (B, 6);
    ``controls`` (B, T, 3) applied controls to start from; ``logit`` (B,) the time-step logit; ``dust``
    (B,); ``alpha`` (B,); ``target`` (B, 3); ``config`` the kernel's settings block (18 numbers).
    """

    horizons: np.ndarray
    initial: np.ndarray
    controls: np.ndarray
    logit: np.ndarray
    dust: np.ndarray
    alpha: np.ndarray
    target: np.ndarray
    config: np.ndarray
    network: LoopNetwork
    parameters: VacuumBotParameters


@dataclass(frozen=True)
class LoopResult:
    """Per trajectory: the best iterate's applied controls (B, T, 3) and logit (B,), its objective and
    success value, whether a feasible iterate was found, Adam steps taken, and convergence."""

    controls: np.ndarray
    logit: np.ndarray
    best: np.ndarray
    best_g: np.ndarray
    found: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


def _problem_arrays(problem: LoopProblem) -> tuple[np.ndarray, ...]:
    return (
        _c(problem.horizons, np.int64),
        _c(problem.initial),
        _c(problem.controls),
        _c(problem.logit),
        _c(problem.dust),
        _c(problem.alpha),
        _c(problem.target),
    )


def optimise(problem: LoopProblem, iterations: int, check_every: int) -> LoopResult:
    """Run vb_optimise: the whole projected-Adam stage in C."""
    assert LIBRARY is not None
    horizons, initial, controls, logit, dust, alpha, target = _problem_arrays(problem)
    batch, steps, _ = controls.shape
    spec, weights = problem.network.spec()
    best_controls = np.zeros((batch, steps, 3))
    best_logit, best, best_g = np.empty(batch), np.empty(batch), np.empty(batch)
    found, converged = np.zeros(batch, dtype=np.uint8), np.zeros(batch, dtype=np.uint8)
    used = np.zeros(batch, dtype=np.int64)
    config = _c(problem.config)
    status = LIBRARY.vb_optimise(
        batch,
        steps,
        iterations,
        check_every,
        *(pointer(a) for a in (horizons, initial, controls, logit, dust, alpha, target)),
        pointer(_params(problem.parameters)),
        pointer(config),
        pointer(spec),
        pointer(weights),
        *(pointer(a) for a in (best_controls, best_logit, best, best_g, found, used, converged)),
    )
    if status != 0:
        raise ValueError(f"the compiled optimiser refused the problem (status {status})")
    return LoopResult(
        best_controls, best_logit, best, best_g, found.astype(bool), used, converged.astype(bool)
    )


def objective(problem: LoopProblem, variables: np.ndarray) -> dict[str, np.ndarray]:
    """One evaluation by vb_objective at the scaled control variables (B, T, 3) and ``problem.logit``:
    objective and g (B,), the loss's gradient w.r.t. the variables and the logit, and g's gradient
    w.r.t. the applied controls and dt. For tests against torch autograd."""
    assert LIBRARY is not None
    horizons, initial, _, logit, dust, alpha, target = _problem_arrays(problem)
    variables = _c(variables)
    batch, steps, _ = variables.shape
    spec, weights = problem.network.spec()
    out = {
        "objective": np.empty(batch),
        "g": np.empty(batch),
        "grad_variables": np.empty((batch, steps, 3)),
        "grad_logit": np.empty(batch),
        "grad_g_controls": np.empty((batch, steps, 3)),
        "grad_g_dt": np.empty(batch),
    }
    status = LIBRARY.vb_objective(
        batch,
        steps,
        *(pointer(a) for a in (horizons, initial, variables, logit, dust, alpha, target)),
        pointer(_params(problem.parameters)),
        pointer(_c(problem.config)),
        pointer(spec),
        pointer(weights),
        *(pointer(out[name]) for name in out),
    )
    if status != 0:
        raise ValueError(f"the compiled objective refused the problem (status {status})")
    return out
