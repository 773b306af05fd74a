"""As-built feedback on simulated production: robots built from the
design's tolerances (or not), measured by the simulator with its noise, drive
compliance and encoder quantisation, then judged by `production_check`."""
from pathlib import Path

import numpy as np
import pytest

import tolerance
from calibration.asbuilt import production_check
from calibration.simulate import simulate_measurements
from calibration.studies import Simulator
from tolerance.sampling import Stream, block_rng, draw_inputs, workspace_poses

ROOT = Path(__file__).resolve().parents[2]
PUMA = tolerance.load_design(ROOT / "examples/puma560.yaml")
R = 150


def _production(design, *, seed=77, widen=None, shift=None, T_instrument_base=None):
    """R robots of another seed, measured at the design's calibration poses;
    widen = (input, factor) builds one tolerance wider than drawn, shift =
    (parameter, metres) offsets one parameter on every robot."""
    sim = Simulator(design, seed=seed)
    q = sim.measurement_poses(sim.base_case())
    tol = design.tolerances
    x = draw_inputs(tol, seed=seed, start=0, stop=R)
    if widen:
        x[:, tol.names.index(widen[0])] *= widen[1]
    deltas = tol.to_deltas(x)
    if shift:
        deltas[:, design.model.param_names.index(shift[0])] += shift[1]
    cal = design.calibration
    meas = []
    for r in range(R):
        _, cm = sim.robot(r)
        meas.append(simulate_measurements(
            design.model, deltas[r], q, encoder_resolution=sim.resolution, compliance=cm,
            noise_position=cal.noise_position,
            T_instrument_base=cal.T_instrument_base if T_instrument_base is None
            else T_instrument_base,
            rng=block_rng(seed, Stream.NOISE, r)).positions)
    return q, np.array(meas), deltas


@pytest.fixture(scope="module")
def as_designed():
    q, meas, deltas = _production(PUMA)
    poses = workspace_poses(PUMA.workspace.limits, 64, "sobol", seed=1)
    return production_check(PUMA, q, meas, poses=poses), deltas, poses


def test_production_to_the_design_holds(as_designed):
    # compliance identified, quantisation and mass scatter in the robots: still
    # centred and spread as the tolerances say
    res, _, _ = as_designed
    out = res.to_dict()
    assert out["holding"] and out["inputs_off"] == []
    assert out["mean_test"]["p"] > 0.01 and out["spread_test"]["p"] > 0.01
    assert 0.9 < out["spread_test"]["ratio"] < 1.1
    assert len(out["robots_out_of_family"]) <= 4                 # 0.27 % of 150, a few by chance
    assert out["widest_directions"][0]["variance_ratio"] < 1.3 * out["widest_directions"][0]["chance_edge"]


def test_as_built_accuracy_follows_the_true_robots(as_designed):
    # the identified δ̂ carry every error that moves the tool point: the
    # workspace accuracy they give is the true robots' (independent: the true δ)
    res, deltas, poses = as_designed
    m = PUMA.model
    p0 = m.tool_position(poses)
    true = np.linalg.norm(m.positions(poses, deltas) - p0, axis=-1).max(axis=1)
    hat = np.linalg.norm(m.positions(poses, res.delta_hat) - p0, axis=-1).max(axis=1)
    # the estimate's own noise at workspace poses is about 0.03 mm RMS here
    # (instrument σ 0.05 mm through 80 measurements)
    assert np.sqrt(np.mean((hat - true) ** 2)) < 0.04e-3
    assert np.max(np.abs(hat - true)) < 0.15e-3
    assert res.accuracy["ks_p"] > 1e-3


def test_a_wider_tolerance_is_found_and_named():
    q, meas, _ = _production(PUMA, widen=("link2.da", 2.5))
    out = production_check(PUMA, q, meas).to_dict()
    assert not out["holding"] and out["spread_test"]["p"] < 1e-6
    assert out["spread_test"]["ratio"] > 1
    top = out["widest_directions"][0]
    assert top["variance_ratio"] > 2 * top["chance_edge"]
    # identified as a combination (link2.da goes with link3.dalpha on this
    # arm); which input's tolerance it is most like is said outright
    assert "link2.da" in top["components"]
    assert top["most_like"][0]["input"] == "link2.da" and top["most_like"][0]["cos2"] > 0.8
    # and the input's own test says how much wider its band is built
    assert out["inputs_off"][0] == "link2.da"
    assert [x["input"] for x in out["attribution"]] == ["link2.da"]
    assert out["attribution"][0]["band_factor"] == pytest.approx(2.5, rel=0.2)
    row = next(r for r in out["inputs"] if r["input"] == "link2.da")
    assert row["band_factor"] == pytest.approx(2.5, rel=0.2) and row["p_spread"] < 1e-10


