"""Real measurements taken at a used tool (`calibration.tool: side`, a target
100 mm off the J6 axis): `calibrate --measurements` and `tolerance asbuilt`
read them on the chain whose tool is the target. The robots are simulated
here by the placement rule

    T_base_side = T_base_tool(q, δ) · T_tool⁻¹ · T_side · E(δ_side)

with this file's own E(δ), noise and writers, and the results compared with
the true robots, with Pinocchio's forward kinematics of the exported URDF,
and with the same data read on a design whose robot.tool is the target."""
import json
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from typer.testing import CliRunner

from tolerance.cli import app
from tolerance.sampling import workspace_poses
from tolerance.schema import load_design
from helpers import rot as _rot, error_T as _E, error_T_inverse as _E_inv, placement as _placement

runner = CliRunner()

DESIGN = """\
schema_version: 1
name: PUMA-class arm measured at a side target
robot:
  kinematics:
    convention: dh
    units: {length: mm, angle: deg}
    joints:
      - {name: J1, d: 671.8,  a: 0,     alpha: 90,  limits: [-160, 160]}
      - {name: J2, d: 0,      a: 431.8, alpha: 0,   limits: [-45, 225]}
      - {name: J3, d: 150.05, a: 20.3,  alpha: -90, limits: [-225, 45]}
      - {name: J4, d: 431.8,  a: 0,     alpha: 90,  limits: [-110, 170]}
      - {name: J5, d: 0,      a: 0,     alpha: -90, limits: [-100, 100]}
      - {name: J6, d: 0,      a: 0,     alpha: 0,   limits: [-266, 266]}
  tool: TOOL
TOOLS
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg, distribution: normal, k: 3}
  transforms:
    base: {da: ±0.2 mm, db: ±0.2 mm, dc: ±0.2 mm, dalpha: ±0.03 deg, dbeta: ±0.03 deg,
           dgamma: ±0.03 deg}
    link5: {dgamma: ±0.03 deg}
    tool: TOOL_BANDS
workspace:
  poses: 50
spec:
  accuracy: 50 mm
  metric: rms
  yield: 0.95
  after_calibration: 0.2 mm
analysis:
  samples: 200
  seed: 3
calibration:
  measurements: 40
  measure: position
  noise: {position: 0.02 mm}
  instrument: {known: true, xyz: [2000, 0, 0], rpy: [0, 0, 180], units: {length: mm, angle: deg}}
  tool: MEASURED
"""
FLANGE = "{xyz: [0, 0, 100], units: {length: mm}}"
TARGET = "{xyz: [100, 0, 100], rpy: [0, 0, 30], units: {length: mm, angle: deg}}"
SIDE = ("  tools:\n    side:\n      xyz: [100, 0, 100]\n      rpy: [0, 0, 30]\n"
        "      units: {length: mm, angle: deg}\n      mount: MOUNT")
MOUNT = "{da: ±0.1 mm, db: ±0.1 mm, dc: ±0.1 mm, dgamma: ±0.03 deg}"
TOOL_BANDS = "{da: ±0.1 mm, db: ±0.1 mm, dc: ±0.1 mm}"
ZERO = "{da: 0 mm, db: 0 mm, dc: 0 mm, dalpha: 0 deg, dbeta: 0 deg, dgamma: 0 deg}"


def _design(tmp, name, *, mount=MOUNT, bands=TOOL_BANDS, moved=False):
    """At the side target (a used tool), or with robot.tool moved onto it."""
    text = (DESIGN.replace("TOOL_BANDS", bands)
            .replace("  tool: TOOL", f"  tool: {TARGET if moved else FLANGE}")
            .replace("TOOLS\n", "" if moved else SIDE.replace("MOUNT", mount) + "\n")
            .replace("MEASURED", "tool" if moved else "side"))
    path = Path(tmp) / f"{name}.yaml"
    path.write_text(text)
    return path


# -- the test's own placement rule ---------------------------------------------------------


X = np.linalg.inv(_placement([0, 0, 100])) @ _placement([100, 0, 100], [0, 0, 30])


def _robots(d, R, *, seed, mount_factor=1.0):
    """R robots drawn from the design's bands (mount ×mount_factor): their
    errors δ (R, n_params) and the target's mounts (R, 6)."""
    rng = np.random.default_rng(seed)
    tol = d.tolerances
    delta = tol.to_deltas(tol.inputs_from_unit(rng.random((R, tol.n_inputs))))
    ms = d.tool_mounts
    mount = np.zeros((R, 6)) if ms is None or ms.n_inputs == 0 else \
        ms.to_deltas(ms.inputs_from_unit(rng.random((R, ms.n_inputs))))[:, :6] * mount_factor
    return delta, mount


def _measured(d, q, delta, mount, rng):
    """The target's positions in the instrument frame, with the instrument's noise."""
    cal = d.calibration
    p = (d.model.tool_pose(q, delta) @ X @ _E(mount))[:, :3, 3]
    T = cal.T_instrument_base
    return p @ T[:3, :3].T + T[:3, 3] + rng.standard_normal(p.shape) * cal.noise_position


