"""Seeded, counter-based Gaussian noise for the compiled kernel.

Each sample is a pure function of ``(seed, counter)``: the SplitMix64 mixer
(Steele, Lea and Flood 2014) turns the counter into two independent uniforms, and
the Box-Muller transform into one standard normal. So a run's noise is the same
whatever the thread, the batch or the order it runs in, and a batch varies it by
the seed like any other parameter. The kernel numbers its samples by tick and
channel (:func:`sample_index`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TWO53 = 1.0 / 9007199254740992.0


@njit(inline="always", cache=True)
def splitmix64(x):
    """SplitMix64's finalizer of the uint64 ``x`` (Steele et al. 2014): a bijection that
    scrambles consecutive counters into independent-looking 64-bit words."""
    z = x + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True)
def standard_normal(seed, counter):
    """One N(0, 1) sample, a pure function of the integers ``seed`` and ``counter`` (>= 0):
    two uniforms in (0, 1] from SplitMix64 of ``(seed, 2 counter)`` and ``(seed,
    2 counter + 1)``, then Box-Muller ``sqrt(-2 ln u1) cos(2 pi u2)``."""
    base = splitmix64(np.uint64(seed)) + np.uint64(2) * np.uint64(counter)
    u1 = (float(splitmix64(base) >> _S11) + 1.0) * _TWO53
    u2 = float(splitmix64(base + np.uint64(1)) >> _S11) * _TWO53
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@njit(inline="always", cache=True)
def sample_index(tick, channel, n_channels):
    """The counter of channel ``channel`` (of ``n_channels``) at control tick ``tick``."""
    return tick * n_channels + channel


@njit(cache=True)
def normal_samples(seed, start, n, out):
    """``out[:n]`` = :func:`standard_normal` at counters ``start .. start + n - 1`` (for tests)."""
    for i in range(n):
        out[i] = standard_normal(seed, start + i)
