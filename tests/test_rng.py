import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from advdrive.sim.rng import uniform

MASK = (1 << 64) - 1


def splitmix64_reference(state):
    """SplitMix64 as published (Steele, Lea, Flood 2014), in plain Python integers."""
    state = (state + 0x9E3779B97F4A7C15) & MASK
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return state, z ^ (z >> 31)


@settings(deadline=None)  # the first example may include the kernel's compile
@given(st.integers(0, MASK))
def test_kernel_stream_matches_the_reference(seed):
    streams = np.array([seed], dtype=np.uint64)
    state = seed
    for _ in range(3):
        state, z = splitmix64_reference(state)
        assert uniform(streams, 0) == (z >> 11) / 2**53
        assert int(streams[0]) == state


def test_uniform_is_roughly_uniform():
    streams = np.array([12345], dtype=np.uint64)
    draws = np.array([uniform(streams, 0) for _ in range(20000)])
    assert draws.min() >= 0.0 and draws.max() < 1.0
    counts, _ = np.histogram(draws, bins=10, range=(0, 1))
    assert np.all(np.abs(counts - 2000) < 200)