def test_an_offset_parameter_is_found_and_named():
    q, meas, _ = _production(PUMA, shift=("link2.da", 0.1e-3))     # σ of link2.da is 0.0167 mm
    out = production_check(PUMA, q, meas).to_dict()
    assert not out["holding"] and out["mean_test"]["p"] < 1e-12
    assert out["spread_test"]["p"] > 0.01                          # the spread is still right
    assert "link2.da" in out["mean_shift"]["components"].split(",")[0]
    like = out["mean_shift"]["most_like"][0]
    assert like["input"] == "link2.da"
    assert like["shift"] == pytest.approx(0.1, rel=0.1)             # [mm], the built-in offset
    row = next(r for r in out["inputs"] if r["input"] == "link2.da")
    assert row["p_centre"] < 1e-10 and row["offset"] == pytest.approx(0.1, rel=0.15)
    assert "link2.da" in out["inputs_off"]


def test_bad_measurements_are_refused():
    q = np.zeros((5, 6))
    with pytest.raises(ValueError, match="measured_positions must have shape"):
        production_check(PUMA, q, np.zeros((3, 4, 3)))
    with pytest.raises(ValueError, match="at least 2 robots"):
        production_check(PUMA, q, np.zeros((1, 5, 3)))


def test_each_robot_at_its_own_readings():
    # real controllers read the same program a count or two apart: robot r is
    # measured, and identified, at its own readings
    sim = Simulator(PUMA, seed=91)
    q0 = sim.measurement_poses(sim.base_case())
    res = sim.resolution
    rng = np.random.default_rng(5)
    n_rob = 60
    q = q0[None] + rng.integers(-2, 3, (n_rob,) + q0.shape) * res
    tol, cal = PUMA.tolerances, PUMA.calibration
    deltas = tol.to_deltas(draw_inputs(tol, seed=91, start=0, stop=n_rob))
    meas = []
    for r in range(n_rob):
        _, cm = sim.robot(r)
        meas.append(simulate_measurements(
            PUMA.model, deltas[r], q[r], encoder_resolution=res, compliance=cm,
            noise_position=cal.noise_position, T_instrument_base=cal.T_instrument_base,
            rng=block_rng(91, Stream.NOISE, r)).positions)
    out = production_check(PUMA, q, np.array(meas)).to_dict()
    assert out["settings"]["own_readings"]
    assert out["holding"] and out["spread_test"]["p"] > 0.01 and out["mean_test"]["p"] > 0.01


def test_an_identified_instrument_pose_is_not_read_as_off_centre(tmp_path):
    # instrument `known: false`: every robot is measured from the same, really
    # displaced instrument; the base errors take that up — the check must not
    # call it an off-centre production
    text = (ROOT / "examples/puma560.yaml").read_text().replace("known: true", "known: false")
    path = tmp_path / "puma_unknown.yaml"
    path.write_text(text)
    d = tolerance.load_design(path)
    T_true = Simulator(d, seed=77).instrument_true()
    assert not np.allclose(T_true, d.calibration.T_instrument_base)
    q, meas, _ = _production(d, T_instrument_base=T_true)
    out = production_check(d, q, meas).to_dict()
    assert out["mean_test"]["dof"] < out["directions_judged"]
    assert out["holding"], (out["mean_test"], out["inputs_off"])
    assert any("instrument pose is identified" in n for n in out["notes"])


def test_the_drives_own_reading_is_not_production_s(tmp_path):
    # compliance not identified: the drives' deflection is read as geometry,
    # the same offset on every robot — the design's, not production's
    text = (ROOT / "examples/puma560.yaml").read_text().replace(
        "identify_compliance: true", "identify_compliance: false")
    path = tmp_path / "puma_geometric.yaml"
    path.write_text(text)
    d = tolerance.load_design(path)
    assert not d.calibration.identify_compliance
    q, meas, _ = _production(d)
    out = production_check(d, q, meas).to_dict()
    assert out["holding"], (out["mean_test"], out["inputs_off"])


def test_two_wider_bands_are_told_apart_from_their_overlaps():
    # two bands built wider: each flags inputs whose footprints overlap its
    # own; the attribution, one input at a time, keeps just the two
    q, meas, _ = _production(PUMA, widen=("link3.dalpha", 3.0))
    out = production_check(PUMA, q, meas).to_dict()
    assert len(out["inputs_off"]) > 1                       # the overlaps are flagged too
    assert [x["input"] for x in out["attribution"]] == ["link3.dalpha"]
    # and with a second one
    tol = PUMA.tolerances
    sim = Simulator(PUMA, seed=78)
    qq = sim.measurement_poses(sim.base_case())
    x = draw_inputs(tol, seed=78, start=0, stop=R)
    x[:, tol.names.index("link3.dalpha")] *= 3.0
    x[:, tol.names.index("base.da")] *= 2.5
    deltas = tol.to_deltas(x)
    cal = PUMA.calibration
    meas = np.array([simulate_measurements(
        PUMA.model, deltas[r], qq, encoder_resolution=sim.resolution, compliance=sim.robot(r)[1],
        noise_position=cal.noise_position, T_instrument_base=cal.T_instrument_base,
        rng=block_rng(78, Stream.NOISE, r)).positions for r in range(R)])
    out = production_check(PUMA, qq, meas).to_dict()
    got = {x["input"]: x["band_factor"] for x in out["attribution"]}
    assert set(got) == {"link3.dalpha", "base.da"}
    assert got["link3.dalpha"] == pytest.approx(3.0, rel=0.2)
    assert got["base.da"] == pytest.approx(2.5, rel=0.2)
