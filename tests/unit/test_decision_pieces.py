"""Pieces of the inverse mode: the allocation solver (against scipy's
general-purpose SLSQP), scaled bands, first-order effects (against the exact
model)."""
import dataclasses

import numpy as np
import pytest

from helpers import puma, uniform_tolerances
from calibration.transfer import calibration_transfer
from tolerance.allocation import allocate_factors
from tolerance.decisions import input_effects
from tolerance.tolerances import band_text
from tolerance.sampling import draw_inputs, workspace_poses
from tolerance.tolerances import ToleranceInput, ToleranceSet


def _closed_form(h, b, t0, budget, lo, hi):
    """One constraint: stationarity gives f_j = (b_j / (2λ·h_j·t0_j))^(1/3),
    clipped to the bounds, λ by bisection (the mean square falls as λ grows)."""
    pos = h > 0
    f_of = lambda lam: np.where(pos, np.clip((b / (2 * lam * np.where(pos, h, 1) * t0)) ** (1 / 3),
                                             lo, hi), hi)
    a, z = 1e-30, 1e30
    for _ in range(400):
        mid = np.sqrt(a * z)
        a, z = (mid, z) if np.sum(h * f_of(mid) ** 2) > budget else (a, mid)
    return f_of(z)


@pytest.mark.parametrize("seed", range(6))
def test_allocation_matches_the_closed_form_with_one_constraint(seed):
    rng = np.random.default_rng(seed)
    K = 8
    h = rng.uniform(0.1, 2.0, K) * np.where(rng.random(K) < 0.25, 0.0, 1.0)  # some cost nothing
    b, t0 = rng.uniform(0.5, 2.0, K), rng.uniform(0.5, 2.0, K)
    budget = 0.6 * np.sum(h)                       # tighter than the design on average
    f, ok = allocate_factors(b, t0, [(h, budget)], lo=0.25, hi=4.0)
    assert ok
    ref = _closed_form(h, b, t0, budget, 0.25, 4.0)
    cost = lambda x: np.sum(b / (x * t0))
    assert np.sum(h * f * f) <= budget * (1 + 1e-9)
    assert cost(f) == pytest.approx(cost(ref), rel=1e-6)
    np.testing.assert_allclose(f, ref, rtol=1e-3, atol=1e-3)
    assert np.all(f[h == 0] == pytest.approx(4.0))      # free inputs go to the bound


def test_a_second_constraint_binds_where_it_should():
    # after calibration nothing matters (h ≈ 0); before calibration g does:
    # the forward budget then decides, and the cheapest bands meet it exactly
    K = 5
    h, g = np.zeros(K), np.array([4.0, 1.0, 1.0, 0.25, 0.0])
    b, t0 = np.ones(K), np.ones(K)
    B = 1.5 * g.sum()
    f, ok = allocate_factors(b, t0, [(h, 1.0), (g, B)], lo=0.25, hi=4.0)
    assert ok and np.sum(g * f * f) == pytest.approx(B, rel=1e-6)
    ref = _closed_form(g, b, t0, B, 0.25, 4.0)
    np.testing.assert_allclose(f, ref, rtol=1e-3, atol=1e-3)


def test_allocation_bounds_and_infeasibility():
    h, b, t0 = np.array([1.0, 2.0]), np.ones(2), np.ones(2)
    f, ok = allocate_factors(b, t0, [(h, 100.0)], lo=0.25, hi=4.0)
    assert ok and np.allclose(f, 4.0)                # everything at the upper bound fits
    f, ok = allocate_factors(b, t0, [(h, 0.01)], lo=0.25, hi=4.0)
    assert not ok and np.all(f == 0.25)              # even the lower bound is too much


def test_scaled_bands_scale_every_robot_s_inputs():
    m = puma()
    base = uniform_tolerances(m)
    one_sided = ToleranceInput("tool.dc", "length", "uniform", -1e-4, 2e-4,
                               coefficients={"tool.dc": 1.0}, text="+0.2/-0.1 mm")
    tol = ToleranceSet(base.inputs[:-1] + (one_sided,), base.param_names)
    f = np.linspace(0.5, 3.0, tol.n_inputs)
    x = draw_inputs(tol, seed=3, start=0, stop=500)
    xs = draw_inputs(tol.scaled(f), seed=3, start=0, stop=500)
    np.testing.assert_allclose(xs, f * x, rtol=1e-14, atol=1e-20)
    assert band_text(one_sided, 2.0) == "+0.4/-0.2 mm"
    deg = ToleranceInput("link1.dalpha", "angle", "normal", -np.radians(0.03), np.radians(0.03),
                         coefficients={"link1.dalpha": 1.0}, text="±0.03 deg")
    assert band_text(deg, 4.0) == "±0.12 deg"                  # the design's unit kept
    sec = dataclasses.replace(deg, text="±108 arcsec")
    assert band_text(sec, 0.5) == "±54 arcsec"
    assert tol.scaled(1.0).inputs[0].text == tol.inputs[0].text


def test_first_order_effects_before_match_the_exact_model():
    # each input alone, small bands: mean square of the exact position error
    # at the validation poses vs E[x²]·mean|J·c|²
    m = puma((0.05, 0.03, 0.1))
    tol = uniform_tolerances(m)
    tol = tol.scaled(1e-2)
    qm = workspace_poses(m.limits, 40, "random", seed=1)
    qv = workspace_poses(m.limits, 30, "random", seed=2)
    tr = calibration_transfer(m, qm, qv, noise_position=5e-5)
    eff = input_effects(tol, tr)
    x = draw_inputs(tol, seed=4, start=0, stop=4000)
    C = tol.coefficient_matrix
    p0 = m.tool_position(qv)
    for j in (0, 9, 17, 40):
        d = x[:, j:j + 1] * C[j]
        e = m.positions(qv, d) - p0
        ms = np.mean(np.sum(e ** 2, -1), 1)               # per robot
        z = (ms.mean() - eff[j].ms_before) / (ms.std(ddof=1) / np.sqrt(ms.size))
        assert abs(z) < 4, (j, z)
        assert eff[j].ms_after < 1e-12 * eff[j].ms_before   # a generic set removes it
