"""Measuring at a used tool (`calibration.tool: <u>`): a PUMA-class arm
measured at a tracker target 100 mm off the J6 axis (`tools.side`) and used
with it and with a probe on the J6 axis. Checked against an independent
simulation written here from the placement rule

    T_base_u = T_base_tool(q, δ) · T_tool⁻¹ · T_u · E(δ_u)

(its own E(δ) and E⁻¹, its own finite-difference stacks and maps, its own
Σ-weighted identification), and against the same physical set-up described
with robot.tool moved to the target."""
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import tolerance
from calibration.studies import prepare_calibration
from calibration.tools import tool_errors_after, tool_transfer
from tolerance.cli import app
from tolerance.schema import DesignError
from tolerance.tools import measured_map, measured_tool, mount_deltas, mount_of, tool_deltas
from helpers import rot as _rot, error_T as _E, error_T_inverse as _E_inv, placement as _placement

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
  tool: {xyz: [0, 0, 100], units: {length: mm}}
  tools:
    side:
      xyz: [100, 0, 100]                               # 100 mm off the J6 axis
      rpy: [0, 0, 30]
      units: {length: mm, angle: deg}
      mount: SIDE_MOUNT
    probe:
      xyz: [0, 0, 150]                                 # on the J6 axis
      units: {length: mm}
      mount: {dc: ±0.02 mm, da: ±0.01 mm}
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg, distribution: normal, k: 3}
  transforms:
    base: {da: ±0.2 mm, db: ±0.2 mm, dc: ±0.2 mm, dalpha: ±0.03 deg, dbeta: ±0.03 deg,
           dgamma: ±0.03 deg}
    link4: {dgamma: ±0.03 deg}
    link5: {dgamma: ±0.03 deg}                          # the J6 zero
    tool: TOOL_BANDS
workspace:
  poses: 64
spec:
  accuracy: 50 mm
  metric: max
  yield: 0.95
  after_calibration: 0.2 mm
analysis:
  samples: 300
  seed: 3
calibration:
  measurements: 40
  measure: position
  noise: {position: 0.02 mm}
  instrument: {known: true, xyz: [2000, 0, 0], rpy: [0, 0, 180], units: {length: mm, angle: deg}}
  poses: {select: random}
  validation_poses: 100
  robots: 64
  max_robots: 64
  tool: MEASURED
"""
SIDE_MOUNT = "{da: ±0.02 mm, db: ±0.02 mm, dc: ±0.02 mm, dgamma: ±0.01 deg}"
TOOL_BANDS = "{da: ±0.1 mm, db: ±0.1 mm, dc: +0.2/-0.1 mm, distribution: uniform}"
ZERO = "{da: 0 mm, db: 0 mm, dc: 0 mm, dalpha: 0 deg, dbeta: 0 deg, dgamma: 0 deg}"


def _write(tmp, name, measured="side", mount=SIDE_MOUNT, bands=TOOL_BANDS, text=None):
    p = Path(tmp) / f"{name}.yaml"
    text = text or DESIGN
    p.write_text(text.replace("SIDE_MOUNT", mount).replace("TOOL_BANDS", bands)
                 .replace("MEASURED", measured))
    return p


def _load(tmp, name, **kw):
    return tolerance.load_design(_write(tmp, name, **kw))


# -- the independent route ----------------------------------------------------------------


T_TOOL = _placement([0, 0, 100])
REL = {"side": np.linalg.inv(T_TOOL) @ _placement([100, 0, 100], [0, 0, 30]),
       "probe": np.linalg.inv(T_TOOL) @ _placement([0, 0, 150])}
X = REL["side"]                               # the measured target in the flange frame


def _at(model, q, delta, tool, mount=None):
    """Tool frames by the placement rule (V, 4, 4)."""
    return model.tool_pose(q, delta) @ REL[tool] @ (np.eye(4) if mount is None else _E(mount))


def _to_target(delta, mount=None):
    """The target chain's errors: its last six with E = X⁻¹·E(δ_n)·X·E(δ_u)."""
    out = np.array(delta, dtype=float, copy=True)
    out[-6:] = _E_inv(np.linalg.inv(X) @ _E(delta[-6:]) @ X
                      @ (np.eye(4) if mount is None else _E(mount)))
    return out


def _from_target(delta_t):
    out = np.array(delta_t, dtype=float, copy=True)
    out[-6:] = _E_inv(X @ _E(delta_t[-6:]) @ np.linalg.inv(X))
    return out


