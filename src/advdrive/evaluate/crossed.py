"""Comparisons that count both random samples of a test: the training seeds and the test episodes.

Every method meets the same test episodes (episode i of a split is the same for every method and seed), so
an agent's outcomes form a crossed design, a matrix of training seeds x episodes (one row per seed, one
column per episode, a 0/1 collision or success indicator in each cell), and a planner's is one row. A
t-test over seeds (:mod:`.stats`) treats the episodes as fixed: it answers "on these episodes". The
functions here answer "on episodes like these" too, by resampling both.

- :func:`compare_agents`: ``rate(a) - rate(b)`` in % for two agents whose independent training seeds all
  drove the same episodes (``a``: seeds_a x E, ``b``: seeds_b x E);
- :func:`compare_to_planner`: ``rate(a) - rate(planner)`` in %, the planner one outcome per episode;
- :func:`compare`: either (a planner is a matrix of one row): the difference, its 95% interval and a
  two-sided p-value from a two-way ("pigeonhole") bootstrap (Owen 2007, "The pigeonhole bootstrap",
  Ann. Appl. Stat. 1(2), 386-411): each resample draws each side's seeds with replacement, independently
  (their training runs are independent), and one draw of the episodes with replacement that both sides
  share (the pairing is kept: a hard episode drawn twice is hard for both);
- :func:`variance_components` and :func:`difference_variance`: the analytic crossed random-effects
  variance (ANOVA estimators of the seed, episode and seed x episode components, Brennan 2001,
  "Generalizability theory"), the cross-check of the bootstrap's standard error.

**The small-sample correction.** The interval is ``difference ± t(0.975, df) * se``, ``se`` the standard
deviation of the bootstrap differences and ``df`` the fewest seeds of a side with more than one, minus 1;
the p-value is the same t's, ``2 * t.sf(|difference| / se, df)``, so p < 0.05 exactly where the interval
leaves out 0. Why this one: a bootstrap over n seeds spreads like the seeds' plug-in variance ((n - 1) / n
of the unbiased one) and its percentile interval is [min, max] at 3 seeds, so it under-covers at the 3-10
seeds papers use (``tests/test_stats.py``); the seed component is the one estimated from few units, with
``n - 1`` degrees of freedom, while the episode component comes from hundreds of episodes and is nearly
known. The degrees of freedom of the whole (Satterthwaite's) lie between the fewest seeds' ``n - 1`` and
many hundreds, and estimating where needs the components' shares, which at 3-5 seeds are themselves poorly
known; the lower bound is the safe choice. It is conservative where the episodes dominate (t(9) = 2.26
against 1.96 at 10 seeds), as the pigeonhole bootstrap is itself: no bootstrap of a crossed design is exact
(McCullagh 2000, Bernoulli 6, 285-301), and this one errs upward (Owen 2007; Owen and Eckles 2012 call it
"mildly conservative"). For the mean of one S x E matrix its variance is exactly ``(S-1)/S * v_rows / S +
(E-1)/E * v_cols / E + (S-1)(E-1)/(SE) * MS_residual / (SE)``, ``v_rows`` and ``v_cols`` the variances of the
row and column means, each of which carries the seed x episode term once more: it counts that term about
three times where the ANOVA estimate (:func:`difference_variance`) counts it once. Where that term dominates
(two agents with no seed-to-seed spread, their shared episodes cancelling) the standard error is up to
about sqrt(3) too large; on the simulated data of ``tests/test_crossed.py`` it is 4-8% too large (the test
measures the coverage), on the headline runs' test outcomes (results/headline) 0-14% above the ANOVA one.
A bootstrap-t would need a standard error inside each resample; this needs none.

**Edge cases.** One seed on a side: nothing of that side's seed-to-seed spread can be known, and the result
says so (``counts``); with one seed on both sides (or an agent of one seed against a planner) the interval
counts the episodes only, with ``df = episodes - 1``, and speaks of that one trained model. No spread at all
in the resamples (every cell of each side equal, say): the interval is the point, and a non-zero difference
gets ``p = 1 / (resamples + 1)``, the smallest a bootstrap of that many resamples can give, finite and not
NaN. Equal means (identical sides among them) give ``p = 1``.

Resampling draws from a seeded numpy ``Generator``, vectorised: per resample the counts of each seed and
episode drawn, and the resampled mean a weighted sum of the matrix (10 x 1,000 against 10 x 1,000 at 5,000
resamples takes about 0.1 s).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import stats as st

from advdrive.evaluate.stats import BOOTSTRAP_SEED, CONFIDENCE

RESAMPLES = 5_000
CHUNK = 500  # resamples drawn at once (the episode counts: CHUNK x episodes floats)
PERCENT = 100.0


def _matrix(x: Any, name: str) -> np.ndarray:
    """Outcomes as a float (seeds, episodes) matrix; one row (a planner's, or one seed) may come 1-D."""
    m = np.asarray(x, dtype=float)
    m = m[None, :] if m.ndim == 1 else m
    if m.ndim != 2 or m.shape[0] == 0 or m.shape[1] == 0:
        raise ValueError(f"{name}: outcomes must be a non-empty seeds x episodes matrix, got shape {np.shape(x)}")
    if not np.all(np.isfinite(m)):
        raise ValueError(f"{name}: outcomes must be finite")
    return m


def _pair(a: Any, b: Any) -> tuple[np.ndarray, np.ndarray]:
    x, y = _matrix(a, "a"), _matrix(b, "b")
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"crossed comparisons need the same episodes on both sides: {x.shape[1]} and "
                         f"{y.shape[1]} episodes")
    return x, y


