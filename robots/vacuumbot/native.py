"""The compiled VacuumBot rollout (``_rollout.c``), loaded with ctypes; None when it was not built.

``pip install`` (and so ``make install``) compiles it when a C compiler is present. Set
``VAD_NATIVE_ROLLOUT=0`` to force the numpy implementation (tests compare the two).
"""

from __future__ import annotations

import ctypes
import importlib.machinery
import os
from functools import lru_cache
from pathlib import Path

import numpy as np

from robots.vacuumbot.model import (
    CONTROL_SCALE,
    FLOOR_TOLERANCE,
    MAX_FLOOR_ANGLE,
    MIN_FLOOR_ANGLE,
    STATE_HIGH,
    STATE_LOW,
    VacuumBotParameters,
)

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)
_BYTE_P = ctypes.POINTER(ctypes.c_uint8)
MAX_COTANGENTS = 8


def _find_library() -> Path | None:
    here = Path(__file__).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = here / f"_rollout{suffix}"
        if candidate.is_file():
            return candidate
    return None


def _load() -> ctypes.CDLL | None:
    if os.environ.get("VAD_NATIVE_ROLLOUT", "1") == "0":
        return None
    path = _find_library()
    if path is None:
        return None
    try:
        library = ctypes.CDLL(str(path))
    except OSError:
        return None
    i64 = ctypes.c_int64
    library.vb_forward.argtypes = [i64, i64, *[_DOUBLE_P] * 4, _BYTE_P, _DOUBLE_P, _DOUBLE_P]
    library.vb_forward.restype = None
    library.vb_backward.argtypes = [i64, i64, i64, *[_DOUBLE_P] * 5, _BYTE_P, *[_DOUBLE_P] * 3]
    library.vb_backward.restype = None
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


def _ptr(array: np.ndarray) -> ctypes._Pointer:  # type: ignore[type-arg]
    return array.ctypes.data_as(_BYTE_P if array.dtype == np.uint8 else _DOUBLE_P)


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
        _ptr(initial),
        _ptr(controls),
        _ptr(dt),
        _ptr(decay),
        _ptr(mask),
        _ptr(params),
        _ptr(states),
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
        _ptr(grad_states),
        _ptr(states),
        _ptr(controls),
        _ptr(dt),
        _ptr(decay),
        _ptr(mask),
        _ptr(params),
        _ptr(grad_controls),
        _ptr(grad_dt),
    )
    return grad_controls, grad_dt
