"""Honest statistics across seeds: interquartile mean, bootstrap intervals, probability of improvement.

Following Agarwal et al. (2021, "Deep RL at the edge of the statistical precipice", the rliable
recommendations): aggregate runs with the interquartile mean (IQM), give 95% percentile-bootstrap
confidence intervals over runs (stratified: runs are resampled within each stratum, e.g. each
environment variant), and compare two methods by the probability of improvement
``P(X > Y) + P(X = Y) / 2`` (the Mann-Whitney U statistic over ``n_x * n_y``). Every resampling is
done by :func:`scipy.stats.bootstrap`; nothing here draws its own resamples.

With fewer than two runs there is nothing to resample: the interval is ``(nan, nan)``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from cartpole_lab.report.formatting import format_interval

CONFIDENCE = 0.95
"""Confidence level of every interval in the report."""
N_RESAMPLES = 5000
"""Bootstrap resamples of a scalar statistic."""
N_RESAMPLES_CURVE = 2000
"""Bootstrap resamples per point of a curve."""

SOLVE_WINDOW = 100
"""Solved: the mean original return over a full window of this many consecutive episodes."""
SOLVE_THRESHOLDS = {"report": 195.0, "v1": 475.0}
"""The project report's criterion (195, CartPole-v0's) and CartPole-v1's (475)."""
MAX_RETURN = 500.0
"""CartPole-v1's time limit: the report's "accuracy" is return / 500."""


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its confidence interval and the number of runs behind it."""

    value: float
    low: float
    high: float
    n: int

    def contains(self, x: float) -> bool:
        """Whether ``x`` lies in the interval (``False`` when the interval is undefined)."""
        return bool(np.isfinite(self.low) and self.low <= x <= self.high)

    def format(self, digits: int = 1, scale: float = 1.0) -> str:
        """``value [low, high]`` (``value`` alone when there is no interval)."""
        return format_interval(self.value, self.low, self.high, digits, scale, thousands=False)


def iqm(x: np.ndarray | Sequence[float], axis: int = -1) -> np.ndarray | float:
    """Interquartile mean: the mean of the middle 50% (``scipy.stats.trim_mean(x, 0.25)``)."""
    result: np.ndarray | float = stats.trim_mean(np.asarray(x, dtype=float), 0.25, axis=axis)
    return result


def median(x: np.ndarray | Sequence[float], axis: int = -1) -> np.ndarray | float:
    """Median along ``axis``."""
    result: np.ndarray | float = np.median(np.asarray(x, dtype=float), axis=axis)
    return result


def mean(x: np.ndarray | Sequence[float], axis: int = -1) -> np.ndarray | float:
    """Arithmetic mean along ``axis``."""
    result: np.ndarray | float = np.mean(np.asarray(x, dtype=float), axis=axis)
    return result


STATISTICS: dict[str, Callable[..., np.ndarray | float]] = {"iqm": iqm, "median": median, "mean": mean}


def _bootstrap(
    samples: tuple[np.ndarray, ...],
    statistic: Callable[..., Any],
    n_resamples: int,
    seed: int,
    axis: int = -1,
) -> Any:
    with warnings.catch_warnings():
        # A degenerate bootstrap distribution (all runs equal) is a valid, zero-width interval.
        warnings.simplefilter("ignore", category=RuntimeWarning)
        warnings.filterwarnings("ignore", message=".*degenerate.*")
        res = stats.bootstrap(
            samples,
            statistic,
            n_resamples=n_resamples,
            confidence_level=CONFIDENCE,
            method="percentile",
            vectorized=True,
            axis=axis,
            rng=np.random.default_rng(seed),
        )
    return res.confidence_interval


def _infinite_bound(bound: float, x: np.ndarray) -> float:
    """A percentile between two equal infinite values comes out NaN (``inf - inf``): it is that value."""
    if np.isnan(bound):
        pos, neg = bool(np.isposinf(x).any()), bool(np.isneginf(x).any())
        if pos != neg:
            return np.inf if pos else -np.inf
    return float(bound)


def aggregate(
    scores: np.ndarray | Sequence[float],
    statistic: str = "iqm",
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
) -> Estimate:
    """``statistic`` of per-run scores with its 95% bootstrap interval over runs.

    NaN scores (runs without that measurement) are left out; infinite ones (a seed that never
    solved: ``inf`` steps) stay, so an IQM with one in its middle half is ``inf``.
    """
    x = np.asarray(scores, dtype=float).ravel()
    x = x[~np.isnan(x)]
    fn = STATISTICS[statistic]
    if x.size == 0:
        return Estimate(np.nan, np.nan, np.nan, 0)
    value = float(fn(x))
    if x.size < 2:
        return Estimate(value, np.nan, np.nan, int(x.size))
    ci = _bootstrap((x,), lambda a, axis: fn(a, axis=axis), n_resamples, seed)
    return Estimate(value, _infinite_bound(ci.low, x), _infinite_bound(ci.high, x), int(x.size))


def stratified_aggregate(
    strata: Sequence[np.ndarray | Sequence[float]],
    statistic: str = "iqm",
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
) -> Estimate:
    """``statistic`` of all runs pooled, with a stratified bootstrap interval.

    Each stratum (e.g. the seeds of one environment variant) is resampled within itself, as
    :func:`scipy.stats.bootstrap` does with several independent samples; the statistic is taken
    over the pooled resample.
    """
    groups = [np.asarray(stratum, dtype=float).ravel() for stratum in strata]
    groups = [g[~np.isnan(g)] for g in groups]
    groups = [g for g in groups if g.size]
    if not groups:
        return Estimate(np.nan, np.nan, np.nan, 0)
    if len(groups) == 1:
        return aggregate(groups[0], statistic, n_resamples, seed)
    fn = STATISTICS[statistic]
    pooled = np.concatenate(groups)
    value = float(fn(pooled))
    usable = [g for g in groups if g.size >= 2]
    if not usable:
        return Estimate(value, np.nan, np.nan, int(pooled.size))
    fixed = [g for g in groups if g.size < 2]  # a single run cannot be resampled: kept as it is

    def pooled_stat(*xs: np.ndarray, axis: int = -1) -> np.ndarray:
        shape = xs[0].shape[:-1]
        extra = [np.broadcast_to(g, (*shape, g.size)) for g in fixed]
        return np.asarray(fn(np.concatenate([*xs, *extra], axis=-1), axis=-1))

    ci = _bootstrap(tuple(usable), pooled_stat, n_resamples, seed)
    return Estimate(
        value, _infinite_bound(ci.low, pooled), _infinite_bound(ci.high, pooled), int(pooled.size)
    )


@dataclass(frozen=True)
class Band:
    """A curve across runs: the statistic at each x with its pointwise 95% interval."""

    x: np.ndarray
    value: np.ndarray
    low: np.ndarray
    high: np.ndarray
    n: np.ndarray
    """Runs that have data at each x."""


def curve_band(
    curves: np.ndarray,
    statistic: str = "iqm",
    n_resamples: int = N_RESAMPLES_CURVE,
    seed: int = 0,
    x: np.ndarray | None = None,
    min_runs: int = 1,
) -> Band:
    """Pointwise ``statistic`` across runs of ``curves`` (runs x points; NaN where a run has no data).

    The interval at each point is a percentile bootstrap over the runs that have data there;
    points with fewer than ``min_runs`` runs are NaN.
    """
    c = np.asarray(curves, dtype=float)
    if c.ndim != 2:
        raise ValueError(f"curves: expected a 2-D array (runs x points), got shape {c.shape}")
    runs, points = c.shape
    fn = STATISTICS[statistic]
    value = np.full(points, np.nan)
    low = np.full(points, np.nan)
    high = np.full(points, np.nan)
    present = ~np.isnan(c)
    n = present.sum(axis=0)
    # Group the points by which runs have data there, so each group is one batched bootstrap.
    keys = np.packbits(present, axis=0).T if runs else np.zeros((points, 0), np.uint8)
    groups: dict[bytes, list[int]] = {}
    for j in range(points):
        if n[j] >= max(min_runs, 1):
            groups.setdefault(keys[j].tobytes(), []).append(j)
    for cols in groups.values():
        idx = np.asarray(cols)
        rows = present[:, idx[0]]
        block = c[np.ix_(rows, idx)]  # runs_present x points
        value[idx] = fn(block, axis=0)
        if block.shape[0] >= 2:
            ci = _bootstrap((block,), lambda a, axis: fn(a, axis=axis), n_resamples, seed, axis=0)
            low[idx], high[idx] = ci.low, ci.high
    return Band(np.arange(points, dtype=float) if x is None else np.asarray(x, float), value, low, high, n)


def probability_of_improvement(
    x: np.ndarray | Sequence[float],
    y: np.ndarray | Sequence[float],
    n_resamples: int = N_RESAMPLES,
    seed: int = 0,
    higher_is_better: bool = True,
) -> Estimate:
    """``P(X > Y) + P(X = Y) / 2`` for a run X of one method and a run Y of another, with a CI.

    The point value is the Mann-Whitney U statistic divided by ``n_x * n_y``; the interval is a
    percentile bootstrap resampling the runs of each method independently. With
    ``higher_is_better=False`` (e.g. steps to solve) improvement means a smaller value. ``inf``
    is allowed (e.g. a run that never solved) and ranks as the largest value.
    """
    a = np.asarray(x, dtype=float).ravel()
    b = np.asarray(y, dtype=float).ravel()
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    if not higher_is_better:
        a, b = -a, -b
    if a.size == 0 or b.size == 0:
        return Estimate(np.nan, np.nan, np.nan, 0)

    def poi(p: np.ndarray, q: np.ndarray, axis: int = -1) -> np.ndarray:
        u = stats.mannwhitneyu(p, q, axis=axis, method="asymptotic", use_continuity=False).statistic
        return np.asarray(u / (p.shape[axis] * q.shape[axis]))

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", category=RuntimeWarning)
        value = float(poi(a, b))
    n = int(min(a.size, b.size))
    if a.size < 2 or b.size < 2:
        return Estimate(value, np.nan, np.nan, n)
    ci = _bootstrap((a, b), poi, n_resamples, seed)
    return Estimate(value, float(ci.low), float(ci.high), n)


def solve_episode(returns: np.ndarray, threshold: float, window: int = SOLVE_WINDOW) -> int | None:
    """Index (0-based) of the first episode that completes a full window with mean >= threshold.

    Only full windows of ``window`` consecutive episodes count (the report's code also tested
    shorter ones, defect 3). ``None`` if never solved.
    """
    r = np.asarray(returns, dtype=float)
    if r.size < window:
        return None
    means = np.convolve(r, np.ones(window) / window, mode="valid")
    # Guard against rounding: sums of integers divided by window.
    hits = np.flatnonzero(means >= threshold - 1e-9)
    return int(hits[0] + window - 1) if hits.size else None


def steps_to_solve(
    returns: np.ndarray, env_steps: np.ndarray, threshold: float, window: int = SOLVE_WINDOW
) -> float:
    """Cumulative environment steps (teacher steps included) when first solved; ``inf`` if never."""
    i = solve_episode(returns, threshold, window)
    return float(np.inf) if i is None else float(np.asarray(env_steps, dtype=float)[i])


def verdict(poi: Estimate) -> str:
    """``held`` (interval above 1/2), ``did not hold`` (below 1/2) or ``inconclusive``."""
    if not np.isfinite(poi.value):
        return "inconclusive"
    if np.isfinite(poi.low) and poi.low > 0.5:
        return "held"
    if np.isfinite(poi.high) and poi.high < 0.5:
        return "did not hold"
    return "inconclusive"
