"""What to buy (`tolerance.factors`): the first-order recombination of each
robot's sources, checked against full simulations of changed designs (the
design file edited, the robots calibrated again through the simulator)."""
from pathlib import Path

import numpy as np
import pytest

import tolerance
from calibration.studies import prepare_calibration
from calibration.transfer import calibration_transfer
from tolerance.factors import FactorStudy, what_to_buy
from tolerance.propagate import robot_metric
from tolerance.stats import quantile_estimate

ROOT = Path(__file__).resolve().parents[2]
SOFT_J2 = "K1: 2.2e4 N*m/rad, K2: 3.7e4 N*m/rad, K3: 4.0e4 N*m/rad"


def _design(tmp, j2=SOFT_J2, counts=2500):
    """The PUMA with a soft J2 harmonic drive and a precise instrument: the
    drive's deflection dominates what calibration leaves."""
    src = (ROOT / "examples/puma560.yaml").read_text()
    src = src.replace("K1: 6.7e4 N*m/rad, K2: 1.1e5 N*m/rad, K3: 1.2e5 N*m/rad", j2)
    src = src.replace("counts_per_rev: 2500", f"counts_per_rev: {counts}")
    for a, b in (("noise: {position: 0.05 mm}", "noise: {position: 0.01 mm}"),
                 ("measurements: 80", "measurements: 40"),
                 ("poses: {select: optimised, index: O1, candidates: 2000}",
                  "poses: {select: random}"),
                 ("validation_poses: 1000", "validation_poses: 200"),
                 ("robots: 200", "robots: 60"), ("yield: 0.9973", "yield: 0.9")):
        assert a in src
        src = src.replace(a, b)
    path = Path(tmp) / f"puma_{abs(hash((j2, counts)))}.yaml"
    path.write_text(src)
    return tolerance.load_design(path)


def _transfer(d, p):
    sim, case, q, val = p.sim, p.case, p.q, p.validation
    kw = sim.compliance_arguments(case, q)
    if kw:
        kw["compliance_torques_validation"] = sim._torques(val)
    return calibration_transfer(d.model, q, val, measure=case.measure,
                                noise_position=case.noise_position,
                                tolerance_cov=d.tolerances.delta_cov, **kw)


def _figures(d, errors):
    per_robot = np.sort(robot_metric(errors, d.spec.metric))
    return (float(np.sqrt(np.mean(errors ** 2))),
            quantile_estimate(per_robot, d.spec.yield_required, assume_sorted=True).value)


@pytest.fixture(scope="module")
def soft(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("f")
    d = _design(tmp)
    p = prepare_calibration(d)
    tr = _transfer(d, p)
    return tmp, d, p, tr, what_to_buy(d, p, tr, confirm=0)


def test_the_sources_add_up_to_the_simulated_robots(soft):
    _, d, p, tr, _ = soft
    st = FactorStudy(d, p, tr)
    # the study rebuilds each simulated robot's error vector exactly …
    assert np.allclose(np.linalg.norm(st.sim_after, axis=-1), p.main.error_after, atol=1e-12)
    # … and the first-order sum of its sources leaves little to the rest
    assert st.split["non_linearity"] < 1e-3 * st.split["total"]
    # robots 0 … 19 of the population are the same robots
    few = FactorStudy(d, p, tr, max_robots=20)
    assert np.array_equal(few.sim_after, st.sim_after[:20])
    drives = [k for k in st.split if k.startswith("drive_J")]
    assert max(st.split, key=lambda k: st.split[k] if k != "total" else -1) == "drive_J2"
    assert drives == ["drive_J2", "drive_J3"]


def test_a_compliance_dominated_design_ranks_its_drive_first_and_the_design_agrees(soft):
    tmp, d, p, _, res = soft
    rows = res.factors
    upgrades = [r for r in rows if not r["saving"]]
    figs = [r["figure_mm"] for r in upgrades]
    assert figs == sorted(figs)
    # link-side encoders take the whole deflection away; of the parts one buys
    # for the drive, the stiffer J2 comes first
    ranked = [r for r in upgrades if r["factor"] != "link_side_encoders"]
    top = ranked[0]
    assert (top["factor"], top["change"]) == ("drive_J2_stiffness", "J2 drive stiffness ×2")
    assert top["change_rms_pct"] < -20
    # the design with that drive doubled, calibrated again on the same seed
    stiff = _design(tmp, j2="K1: 4.4e4 N*m/rad, K2: 7.4e4 N*m/rad, K3: 8.0e4 N*m/rad")
    rms, fig = _figures(stiff, prepare_calibration(stiff).main.error_after)
    lo, hi = top["figure_ci_mm"]
    assert lo <= fig * 1e3 <= hi
    assert rms * 1e3 == pytest.approx(top["after_rms_mm"], rel=0.02)
    base_rms, _ = _figures(d, p.main.error_after)
    assert 100 * (rms / base_rms - 1) == pytest.approx(top["change_rms_pct"], abs=2.0)


def test_finer_encoders_in_the_design_match_their_prediction(soft):
    tmp, _, _, _, res = soft
    row = next(r for r in res.factors if r["factor"] == "encoder_counts")
    finer = _design(tmp, counts=10000)
    rms, fig = _figures(finer, prepare_calibration(finer).main.error_after)
    assert rms * 1e3 == pytest.approx(row["after_rms_mm"], rel=0.02)
    lo, hi = row["figure_ci_mm"]
    assert lo <= fig * 1e3 <= hi


def test_the_confirmation_simulates_the_same_robots(soft):
    _, d, p, tr, _ = soft
    res = what_to_buy(d, p, tr, confirm=1)
    top = res.factors[0]
    sim = top["simulated"]
    assert sim["after_rms_mm"] == pytest.approx(top["after_rms_mm"], rel=0.02)
    assert "simulated" not in res.factors[1]
