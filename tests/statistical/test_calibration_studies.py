"""Simulated calibration of a design end to end (calibration/studies.py)."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

import tolerance
from calibration.studies import (Simulator, accuracy_block, study_compliance,
                                 study_measurements, study_noise, study_observability,
                                 study_region, study_selection)

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def sim():
    return Simulator(tolerance.load_design(ROOT / "examples/puma560.yaml"))


def test_compliance_ruins_geometric_calibration_and_identifying_it_repairs(sim):
    val = sim.validation_poses(150)
    rows = {r["case"]: r for r in study_compliance(sim, val, robots=8)}
    free = rows["no compliance"]["after_rms_mm"]
    geo = rows["compliance, geometric calibration"]["after_rms_mm"]
    ident = rows["compliance, compliances identified"]["after_rms_mm"]
    # the seed's Table 1: compliance the model cannot represent dominates the residual
    assert geo > 4 * free
    # one compliance per drive brings it back near the compliance-free figure
    assert ident < 2 * free
    assert rows["no compliance"]["before_rms_mm"] > 5 * free   # calibration did something


def test_post_calibration_error_scales_with_noise(sim):
    base = dataclasses.replace(sim.base_case(), compliance=False, encoder=False,
                               identify_compliance=False)
    q = sim.measurement_poses(base)
    val = sim.validation_poses(150)
    a = sim.run(dataclasses.replace(base, noise_position=2e-5), 8, val, q_measured=q)
    b = sim.run(dataclasses.replace(base, noise_position=8e-5), 8, val, q_measured=q)
    ra = np.sqrt(np.mean(a.error_after**2))
    rb = np.sqrt(np.mean(b.error_after**2))
    assert 3.0 < rb / ra < 5.0, (ra, rb)


def test_noise_free_calibration_is_exact_at_validation(sim):
    base = dataclasses.replace(sim.base_case(), compliance=False, encoder=False,
                               noise_position=1e-12, identify_compliance=False)
    val = sim.validation_poses(100)
    r = sim.run(base, 3, val)
    # The example's tool point is on J6's axis: the two tilts of that axis are
    # invisible to position measurements at the nominal and are not fitted, so
    # what is left is second order in δ (~(1e-4 rad)² × 1 m), not rounding. The
    # off-axis case is exact to 1e-9 m (tests/property/test_identify.py).
    assert r.error_after.max() < 1e-7
    assert r.error_before.max() > 1e-4
    assert r.error_after.max() < 1e-4 * r.error_before.max()


def test_same_seed_same_numbers(sim):
    val = sim.validation_poses(50)
    case = dataclasses.replace(sim.base_case(), measurements=30)
    a = sim.run(case, 3, val)
    b = Simulator(sim.design).run(case, 3, val)
    np.testing.assert_array_equal(a.error_after, b.error_after)


def test_accuracy_block_figures():
    e = np.array([[1e-4, 3e-4], [2e-4, 2e-4]])
    blk = accuracy_block(e, "max", spec=2.5e-4, yield_required=0.5)
    assert blk["max_mm"] == pytest.approx(0.3) and blk["mean_mm"] == pytest.approx(0.2)
    assert blk["yield"] == 0.5 and blk["spec_met"] is True


def test_unknown_instrument_is_absorbed_by_the_base(sim):
    base = dataclasses.replace(sim.base_case(), compliance=False, encoder=False,
                               noise_position=1e-12, identify_compliance=False)
    val = sim.validation_poses(60)
    known = sim.run(base, 2, val)
    unknown = sim.run(dataclasses.replace(base, instrument_known=False), 2, val)
    D = np.linalg.solve(sim.cal.T_instrument_base, sim.instrument_true())
    assert np.linalg.norm(D[:3, 3]) > 1e-4                  # the instrument really is off
    # its offset shows before calibration and is gone after it
    assert unknown.error_before.mean() > known.error_before.mean() + 1e-4
    assert unknown.error_after.max() < 1e-7


def test_noise_study_adds_the_instrument_noise_in_quadrature(sim):
    """The same measurement poses and noise draws at six levels: the noise
    adds its variance to what calibration leaves without it, so the mean
    square after calibration is a + b·σ² (a straight line in σ², both > 0)."""
    val = sim.validation_poses(100)
    rows = study_noise(sim, val, robots=6)
    s2 = np.array([r["noise_mm"] for r in rows]) ** 2
    ms = np.array([r["after_rms_mm"] for r in rows]) ** 2
    b, a = np.polyfit(s2, ms, 1)
    assert a > 0 and b > 0
    np.testing.assert_allclose(a + b * s2, ms, rtol=0.05)
    assert np.all(np.diff(ms) > 0)


def test_measurement_region_and_selection_studies(sim):
    val = sim.validation_poses(100)
    by_m = {r["measurements"]: r["after_rms_mm"] for r in study_measurements(sim, val, robots=6)}
    # fewer poses than unknowns' worth of data is worst; beyond, more poses, less error
    assert by_m[10] == max(by_m.values())
    assert by_m[20] > by_m[40] > by_m[80] > by_m[160]
    region = {r["calibrated_in"]: r["after_rms_mm"] for r in study_region(sim, val, robots=6)}
    # validated over the whole workspace, a calibration in the middle half extrapolates
    assert region["limited region"] > region["whole workspace"]
    sel = study_selection(sim, val, robots=6)
    assert sel[0]["selection"].startswith("optimised") and sel[1]["selection"] == "random"
    assert sel[0]["O1"] > sel[1]["O1"]
    assert sel[0]["after_rms_mm"] <= 1.1 * sel[1]["after_rms_mm"]


def test_observability_study_uses_different_pose_sets(sim):
    base = dataclasses.replace(sim.base_case(), select="random")
    q1, q2 = sim.measurement_poses(base, variant=1), sim.measurement_poses(base, variant=2)
    assert q1.shape == q2.shape and not np.allclose(q1, q2)
    out = study_observability(sim, sim.validation_poses(60), sets=4, robots=3)
    assert len(out["sets"]) == 4 and len({r["O1"] for r in out["sets"]}) == 4
    assert all(v is None or -1 <= v <= 1 for v in out["spearman_vs_after_rms"].values())
