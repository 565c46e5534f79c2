"""Every statistic the package reports, in one place (Table 1, sweep summaries, ablations, claims),
from SciPy: intervals, tests and bootstraps, including rliable's methods (Agarwal et al., 2021: the
IQM, probability of improvement, performance profiles, sample-efficiency curves), computed the same
way as rliable computes them (``tests/test_stats.py`` checks that they agree) and far faster.

- :class:`Rate`: a proportion of episodes with its 95% Wilson score interval;
- over training seeds (one value per seed): the mean with its Student t interval, which covers at its
  nominal 95% for normal data at any number of seeds (a percentile bootstrap over 3 seeds is just
  [min, max], over 5 it covers about 83%: ``tests/test_stats.py``), and the IQM with a percentile
  bootstrap (for reading; the claims rest on the tests);
- a comparison is a difference, its interval and a named test's p-value: :func:`compare_over_seeds`
  (Welch's t-test, and a permutation test beside it), :func:`compare_paired` (the same episodes for
  both: per seed the difference over shared episodes, then a t-test over seeds; and an exact McNemar
  test over all the pairs);
- many tests at once: :func:`holm`, Holm's step-down adjusted p-values over a family;
- a policy's figures from its test results: per seed (:func:`seed_metrics`), over seeds
  (:func:`over_seeds`) and pooled over every episode of every seed (:func:`pooled`).

Resampling draws from a fixed seed, so a summary is a pure function of its inputs.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats as st

from advdrive.sim.layout import OUTCOME_NAMES

OUTCOMES = tuple(name for name in OUTCOME_NAMES if name is not None)
METRICS = (*OUTCOMES, "speed")  # a policy's figures: outcome rates in %, and the mean speed in km/h
PERCENT = (0.0, 100.0)  # what a rate in % can be (its intervals are clipped to it)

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


def iqm(values: np.ndarray | Sequence[float], axis: int = -1) -> np.ndarray | float:
    """Interquartile mean (rliable's ``aggregate_iqm``): ``scipy.stats.trim_mean(x, 0.25)``, which trims
    whole values only (n = 1..3 gives the plain mean, n = 5 the mean of the middle 3)."""
    out = st.trim_mean(np.asarray(values, dtype=float), 0.25, axis=axis)
    return float(out) if np.ndim(out) == 0 else out


def mean_interval(values: Sequence[float], confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Student t interval of the mean over seeds (nan below two values; a point when all are equal)."""
    x = np.asarray(values, dtype=float)
    if x.size < 2:
        return math.nan, math.nan
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    low, high = st.t.interval(confidence, x.size - 1, loc=x.mean(), scale=st.sem(x))
    return float(low), float(high)


def iqm_interval(values: Sequence[float], confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Percentile bootstrap of the IQM over seeds (``scipy.stats.bootstrap``): for reading only, as it
    under-covers at a few seeds."""
    x = np.asarray(values, dtype=float)
    if x.size < 2 or np.all(x == x[0]):
        return (float(x[0]), float(x[0])) if x.size else (math.nan, math.nan)
    res = st.bootstrap((x,), iqm, confidence_level=confidence, n_resamples=RESAMPLES, method="percentile",
                       random_state=np.random.default_rng(BOOTSTRAP_SEED), vectorized=True)
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def describe(values: Sequence[float], bounds: tuple[float, float] | None = None) -> dict[str, Any]:
    """Mean over seeds with its Student t interval, the IQM with its bootstrap interval, the values;
    ``bounds`` clips the intervals to what the metric can be (a rate: 0 to 100)."""
    x = [float(v) for v in values]
    if not x:
        nan = math.nan
        return {"n": 0, "mean": nan, "mean_low": nan, "mean_high": nan, "iqm": nan, "iqm_low": nan,
                "iqm_high": nan, "per_seed": []}
    lo, hi = bounds or (-math.inf, math.inf)
    mean_low, mean_high = (_bounded(v, lo, hi) for v in mean_interval(x))
    iqm_low, iqm_high = (_bounded(v, lo, hi) for v in iqm_interval(x))
    return {"n": len(x), "mean": float(np.mean(x)), "mean_low": mean_low, "mean_high": mean_high,
            "iqm": float(iqm(x)), "iqm_low": iqm_low, "iqm_high": iqm_high, "per_seed": x}


def _bounded(value: float, lo: float, hi: float) -> float | None:
    """Clipped to the metric's range; None where there is no interval (one seed), which JSON can hold."""
    return None if math.isnan(value) else float(np.clip(value, lo, hi))


def format_rate_bound(x: float) -> str:
    """A rate's bound in %, to 0.1, or finer where 0.1 would round a bound within 0.1 of 0 or 100 onto it: the
    exact upper bound of 0 collisions in 10,000 episodes prints as 0.037, not as a zero-width 0.0."""
    if 1e-9 < x < 0.1:  # (a bound 1e-17 off 0 or 100 is rounding, and prints as 0.0 or 100.0)
        return f"{x:.2g}"
    return f"{x:.3f}" if 99.9 < x < 100.0 - 1e-9 else f"{x:.1f}"


def format_mean(d: dict[str, Any], digits: int = 1) -> str:
    """``"12.3 [10.1, 14.5]"`` (mean [95% t interval over seeds]), or the mean alone for one seed."""
    if d["n"] == 0:
        return "—"
    if d["mean_low"] is None:
        return f"{d['mean']:.{digits}f}"
    return f"{d['mean']:.{digits}f} [{d['mean_low']:.{digits}f}, {d['mean_high']:.{digits}f}]"


# ---- comparisons: a difference, its interval, a named test and its p-value -----------------------
def compare_over_seeds(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """``mean(a) - mean(b)`` over independent training seeds: Welch's t interval and two-sided p-value,
    and a permutation test's p-value beside it (no normality assumed)."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    out = {"difference": float(x.mean() - y.mean()), "n": [int(x.size), int(y.size)],
           "test": "Welch's t-test over training seeds (two-sided)"}
    if x.size < 2 or y.size < 2 or (np.all(x == x[0]) and np.all(y == y[0])):
        return {**out, "low": math.nan, "high": math.nan, "p": math.nan, "p_permutation": math.nan}
    with warnings.catch_warnings():  # nearly equal values: scipy warns of precision, the p-value is right
        warnings.simplefilter("ignore", RuntimeWarning)
        welch = st.ttest_ind(x, y, equal_var=False)
        interval = welch.confidence_interval(CONFIDENCE)
    permutation = st.permutation_test((x, y), lambda u, v, axis: np.mean(u, axis) - np.mean(v, axis),
                                      n_resamples=RESAMPLES, vectorized=True,
                                      random_state=np.random.default_rng(BOOTSTRAP_SEED))
    return {**out, "low": float(interval.low), "high": float(interval.high), "p": float(welch.pvalue),
            "p_permutation": float(permutation.pvalue)}


def interaction_over_seeds(a1: Sequence[float], a2: Sequence[float], b1: Sequence[float],
                           b2: Sequence[float]) -> dict[str, Any]:
    """``(mean(a1) - mean(a2)) - (mean(b1) - mean(b2))`` over four independent groups of training seeds (how
    much more one method changes than another between two settings): the t interval and two-sided p-value
    with Welch-Satterthwaite degrees of freedom, the four groups' variances unpooled (Welch's test when a
    contrast of two groups)."""
    groups = [np.asarray(g, dtype=float) for g in (a1, a2, b1, b2)]
    means = [g.mean() for g in groups]
    out = {"difference": float((means[0] - means[1]) - (means[2] - means[3])), "n": [int(g.size) for g in groups],
           "test": "t-test of the interaction, Welch-Satterthwaite df over the four groups of seeds (two-sided)"}
    if any(g.size < 2 for g in groups):
        return {**out, "low": math.nan, "high": math.nan, "p": math.nan}
    parts = [g.var(ddof=1) / g.size for g in groups]
    se = math.sqrt(sum(parts))
    if se == 0:
        return {**out, "low": math.nan, "high": math.nan, "p": math.nan}
    df = sum(parts) ** 2 / sum(v ** 2 / (g.size - 1) for v, g in zip(parts, groups, strict=True) if v > 0)
    half = float(st.t.ppf(0.5 + CONFIDENCE / 2, df)) * se
    p = float(2 * st.t.sf(abs(out["difference"]) / se, df))
    return {**out, "low": out["difference"] - half, "high": out["difference"] + half, "p": p, "df": float(df)}


def mcnemar(a: Sequence[bool], b: Sequence[bool]) -> dict[str, Any]:
    """Exact McNemar test on paired outcomes (the same episodes): a binomial test on the discordant pairs."""
    x, y = np.asarray(a, dtype=bool), np.asarray(b, dtype=bool)
    only_a, only_b = int(np.sum(x & ~y)), int(np.sum(~x & y))
    p = st.binomtest(only_a, only_a + only_b, 0.5).pvalue if only_a + only_b else 1.0
    return {"pairs": int(x.size), "only_a": only_a, "only_b": only_b, "p": float(p),
            "test": "exact McNemar test on the shared episodes (two-sided)"}


def compare_paired(a_by_seed: Sequence[Sequence[bool]], b_by_seed: Sequence[Sequence[bool]]) -> dict[str, Any]:
    """``rate(a) - rate(b)`` in % where both drove the same episodes, seed by seed (``b`` may be one run,
    a planner's, that every seed of ``a`` is set against). Per seed the difference over the shared
    episodes; over seeds its mean, Student t interval and one-sample t-test (the headline: it holds for
    new training seeds); and the exact McNemar test over all the pairs (the episodes' own evidence)."""
    a = [np.asarray(s, dtype=bool) for s in a_by_seed]
    b = [np.asarray(s, dtype=bool) for s in b_by_seed]
    b = b * len(a) if len(b) == 1 else b
    if len(a) != len(b) or any(x.shape != y.shape for x, y in zip(a, b, strict=True)):
        raise ValueError("paired comparisons need the same episodes on both sides")
    per_seed = [100.0 * (x.mean() - y.mean()) for x, y in zip(a, b, strict=True)]
    low, high = mean_interval(per_seed)
    with warnings.catch_warnings():  # nearly equal differences: scipy warns of precision, the p-value is right
        warnings.simplefilter("ignore", RuntimeWarning)
        p = st.ttest_1samp(per_seed, 0.0).pvalue if len(per_seed) > 1 and np.ptp(per_seed) > 0 else math.nan
    return {"difference": float(np.mean(per_seed)), "low": low, "high": high, "p": float(p), "per_seed": per_seed,
            "test": "paired over the shared episodes, t-test over training seeds (two-sided)",
            "mcnemar": mcnemar(np.concatenate(a), np.concatenate(b))}


def shared_episodes(evaluations: Sequence[dict[str, Any]]) -> bool:
    """Whether every evaluation drove the same episodes (their per-episode env seeds; results written
    before issue 18 have none)."""
    seeds_of = [e["per_episode"].get("seed") for e in evaluations]
    return all(s is not None and s == seeds_of[0] for s in seeds_of)


def compare_learners(a_by_seed: Sequence[Sequence[bool]], b_by_seed: Sequence[Sequence[bool]]) -> dict[str, Any]:
    """``rate(a) - rate(b)`` in % for two learners whose independent training seeds all drove the same
    episodes: Welch's test over the per-seed rates (the shared episodes cancel from the difference, so
    pairing seed with seed would only cost degrees of freedom), and the exact McNemar test over the
    pairs beside it (seed s of each, the episodes' own evidence)."""
    a = [np.asarray(s, dtype=bool) for s in a_by_seed]
    b = [np.asarray(s, dtype=bool) for s in b_by_seed]
    out = compare_over_seeds([100.0 * x.mean() for x in a], [100.0 * y.mean() for y in b])
    if len(a) == len(b) and all(x.shape == y.shape for x, y in zip(a, b, strict=True)):
        out["mcnemar"] = mcnemar(np.concatenate(a), np.concatenate(b))
    return out


def compare_to_rate(a: Sequence[float], rate: float) -> dict[str, Any]:
    """``mean(a) - rate`` where ``rate`` is one run's (a planner's) and the episodes are not shared: the
    Student t interval and one-sample t-test over ``a``'s training seeds (the planner's own sampling
    error, a Wilson interval of a few points over 1,000 episodes, is not in it)."""
    x = np.asarray(a, dtype=float)
    out = {"difference": float(x.mean() - rate), "n": [int(x.size), 1],
           "test": "one-sample t-test over training seeds against the planner's rate (episodes not shared)"}
    if x.size < 2 or np.ptp(x) == 0:
        return {**out, "low": math.nan, "high": math.nan, "p": math.nan}
    low, high = mean_interval(x - rate)
    return {**out, "low": low, "high": high, "p": float(st.ttest_1samp(x, rate).pvalue)}


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm's (1979) step-down adjusted p-values for a family of tests, in the order given: the i-th smallest
    of m becomes ``max over j <= i of min(1, (m - j + 1) * p_(j))``, so they keep the raw p-values' order, are
    at least as large, and are capped at 1; rejecting where the adjusted p < alpha holds the family-wise error
    at alpha. A NaN (no test possible) counts in m as p = 1 and stays NaN. (``scipy.stats
    .false_discovery_control`` is Benjamini-Hochberg's, which controls the false discovery rate instead.)"""
    p = np.asarray(pvalues, dtype=float)
    if p.ndim != 1:
        raise ValueError("holm takes one family of p-values, a 1-D sequence")
    m = p.size
    order = np.argsort(np.where(np.isnan(p), 1.0, p), kind="stable")
    stepped = np.maximum.accumulate((m - np.arange(m)) * np.where(np.isnan(p), 1.0, p)[order])
    adjusted = np.empty(m)
    adjusted[order] = np.minimum(stepped, 1.0)
    return np.where(np.isnan(p), np.nan, adjusted)


def probability_of_improvement(a: Sequence[float], b: Sequence[float]) -> float:
    """P(a seed of ``a`` scores above a seed of ``b``), ties counting half (rliable's, Agarwal et al. 2021)."""
    return float(st.mannwhitneyu(a, b).statistic / (len(a) * len(b)))


def _improvement(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    x, y = np.moveaxis(x, axis, -1), np.moveaxis(y, axis, -1)
    above = (x[..., :, None] > y[..., None, :]).mean(axis=(-2, -1))
    tied = (x[..., :, None] == y[..., None, :]).mean(axis=(-2, -1))
    return above + 0.5 * tied


def probability_of_improvement_interval(a: Sequence[float], b: Sequence[float]) -> dict[str, Any]:
    """:func:`probability_of_improvement` with its 95% stratified-bootstrap interval: each method's seeds
    resampled on their own, as rliable's ``StratifiedBootstrap`` does, here by ``scipy.stats.bootstrap``
    (rliable's arch-based loop takes about 20 s per comparison at 2,000 resamples, this well under one)."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    value = probability_of_improvement(x, y)
    if x.size < 2 or y.size < 2:
        return {"value": value, "interval": [math.nan, math.nan]}
    with warnings.catch_warnings():  # a degenerate resample distribution (all 0 or 1) warns; the interval is a point
        warnings.simplefilter("ignore")
        res = st.bootstrap((x, y), _improvement, n_resamples=RESAMPLES, method="percentile", vectorized=True,
                           confidence_level=CONFIDENCE, random_state=np.random.default_rng(BOOTSTRAP_SEED))
    low, high = res.confidence_interval.low, res.confidence_interval.high
    if not np.isfinite(low):
        low = high = value
    return {"value": value, "interval": [float(low), float(high)]}


# ---- a policy's figures from its test results (EvaluationResult.to_dict() of each seed) --------------
def seed_metrics(evaluation: dict[str, Any]) -> dict[str, float]:
    """One test result's figures: outcome rates in % over its episodes, and the mean speed."""
    values = {o: 100.0 * evaluation["rates"][o]["rate"] for o in OUTCOMES}
    values["speed"] = float(evaluation["mean_speed_kmh"])
    return values


def over_seeds(evaluations: Sequence[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Each metric per seed, with its mean (Student t interval) and IQM over seeds: the
    spread between training runs, which pooling episodes hides."""
    per_seed = [seed_metrics(e) for e in evaluations]
    return {m: describe([v[m] for v in per_seed], None if m == "speed" else PERCENT) for m in METRICS}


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


# ---- curves and profiles over training seeds, with bootstrap bands (rliable's methods, by SciPy) -------
def sample_efficiency(curves: dict[str, np.ndarray]) -> dict[str, dict[str, np.ndarray]]:
    """Per method, a score at each point of training (``(seeds, points)`` arrays, one row per training
    seed) -> the IQM over seeds at each point and its 95% bootstrap band over seeds (rliable's
    sample-efficiency curve; with one task its stratified bootstrap is a bootstrap over runs)."""
    out = {}
    for method, scores in curves.items():
        scores = np.asarray(scores, dtype=float)
        bands = np.array([iqm_interval(scores[:, i]) for i in range(scores.shape[1])]).reshape(-1, 2)
        out[method] = {"iqm": np.asarray(iqm(scores, axis=0)), "low": bands[:, 0], "high": bands[:, 1]}
    return out


def performance_profile(scores: dict[str, Sequence[float]], taus: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
    """Per method, the share of its runs scoring above each threshold in ``taus`` (a run's score: one
    value per training seed), with its 95% bootstrap band over runs (rliable's performance profile:
    ``tests/test_stats.py`` checks the two agree)."""
    taus = np.asarray(taus, dtype=float)

    def share_above(x: np.ndarray, axis: int = -1) -> np.ndarray:
        x = np.moveaxis(x, axis, -1)
        return np.moveaxis((x[..., None, :] > taus[:, None]).mean(axis=-1), -1, 0)  # thresholds first

    out = {}
    for method, values in scores.items():
        x = np.asarray(values, dtype=float)
        share = share_above(x)
        low, high = share, share
        if x.size > 1 and np.ptp(x) > 0:
            res = st.bootstrap((x,), share_above, n_resamples=RESAMPLES, method="percentile", vectorized=True,
                               confidence_level=CONFIDENCE, random_state=np.random.default_rng(BOOTSTRAP_SEED))
            low, high = res.confidence_interval.low, res.confidence_interval.high
        out[method] = {"share": share, "low": np.asarray(low), "high": np.asarray(high)}
    return out
