"""Statistics over seeds, as rliable (Agarwal et al., 2021) recommends for few runs: the mean and the
interquartile mean (IQM), each with a 95% percentile bootstrap confidence interval over seeds.

Everything is numpy only (no scipy). The bootstrap draws from a fixed RNG seed, so a summary is a pure
function of the per-seed values: rerunning it never moves an interval.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

CONFIDENCE = 0.95
RESAMPLES = 10_000
BOOTSTRAP_SEED = 0

# A statistic maps an array to its value along ``axis`` (the bootstrap passes a (resamples, n) array).
Statistic = Callable[..., Any]


def mean(values: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(values, axis=axis)


def iqm(values: np.ndarray | Sequence[float], axis: int = -1) -> np.ndarray | float:
    """Interquartile mean: drop ``floor(n / 4)`` values at each end, average the rest.

    This is rliable's ``aggregate_iqm``, i.e. ``scipy.stats.trim_mean(x, proportiontocut=0.25)``,
    which trims whole values only (so n = 1..3 gives the plain mean, n = 5 the mean of the middle 3)."""
    x = np.sort(np.asarray(values, dtype=float), axis=axis)
    n = x.shape[axis]
    cut = int(0.25 * n)
    middle = np.take(x, np.arange(cut, n - cut), axis=axis)
    out = np.mean(middle, axis=axis)
    return float(out) if np.ndim(out) == 0 else out


def bootstrap_ci(values: Sequence[float] | np.ndarray, statistic: Statistic = mean, *, confidence: float = CONFIDENCE,
                 resamples: int = RESAMPLES, seed: int = BOOTSTRAP_SEED) -> tuple[float, float]:
    """Percentile bootstrap interval of ``statistic`` over the values (one per seed).

    Draws ``resamples`` samples of n values with replacement, takes the statistic of each, and returns
    the (1 - confidence) / 2 and (1 + confidence) / 2 percentiles (numpy's linear interpolation).
    One value, or all values equal, gives the point itself."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return math.nan, math.nan
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    rng = np.random.default_rng(seed)  # the same draws for every call with the same n: order-independent
    draws = statistic(x[rng.integers(0, x.size, size=(resamples, x.size))], axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(draws, [tail, 100 - tail])
    return float(low), float(high)


def describe(values: Sequence[float]) -> dict[str, Any]:
    """Mean and IQM over seeds, each with its bootstrap interval, and the values themselves."""
    x = [float(v) for v in values]
    if not x:
        nan = math.nan
        return {"n": 0, "mean": nan, "mean_low": nan, "mean_high": nan, "iqm": nan, "iqm_low": nan,
                "iqm_high": nan, "per_seed": []}
    mean_low, mean_high = bootstrap_ci(x, mean)
    iqm_low, iqm_high = bootstrap_ci(x, iqm)
    return {"n": len(x), "mean": float(np.mean(x)), "mean_low": mean_low, "mean_high": mean_high,
            "iqm": float(iqm(x)), "iqm_low": iqm_low, "iqm_high": iqm_high, "per_seed": x}
