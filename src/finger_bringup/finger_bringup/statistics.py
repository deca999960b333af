"""Means over seeds with 95 % bootstrap confidence intervals (scipy.stats.bootstrap), and which
differences between two rows are significant.

With the 5 seeds of a reproduction an interval is rough (a bootstrap of 5 values cannot be wider
than their range); it is what tells a real difference from a lucky seed, not a precise figure.
A row with one value (the PI's grid search and the oracle are deterministic) has no interval.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CONFIDENCE = 0.95
RESAMPLES = 4999
MIN_SEEDS = 3
"""Fewer values than this on a resampled side: no verdict on a difference (two seeds that happen to
agree would give a zero-width interval and a 'significant' that means nothing)."""
SEED = 0
"""The bootstrap's own generator, fixed so that a report recomputes to the same digits."""


@dataclass(frozen=True)
class Estimate:
    mean: float
    low: float
    high: float
    n: int

    def text(self, digits: int = 3) -> str:
        if not math.isfinite(self.mean):
            return "—"
        if self.n < 2 or not math.isfinite(self.low):
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} [{self.low:.{digits}f}, {self.high:.{digits}f}]"


def mean_ci(values) -> Estimate:
    """The mean and its 95 % percentile-bootstrap interval (none for fewer than 2 values)."""
    from scipy.stats import bootstrap

    x = np.asarray([v for v in values if v is not None and math.isfinite(v)], float)
    if x.size == 0:
        return Estimate(math.nan, math.nan, math.nan, 0)
    if x.size < 2 or np.all(x == x[0]):
        return Estimate(float(x.mean()), float(x.mean()) if x.size > 1 else math.nan,
                        float(x.mean()) if x.size > 1 else math.nan, int(x.size))
    ci = bootstrap((x,), np.mean, confidence_level=CONFIDENCE, n_resamples=RESAMPLES, method="percentile",
                   rng=np.random.default_rng(SEED)).confidence_interval
    return Estimate(float(x.mean()), float(ci.low), float(ci.high), int(x.size))


def band(curves) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per episode: the mean over seeds and its 95 % bootstrap interval (curves cut to the shortest)."""
    from scipy.stats import bootstrap

    curves = [np.asarray(c, float) for c in curves if len(c)]
    if not curves:
        return np.array([]), np.array([]), np.array([])
    n = min(len(c) for c in curves)
    data = np.stack([c[:n] for c in curves])
    mean = data.mean(axis=0)
    if data.shape[0] < 2:
        return mean, mean.copy(), mean.copy()
    ci = bootstrap((data,), np.mean, axis=0, confidence_level=CONFIDENCE, n_resamples=999, method="percentile",
                   rng=np.random.default_rng(SEED), vectorized=True).confidence_interval
    low, high = np.nan_to_num(ci.low, nan=0.0), np.nan_to_num(ci.high, nan=0.0)
    same = np.all(data == data[0], axis=0)  # a zero-width interval scipy leaves as nan
    low, high = np.where(same, mean, low), np.where(same, mean, high)
    return mean, low, high


@dataclass(frozen=True)
class Difference:
    """mean(a) - mean(b) with its 95 % bootstrap interval; significant if the interval excludes 0."""

    a: str
    b: str
    estimate: Estimate

    resampled: int = 0
    """The fewest values on a side that was resampled."""

    @property
    def significant(self) -> bool | None:
        e = self.estimate
        if not (math.isfinite(e.low) and math.isfinite(e.high)) or self.resampled < MIN_SEEDS:
            return None
        return e.low > 0 or e.high < 0

    def verdict(self) -> str:
        s = self.significant
        if s is None:
            return f"cannot tell (fewer than {MIN_SEEDS} seeds)"
        if not s:
            return "not significant"
        return f"{self.a} {'higher' if self.estimate.mean > 0 else 'lower'}"


def difference(a_name: str, a_values, b_name: str, b_values) -> Difference:
    """Independent samples (different trainings), each resampled on its own."""
    from scipy.stats import bootstrap

    a = np.asarray([v for v in a_values if v is not None and math.isfinite(v)], float)
    b = np.asarray([v for v in b_values if v is not None and math.isfinite(v)], float)
    if a.size == 0 or b.size == 0:
        return Difference(a_name, b_name, Estimate(math.nan, math.nan, math.nan, 0))
    d = float(a.mean() - b.mean())
    n = min(a.size, b.size)
    if a.size < 2 and b.size < 2:
        return Difference(a_name, b_name, Estimate(d, math.nan, math.nan, n))
    if a.size < 2 or b.size < 2:  # one side is a constant (a deterministic row): resample the other
        x, sign = (b, -1.0) if a.size < 2 else (a, 1.0)
        c = mean_ci(x)
        lo, hi = sorted((sign * (c.low - x.mean()) + d, sign * (c.high - x.mean()) + d))
        return Difference(a_name, b_name, Estimate(d, lo, hi, n), resampled=int(x.size))
    ci = bootstrap((a, b), lambda x, y, axis=-1: np.mean(x, axis=axis) - np.mean(y, axis=axis),
                   confidence_level=CONFIDENCE, n_resamples=RESAMPLES, method="percentile", vectorized=True,
                   rng=np.random.default_rng(SEED)).confidence_interval
    return Difference(a_name, b_name, Estimate(d, float(ci.low), float(ci.high), n), resampled=n)
