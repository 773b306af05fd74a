"""A population's distribution at a bounded size, for the JSON and the report:
1,001 quantiles (levels 0, 0.001, …, 1) and a 100-bin histogram."""
from __future__ import annotations

import numpy as np

QUANTILE_LEVELS = 1001
HISTOGRAM_BINS = 100


def distribution_summary(values_mm, digits: int = 6) -> dict:
    """Quantiles (numpy's linear rule) and a histogram of `values_mm`; values
    in mm rounded to `digits` decimals (1e-6 mm: a nanometre)."""
    x = np.sort(np.asarray(values_mm, dtype=float).ravel())
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0}
    levels = np.linspace(0.0, 1.0, QUANTILE_LEVELS)
    lo, hi = float(x[0]), float(x[-1])
    if hi <= lo:                       # every robot alike: one bin around the value
        lo, hi = lo - 0.5e-6, hi + 0.5e-6
    counts, edges = np.histogram(x, bins=HISTOGRAM_BINS, range=(lo, hi))
    return {"n": int(x.size),
            "quantile_levels": f"0 to 1 in steps of {1 / (QUANTILE_LEVELS - 1):g}",
            "quantiles_mm": np.round(np.quantile(x, levels), digits).tolist(),
            "histogram": {"edges_mm": np.round(edges, digits).tolist(),
                          "counts": counts.astype(int).tolist()}}


def quantile_at(dist: dict, level: float):
    """The quantile at `level` read (linearly) from a summary's 1,001 quantiles."""
    q = dist.get("quantiles_mm")
    if not q:
        return None
    levels = np.linspace(0.0, 1.0, len(q))
    return float(np.interp(level, levels, q))


def capability_block(metric_per_robot_m, spec_m, yield_required, yield_ci, *,
                     worst_case_m, rss_m) -> dict:
    """Worst case, RSS (first order) and Monte Carlo side by side; parts per
    million beyond the spec with its interval; the margin to the spec at the
    required yield (mm)."""
    from .stats import quantile_estimate
    x = np.sort(np.asarray(metric_per_robot_m, dtype=float))
    q = quantile_estimate(x, yield_required, assume_sorted=True)
    beyond = int(np.count_nonzero(x > spec_m))

    def mm(v):
        return None if v is None or not np.isfinite(v) else float(v) * 1e3
    return {"spec_mm": mm(spec_m),
            "worst_case_mm": mm(worst_case_m),
            "worst_case_is": "largest over the poses of the first-order error with every "
                             "tolerance at the limit that adds (the stack-up)",
            "rss_mm": mm(rss_m),
            "rss_is": "largest over the poses of |J·μ| + 3·√tr(J·Σ·Jᵀ) (first order)",
            "monte_carlo_mm": mm(q.value), "monte_carlo_ci_mm": [mm(q.low), mm(q.high)],
            "monte_carlo_is": f"the robot metric's {yield_required:g} quantile over the "
                              f"simulated robots",
            "robots_beyond_spec": beyond, "robots": int(x.size),
            "ppm_beyond_spec": 1e6 * beyond / x.size if x.size else None,
            "ppm_beyond_spec_ci": [1e6 * (1.0 - yield_ci[1]), 1e6 * (1.0 - yield_ci[0])],
            "margin_mm": mm(spec_m - q.value),
            "margin_is": "spec minus the Monte-Carlo figure (negative: the spec is missed)"}
