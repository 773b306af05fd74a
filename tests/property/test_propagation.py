import numpy as np
import pytest

from helpers import DEG, puma, uniform_tolerances
from tolerance.propagate import propagate, robot_metric
from tolerance.sampling import Stream, draw_inputs, workspace_poses
from tolerance.tolerances import ToleranceInput

MODEL = puma()
POSES = workspace_poses(MODEL.limits, 32, "sobol", seed=3)


def test_draws_do_not_depend_on_the_range_they_are_drawn_in():
    tol = uniform_tolerances(MODEL)
    whole = draw_inputs(tol, seed=5, start=0, stop=5000)
    for a, b in ((4093, 4103), (0, 1), (4999, 5000), (17, 2500)):
        np.testing.assert_array_equal(draw_inputs(tol, seed=5, start=a, stop=b), whole[a:b])


def test_streams_do_not_share_draws():
    tol = uniform_tolerances(MODEL)
    a = draw_inputs(tol, seed=5, start=0, stop=10, stream=Stream.ROBOTS)
    b = draw_inputs(tol, seed=5, start=0, stop=10, stream=Stream.NOISE)
    assert not np.allclose(a, b)


@pytest.mark.parametrize("metric", ["max", "rms", "p95"])
def test_chunk_size_does_not_change_any_figure(metric):
    tol = uniform_tolerances(MODEL)
    kw = dict(samples=1500, seed=11, metric=metric, accuracy=3e-4)
    ref = propagate(MODEL, tol, POSES, **kw, chunk=100000)
    for chunk in (256, 512, 1024):
        r = propagate(MODEL, tol, POSES, **kw, chunk=chunk)
        np.testing.assert_array_equal(r.metric_per_robot, ref.metric_per_robot)
        np.testing.assert_array_equal(r.pose_map.mean_square, ref.pose_map.mean_square)
        np.testing.assert_array_equal(r.pose_map.mean_error, ref.pose_map.mean_error)
        assert r.p99_73 == ref.p99_73 and r.yield_fraction == ref.yield_fraction


def test_zero_tolerance_gives_zero_error():
    tol = uniform_tolerances(MODEL, length=0.0, angle=0.0)
    assert tol.n_inputs == 0
    r = propagate(MODEL, tol, POSES, samples=300, seed=0, accuracy=1e-6)
    assert r.max == 0.0 and r.yield_fraction.value == 1.0


def test_robot_metric_against_direct_formula():
    rng = np.random.default_rng(0)
    n = rng.random((5, 40))
    np.testing.assert_allclose(robot_metric(n, "rms"), [np.sqrt(np.mean(r**2)) for r in n])
    np.testing.assert_array_equal(robot_metric(n, "max"), n.max(1))
    np.testing.assert_allclose(robot_metric(n, "p95"), [np.quantile(r, 0.95) for r in n])


def test_per_robot_metric_matches_the_api_model():
    tol = uniform_tolerances(MODEL)
    r = propagate(MODEL, tol, POSES, samples=20, seed=2, metric="max", accuracy=1.0)
    x = draw_inputs(tol, seed=2, start=0, stop=20)
    d = tol.to_deltas(x)
    dp = MODEL.tool_position(POSES[None], d[:, None]) - MODEL.tool_position(POSES)
    np.testing.assert_allclose(r.metric_per_robot, np.linalg.norm(dp, axis=-1).max(1), atol=1e-15)


def test_yield_counts_robots_within_spec():
    # The robots simulated here with the API model (not the result's own metric):
    # the yield is the share of them within the accuracy, the spec its comparison.
    tol = uniform_tolerances(MODEL)
    r = propagate(MODEL, tol, POSES, samples=400, seed=2, accuracy=2.5e-4)
    d = tol.to_deltas(draw_inputs(tol, seed=2, start=0, stop=400))
    dp = MODEL.tool_position(POSES[None], d[:, None]) - MODEL.tool_position(POSES)
    worst = np.linalg.norm(dp, axis=-1).max(1)
    within = np.count_nonzero(worst <= 2.5e-4)
    assert 0 < within < 400                                 # the accuracy cuts the population
    assert r.yield_fraction.value == within / 400
    assert r.spec_met == (within / 400 >= 0.9973)


def test_population_figures_equal_numpy_and_scipy_on_the_robots_metric():
    """mean, P95, P99.73 with their intervals, max and yield of a pooled run
    (several chunks, the sort on the pool, the ranks made while it runs)
    against numpy's mean, std and quantile and scipy's binomial ranks on
    metric_per_robot."""
    from scipy.stats import binom
    tol = uniform_tolerances(MODEL)
    r = propagate(MODEL, tol, POSES, samples=3000, seed=4, accuracy=2.5e-4, chunk=256)
    m = r.metric_per_robot
    n = m.size
    half = 1.959963984540054 * np.std(m, ddof=1) / np.sqrt(n)
    np.testing.assert_allclose(r.mean, (m.mean(), m.mean() - half, m.mean() + half),
                               rtol=1e-12)
    s = np.sort(m)
    for est, q in ((r.p95, 0.95), (r.p99_73, 0.9973)):
        lo, hi = int(binom.ppf(0.025, n, q)), int(binom.ppf(0.975, n, q))
        assert est.value == pytest.approx(np.quantile(m, q), rel=1e-14)
        assert est.low == s[lo - 1] and (est.high == s[hi] if hi < n else np.isnan(est.high))
    assert r.max == m.max()
    assert r.yield_fraction.value == np.count_nonzero(m <= 2.5e-4) / n
