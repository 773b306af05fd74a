"""Population statistics with 95 % intervals."""
from __future__ import annotations

from typing import NamedTuple, Optional

import numpy as np
from scipy.stats import binom, norm

Z95 = float(norm.ppf(0.975))


class Estimate(NamedTuple):
    value: float
    low: float
    high: float   # 95 % interval


def mean_estimate(x) -> Estimate:
    """Mean with a normal-approximation 95 % interval."""
    x = np.asarray(x, dtype=float)
    m = float(np.mean(x))
    half = Z95 * float(np.std(x, ddof=1)) / np.sqrt(x.size) if x.size > 1 else np.nan
    return Estimate(m, m - half, m + half)


def quantile_estimate(x, q: float, *, assume_sorted: bool = False) -> Estimate:
    """Quantile q with a distribution-free 95 % interval from order statistics.

    The interval is [x_(l), x_(u)] with l, u the binomial(n, q) 2.5 % and
    97.5 % points; where they fall outside the sample the bound is NaN
    (a sample too small to bound that quantile).

    >>> quantile_estimate(np.arange(1, 1001), 0.5).value
    500.5
    """
    x = np.asarray(x, dtype=float)
    if not assume_sorted:
        x = np.sort(x)
    n = x.size
    # numpy's default (linear) quantile, read off the sorted sample
    h = (n - 1) * q
    lo_i = int(np.floor(h))
    value = float(x[lo_i] + (h - lo_i) * (x[min(lo_i + 1, n - 1)] - x[lo_i]))
    lo_rank = int(binom.ppf(0.025, n, q))          # 0-based index of the lower bound
    hi_rank = int(binom.ppf(0.975, n, q))
    low = float(x[lo_rank - 1]) if lo_rank >= 1 else np.nan
    high = float(x[hi_rank]) if hi_rank < n else np.nan
    return Estimate(value, low, high)


def wilson_interval(k: int, n: int, z: float = Z95) -> Estimate:
    """Share k/n with its Wilson score interval.

    >>> round(wilson_interval(50, 100).low, 4)
    0.4038
    """
    if n <= 0:
        return Estimate(np.nan, np.nan, np.nan)
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return Estimate(float(p), float(max(0.0, centre - half)), float(min(1.0, centre + half)))


def robots_needed(p_observed: float, required: float, z: float = Z95,
                  limit: int = 10**9) -> Optional[int]:
    """Smallest population at which the Wilson lower bound at the observed
    rate clears `required`; None if the observed rate does not exceed it."""
    if not p_observed > required:
        return None
    def low(n):
        return wilson_interval(p_observed * n, n, z).low
    hi = 16
    while low(hi) < required:
        hi *= 2
        if hi > limit:
            return None
    lo = hi // 2
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if low(mid) >= required:
            hi = mid
        else:
            lo = mid
    return hi
