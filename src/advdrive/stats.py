"""Every statistic the package reports, in one place (Table 1, sweep summaries, ablations, claims).

- :class:`Rate`: a proportion of episodes with its 95% Wilson score interval;
- over seeds, as rliable (Agarwal et al., 2021) recommends for few runs: the mean and the
  interquartile mean (IQM), each with a 95% percentile bootstrap confidence interval over seeds
  (:func:`describe`);
- a policy's figures from its test results: per seed (:func:`seed_metrics`), over seeds
  (:func:`over_seeds`) and pooled over every episode of every seed (:func:`pooled`).

The bootstrap draws from a fixed RNG seed, so a summary is a pure function of the per-seed values:
rerunning it never moves an interval.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .sim.layout import OUTCOME_NAMES

OUTCOMES = tuple(name for name in OUTCOME_NAMES if name is not None)
METRICS = (*OUTCOMES, "speed")  # a policy's figures: outcome rates in %, and the mean speed in km/h

CONFIDENCE = 0.95
RESAMPLES = 10_000
BOOTSTRAP_SEED = 0

@dataclass
class Rate:
    """A proportion with its 95% Wilson score interval."""

    rate: float
    low: float
    high: float
    count: int
    n: int

    @classmethod
    def of(cls, count: int, n: int, z: float = 1.959963984540054) -> Rate:
        if n == 0:
            return cls(math.nan, math.nan, math.nan, 0, 0)
        p = count / n
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        return cls(p, max(0.0, centre - half), min(1.0, centre + half), count, n)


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


# ---- a policy's figures from its test results (EvaluationResult.to_dict() of each seed) --------------
def seed_metrics(evaluation: dict[str, Any]) -> dict[str, float]:
    """One test result's figures: outcome rates in % over its episodes, and the mean speed."""
    values = {o: 100.0 * evaluation["rates"][o]["rate"] for o in OUTCOMES}
    values["speed"] = float(evaluation["mean_speed_kmh"])
    return values


def over_seeds(evaluations: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Each metric per seed, with its mean and IQM over seeds and their bootstrap intervals: the
    spread between training runs, which pooling episodes hides."""
    per_seed = [seed_metrics(e) for e in evaluations]
    return {m: describe([v[m] for v in per_seed]) for m in METRICS}


def pooled(evaluations: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """One method's figures over all its test episodes (all seeds pooled) with 95% intervals (Wilson
    for rates, normal for the mean speed), the mean share of each chosen action, and :func:`over_seeds`."""
    outcomes = [o for e in evaluations for o in e["per_episode"]["outcome"]]
    speeds = np.array([v for e in evaluations for v in e["per_episode"]["mean_speed_kmh"]])
    n = len(outcomes)
    sem = speeds.std(ddof=1) / np.sqrt(n) if n > 1 else float("nan")
    row: dict[str, Any] = {"episodes": n, "seeds": len(evaluations)}
    for outcome in OUTCOMES:
        rate = Rate.of(outcomes.count(outcome), n)
        row[outcome] = {"rate": 100 * rate.rate, "low": 100 * rate.low, "high": 100 * rate.high}
    mean = float(speeds.mean())
    row["speed"] = {"rate": mean, "low": mean - 1.96 * sem, "high": mean + 1.96 * sem}
    shares = [e["chosen_actions"] for e in evaluations if e.get("chosen_actions")]
    if shares:
        row["chosen_actions"] = {k: float(np.mean([s[k] for s in shares])) for k in shares[0]}
    row["over_seeds"] = over_seeds(evaluations)
    return row