def _target_position(model, q, delta_t):
    return _at(model, q, _from_target(delta_t), "side")[:, :3, 3]


def _fd(f, x0, h=1e-7):
    cols = [(f(x0 + h * e) - f(x0 - h * e)).ravel() / (2 * h) for e in np.eye(x0.size)]
    return np.array(cols).T


def _target_prior(d):
    """Σ', μ' of the target chain's errors, by finite differences of `_to_target`."""
    n = d.model.n_params
    M = _fd(lambda x: _to_target(x), np.zeros(n))
    i = 6 * [t.name for t in d.tools].index("side")
    Sm, mm = d.tool_mounts.delta_cov[i:i + 6, i:i + 6], d.tool_mounts.delta_mean[i:i + 6]
    S = M @ d.tolerances.delta_cov @ M.T
    S[-6:, -6:] += Sm
    return S, _to_target(d.tolerances.delta_mean, mm)


def _completion(A, S):
    return S @ A.T @ np.linalg.pinv(A @ S @ A.T, rcond=1e-10) @ A


# -- the tests ------------------------------------------------------------------------------
def test_measured_map_is_the_derivative_of_the_target_chain_errors():
    from tolerance.tools import UsedTool
    u = UsedTool("side", X, 0, "none")
    M = measured_map(42, u)
    np.testing.assert_allclose(M, _fd(lambda x: _to_target(x), np.zeros(42)), rtol=0, atol=1e-8)
    rng = np.random.default_rng(1)
    d = rng.normal(size=(3, 42)) * 1e-3
    m = rng.normal(size=(3, 6)) * 1e-3
    np.testing.assert_allclose(tool_deltas(d, u, m), [_to_target(a, b) for a, b in zip(d, m)],
                               rtol=0, atol=1e-15)


def test_calibration_tool_names_a_used_tool_or_is_a_located_error(tmp_path):
    d = _load(tmp_path, "ok")
    assert measured_tool(d).name == "side"
    assert measured_tool(_load(tmp_path, "flange", measured="tool")) is None
    bad = _write(tmp_path, "bad", measured="sid")
    with pytest.raises(DesignError) as e:
        tolerance.load_design(bad)
    text = str(e.value)
    line = DESIGN.splitlines().index("  tool: MEASURED") + 1
    assert f"bad.yaml:{line}" in text and "calibration.tool" in text and "'side'" in text
    r = CliRunner().invoke(app, ["validate", str(bad)])
    assert r.exit_code == 2 and "calibration.tool" in r.output


def test_per_tool_errors_after_calibration_at_the_measured_target(tmp_path):
    d = _load(tmp_path, "side")
    R = 16
    prep = prepare_calibration(d, robots=R)
    got = tool_errors_after(d, prep)
    model, val, q = d.model, prep.validation, prep.q
    mounts = mount_deltas(d.tool_mounts, seed=d.analysis.seed, start=0, stop=R)
    mount = {t.name: mount_of(mounts, t) for t in d.tools}
    n = model.n_params
    A = _fd(lambda x: _target_position(model, q, x), np.zeros(n))      # the target's stack
    S, mu = _target_prior(d)
    Pi = _completion(A, S)
    for r in range(R):
        true, hat = prep.main.deltas_true[r], prep.main.deltas_hat[r]
        # the simulator's own figure: the target itself, predicted from the estimate
        e = _at(model, val, true, "side", mount["side"][r])[:, :3, 3] \
            - _at(model, val, hat, "side")[:, :3, 3]
        np.testing.assert_allclose(prep.main.error_after[r], np.linalg.norm(e, axis=1),
                                   rtol=0, atol=1e-12)
        # every used tool, from the estimate completed on the target's chain
        done = _from_target(mu + Pi @ (_to_target(hat) - mu))
        for u in ("side", "probe"):
            e = _at(model, val, true, u, mount[u][r])[:, :3, 3] - _at(model, val, done, u)[:, :3, 3]
            np.testing.assert_allclose(got[u][r], np.linalg.norm(e, axis=1), rtol=0, atol=2e-9)