def _counts(rng: np.random.Generator, rows: int, n: int) -> np.ndarray:
    """``rows`` draws of ``n`` indices out of ``n`` with replacement, as counts: a (rows, n) float matrix."""
    if n == 1:
        return np.ones((rows, 1))
    idx = rng.integers(0, n, size=(rows, n)) + n * np.arange(rows)[:, None]
    return np.bincount(idx.ravel(), minlength=rows * n).reshape(rows, n).astype(float)


def pigeonhole(a: Any, b: Any, resamples: int = RESAMPLES, seed: int | np.random.Generator = BOOTSTRAP_SEED,
               resample_seeds: bool = True, resample_episodes: bool = True) -> np.ndarray:
    """The bootstrap differences ``mean(a*) - mean(b*)`` (in the outcomes' units), one per resample: each
    side's seeds drawn with replacement on their own, the episodes drawn once per resample for both sides.
    ``resample_seeds`` / ``resample_episodes`` switch one factor off (the seed-only and episode-only
    bootstraps, for reading what each contributes)."""
    x, y = _pair(a, b)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    (sa, episodes), sb = x.shape, y.shape[0]
    out = np.empty(resamples)
    for start in range(0, resamples, CHUNK):
        rows = min(CHUNK, resamples - start)
        we = _counts(rng, rows, episodes) if resample_episodes else np.ones((rows, episodes))
        wa = _counts(rng, rows, sa) if resample_seeds else np.ones((rows, sa))
        wb = _counts(rng, rows, sb) if resample_seeds else np.ones((rows, sb))
        # per resample and seed, its outcomes summed over the drawn episodes, then weighted by the drawn seeds
        # (einsum's own loop, not BLAS: OpenBLAS threads thrash on a busy machine, 5x slower here)
        mean_a = np.einsum("rs,rs->r", np.einsum("re,se->rs", we, x), wa) / (sa * episodes)
        mean_b = np.einsum("rs,rs->r", np.einsum("re,se->rs", we, y), wb) / (sb * episodes)
        out[start:start + rows] = mean_a - mean_b
    return out


