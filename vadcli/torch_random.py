"""PyTorch's CPU random numbers without PyTorch, bit for bit (torch 2.x, float64).

The planner's restart perturbations (``torch.randn`` under a seeded ``torch.Generator``) and an untrained
style network (``nn.Linear``'s default init under ``torch.manual_seed``) are drawn here in numpy when
torch is not imported, so a cold command does not pay torch's import (about two seconds). A test holds
every draw equal to torch's over many seeds and sizes (tests/unit/test_torch_random.py).

What torch's CPU generator does, as emulated here:

* the engine is the standard 32-bit Mersenne Twister seeded with ``init_genrand(seed mod 2**32)``;
* ``random64`` is two draws, the first the high word;
* a float64 uniform on [0, 1) is ``(random64 & (2**53 - 1)) * 2**-53``; ``uniform_(a, b)`` returns
  ``x * (b - a) + a`` rounded once (torch's kernel is compiled with fused multiply-adds);
* ``normal_`` on a tensor of at least 16 elements draws all its uniforms first, then applies Box-Muller
  in blocks of 16, pairing element j with j + 8 (``u1 = 1 - data[j]``, ``u2 = data[j + 8]``); when the
  size is not a multiple of 16 the last 16 are drawn again and transformed again;
* a smaller tensor draws its normals one by one (``at::normal_distribution<double>``): two uniforms
  give a cosine sample and a sine sample, and the sine one is kept in the generator for the next draw.

The transcendental functions are the C library's (Python's ``math``), as torch's scalar code calls them.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

_MT_SIZE = 624
_MASK_53 = np.uint64((1 << 53) - 1)
_TWO_PI = 2.0 * math.pi


def _mt19937_key(seed: int) -> np.ndarray:
    """The Mersenne Twister's state after ``init_genrand(seed mod 2**32)`` (torch's seeding)."""
    key = np.empty(_MT_SIZE, dtype=np.uint32)
    value = seed & 0xFFFFFFFF
    key[0] = value
    for index in range(1, _MT_SIZE):
        value = (1812433253 * (value ^ (value >> 30)) + index) & 0xFFFFFFFF
        key[index] = value
    return key


class TorchGenerator:
    """A ``torch.Generator()`` on the CPU, seeded with ``manual_seed``: the same float64 draws."""

    def __init__(self, seed: int) -> None:
        self.manual_seed(seed)

    def manual_seed(self, seed: int) -> TorchGenerator:
        if not 0 <= seed < 2**64:
            raise ValueError(f"a generator seed must lie in [0, 2**64), got {seed}")
        self._engine = np.random.MT19937()
        self._engine.state = {
            "bit_generator": "MT19937",
            "state": {"key": _mt19937_key(seed), "pos": _MT_SIZE},
        }
        self._next_normal: float | None = None
        return self

    def random64(self, count: int) -> np.ndarray:
        """(count,) uint64: each from two 32-bit draws, the first the high word."""
        words = self._engine.random_raw(2 * count)
        result: np.ndarray = (words[0::2] << np.uint64(32)) | words[1::2]
        return result

    def uniform(self, count: int) -> np.ndarray:
        """(count,) float64 on [0, 1), 53 random bits each."""
        doubles: np.ndarray = (self.random64(count) & _MASK_53).astype(np.float64) * 2.0**-53
        return doubles

    def uniform_(self, shape: tuple[int, ...], low: float, high: float) -> np.ndarray:
        """``torch.empty(shape, dtype=float64).uniform_(low, high, generator=self)``."""
        count = math.prod(shape)
        if low == -high:
            # u * (high - low) + low rounded once is (2^53 u - 2^52) * (high - low) * 2^-53: the
            # integer is exact, so is the power of two, and one product rounds (nn.Linear's case).
            bits = (self.random64(count) & _MASK_53).astype(np.int64) - (1 << 52)
            symmetric: np.ndarray = (bits.astype(np.float64) * (high - low) * 2.0**-53).reshape(shape)
            return symmetric
        span, offset = Fraction(high - low), Fraction(low)
        values = [float(Fraction(x) * span + offset) for x in self.uniform(count).tolist()]
        return np.array(values, dtype=np.float64).reshape(shape)

    def randn(self, shape: tuple[int, ...]) -> np.ndarray:
        """``torch.randn(shape, generator=self, dtype=torch.float64)``."""
        count = math.prod(shape)
        if count >= 16:
            values = self._normal_fill(count)
        else:
            values = np.array([self._normal() for _ in range(count)], dtype=np.float64)
        return values.reshape(shape)

    # ------------------------------------------------------------------------------------ internals
    def _normal_fill(self, count: int) -> np.ndarray:
        data = self.uniform(count).tolist()
        for start in range(0, count - 15, 16):
            _box_muller_16(data, start)
        if count % 16:
            start = count - 16
            data[start:] = self.uniform(16).tolist()
            _box_muller_16(data, start)
        return np.array(data, dtype=np.float64)

    def _normal(self) -> float:
        if self._next_normal is not None:
            value, self._next_normal = self._next_normal, None
            return value
        u1, u2 = self.uniform(2).tolist()
        radius = math.sqrt(-2.0 * math.log1p(-u2))
        theta = _TWO_PI * u1
        self._next_normal = radius * math.sin(theta)
        return radius * math.cos(theta)


def _box_muller_16(data: list[float], start: int) -> None:
    """torch's ``normal_fill_16`` in place on data[start : start + 16] (mean 0, std 1)."""
    for j in range(start, start + 8):
        u1 = 1.0 - data[j]
        u2 = data[j + 8]
        radius = math.sqrt(-2.0 * math.log(u1))
        theta = _TWO_PI * u2
        data[j] = radius * math.cos(theta)
        data[j + 8] = radius * math.sin(theta)


def linear_init(generator: TorchGenerator, in_features: int, out_features: int) -> tuple[np.ndarray, ...]:
    """``nn.Linear(in_features, out_features, dtype=float64)``'s default init: (weight, bias).

    ``kaiming_uniform_(weight, a=sqrt(5))`` then ``uniform_(bias, -1/sqrt(fan_in), 1/sqrt(fan_in))``,
    with the bounds computed as torch computes them.
    """
    gain = math.sqrt(2.0 / (1 + math.sqrt(5) ** 2))
    bound = math.sqrt(3.0) * (gain / math.sqrt(in_features))
    weight = generator.uniform_((out_features, in_features), -bound, bound)
    bias_bound = 1 / math.sqrt(in_features)
    bias = generator.uniform_((out_features,), -bias_bound, bias_bound)
    return weight, bias
