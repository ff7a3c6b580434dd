"""The C kernels built beside their Python modules (``setup.py``'s optional extensions), loaded with
ctypes: VacuumBot's planner (``robots/vacuumbot/_rollout.c``) and the style networks' trainer
(``vadcli/model/_train.c``). They use no Python headers; where one was not built, or does not load,
its module says so and the numpy / torch code runs instead.
"""

from __future__ import annotations

import ctypes
import importlib.machinery
import os
from pathlib import Path

import numpy as np

DOUBLE_P = ctypes.POINTER(ctypes.c_double)
BYTE_P = ctypes.POINTER(ctypes.c_uint8)
INT64_P = ctypes.POINTER(ctypes.c_int64)


def find(module_file: str, stem: str) -> Path | None:
    """The built library ``stem`` (e.g. ``_rollout``) beside ``module_file``, under any of this
    Python's extension suffixes; None if there is none."""
    here = Path(module_file).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = here / f"{stem}{suffix}"
        if candidate.is_file():
            return candidate
    return None


def load(module_file: str, stem: str, switch: str) -> ctypes.CDLL | None:
    """The library ``find`` finds, loaded; None when the environment variable ``switch`` is ``0``, when
    it was not built, or when it does not load. The caller declares its functions' types."""
    if os.environ.get(switch, "1") == "0":
        return None
    path = find(module_file, stem)
    if path is None:
        return None
    try:
        return ctypes.CDLL(str(path))
    except OSError:
        return None


def pointer(array: np.ndarray | None) -> ctypes._Pointer | None:  # type: ignore[type-arg]
    """A C pointer to a contiguous array's data: uint8, int64 or (anything else) float64; None for None."""
    if array is None:
        return None
    if array.dtype == np.uint8:
        return array.ctypes.data_as(BYTE_P)
    if array.dtype == np.int64:
        return array.ctypes.data_as(INT64_P)
    return array.ctypes.data_as(DOUBLE_P)