def _independent_calibration(d, prep, noise_seed=11, iters=4):
    """Robots 0 … R−1 (their true δ and mounts) measured by this test at the
    target (placement rule, its own noise), identified by a Σ-weighted
    minimum-norm Gauss–Newton on the target chain's errors, and validated
    at every tool: {tool: (R, V)} [m]."""
    model, q, val = d.model, prep.q, prep.validation
    R, n = prep.main.deltas_true.shape[0], model.n_params
    mounts = mount_deltas(d.tool_mounts, seed=d.analysis.seed, start=0, stop=R)
    mount = {t.name: mount_of(mounts, t) for t in d.tools}
    S, mu = _target_prior(d)
    A = _fd(lambda x: _target_position(model, q, x), np.zeros(n))
    K = S @ A.T @ np.linalg.pinv(A @ S @ A.T, rcond=1e-10)
    rng = np.random.default_rng(noise_seed)
    sigma = d.calibration.noise_position
    out = {u: np.empty((R, val.shape[0])) for u in REL}
    for r in range(R):
        true = prep.main.deltas_true[r]
        y = _at(model, q, true, "side", mount["side"][r])[:, :3, 3] \
            + rng.standard_normal((q.shape[0], 3)) * sigma
        x = mu.copy()
        for _ in range(iters):
            x = x + K @ (y - _target_position(model, q, x)).ravel()
        hat = _from_target(x)
        for u in REL:
            e = _at(model, val, true, u, mount[u][r])[:, :3, 3] - _at(model, val, hat, u)[:, :3, 3]
            out[u][r] = np.linalg.norm(e, axis=1)
    return out


def test_per_tool_figures_match_an_independent_calibration_within_their_intervals(tmp_path):
    d = _load(tmp_path, "side_mc")
    R = 48
    prep = prepare_calibration(d, robots=R)
    got = tool_errors_after(d, prep)
    mine = _independent_calibration(d, prep)
    for u in REL:
        # paired by robot (same δ, same mounts; the noise is each side's own):
        # the mean squares agree within 3 standard errors of their difference
        a, b = np.mean(got[u] ** 2, axis=1), np.mean(mine[u] ** 2, axis=1)
        diff = a - b
        se = np.std(diff, ddof=1) / np.sqrt(R)
        assert abs(diff.mean()) <= 3 * se + 1e-3 * a.mean(), (u, a.mean(), b.mean(), se)
    # the same robots measured on the J6 axis keep the J6 zero at the side tool
    # (0.032 mm RMS there against 0.019 mm measured at it)
    j6 = _load(tmp_path, "side_mc_j6", measured="tool")
    at_j6 = tool_errors_after(j6, prepare_calibration(j6, robots=R))["side"]
    assert np.sqrt(np.mean(got["side"] ** 2)) < 0.8 * np.sqrt(np.mean(at_j6 ** 2))


def test_measuring_at_the_off_axis_target_makes_the_j6_zero_visible(tmp_path):
    at_side = _load(tmp_path, "at_side")
    at_j6 = _load(tmp_path, "at_j6", measured="tool")
    prep = prepare_calibration(at_j6, robots=4)                # the same poses for both
    names = list(at_side.tolerances.names)
    j = names.index("link5.dgamma")
    t_side = tool_transfer(at_side, prep.q, prep.validation, "position")
    t_j6 = tool_transfer(at_j6, prep.q, prep.validation, "position")
    assert t_j6.invisible[j] and not t_side.invisible[j]
    sigma = np.radians(0.03) / 3
    rms = lambda t, u: float(np.sqrt(t.mean_square(u)[j]))
    # measured on the axis all of it stays at the side tool (σ · 100 mm), measured there none
    assert rms(t_j6, "side") == pytest.approx(sigma * 0.1, rel=1e-6)
    assert rms(t_side, "side") < 1e-3 * sigma * 0.1
    # (at the probe it is not zero: at one point a turn about J6 is a translation of the
    # tool transform, and the completion shares it between them)
    # the target's own mount is seen now, the probe's is not
    k_side = len(names) + list(at_side.tool_mounts.names).index("tools.side.da")
    k_probe = len(names) + list(at_side.tool_mounts.names).index("tools.probe.dc")
    assert not t_side.invisible[k_side] and t_side.invisible[k_probe]
    assert t_j6.invisible[k_side]
    before = float(np.sqrt(t_side.mean_square("side", after=False)[k_side]))
    assert float(np.sqrt(t_side.mean_square("side")[k_side])) < 0.05 * before
    assert float(np.sqrt(t_side.mean_square("probe")[k_probe])) == pytest.approx(
        float(np.sqrt(t_side.mean_square("probe", after=False)[k_probe])), rel=1e-12)


