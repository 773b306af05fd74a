"""The inverse mode on a small calibrated UR5-class design, checked by
calibrating robots again through the simulator (the real, iterated
identification) — other robots, other bands — rather than by the first-order
model the decisions use."""
from pathlib import Path

import numpy as np
import pytest

import tolerance
from calibration.studies import Simulator
from tolerance.propagate import robot_metric
from tolerance.decisions import calibration_and_decisions

ROOT = Path(__file__).resolve().parents[2]


def _design(tmp, noise, measurements, promise="0.3 mm", costs=""):
    src = (ROOT / "examples/ur5.yaml").read_text()
    # a 95 % yield: 128 robots that all pass show it (99 % would take ~600)
    src = src.replace("  yield: 0.99\n", "  yield: 0.95\n")
    if promise:
        src = src.replace("  yield: 0.95\n", f"  yield: 0.95\n  after_calibration: {promise}\n")
    src = src.replace("tolerances:\n", "tolerances:\n" + costs) if costs else src
    src += (f"\ncalibration:\n  measurements: {measurements}\n  measure: position\n"
            f"  noise: {{position: {noise}}}\n"
            "  instrument: {known: true, xyz: [2000, 0, 0], rpy: [0, 0, 180], "
            "units: {length: mm, angle: deg}}\n"
            "  poses: {select: random}\n  validation_poses: 200\n  robots: 128\n"
            "  max_robots: 128\n")
    path = Path(tmp) / f"ur5_{noise.replace(' ', '')}_{measurements}.yaml"
    path.write_text(src)
    return tolerance.load_design(path)


@pytest.fixture(scope="module")
def precise(tmp_path_factory):
    d = _design(tmp_path_factory.mktemp("d"), "0.05 mm", 40)
    return d, calibration_and_decisions(d)


@pytest.fixture(scope="module")
def noisy(tmp_path_factory):
    d = _design(tmp_path_factory.mktemp("d"), "0.2 mm", 12)
    return d, calibration_and_decisions(d)


def test_a_precise_calibration_loosens_what_the_uncalibrated_spec_allows(precise):
    d, (cal, inv) = precise
    out = inv.to_dict()
    recs = out["recommendations"]
    acts = {r["action"] for r in recs}
    assert acts == {"loosen", "keep"}                  # the forward spec stops some
    assert out["loosen_check"]["passed"]
    assert out["contributors_share"]["tolerances_first_order"] < 1e-6
    kept = [r for r in recs if r["action"] == "keep"]
    loose = [r for r in recs if r["action"] == "loosen"]
    assert all("uncalibrated robots past" in r["reason"] for r in kept)
    # fewest forward effects first: every kept band moves the uncalibrated
    # robots more than every loosened one
    assert min(r["effect_before_mm"] for r in kept) >= max(r["effect_before_mm"] for r in loose)
    # Independent check, other robots (another seed): with the proposed bands
    # they keep the after-calibration promise, and uncalibrated the spec.
    scale = np.array([r["factor"] for r in recs])
    from tolerance.analysis import design_poses
    from tolerance.propagate import propagate
    sim = Simulator(d, seed=12345)
    val = sim.validation_poses(200)
    res = sim.run(sim.base_case(), 60, val, scale=scale,
                  tolerance_cov=d.tolerances.scaled(scale).delta_cov)
    figure = np.quantile(robot_metric(res.error_after, d.spec.metric), d.spec.yield_required)
    assert figure <= d.spec.after_calibration
    fwd = propagate(d.model, d.tolerances.scaled(scale), design_poses(d, 5),
                    samples=4000, seed=5, metric=d.spec.metric, accuracy=d.spec.accuracy,
                    yield_required=d.spec.yield_required)
    # 2 %: the 0.99 quantile of 4,000 other robots vs the 2,000-robot estimate
    # the decision was made on (its sampling spread is about 1 %)
    assert np.quantile(fwd.metric_per_robot, d.spec.yield_required) <= d.spec.accuracy * 1.02


def test_weak_directions_leave_their_tolerances_and_the_simulator_agrees(noisy):
    d, (cal, inv) = noisy
    out = inv.to_dict()
    s = out["settings"]
    assert 0 < s["fitted"] < s["identifiable"]
    assert any("left out of the fit" in n for n in out["notes"])
    recs = sorted(out["recommendations"], key=lambda r: -r["effect_after_mm"])
    assert recs[0]["effect_after_mm"] > 0.01
    # Each of the top inputs alone on the same robots (the others ×1e-9), minus
    # the robots with no errors at all: what that input leaves after the real
    # identification (weak directions dropped by the same rule), vs first order.
    sim = Simulator(d)
    case = sim.base_case()
    q = sim.measurement_poses(case)
    val = sim.validation_poses(d.calibration.validation_poses)
    names = d.tolerances.names
    none = sim.run(case, 60, val, q_measured=q, scale=np.full(len(names), 1e-9))
    ms_none = np.mean(none.error_after ** 2, axis=1)
    for r in recs[:3]:
        scale = np.full(len(names), 1e-9)
        scale[names.index(r["name"])] = 1.0
        alone = sim.run(case, 60, val, q_measured=q, scale=scale)
        diff = np.mean(alone.error_after ** 2, axis=1) - ms_none        # per robot [m²]
        z = (diff.mean() - (r["effect_after_mm"] * 1e-3) ** 2) / (diff.std(ddof=1) / np.sqrt(60))
        assert abs(z) < 4, (r["name"], z)