def _write_figaroh(path, names, q, p):
    lines = [",".join(["x1", "y1", "z1"] + list(names))]
    lines += [",".join(repr(float(v)) for v in np.r_[pk, qk]) for qk, pk in zip(q, p)]
    path.write_text("\n".join(lines) + "\n")


def _write_eol(path, names, q, ps):
    lines = [",".join(["robot"] + [f"{n}_deg" for n in names] + ["x_mm", "y_mm", "z_mm"])]
    lines += [",".join([f"SN{r:03d}"] + [repr(float(v)) for v in np.r_[np.degrees(qk), pk * 1e3]])
              for r, p in enumerate(ps) for qk, pk in zip(q, p)]
    path.write_text("\n".join(lines) + "\n")


def _calibrate(tmp, design, csv, name):
    out, urdf = tmp / f"{name}.json", tmp / f"{name}.urdf"
    r = runner.invoke(app, ["calibrate", str(design), "--measurements", str(csv), "--json",
                            str(out), "--export-urdf", str(urdf), "--export-parameters",
                            str(tmp / f"{name}.yaml"), "--quiet"])
    assert r.exit_code in (0, 1), r.output
    return json.loads(out.read_text()), urdf


def _urdf_tool(urdf, q):
    """Pinocchio's pose of the exported URDF's tool frame (m, 4, 4)."""
    pm = pin.buildModelFromUrdf(str(urdf))
    pd_ = pm.createData()
    fid = pm.getFrameId("tool_point")
    out = []
    for qk in q:
        pin.framesForwardKinematics(pm, pd_, qk)
        out.append(pd_.oMf[fid].homogeneous.copy())
    return np.array(out)


def test_one_robot_measured_at_the_target_is_recovered_with_its_own_tool(tmp_path):
    path = _design(tmp_path, "side")
    d = load_design(path)
    delta, mount = _robots(d, 1, seed=3)
    q = workspace_poses(d.workspace.limits, 60, "random", seed=5)
    y = _measured(d, q, delta[0], mount[0], np.random.default_rng(4))
    _write_figaroh(tmp_path / "robot.csv", d.model.joint_names, q, y)
    data, urdf = _calibrate(tmp_path, path, tmp_path / "robot.csv", "robot")
    cal = data["calibration"]
    assert cal["settings"]["measured_point"] == "tools.side"
    # the chain's own errors: its tool transform carries the target's mount,
    # E(δ_n) · X · E(δ_side) · X⁻¹ — what measurements at the target can tell
    true = delta[0].copy()
    true[-6:] = _E_inv(_E(delta[0][-6:]) @ X @ _E(mount[0]) @ np.linalg.inv(X))
    names = list(d.model.param_names)
    conv = {"mm": 1e-3, "deg": np.pi / 180}
    alone = [p for p in cal["identified"] if p["status"] == "alone"]
    assert len(alone) >= 12 and any(p["name"].startswith("tool.") for p in alone)
    for p in alone:
        k = names.index(p["name"])
        z = (p["value"] * conv[p["unit"]] - true[k]) / (p["std"] * conv[p["unit"]])
        assert abs(z) < 4.0, (p["name"], z)               # 16 of them: 4σ each
    # the exported URDF is the chain with its own tool (Pinocchio), and the target
    # carried on it is where the true robot's target is, to the instrument's level
    si = np.array([p["value"] * conv[p["unit"]] for p in cal["identified"]
                   if not p["name"].startswith("compliance")])
    q_f = workspace_poses(d.workspace.limits, 40, "random", seed=9)
    T_pin = _urdf_tool(urdf, q_f)
    np.testing.assert_allclose(T_pin[:, :3, 3], d.model.tool_position(q_f, si), rtol=0,
                               atol=1e-9)
    err = (T_pin @ X)[:, :3, 3] - (d.model.tool_pose(q_f, delta[0]) @ X @ _E(mount[0]))[:, :3, 3]
    before = (d.model.tool_pose(q_f) @ X)[:, :3, 3] - \
        (d.model.tool_pose(q_f, delta[0]) @ X @ _E(mount[0]))[:, :3, 3]
    rms = lambda e: float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    assert rms(err) < 2 * d.calibration.noise_position and rms(before) > 10 * rms(err), \
        (rms(err), rms(before))