def test_measuring_at_a_used_tool_is_measuring_at_robot_tool_moved_there(tmp_path):
    # the same physical set-up twice: measured at tools.side, and robot.tool put
    # where the target is (side listed as a used tool on it); no band on the
    # tool transform or the mount, so that both describe the same robots
    a = _load(tmp_path, "a", mount="{}", bands=ZERO)
    moved = DESIGN.replace("  tool: {xyz: [0, 0, 100], units: {length: mm}}",
                           "  tool: {xyz: [100, 0, 100], rpy: [0, 0, 30], "
                           "units: {length: mm, angle: deg}}")
    b = _load(tmp_path, "b", mount="{}", bands=ZERO, measured="tool", text=moved)
    assert measured_tool(b) is None
    # in b the probe is placed on b's robot.tool: same place, relative to it
    assert np.allclose(b.tools[1].T_rel, np.linalg.inv(X) @ REL["probe"], atol=1e-15)
    pa, pb = prepare_calibration(a, robots=12), prepare_calibration(b, robots=12)
    np.testing.assert_array_equal(pa.q, pb.q)
    np.testing.assert_allclose(pa.main.error_after, pb.main.error_after, rtol=0, atol=1e-12)
    np.testing.assert_allclose(pa.main.error_before, pb.main.error_before, rtol=0, atol=1e-12)
    ea, eb = tool_errors_after(a, pa), tool_errors_after(b, pb)
    for u in REL:
        np.testing.assert_allclose(ea[u], eb[u], rtol=0, atol=1e-12)
    ta = tool_transfer(a, pa.q, pa.validation, "position")
    tb = tool_transfer(b, pb.q, pb.validation, "position")
    np.testing.assert_array_equal(ta.invisible, tb.invisible)
    for u in REL:
        np.testing.assert_allclose(ta.after[u], tb.after[u], rtol=0, atol=1e-12)


def test_an_input_invisible_at_the_target_that_moves_the_probe_is_never_loosened(tmp_path):
    from tolerance.decisions import calibration_and_decisions
    d = _load(tmp_path, "rules")
    cal, inv = calibration_and_decisions(d, robots=64, factors=False)
    out = inv.to_dict()
    assert out["settings"]["measured_point"] == "tools.side"
    assert out["after"]["measured_point"] == "tools.side"
    assert cal["settings"]["measured_point"] == "tools.side"
    invisible = set(out["settings"]["tools"]["invisible_to_measurement"])
    # a tilt about the tool x axis: the target lies on that axis, the probe 50 mm off it
    assert "tool.dalpha" in invisible and "link5.dgamma" not in invisible
    recs = {r["name"]: r for r in out["recommendations"]}
    r = recs["tool.dalpha"]
    assert r["per_tool"]["probe"]["effect_after_mm"] > 1e-4
    assert r["action"] in ("keep", "tighten") and "tool probe" in r["reason"]
    # the target's own mount is seen (identified into the tool transform), the probe's not
    m = recs["tools.side.da"]
    assert m["action"] != "loosen" and "seen by the calibration" in m["reason"]
    assert not m["invisible_to_measurement"]
    assert "never identifies" in recs["tools.probe.dc"]["reason"]


def test_three_targets_on_the_flange_identify_what_a_pose_measurement_does(tmp_path):
    # noise-free, three targets not on a line fix the measured frame as a
    # 6-DoF measurement does: the same identifiable subspace, the same exact
    # fit — so the same estimate (positions computed here by the placement rule)
    from calibration.identify import identify_population
    d = _load(tmp_path, "targets", measured="tool")
    model = d.model
    prep = prepare_calibration(d, robots=4)
    q, deltas = prep.q, prep.main.deltas_true[:4]
    offsets = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    T = np.array([model.tool_pose(q, dl) for dl in deltas])                 # (R, m, 4, 4)
    p_targets = T[:, :, None, :3, 3] + np.einsum("rmij,kj->rmki", T[..., :3, :3], offsets)
    kw = dict(noise_position=1e-6, T_instrument_base=np.eye(4))
    by_targets = identify_population(model, q, p_targets, targets=offsets, **kw)
    by_pose = identify_population(model, q, T[..., :3, 3], measured_rotations=T[..., :3, :3],
                                  noise_orientation=1e-5, **kw)
    assert by_targets.n_identifiable == by_pose.n_identifiable
    val = prep.validation
    for r in range(4):
        a = model.tool_pose(val, by_targets.delta[r]) @ np.r_[offsets[1], 1.0]
        b = model.tool_pose(val, by_pose.delta[r]) @ np.r_[offsets[1], 1.0]
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-10)
    assert np.all(by_targets.residual_rms_after["position"] < 1e-10)
