"""Per-env random stream for the numba kernels.

Why not NumPy's Generator: numba's ``np.random`` is one stream per thread, so envs stepped in a
``prange`` would share it and a batched env could not reproduce N single envs with the same
seeds. Each env therefore owns one uint64 of state advanced by SplitMix64 (Steele et al., 2014;
the seeding generator of Java's SplittableRandom and of xoshiro): tiny, fast, and statistically
sound for simulation. Seeds come from Gymnasium's ``np_random`` (PCG64), see ``draw_stream_seed``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30, _S27, _S31, _S11 = np.uint64(30), np.uint64(27), np.uint64(31), np.uint64(11)
_TO_UNIT = 1.0 / 9007199254740992.0  # 2**-53


@njit(cache=True, inline="always")
def uniform(rng, e):
    """Next float in [0, 1) from env ``e``'s stream (advances ``rng[e]``)."""
    s = rng[e] + _GOLDEN
    rng[e] = s
    z = (s ^ (s >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    return float(z >> _S11) * _TO_UNIT


def draw_stream_seed(np_random: np.random.Generator) -> np.uint64:
    """A stream state drawn from a Gymnasium ``np_random`` generator."""
    return np.uint64(np_random.integers(0, 2**64, dtype=np.uint64))
