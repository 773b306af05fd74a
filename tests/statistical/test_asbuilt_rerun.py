"""`asbuilt --rerun`: a production with one band built wider moves the
fleet's figures the way an independent simulation of the design with that
band widened in its YAML does; robots measured at their own
configurations; each robot's identified parameters in the JSON."""
import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import tolerance
from calibration.simulate import simulate_measurements
from calibration.studies import Simulator
from tolerance.analysis import analyse
from tolerance.cli import app
from tolerance.sampling import Stream, block_rng, draw_inputs, workspace_poses

ROOT = Path(__file__).resolve().parents[2]
DESIGN = ROOT / "examples" / "puma560.yaml"
PUMA = tolerance.load_design(DESIGN)
R, SAMPLES = 30, 2000


def _fleet(path, *, widen=None, own=False, seed=55):
    """R robots of another seed written as an end-of-line file; widen =
    (input, factor); own: every robot at its own random configurations."""
    sim = Simulator(PUMA, seed=seed)
    q0 = sim.measurement_poses(sim.base_case())
    tol, cal, m = PUMA.tolerances, PUMA.calibration, PUMA.model
    x = draw_inputs(tol, seed=seed, start=0, stop=R)
    if widen:
        x[:, tol.names.index(widen[0])] *= widen[1]
    deltas = tol.to_deltas(x)
    lines = ["robot," + ",".join(f"{j}_rad" for j in m.joint_names) + ",x_m,y_m,z_m"]
    for r in range(R):
        q = workspace_poses(cal.limits, 70 + r % 3, "random", seed=1000 + r) if own else q0
        meas = simulate_measurements(m, deltas[r], q, encoder_resolution=sim.resolution,
                                     compliance=sim.robot(r)[1], noise_position=cal.noise_position,
                                     T_instrument_base=cal.T_instrument_base,
                                     rng=block_rng(seed, Stream.NOISE, r))
        lines += [f"SN{r}," + ",".join(repr(float(v)) for v in np.r_[qk, pk])
                  for qk, pk in zip(meas.q_read, meas.positions)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _asbuilt(tmp_path, csv, *extra):
    out = tmp_path / "ab.json"
    r = CliRunner().invoke(app, ["asbuilt", str(DESIGN), str(csv), "--json", str(out), *extra])
    assert r.exit_code in (0, 1), r.output
    return json.loads(out.read_text())["as_built"], r.output


def test_rerun_moves_like_an_independent_simulation_of_the_wider_band(tmp_path):
    a, text = _asbuilt(tmp_path, _fleet(tmp_path / "wide.csv", widen=("base.dalpha", 2.5)),
                       "--rerun", "--samples", SAMPLES)
    rr = a["rerun"]
    assert [c["input"] for c in rr["changes"]] == ["base.dalpha"]
    assert "rerun (2000 robots" in text
    # the independent route: the design with that band widened in its YAML
    wide = tmp_path / "wide.yaml"
    wide.write_text(DESIGN.read_text().replace("dalpha: ±0.03 deg", "dalpha: ±0.075 deg", 1))
    ref_d = analyse(PUMA, samples=SAMPLES).accuracy.metric_per_robot * 1e3
    ref_w = analyse(tolerance.load_design(wide), samples=SAMPLES).accuracy.metric_per_robot * 1e3
    assert rr["design"]["mean_mm"] == pytest.approx(ref_d.mean(), rel=1e-12)
    for key, f in (("mean_mm", np.mean), ("p95_mm", lambda v: np.quantile(v, 0.95))):
        moved, expected = rr["as_built"][key] - rr["design"][key], f(ref_w) - f(ref_d)
        assert expected > 0.05 * f(ref_d)                     # the wider band matters
        # the band factor is estimated from 30 robots (±13 %): so is the movement
        assert 0.7 < moved / expected < 1.45, (key, moved, expected)


def test_own_configurations_and_each_robots_parameters(tmp_path):
    a, _ = _asbuilt(tmp_path, _fleet(tmp_path / "own.csv", own=True))
    assert a["settings"]["own_configurations"] and a["holding"]
    assert a["spread_test"]["p"] > 0.001 and a["mean_test"]["p"] > 0.001
    rob = a["robots_identified"]
    assert len(rob) == R and len(rob[0]["identified"]) == 42
    assert {p["status"] for p in rob[0]["identified"]} <= {"alone", "in_combination",
                                                          "not_identified", "weak"}
    assert [c["joint"] for c in rob[0]["identified_compliance"]] == ["J2", "J3"]
    # the residuals are at the tracker's noise, √3·σ
    rms = np.array([r["residual_rms_mm"] for r in rob])
    assert 0.8 * np.sqrt(3) * 0.05 < np.median(rms) < 1.15 * np.sqrt(3) * 0.05
    # the per-configuration residuals are those the RMS is taken of
    for r in rob[:3]:
        res = np.array(r["residuals_mm"])
        assert res.size in (70, 71, 72)
        assert np.sqrt(np.mean(res ** 2)) == pytest.approx(r["residual_rms_mm"], rel=1e-6)


def _encoders_only(tmp_path, identify):
    text = DESIGN.read_text()
    a, b = text.index("drives:"), text.index("tolerances:")
    drives = ("drives:\n" + "".join(f"  J{j}: {{encoder: {{counts_per_rev: 2500, reduction: 100}}}}\n"
                                    for j in (1, 2, 3))) if identify is None else text[a:b]
    text = text[:a] + drives + "\n" + text[b:]
    text = text.replace("identify_compliance: true", f"identify_compliance: {str(bool(identify)).lower()}")
    p = tmp_path / f"enc_{identify}.yaml"
    p.write_text(text)
    return tolerance.load_design(p)


@pytest.mark.parametrize("identify", [None, False])
def test_the_drive_note_only_for_compliant_drives(tmp_path, identify):
    from calibration.asbuilt import production_check
    d = _encoders_only(tmp_path, identify)
    q = workspace_poses(d.calibration.limits, 40, "random", seed=3)
    meas = np.array([simulate_measurements(d.model, np.zeros(d.model.n_params), q,
                                           noise_position=5e-5, T_instrument_base=d.calibration
                                           .T_instrument_base, rng=np.random.default_rng(r))
                     .positions for r in range(3)])
    notes = production_check(d, q, meas).notes
    said = any("compliance is not identified" in n for n in notes)
    assert said == (identify is False)       # encoders only: nothing to identify, no note