def test_a_missed_promise_tightens_the_top_drivers_only(noisy):
    d, (cal, inv) = noisy
    out = inv.to_dict()
    assert out["after"]["spec_met"] is False
    acts = [r["action"] for r in out["recommendations"]]
    assert "loosen" not in acts and out["loosen_check"] is None
    tight = [r for r in out["recommendations"] if r["action"] == "tighten"]
    kept = [r for r in out["recommendations"] if r["action"] == "keep"]
    assert tight and kept
    assert min(r["effect_after_mm"] for r in tight) >= max(r["effect_after_mm"] for r in kept)


def test_tighten_proposals_resimulated_with_their_bands(noisy):
    """The tightened bands, re-simulated on other robots through the real
    identification: each robot's mean-square error after calibration drops,
    paired robot by robot, by what the tightened inputs' first-order effects
    say (Σ effect² · (1 − factor²))."""
    d, (cal, inv) = noisy
    recs = inv.to_dict()["recommendations"]
    assert [r["name"] for r in recs] == list(d.tolerances.names)
    tight = [r for r in recs if r["action"] == "tighten"]
    assert tight and all(0 < r["factor"] < 1 for r in tight)
    scale = np.array([r["factor"] for r in recs])
    sim = Simulator(d, seed=777)
    case = sim.base_case()
    q = sim.measurement_poses(case)
    val = sim.validation_poses(200)
    base = sim.run(case, 60, val, q_measured=q)
    tightened = sim.run(case, 60, val, q_measured=q, scale=scale)
    diff = np.mean(base.error_after ** 2, axis=1) - np.mean(tightened.error_after ** 2, axis=1)
    predicted = sum((r["effect_after_mm"] * 1e-3) ** 2 * (1 - r["factor"] ** 2) for r in tight)
    assert diff.mean() > 0
    z = (diff.mean() - predicted) / (diff.std(ddof=1) / np.sqrt(len(diff)))
    assert abs(z) < 4, (diff.mean(), predicted, z)


def test_allocation_with_costs_is_cheaper_and_simulated(tmp_path):
    costs = "  costs: {length: {a: 1, b: 0.05 mm}, angle: {a: 1, b: 0.01 deg}}\n"
    d = _design(tmp_path, "0.05 mm", 40, costs=costs)
    cal, inv = calibration_and_decisions(d)
    al = inv.to_dict()["allocation"]
    assert al["feasible"] and al["verified"]
    assert al["cost_allocated"] < al["cost_design"]
    assert al["simulated_after_mm"] <= al["target_mm"]
    f = np.array([t["factor"] for t in al["tolerances"]])
    assert np.all((f >= 0.25 - 1e-12) & (f <= 4.0 + 1e-12))
    # the cost model itself: Σ a + b/t over the inputs, by hand
    tol = d.tolerances
    b = {"length": 0.05e-3, "angle": np.radians(0.01)}
    hand = sum(1 + b[i.kind] / i.half_width for i in tol.inputs)
    assert al["cost_design"] == pytest.approx(hand, rel=1e-12)


def test_allocation_without_an_after_calibration_promise(tmp_path):
    # the target is then today's after-calibration figure + 10 %: feasible
    # whatever the rounding of a budget that is all floor
    costs = "  costs: {length: {a: 1, b: 0.05 mm}, angle: {a: 1, b: 0.01 deg}}\n"
    d = _design(tmp_path, "0.05 mm", 40, promise=None, costs=costs)
    cal, inv = calibration_and_decisions(d)
    al = inv.to_dict()["allocation"]
    assert al["feasible"] and al["verified"]
    fig = inv.to_dict()["loosen_check"]["after_mm"]
    assert al["target_mm"] == pytest.approx(1.1 * fig, rel=1e-9)
    assert al["simulated_after_mm"] <= al["target_mm"]


def test_a_design_without_drives_is_its_own_rigid_population(precise):
    """The split's rigid robots with exact encoders are the design's robots
    when nothing deflects or quantises: simulated with both switched off they
    come out the same, bit for bit, and the drives' share is zero."""
    import dataclasses
    from calibration.studies import prepare_calibration
    d, (cal, inv) = precise
    prep = prepare_calibration(d)
    assert prep.sim.drives_inert(prep.case)
    rigid = prep.sim.run(dataclasses.replace(prep.case, compliance=False, encoder=False),
                         prep.robots, prep.validation, q_measured=prep.q)
    assert np.array_equal(rigid.error_after, prep.main.error_after)
    c = inv.contributors
    assert c["drives"] == 0.0
    assert c["total"] == pytest.approx(float(np.mean(prep.main.error_after ** 2)), rel=1e-15)
    # the PUMA example's drives and encoders are not inert
    puma = tolerance.load_design(ROOT / "examples/puma560.yaml")
    sim = Simulator(puma)
    assert not sim.drives_inert(sim.base_case())
    assert sim.drives_inert(dataclasses.replace(sim.base_case(), compliance=False, encoder=False))
