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


def quantile_ranks(n: int, q: float) -> tuple:
    """Ranks of `quantile_estimate`'s interval for a sample of n: the
    binomial(n, q) 2.5 % and 97.5 % points (the sample is not needed, so a
    caller can have them while the sample is still being made)."""
    return int(binom.ppf(0.025, n, q)), int(binom.ppf(0.975, n, q))


def quantile_estimate(x, q: float, *, assume_sorted: bool = False,
                      ranks: Optional[tuple] = None) -> Estimate:
    """Quantile q with a distribution-free 95 % interval from order statistics.

    The interval is [x_(l), x_(u)] with l, u the binomial(n, q) 2.5 % and
    97.5 % points; where they fall outside the sample the bound is NaN
    (a sample too small to bound that quantile).
    ranks : `quantile_ranks(x.size, q)`, if made already.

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
    lo_rank, hi_rank = ranks if ranks is not None else quantile_ranks(n, q)   # 0-based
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


VERDICTS = ("met", "not_met", "not_shown")


def bonferroni_z(looks: int = 1, confidence: float = 0.95) -> float:
    """Two-sided normal quantile of a 95 % interval shared over `looks`
    planned looks at a growing sample (Bonferroni: each look at 1 − α/looks),
    so that the chance of any false verdict over all looks stays within α."""
    if looks < 1:
        raise ValueError(f"looks must be at least 1, got {looks}")
    return float(norm.ppf(1.0 - (1.0 - confidence) / (2 * looks)))


def verdict(k: int, n: int, required: float, *, looks: int = 1) -> str:
    """Whether a sample of n robots, k of them within the spec, shows the
    required yield: "met" when the Wilson interval's lower bound clears it,
    "not_met" when its upper bound is below it, else "not_shown" (the sample
    cannot tell). The interval is widened for `looks` planned looks.

    >>> verdict(200, 200, 0.9973), verdict(3000, 3000, 0.9973)
    ('not_shown', 'met')
    >>> verdict(190, 200, 0.9973)
    'not_met'
    """
    if n <= 0:
        return "not_shown"
    ci = wilson_interval(k, n, bonferroni_z(looks))
    if ci.low >= required:
        return "met"
    if ci.high < required:
        return "not_met"
    return "not_shown"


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


def yield_judgement(k: int, n: int, required: float, *, looks: int = 1) -> dict:
    """The keys every accuracy block carries about its yield against the
    required one: `spec_met` (the point estimate k/n), `verdict` (with the
    interval over `looks` planned looks, `verdict_yield_ci`),
    `yield_lower_bound_clears` (the plain 95 % interval) and
    `robots_needed_for_confidence` (at the observed rate, with the verdict's
    interval; None when it clears already or the rate does not exceed the
    requirement)."""
    y = wilson_interval(k, n)
    z = bonferroni_z(looks)
    wide = wilson_interval(k, n, z)
    v = verdict(k, n, required, looks=looks)
    return {"spec_met": bool(y.value >= required), "verdict": v, "verdict_looks": int(looks),
            "verdict_yield_ci": [wide.low, wide.high],
            "yield_lower_bound_clears": bool(y.low >= required),
            "robots_needed_for_confidence": None if v == "met"
            else robots_needed(y.value, required, z)}
