"""Confidence intervals for the report: Wilson for rates, percentile bootstrap for means.

Both are deterministic: Wilson is closed-form, the bootstrap draws from a generator with a
fixed seed, so the same data always give the same report.

Thirty episodes are few; the normal-approximation ("Wald") interval for a rate collapses
to zero width at 0/n and n/n (exactly where the paper's 30/30 and 100 % sit), while
Wilson's stays honest there, hence Wilson.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from statistics import NormalDist

import numpy as np

__all__ = ["Interval", "bootstrap_ci", "wilson"]

#: Seed of the bootstrap's generator (any fixed number: it only has to be the same).
BOOTSTRAP_SEED = 20250101


class Interval(tuple):
    """``(estimate, low, high)``; NaN everywhere when there is no data."""

    __slots__ = ()

    def __new__(cls, estimate: float, low: float, high: float) -> Interval:
        return super().__new__(cls, (float(estimate), float(low), float(high)))

    @property
    def estimate(self) -> float:
        return self[0]

    @property
    def low(self) -> float:
        return self[1]

    @property
    def high(self) -> float:
        return self[2]


def _z(confidence: float) -> float:
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    return NormalDist().inv_cdf(0.5 + confidence / 2.0)


def wilson(successes: int, n: int, confidence: float = 0.95) -> Interval:
    """Wilson score interval for a binomial proportion.

    Args:
      successes: number of successes ``k``.
      n: number of trials.
      confidence: two-sided confidence level.

    Returns:
      ``(k / n, low, high)``; all NaN for ``n = 0``.

    Example (Newcombe 1998, Table I: 81/263 → 0.2553–0.3662):
      >>> p, lo, hi = wilson(81, 263)
      >>> round(p, 4), round(lo, 4), round(hi, 4)
      (0.308, 0.2553, 0.3662)
    """
    if n < 0 or not 0 <= successes <= n:
        raise ValueError(f"need 0 <= successes <= n, got {successes}/{n}")
    if n == 0:
        return Interval(math.nan, math.nan, math.nan)
    z = _z(confidence)
    p = successes / n
    z2n = z * z / n
    centre = (p + z2n / 2.0) / (1.0 + z2n)
    half = z / (1.0 + z2n) * math.sqrt(p * (1.0 - p) / n + z2n / (4.0 * n))
    # At k = 0 and k = n the bounds are exactly 0 and 1; clamp away rounding.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return Interval(p, low, high)


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    statistic: Callable[[np.ndarray], float] = np.mean,
    confidence: float = 0.95,
    n_resamples: int = 5000,
    seed: int = BOOTSTRAP_SEED,
) -> Interval:
    """Percentile bootstrap interval of ``statistic`` over ``values``.

    Non-finite values are dropped first (e.g. an infinite TTC).

    Args:
      values: one number per episode.
      statistic: reduces a 1-D array to a number (vectorised over ``axis=-1`` if it
        accepts ``axis``, as ``np.mean`` does; else applied per resample).
      confidence: two-sided confidence level.
      n_resamples: bootstrap resamples.
      seed: the generator's seed (fixed: the same data give the same interval).

    Returns:
      ``(statistic(values), low, high)``; NaN for no data; a point for one value.

    Example:
      >>> est, lo, hi = bootstrap_ci([1.0, 2.0, 3.0, 4.0])
      >>> est, lo <= est <= hi, bootstrap_ci([1.0, 2.0, 3.0, 4.0]) == (est, lo, hi)
      (2.5, True, True)
    """
    _z(confidence)  # validates
    x = np.asarray(values, dtype=np.float64).reshape(-1)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return Interval(math.nan, math.nan, math.nan)
    estimate = float(statistic(x))
    if x.size == 1:
        return Interval(estimate, estimate, estimate)
    rng = np.random.default_rng(seed)
    samples = x[rng.integers(0, x.size, size=(n_resamples, x.size))]
    try:
        stats = np.asarray(statistic(samples, axis=-1), dtype=np.float64)
    except TypeError:
        stats = np.array([statistic(s) for s in samples], dtype=np.float64)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(stats, [alpha, 1.0 - alpha])
    return Interval(estimate, float(low), float(high))