def test_measured_at_the_target_equals_robot_tool_moved_there(tmp_path):
    # no band on the tool transform or the mount: both designs then describe the
    # same robots with the same prior, and read the same file
    a = _design(tmp_path, "at_side", mount="{}", bands=ZERO)
    b = _design(tmp_path, "moved", bands=ZERO, moved=True)
    da = load_design(a)
    delta, _ = _robots(da, 1, seed=8)
    q = workspace_poses(da.workspace.limits, 60, "random", seed=6)
    y = _measured(da, q, delta[0], np.zeros(6), np.random.default_rng(2))
    _write_figaroh(tmp_path / "robot.csv", da.model.joint_names, q, y)
    ja, ua = _calibrate(tmp_path, a, tmp_path / "robot.csv", "a")
    jb, ub = _calibrate(tmp_path, b, tmp_path / "robot.csv", "b")
    ca, cb = ja["calibration"], jb["calibration"]
    conv = {"mm": 1e-3, "deg": np.pi / 180}
    si = lambda c: np.array([p["value"] * conv[p["unit"]] for p in c["identified"]])
    va, vb = si(ca), si(cb)
    np.testing.assert_allclose(va[:-6], vb[:-6], rtol=0, atol=1e-9)
    # a's tool transform is b's carried back to the flange: E_a = X · E_b · X⁻¹
    np.testing.assert_allclose(va[-6:], _E_inv(X @ _E(vb[-6:]) @ np.linalg.inv(X)),
                               rtol=0, atol=1e-9)
    assert [p["status"] for p in ca["identified"]][:-6] == \
        [p["status"] for p in cb["identified"]][:-6]
    std = lambda c: np.array([p["std"] * conv[p["unit"]] for p in c["identified"]])
    np.testing.assert_allclose(std(ca)[:-6], std(cb)[:-6], rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(ca["residuals_mm"], cb["residuals_mm"], rtol=0, atol=1e-6)
    for key in ("rms_mm", "max_mm", "metric_mm"):
        assert ca["validation"][key] == pytest.approx(cb["validation"][key], abs=1e-6)
    assert [o["line"] for o in ca["outliers"]] == [o["line"] for o in cb["outliers"]]
    # the URDFs: a's tool frame carries the target where b's tool frame is
    q_f = workspace_poses(da.workspace.limits, 20, "random", seed=7)
    np.testing.assert_allclose((_urdf_tool(ua, q_f) @ X)[:, :3, 3],
                               _urdf_tool(ub, q_f)[:, :3, 3], rtol=0, atol=1e-9)


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fleet")
    path = _design(tmp, "side")
    d = load_design(path)
    q = workspace_poses(d.workspace.limits, 40, "random", seed=5)
    rng = np.random.default_rng(12)
    files = {}
    for name, factor, seed in (("design", 1.0, 1), ("wide", 2.5, 2)):
        delta, mount = _robots(d, 30, seed=seed, mount_factor=factor)
        ps = [_measured(d, q, dl, m, rng) for dl, m in zip(delta, mount)]
        files[name] = tmp / f"{name}.csv"
        _write_eol(files[name], d.model.joint_names, q, ps)
    return tmp, path, files


def _asbuilt(tmp, path, csv, name):
    out = tmp / f"{name}.json"
    r = runner.invoke(app, ["asbuilt", str(path), str(csv), "--json", str(out), "--quiet"])
    assert r.exit_code in (0, 1), r.output
    return r.exit_code, json.loads(out.read_text())["as_built"]


def test_a_fleet_built_to_the_design_measured_at_the_target_holds(fleet):
    tmp, path, files = fleet
    code, res = _asbuilt(tmp, path, files["design"], "design")
    assert res["settings"]["measured_point"] == "tools.side"
    assert code == 0 and res["holding"]
    assert res["mean_test"]["p"] > 0.01 and res["spread_test"]["p"] > 0.01
    assert not res["inputs_off"] and not res["attribution"]
    # the target's mount is judged with the tolerances: the measurements see it
    judged = {r["input"] for r in res["inputs"]}
    assert {"tools.side.da", "tools.side.db", "tools.side.dc"} <= judged


def test_a_fleet_whose_target_mount_spreads_wider_is_flagged_and_named(fleet):
    tmp, path, files = fleet
    code, res = _asbuilt(tmp, path, files["wide"], "wide")
    assert code == 1 and not res["holding"]
    named = {r["input"] for r in res["attribution"]} | set(res["inputs_off"])
    assert named & {"tools.side.da", "tools.side.db", "tools.side.dc"}
    wide = [r for r in res["attribution"] if r["input"].startswith("tools.side.")]
    assert wide and all(r["band_factor_ci"][0] > 1.2 for r in wide), wide


def test_the_terminal_says_where_the_files_were_measured(fleet):
    """Both commands' headlines name the used tool the files were taken at
    (the JSON's settings.measured_point), so a reader of the log knows it."""
    tmp, path, files = fleet
    r = runner.invoke(app, ["asbuilt", str(path), str(files["design"])])
    assert r.exit_code in (0, 1), r.output
    assert "measured at tools.side" in " ".join(r.output.split())
    d = load_design(path)
    q = workspace_poses(d.workspace.limits, 40, "random", seed=8)
    delta, mount = _robots(d, 1, seed=9)
    _write_figaroh(tmp / "one.csv", d.model.joint_names, q,
                   _measured(d, q, delta[0], mount[0], np.random.default_rng(2)))
    r = runner.invoke(app, ["calibrate", str(path), "--measurements", str(tmp / "one.csv")])
    assert r.exit_code in (0, 1), r.output
    assert "measured at tools.side" in " ".join(r.output.split())
