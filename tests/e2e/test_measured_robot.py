"""One robot calibrated from its measurement file (`calibrate --measurements`),
round trip: a robot with known errors is simulated with the project's
measurement simulation, its measurements written in both layouts by the
test's own writers, calibrated from the file, and its accuracy compared
with the true robot; the exported URDF (Pinocchio) and `analyse
--identified` give the calibrated positions."""
import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from typer.testing import CliRunner

from calibration.simulate import simulate_measurements, true_positions
from calibration.studies import Simulator
from tolerance.cli import app
from tolerance.sampling import workspace_poses
from tolerance.schema import load_design

ROOT = Path(__file__).resolve().parents[2]
DESIGN = ROOT / "examples" / "puma560.yaml"
runner = CliRunner()
SIGMA = 5e-5                  # the design's tracker σ per axis [m]


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def write_figaroh(path, names, q, p):
    lines = [",".join(["x1", "y1", "z1"] + list(names))]
    lines += [",".join(repr(float(v)) for v in np.r_[pk, qk]) for qk, pk in zip(q, p)]
    path.write_text("\n".join(lines) + "\n")


def write_eol(path, names, q, p):
    lines = [",".join(["robot"] + [f"{n}_deg" for n in names] + ["x_mm", "y_mm", "z_mm"])]
    lines += [",".join(["SN7"] + [repr(float(v)) for v in np.r_[np.degrees(qk), pk * 1e3]])
              for qk, pk in zip(q, p)]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="module")
