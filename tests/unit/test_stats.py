import numpy as np
import pytest
from scipy.stats import binomtest

from tolerance.stats import mean_estimate, quantile_estimate, robots_needed, wilson_interval


def test_wilson_matches_scipy_wilson():
    # independent route: scipy's binomtest implements the Wilson score interval
    for k, n in [(0, 50), (7, 50), (9973, 10000), (10000, 10000)]:
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
        w = wilson_interval(k, n)
        assert w.value == pytest.approx(k / n)
        assert w.low == pytest.approx(ci.low, abs=1e-9)
        assert w.high == pytest.approx(ci.high, abs=1e-9)


def test_robots_needed_clears_and_one_fewer_does_not():
    n = robots_needed(1.0, 0.9973)
    assert wilson_interval(n, n).low >= 0.9973
    assert wilson_interval(n - 1, n - 1).low < 0.9973
    assert robots_needed(0.99, 0.9973) is None


def test_quantile_interval_covers_true_quantile():
    rng = np.random.default_rng(4)
    hits = 0
    for _ in range(200):
        x = rng.standard_normal(2000)
        e = quantile_estimate(x, 0.95)
        hits += e.low <= 1.6448536269514722 <= e.high
    # 95 % interval: with 200 trials, fewer than 180 hits has probability < 1e-3
    assert hits >= 180


def test_mean_estimate_interval():
    e = mean_estimate(np.arange(10.0))
    assert e.value == 4.5 and e.low < 4.5 < e.high


def test_verdict_against_scipy_wilson_with_bonferroni():
    # independent route: scipy's Wilson interval at confidence 1 − 0.05/looks
    from tolerance.stats import verdict
    for k, n, req, looks in [(200, 200, 0.9973, 1), (1500, 1500, 0.9973, 1),
                             (1500, 1500, 0.9973, 5), (4096, 4096, 0.9973, 6),
                             (190, 200, 0.9973, 1), (995, 1000, 0.99, 3), (980, 1000, 0.99, 3)]:
        ci = binomtest(k, n).proportion_ci(confidence_level=1 - 0.05 / looks, method="wilson")
        expect = "met" if ci.low >= req else "not_met" if ci.high < req else "not_shown"
        assert verdict(k, n, req, looks=looks) == expect, (k, n, looks)
    assert verdict(200, 200, 0.9973) == "not_shown"
    assert verdict(190, 200, 0.9973) == "not_met"
    # more looks widen the interval: 1500 of 1500 shows 99.73 % at one look, not at five
    assert verdict(1500, 1500, 0.9973) == "met"
    assert verdict(1500, 1500, 0.9973, looks=5) == "not_shown"