def compare(a: Any, b: Any, resamples: int = RESAMPLES, confidence: float = CONFIDENCE,
            seed: int | np.random.Generator = BOOTSTRAP_SEED, scale: float = PERCENT,
            rates: bool = True) -> dict[str, Any]:
    """``mean(a) - mean(b)`` (times ``scale``: in % for 0/1 outcomes) where both are seeds x episodes
    matrices over the same episodes (``b`` one row, or 1-D, for a planner): the pigeonhole bootstrap's
    standard error, the interval ``difference ± t * se`` and the two-sided p-value of the same t with the
    fewest seeds (of a side with more than one) minus 1 degrees of freedom, or episodes - 1 where no side
    has two seeds (see the module's docstring). Returns a dict: ``difference``, ``low``, ``high``, ``p``,
    ``se``, ``df``, ``se_analytic`` (:func:`difference_variance`'s), ``n`` (seeds per side), ``episodes``,
    ``resamples``, ``counts`` (what the interval counts, in words), ``test``. ``rates``: the outcomes are 0/1,
    so the interval is kept within what a difference of rates can be (False for a mean speed, say)."""
    planner = np.ndim(b) == 1
    x, y = _pair(a, b)
    (sa, episodes), sb = x.shape, y.shape[0]
    difference = float(x.mean() - y.mean())
    boot = pigeonhole(x, y, resamples, seed)
    se = float(boot.std(ddof=1)) if resamples > 1 else math.nan
    several = [n for n in (sa, sb) if n > 1]
    df = float(min(several) - 1) if several else float(max(episodes - 1, 1))
    if planner:
        counts = ("a's training seeds and the test episodes (the planner's rate varies with the episodes only)"
                  if sa > 1 else "test episodes only (a's one trained model: not new training seeds)")
    elif several:
        one = "a" if sa == 1 else "b" if sb == 1 else None
        other = "b" if one == "a" else "a"
        counts = ("training seeds and test episodes" if one is None else
                  f"{other}'s training seeds and the test episodes ({one}'s one run: its seed-to-seed spread "
                  "is not counted)")
    else:
        counts = "test episodes only (one seed a side: these trained models, not new training seeds)"
    if se > 0 and math.isfinite(se):
        half = float(st.t.ppf(0.5 + confidence / 2, df)) * se
        low, high = difference - half, difference + half
        p = float(2 * st.t.sf(abs(difference) / se, df))
    else:  # no spread in any resample: the interval is the point
        low = high = difference
        p = 1.0 if difference == 0 else 1.0 / (resamples + 1)
    lo, hi = (-abs(scale), abs(scale)) if rates else (-math.inf, math.inf)  # what a difference of rates can be
    return {"difference": scale * difference, "low": float(np.clip(scale * low, lo, hi)),
            "high": float(np.clip(scale * high, lo, hi)), "p": p, "se": abs(scale) * se, "df": df,
            "se_analytic": abs(scale) * difference_variance(x, y)["se"], "n": [int(sa), int(sb)],
            "episodes": int(episodes), "resamples": int(resamples), "counts": counts,
            "test": "two-way (pigeonhole) bootstrap over training seeds and shared test episodes, "
                    f"t({df:g}) on its standard error (two-sided)"}


def compare_agents(a: Any, b: Any, **kwargs: Any) -> dict[str, Any]:
    """Agent ``a`` (seeds_a x E) against agent ``b`` (seeds_b x E, the same E episodes, its seeds
    independent of ``a``'s): :func:`compare`."""
    if np.ndim(a) != 2 or np.ndim(b) != 2:
        raise ValueError("compare_agents takes two seeds x episodes matrices (a planner: compare_to_planner)")
    return compare(a, b, **kwargs)


def compare_to_planner(a: Any, planner: Any, **kwargs: Any) -> dict[str, Any]:
    """Agent ``a`` (seeds x E) against a planner's one outcome per episode (E, the same episodes):
    :func:`compare`, the planner's rate varying with the episodes only."""
    if np.ndim(a) != 2 or np.ndim(planner) != 1:
        raise ValueError("compare_to_planner takes a seeds x episodes matrix and the planner's outcomes per episode")
    return compare(a, planner, **kwargs)


def rate(matrix: Any, scale: float = PERCENT, **kwargs: Any) -> dict[str, Any]:
    """One method's mean (times ``scale``: in % for 0/1 outcomes; 1 for a speed) over a seeds x episodes matrix,
    with its 95% interval counting both the training seeds and the episodes (a planner's row, or one seed's: the
    episodes).
    Where every outcome is 0 or every one is 1, no resample varies and the bootstrap's interval has no width; the
    interval is then the exact (Clopper-Pearson) one of that many outcomes, as if each were independent: 0
    collisions in 10 x 1,000 episodes gives [0, 0.037]. Returns ``mean``, ``low``, ``high``, ``seeds``,
    ``episodes``."""
    x = _matrix(matrix, "matrix")
    binary = bool(np.all((x == 0) | (x == 1)))
    found = compare(x, np.zeros(x.shape[1]), scale=scale, rates=binary, **kwargs)  # against 0: the mean's own
    low, high = found["low"], found["high"]
    if binary and np.all(x == x.flat[0]):
        exact = st.binomtest(int(x.sum()), int(x.size)).proportion_ci(CONFIDENCE, method="exact")
        low, high = scale * exact.low, scale * exact.high
    elif binary:
        low, high = max(low, 0.0), min(high, scale)
    return {"mean": found["difference"], "low": low, "high": high, "seeds": int(x.shape[0]),
            "episodes": int(x.shape[1])}


