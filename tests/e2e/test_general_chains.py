"""The inverse mode and the as-built check on chains unlike the examples:
a gantry from URDF (three prismatic joints, unaligned axes, a continuous
joint) and a 7-joint URDF arm measured in full pose from an instrument whose
pose is identified. What must hold on any chain: the outputs are complete
and consistent, and the real identification agrees with the first order."""
import shutil
from pathlib import Path

import numpy as np
import pytest

import tolerance
from calibration.asbuilt import production_check
from calibration.simulate import simulate_measurements
from calibration.studies import Simulator
from tolerance.decisions import calibration_and_decisions
from tolerance.sampling import Stream, block_rng, draw_inputs

DATA = Path(__file__).resolve().parents[1] / "data" / "urdf"

GANTRY = """schema_version: 1
name: gantry
robot:
  kinematics: {convention: urdf, file: gantry.urdf}
  tool: {xyz: [0, 0, 50], units: {length: mm}}
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg}
spec: {accuracy: 0.6 mm, yield: 0.99, after_calibration: 0.15 mm}
analysis: {samples: 500, seed: 3}
calibration:
  measurements: 30
  noise: {position: 0.03 mm}
  instrument: {known: true, xyz: [0, 0, 0], units: {length: mm}}
  poses: {select: optimised, index: O1, candidates: 300}
  validation_poses: 150
  robots: 30
  max_robots: 30              # no growth: the test stays cheap
"""

ARM7 = """schema_version: 1
name: arm7
robot:
  kinematics: {convention: urdf, file: arm7.urdf, base: arm7_link0, tip: arm7_hand_tcp}
  tool: {xyz: [0, 0, 10], units: {length: mm}}
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg}
  costs: {length: {a: 1, b: 0.05 mm}, angle: {a: 1, b: 0.01 deg}}
spec: {accuracy: 0.5 mm, after_calibration: 0.1 mm}
analysis: {samples: 500, seed: 3}
calibration:
  measurements: 40
  measure: pose
  noise: {position: 0.03 mm, orientation: 0.002 deg}
  instrument: {known: false, xyz: [1500, 0, 0], rpy: [0, 0, 180], units: {length: mm, angle: deg}}
  poses: {select: random}
  validation_poses: 150
  robots: 30
  max_robots: 30              # no growth: the test stays cheap
"""


@pytest.fixture(scope="module", params=["gantry", "arm7"])
def design(request, tmp_path_factory):
    tmp = tmp_path_factory.mktemp(request.param)
    for f in ("gantry.urdf", "arm7.urdf"):
        shutil.copy(DATA / f, tmp / f)
    path = tmp / f"{request.param}.yaml"
    path.write_text(GANTRY if request.param == "gantry" else ARM7)
    return tolerance.load_design(path)


@pytest.fixture(scope="module")
def decided(design):
    return calibration_and_decisions(design)


def test_inverse_mode_is_complete_on_any_chain(design, decided):
    cal, inv = decided
    out = inv.to_dict()
    recs = out["recommendations"]
    assert [r["name"] for r in recs] == design.tolerances.names
    assert {r["action"] for r in recs} <= {"tighten", "keep", "loosen"}
    assert all(r["effect_before_mm"] >= 0 and r["effect_after_mm"] >= 0 for r in recs)
    assert sum(out["contributors_share"].values()) == pytest.approx(1.0, abs=1e-9)
    s = out["settings"]
    assert 0 < s["fitted"] <= s["identifiable"] == cal["parameters_identifiable"]
    if design.costs:
        al = out["allocation"]
        assert al["feasible"] and al["cost_allocated"] <= al["cost_design"] + 1e-9


def test_pose_measurement_noise_left_against_the_real_identification(design, decided):
    """The 7-joint arm measured in full pose from an unknown instrument: what
    the instrument's position and orientation noise leave after calibration
    (the inverse mode's first-order figure) against the real, iterated
    identification of other rigid robots measured with that noise and with
    none, the difference of their mean squares robot by robot."""
    import dataclasses
    if design.calibration.measure != "pose":
        pytest.skip("the gantry is measured in position")
    out = decided[1].to_dict()
    noise_mm = out["contributors_rms_mm"]["instrument_noise"]
    assert noise_mm > 0.5 * out["contributors_rms_mm"]["total"]       # what is left here
    sim = Simulator(design, seed=99)
    case = dataclasses.replace(sim.base_case(), compliance=False, encoder=False)
    assert case.measure == "pose" and not case.instrument_known
    q = sim.measurement_poses(case)
    val = sim.validation_poses(design.calibration.validation_poses)
    R = 30
    noisy = sim.run(case, R, val, q_measured=q)
    exact = sim.run(dataclasses.replace(case, noise_position=1e-9, noise_orientation=1e-12),
                    R, val, q_measured=q)
    diff = np.mean(noisy.error_after ** 2, axis=1) - np.mean(exact.error_after ** 2, axis=1)
    z = (diff.mean() - (noise_mm * 1e-3) ** 2) / (diff.std(ddof=1) / np.sqrt(R))
    assert abs(z) < 4, (np.sqrt(diff.mean()) * 1e3, noise_mm, z)


def test_as_built_holds_for_production_to_the_design(design):
    sim = Simulator(design, seed=21)
    q = sim.measurement_poses(sim.base_case())
    cal, tol = design.calibration, design.tolerances
    R = 150              # the gantry shares link2.da's footprint among four inputs
    deltas = tol.to_deltas(draw_inputs(tol, seed=21, start=0, stop=R))
    T = cal.T_instrument_base if cal.instrument_known else sim.instrument_true()
    meas = np.array([simulate_measurements(
        design.model, deltas[r], q, noise_position=cal.noise_position, T_instrument_base=T,
        rng=block_rng(21, Stream.NOISE, r)).positions for r in range(R)])
    out = production_check(design, q, meas).to_dict()
    assert out["holding"], (out["mean_test"], out["spread_test"], out["inputs_off"])
    # a band three times wider is caught on the same robots
    x = draw_inputs(tol, seed=21, start=0, stop=R)
    j = tol.names.index("link2.da")
    x[:, j] *= 3.0
    wide = tol.to_deltas(x)
    meas = np.array([simulate_measurements(
        design.model, wide[r], q, noise_position=cal.noise_position, T_instrument_base=T,
        rng=block_rng(21, Stream.NOISE, r)).positions for r in range(R)])
    out = production_check(design, q, meas).to_dict()
    assert not out["holding"]
    assert "link2.da" in out["inputs_off"] or any(
        "link2.da" in n for n in out["notes"] if "indistinguishable" in n)
