"""The measured robot's validated figure carries a 95 % interval: its
coverage of the true RMS and P95 of 3-D normal residuals (closed form: the
chi distribution with 3 degrees of freedom)."""
import numpy as np
from scipy.stats import binomtest, chi

from calibration.single import _metric_interval


def test_rms_and_p95_intervals_cover_the_truth():
    rng = np.random.default_rng(2024)
    sigma, n, reps = 5e-5, 60, 400
    truth = {"rms": np.sqrt(3) * sigma, "p95": chi(3).ppf(0.95) * sigma}
    hits = {"rms": 0, "p95": 0}
    for _ in range(reps):
        norms = np.linalg.norm(rng.normal(0, sigma, (n, 3)), axis=1)
        for metric in hits:
            lo, hi = _metric_interval(norms, metric)
            hits[metric] += lo <= truth[metric] <= hi
    for metric, k in hits.items():
        # 95 % nominal (order statistics are conservative): not far below it
        assert binomtest(k, reps, 0.95).pvalue > 1e-3 or k / reps > 0.95, (metric, k)
    assert _metric_interval(np.ones(10), "max") is None