# ---- the analytic crossed random-effects variance (ANOVA estimators), the bootstrap's cross-check -------
def variance_components(y: Any) -> dict[str, Any]:
    """The two-way crossed random-effects model ``y[s, e] = mu + seed[s] + episode[e] + (seed x
    episode)[s, e]`` fitted to one seeds x episodes matrix by the ANOVA (expected mean squares) estimators:
    ``seed = (MS_seeds - MS_residual) / E``, ``episode = (MS_episodes - MS_residual) / S``,
    ``seed_x_episode = MS_residual`` (with one cell per pair the interaction and the Bernoulli noise are
    one component), negative estimates set to 0. ``variance_of_mean`` is ``seed / S + episode / E +
    seed_x_episode / (S E)``. In the outcomes' units (a rate: a proportion, not %); a component with no
    replication to estimate it from (one seed, or one episode) is NaN and left out of the variance (with one
    seed, the row's spread over episodes is all "episode")."""
    m = _matrix(y, "y")
    seeds, episodes = m.shape
    grand = m.mean()
    row, col = m.mean(axis=1), m.mean(axis=0)
    ms_seed = episodes * np.sum((row - grand) ** 2) / (seeds - 1) if seeds > 1 else math.nan
    ms_episode = seeds * np.sum((col - grand) ** 2) / (episodes - 1) if episodes > 1 else math.nan
    resid = m - row[:, None] - col[None, :] + grand
    ms_resid = np.sum(resid ** 2) / ((seeds - 1) * (episodes - 1)) if seeds > 1 and episodes > 1 else math.nan
    if seeds > 1 and episodes > 1:
        seed_c = max(0.0, (ms_seed - ms_resid) / episodes)
        episode_c = max(0.0, (ms_episode - ms_resid) / seeds)
        inter = float(ms_resid)
        var = seed_c / seeds + episode_c / episodes + inter / (seeds * episodes)
    elif seeds == 1:  # one row: its spread over episodes, the seed unknown
        seed_c, inter = math.nan, math.nan
        episode_c = float(np.var(m[0], ddof=1)) if episodes > 1 else math.nan
        var = episode_c / episodes if episodes > 1 else math.nan
    else:  # one episode: the seeds' spread
        episode_c, inter = math.nan, math.nan
        seed_c = float(np.var(m[:, 0], ddof=1))
        var = seed_c / seeds
    return {"mean": float(grand), "seeds": int(seeds), "episodes": int(episodes), "seed": float(seed_c),
            "episode": float(episode_c), "seed_x_episode": float(inter), "variance_of_mean": float(var)}


def difference_variance(a: Any, b: Any) -> dict[str, Any]:
    """The analytic variance of ``mean(a) - mean(b)`` under the crossed model, the sides' seeds independent
    and their episodes shared: ``seed_a / S_a + seed_b / S_b + var_e(d) / E``, where ``seed_*`` are
    :func:`variance_components`' seed components (a side of one seed or a planner adds none) and
    ``d[e] = mean over seeds of a[:, e] - of b[:, e]``, whose variance over episodes holds the episode
    effects of the difference (what the pairing does not cancel) and both sides' seed x episode terms.
    Unbiased but for the truncation of negative components at 0. Returns ``variance``, ``se``, its three
    parts (``seed_a``, ``seed_b``, ``episode``: shares of ``variance``), ``episode_correlation`` (of the two
    sides' per-episode means: how much the pairing removes) and each side's ``components``; in the outcomes'
    units (a proportion, not %)."""
    x, y = _pair(a, b)
    episodes = x.shape[1]
    ca, cb = variance_components(x), variance_components(y)
    seed_a = ca["seed"] / ca["seeds"] if ca["seeds"] > 1 and episodes > 1 else 0.0
    seed_b = cb["seed"] / cb["seeds"] if cb["seeds"] > 1 and episodes > 1 else 0.0
    col_a, col_b = x.mean(axis=0), y.mean(axis=0)
    episode = float(np.var(col_a - col_b, ddof=1)) / episodes if episodes > 1 else 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = float(np.corrcoef(col_a, col_b)[0, 1]) if episodes > 1 and np.ptp(col_a) > 0 and np.ptp(col_b) > 0 \
            else math.nan
    variance = seed_a + seed_b + episode
    return {"variance": float(variance), "se": float(math.sqrt(variance)), "seed_a": float(seed_a),
            "seed_b": float(seed_b), "episode": float(episode), "episode_correlation": corr,
            "components": {"a": ca, "b": cb}}