def robot(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("robot")
    d = load_design(DESIGN)
    sim = Simulator(d, seed=31)
    q = sim.measurement_poses(sim.base_case())
    delta, cm = sim.robot(0)
    cal = d.calibration
    kw = dict(encoder_resolution=sim.resolution, compliance=cm, noise_position=SIGMA,
              T_instrument_base=cal.T_instrument_base)
    meas = simulate_measurements(d.model, delta, q, rng=np.random.default_rng(5), **kw)
    q_h = workspace_poses(d.workspace.limits, 60, "random", seed=77)
    held = simulate_measurements(d.model, delta, q_h, rng=np.random.default_rng(6), **kw)
    write_figaroh(tmp / "robot_fig.csv", d.model.joint_names, meas.q_read, meas.positions)
    write_eol(tmp / "robot_eol.csv", d.model.joint_names, meas.q_read, meas.positions)
    write_figaroh(tmp / "held.csv", d.model.joint_names, held.q_read, held.positions)
    q_f = workspace_poses(d.workspace.limits, 200, "random", seed=78)
    truth = true_positions(d.model, delta, q_f, compliance=cm,
                           encoder_resolution=sim.resolution, rng=np.random.default_rng(7))
    return dict(tmp=tmp, design=d, sim=sim, q=meas.q_read, p=meas.positions, q_f=q_f,
                truth=truth)


def _calibrate(robot, name, *extra):
    tmp = robot["tmp"]
    out = tmp / f"{name}.json"
    r = run("calibrate", DESIGN, "--measurements", tmp / name, "--json", out, *extra)
    assert r.exit_code in (0, 1), r.output
    data = json.loads(out.read_text())
    v = data["calibration"]["validation"]
    assert r.exit_code == (0 if v["verdict"] == "met" else 1)
    assert v["verdict"] != "met" or v["spec_met"]
    return data, r.output


def test_both_layouts_identify_the_same_robot(robot):
    a, text = _calibrate(robot, "robot_fig.csv")
    b, _ = _calibrate(robot, "robot_eol.csv")
    assert a["measurements"]["layout"] == "figaroh" and b["measurements"]["layout"] == "end_of_line"
    ca, cb = a["calibration"], b["calibration"]
    assert ca["kind"] == "measured-robot" and len(ca["identified"]) == 42 + 2
    for pa, pb in zip(ca["identified"], cb["identified"]):
        assert pa["name"] == pb["name"] and pa["status"] == pb["status"]
        assert pa["value"] == pytest.approx(pb["value"], rel=1e-8, abs=1e-10)
    assert {p["status"] for p in ca["identified"]} <= {"alone", "in_combination",
                                                       "not_identified", "weak"}
    assert ca["validation"]["method"] == "5-fold cross-validation"
    # compliances printed, and the two drives of the design identified
    assert [x["joint"] for x in ca["identified_compliance"]] == ["J2", "J3"]
    assert "compliance J2:" in text and "compliance J3:" in text
    # residuals at the noise: √3·σ for a 3-D point, within sampling (80 points, 25+2 fitted)
    assert 0.8 * np.sqrt(3) * SIGMA * 1e3 < ca["residual_rms_mm"] < 1.1 * np.sqrt(3) * SIGMA * 1e3


def _calibrated_positions(d, ident, q):
    """The calibrated model of identified.yaml at readings q: δ and the
    compliances, torques from the design's masses (Pinocchio's gravity)."""
    delta = np.array(ident["si"]["delta"])
    c = np.array(ident["si"]["compliance"])
    sim = Simulator(d)
    q_eff = np.array(q, dtype=float)
    if c.size:
        tau = sim.gravity.torques(q_eff)[:, sim.drive_joints]
        q_eff[:, sim.drive_joints] -= c * tau
    return d.model.tool_position(q_eff, delta)


def test_round_trip_accuracy_urdf_and_identified(robot):
    tmp, d = robot["tmp"], robot["design"]
    data, _ = _calibrate(robot, "robot_fig.csv", "--validate", tmp / "held.csv",
                         "--export-parameters", tmp / "identified.yaml",
                         "--export-urdf", tmp / "calibrated.urdf", "--html", tmp / "robot.html")
    html = (tmp / "robot.html").read_text()
    assert "link1.da" in html and "J2" in html        # the identified parameters and compliances
    ident = yaml.safe_load((tmp / "identified.yaml").read_text())
    assert len(ident["parameters"]) == 42
    assert ident["measurements"]["sha256"] == data["measurements"]["sha256"]
    # the calibrated model against the true robot over the workspace (no noise)
    err = np.linalg.norm(_calibrated_positions(d, ident, robot["q_f"]) - robot["truth"], axis=-1)
    before = np.linalg.norm(d.model.tool_position(robot["q_f"]) - robot["truth"], axis=-1)
    rms = np.sqrt(np.mean(err ** 2))
    assert rms < SIGMA and np.sqrt(np.mean(before ** 2)) > 10 * rms
    # held-out residuals: the model's error and the instrument's noise together
    v = data["calibration"]["validation"]
    assert v["method"] == "held_out" and v["configurations"] == 60
    expected = np.sqrt(3 * SIGMA ** 2 + rms ** 2) * 1e3
    assert v["rms_mm"] == pytest.approx(expected, rel=0.2)
    # the URDF: Pinocchio's forward kinematics = the identified geometric model
    pm = pin.buildModelFromUrdf(str(tmp / "calibrated.urdf"))
    pd_ = pm.createData()
    fid = pm.getFrameId("tool_point")
    q = robot["q_f"][:50]
    p_pin = []
    for qk in q:
        pin.framesForwardKinematics(pm, pd_, qk)
        p_pin.append(pd_.oMf[fid].translation.copy())
    np.testing.assert_allclose(np.array(p_pin), d.model.tool_position(q, np.array(ident["si"]["delta"])),
                               atol=1e-9, rtol=0)


def test_measurements_do_not_combine_with_the_simulation(robot):
    r = run("calibrate", DESIGN, "--measurements", robot["tmp"] / "robot_fig.csv", "--robots", 5)
    assert r.exit_code == 2 and "--robots" in r.output
    r = run("calibrate", DESIGN, "--export-urdf", robot["tmp"] / "x.urdf")
    assert r.exit_code == 2 and not (robot["tmp"] / "x.urdf").exists()


def test_bad_file_exit_2_located_nothing_written(robot):
    tmp = robot["tmp"]
    text = (tmp / "robot_fig.csv").read_text().splitlines()
    fields = text[3].split(",")
    fields[1] = "nan"
    text[3] = ",".join(fields)
    (tmp / "bad.csv").write_text("\n".join(text) + "\n")
    out = tmp / "bad.json"
    r = run("calibrate", DESIGN, "--measurements", tmp / "bad.csv", "--json", out,
            "--export-urdf", tmp / "bad.urdf")
    assert r.exit_code == 2
    assert "bad.csv:4:2: y1: not a finite number" in r.output
    assert not out.exists() and not (tmp / "bad.urdf").exists()


def test_an_outlier_is_flagged_and_dropped(robot):
    tmp, q, p = robot["tmp"], robot["q"], robot["p"].copy()
    p[17] += [0.0, 0.0, 1.5e-3]                          # a 1.5 mm blunder on configuration 18
    write_figaroh(tmp / "blunder.csv", robot["design"].model.joint_names, q, p)
    data, _ = _calibrate(robot, "blunder.csv")
    out = data["calibration"]["outliers"]
    assert [o["line"] for o in out] == [19] and not out[0]["dropped"]       # header is line 1
    kept, _ = _calibrate(robot, "blunder.csv", "--drop-outliers")
    assert kept["calibration"]["outliers"][0]["dropped"]
    assert kept["calibration"]["settings"]["used"] == 79
    assert kept["calibration"]["residual_rms_mm"] < 0.8 * data["calibration"]["residual_rms_mm"]


def test_analyse_identified_gives_the_calibrated_positions(robot):
    from tolerance.analysis import design_poses
    tmp, d = robot["tmp"], robot["design"]
    ident_path = tmp / "identified2.yaml"
    _calibrate(robot, "robot_fig.csv", "--export-parameters", ident_path)
    out = tmp / "an.json"
    r = run("analyse", DESIGN, "--identified", ident_path, "--json", out, "--html", tmp / "c.html")
    assert r.exit_code in (0, 1), r.output
    assert (tmp / "c.html").read_text().lstrip().lower().startswith("<!doctype html")
    c = json.loads(out.read_text())["calibrated_robot"]
    ident = yaml.safe_load(ident_path.read_text())
    poses = design_poses(d, d.analysis.seed)
    p_cal = _calibrated_positions(d, ident, poses)
    np.testing.assert_allclose(np.array(c["deviation_from_nominal"]["per_pose_mm"]) / 1e3,
                               np.linalg.norm(p_cal - d.model.tool_position(poses), axis=-1),
                               atol=1e-12)
    # prediction std √trace(JΣJᵀ) with J by central differences of the calibrated model
    theta = np.r_[ident["si"]["delta"], ident["si"]["compliance"]]
    cov = np.array(ident["si"]["covariance"])
    n = len(ident["si"]["delta"])
    J = np.empty((len(poses), 3, theta.size))
    for k in range(theta.size):
        h = 1e-7 if k < n else 1e-9
        for sgn in (1, -1):
            t = theta.copy()
            t[k] += sgn * h
            pk = _calibrated_positions(d, {"si": {"delta": t[:n], "compliance": t[n:]}}, poses)
            J[:, :, k] = pk / (2 * h) if sgn == 1 else J[:, :, k] - pk / (2 * h)
    std = np.sqrt(np.einsum("pik,kl,pil->p", J, cov, J))
    np.testing.assert_allclose(np.array(c["prediction_std"]["per_pose_mm"]) / 1e3, std,
                               rtol=1e-4, atol=1e-9)
    # a design with other tolerances is refused
    other = tmp / "other.yaml"
    other.write_text(DESIGN.read_text().replace("±0.05 mm", "±0.06 mm"))
    for f in (ROOT / "examples").glob("*.urdf"):
        (tmp / f.name).write_text(f.read_text())
    r = run("analyse", other, "--identified", ident_path)
    assert r.exit_code == 2 and "identified with other tolerances" in r.output


def test_pose_measurements_with_figaroh_orientation_columns(tmp_path):
    # orientation columns as FIGAROH writes them (roll-pitch-yaw, here from
    # scipy's extrinsic xyz): full-pose identification, 4R + 6 = 30 geometric
    from scipy.spatial.transform import Rotation
    src = DESIGN.read_text().replace("measure: position", "measure: pose").replace(
        "noise: {position: 0.05 mm}", "noise: {position: 0.05 mm, orientation: 0.002 deg}")
    design = tmp_path / "pose.yaml"
    design.write_text(src)
    d = load_design(design)
    sim = Simulator(d, seed=3)
    q = workspace_poses(d.calibration.limits, 80, "random", seed=3)
    delta, cm = sim.robot(0)
    cal = d.calibration
    m = simulate_measurements(d.model, delta, q, encoder_resolution=sim.resolution, compliance=cm,
                              measure="pose", noise_position=cal.noise_position,
                              noise_orientation=cal.noise_orientation,
                              T_instrument_base=cal.T_instrument_base, rng=np.random.default_rng(2))
    rpy = Rotation.from_matrix(m.rotations).as_euler("xyz")
    rows = ["x1,y1,z1,phix1,phiy1,phiz1," + ",".join(d.model.joint_names)]
    rows += [",".join(repr(float(v)) for v in np.r_[p, a, qk])
             for qk, p, a in zip(m.q_read, m.positions, rpy)]
    (tmp_path / "pose.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "pose.json"
    r = run("calibrate", design, "--measurements", tmp_path / "pose.csv", "--json", out)
    assert r.exit_code in (0, 1), r.output
    c = json.loads(out.read_text())["calibration"]
    assert c["parameters_identifiable"] == 30 + 2 and c["settings"]["measure"] == "pose"
    assert 0.8 * np.sqrt(3) * SIGMA * 1e3 < c["residual_rms_mm"] < 1.1 * np.sqrt(3) * SIGMA * 1e3
    assert c["outliers"] == []
