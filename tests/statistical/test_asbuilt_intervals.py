"""The as-built band factors' intervals (built band ÷ design band) against
simulations written here: whitened robots along a footprint drawn from a
normal or a uniform input, and a simulated fleet built with one band twice
the design's, measured with noise and judged by `production_check`."""
from pathlib import Path

import numpy as np
import pytest

import tolerance
from calibration.asbuilt import band_factor_interval, offset_interval, production_check
from calibration.physical import compliance_model, gravity_model
from calibration.simulate import simulate_measurements
from tolerance.sampling import Stream, block_rng, draw_inputs, workspace_poses

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("input_dist", ["normal", "uniform"])
def test_band_factor_interval_covers_the_true_factor(input_dist):
    """Each robot's whitened identified error along input j's footprint: the
    rest of the spread there (design spread and identification noise, share
    1 − |a_j|²) plus input j built f times its design σ (share |a_j|²)."""
    rng = np.random.default_rng(11)
    reps = 3000
    for robots, na, f in ((10, 0.9, 1.0), (40, 0.4, 2.0), (150, 0.2, 0.5), (25, 1.0, 1.5)):
        rest = rng.standard_normal((reps, robots))
        w = (rng.standard_normal((reps, robots)) if input_dist == "normal"
             else rng.uniform(-np.sqrt(3), np.sqrt(3), (reps, robots)))
        x = np.sqrt(1 - na) * rest + np.sqrt(na) * f * w
        var = x.var(axis=1, ddof=1)
        ci = np.array([band_factor_interval(v, na, robots) for v in var])
        assert np.all(ci[:, 0] <= ci[:, 1])
        cover = np.mean((ci[:, 0] <= f) & (f <= ci[:, 1]))
        # 3,000 repetitions: the binomial standard error of a 95 % coverage is 0.004
        if input_dist == "normal":
            assert 0.935 <= cover <= 0.965, (robots, na, f, cover)
        else:                       # lighter tails than normal: the interval is conservative
            assert cover >= 0.935, (robots, na, f, cover)
        # and each end misses on its own side about equally (an interval, not a bound)
        if input_dist == "normal":
            below, above = np.mean(ci[:, 1] < f), np.mean(ci[:, 0] > f)
            assert abs(below - above) < 0.02
        # the centre: input j built off by mu of its σ moves the mean along the footprint
        mu = 0.7
        xs = x + np.sqrt(na) * mu
        oc = np.array([offset_interval(m, v, na, robots)
                       for m, v in zip(xs.mean(axis=1), xs.var(axis=1, ddof=1))])
        cover = np.mean((oc[:, 0] <= mu) & (mu <= oc[:, 1]))
        assert 0.935 <= cover <= 0.965, (robots, na, f, cover)


def test_band_factor_intervals_on_a_simulated_fleet():
    """60 PUMAs built with the shoulder bore's band twice the design's, the
    rest as designed, measured with the instrument's noise: the bore's interval
    holds 2 and not 1; nearly every other input's holds 1."""
    design = tolerance.load_design(ROOT / "examples/puma560.yaml")
    robots, seed = 60, 91
    q = workspace_poses(design.workspace.limits, 80, "random", seed=seed)
    tol, cal = design.tolerances, design.calibration
    x = draw_inputs(tol, seed=seed, start=0, stop=robots)
    x[:, tol.names.index("shoulder_bore")] *= 2.0
    deltas = tol.to_deltas(x)
    drives = compliance_model(design, gravity_model(design))    # the design's, identified
    meas = np.array([simulate_measurements(
        design.model, deltas[r], q, compliance=drives, noise_position=cal.noise_position,
        T_instrument_base=cal.T_instrument_base,
        rng=block_rng(seed, Stream.NOISE, r)).positions for r in range(robots)])
    res = production_check(design, q, meas).to_dict()
    rows = {r["input"]: r for r in res["inputs"]}
    lo, hi = rows["shoulder_bore"]["band_factor_ci"]
    assert lo < 2.0 < hi and lo > 1.0
    assert lo <= rows["shoulder_bore"]["band_factor"] <= hi
    bore = next(a for a in res["attribution"] if a["input"] == "shoulder_bore")
    assert bore["band_factor_ci"][0] < 2.0 < bore["band_factor_ci"][1]
    # the others, built as designed (their footprints overlap the bore's a little)
    others = [r for name, r in rows.items() if name != "shoulder_bore" and r["band_factor_ci"]]
    held = [r["band_factor_ci"][0] <= 1.0 <= r["band_factor_ci"][1] for r in others]
    assert len(others) >= 15 and np.mean(held) >= 0.85
    assert all(r["band_factor_ci"] is None for r in rows.values() if r["band_factor"] is None)
    # every centre as designed: nearly every interval holds 0, in σ and in the input's unit
    resolved = [r for r in rows.values() if r["band_factor"] is not None]
    held = [r["offset_sigma_ci"][0] <= 0.0 <= r["offset_sigma_ci"][1] for r in resolved]
    assert np.mean(held) >= 0.85
    for r in resolved:
        assert r["offset_ci"][0] <= r["offset"] <= r["offset_ci"][1]
    assert res["settings"]["band_factor_interval"]["level"] == 0.95
    assert "chi-square" in res["settings"]["band_factor_interval"]["method"]
