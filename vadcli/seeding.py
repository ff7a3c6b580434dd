"""Explicit randomness: one user seed split with numpy's SeedSequence into named, independent streams."""

from __future__ import annotations

import zlib

import numpy as np

from vadcli.errors import InvalidOptionError


def check_seed(seed: int, option: str = "--seed") -> int:
    """``seed`` if it is a whole number in [0, 2^63); an InvalidOptionError naming ``option``."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0 or seed >= 2**63:
        raise InvalidOptionError(f"{option} must be an integer in [0, 2^63), got {seed}")
    return seed


def stream(seed: int, name: str, *index: int) -> np.random.Generator:
    """A generator for one purpose (``name``) and item (``index``) of a run seeded with ``seed``."""
    check_seed(seed)
    sequence = np.random.SeedSequence([seed, zlib.crc32(name.encode()), *index])
    return np.random.default_rng(sequence)


def child_seed(seed: int, name: str, *index: int) -> int:
    """An integer seed for one item (stored with it so the item can be reproduced alone)."""
    return int(stream(seed, name, *index).integers(0, 2**31 - 1))
