"""What to buy at the used tools (`tolerance.factors` with `robot.tools`):
the PUMA measured on its J6 axis and used with a tool 100 mm off it. Each
tool's figures under a change are checked against the design edited with
that change and calibrated again (prepare_calibration), its tool judged by
`calibration.tools.tool_errors_after` (itself checked against a simulation
written from the placement rule in test_tools.py); what flange targets would
see against a first-order identification written here (finite-difference
stacks of each target, Σ-weighted completion)."""
import re
from pathlib import Path

import numpy as np
import pytest

import tolerance
from calibration.studies import prepare_calibration
from calibration.tools import tool_errors_after
from tolerance.factors import TARGET_SPACING, FactorStudy, what_to_buy
from tolerance.propagate import robot_metric
from tolerance.sensitivity_calibrated import design_transfer
from tolerance.stats import quantile_estimate

ROOT = Path(__file__).resolve().parents[2]
SIDE = ("  tool: {xyz: [0, 0, 100], units: {length: mm}}\n"
        "  tools:\n    side:\n      xyz: [100, 0, 100]\n      units: {length: mm}\n"
        "      mount: {da: ±0.02 mm, db: ±0.02 mm}\n")


def _design(tmp, name, *edits):
    """The PUMA example, a side tool, a precise instrument and a small population."""
    src = (ROOT / "examples/puma560.yaml").read_text()
    base = [("  tool: {xyz: [0, 0, 100], units: {length: mm}}   # tool point 100 mm out on the "
             "flange axis\n", SIDE),
            ("noise: {position: 0.05 mm}", "noise: {position: 0.02 mm}"),
            ("measurements: 80", "measurements: 40"),
            ("poses: {select: optimised, index: O1, candidates: 2000}", "poses: {select: random}"),
            ("validation_poses: 1000", "validation_poses: 150"),
            ("robots: 200", "robots: 48"), ("yield: 0.9973", "yield: 0.9")]
    for a, b in base + list(edits):
        assert a in src, a
        src = src.replace(a, b)
    path = Path(tmp) / f"{name}.yaml"
    path.write_text(src)
    return tolerance.load_design(path)


def _figures(d, errors):
    per_robot = np.sort(robot_metric(errors, d.spec.metric))
    return (float(np.sqrt(np.mean(errors ** 2))) * 1e3,
            quantile_estimate(per_robot, d.spec.yield_required, assume_sorted=True).value * 1e3)


@pytest.fixture(scope="module")
def side(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ft")
    d = _design(tmp, "side")
    p = prepare_calibration(d)
    tr = design_transfer(d, p)
    st = FactorStudy(d, p, tr)
    return tmp, d, p, tr, st, what_to_buy(d, p, tr, confirm=0)


def _row(res, factor, change_starts=""):
    return next(r for r in res.factors if r["factor"] == factor
                and r["change"].startswith(change_starts))


def _per_robot_tool_errors(d, p):
    """The side tool's errors robot by robot through `simulate.true_poses`
    (each robot's perturbed compliance model and its own encoder block)."""
    from calibration.simulate import draw_encoder_errors, true_poses
    from calibration.tools import complete, measurement_stack
    from tolerance.sampling import Stream, block_rng
    from tolerance.tools import mount_deltas
    from tolerance.transforms import error_transform
    sim, val, main, tol, model = p.sim, p.validation, p.main, d.tolerances, d.model
    hat = complete(main.deltas_hat, measurement_stack(model, p.q, "position"), tol.delta_cov,
                   tol.delta_mean)
    tau = sim._torques(val)
    t = d.tools[0]
    mounts = mount_deltas(d.tool_mounts, seed=sim.seed, start=0, stop=p.robots)
    out = np.empty((p.robots, val.shape[0]))
    for r in range(p.robots):
        enc = draw_encoder_errors(sim.resolution, val.shape,
                                  rng=block_rng(sim.seed, Stream.ENCODER, r))
        T, _, _ = true_poses(model, main.deltas_true[r], val, compliance=sim.robot(r)[1],
                             encoder_errors=enc)
        q_val = val.copy()
        q_val[:, sim.drive_joints] -= main.compliance_hat[r] * tau
        pred = model.tool_pose(q_val, hat[r]) @ t.T_rel
        true = T @ t.T_rel @ error_transform(mounts[r, :6])
        out[r] = np.linalg.norm(true[:, :3, 3] - pred[:, :3, 3], axis=1)
    return out


def test_each_tools_robots_are_the_calibrated_ones(side):
    _, d, p, _, st, res = side
    mine = _per_robot_tool_errors(d, p)
    np.testing.assert_allclose(tool_errors_after(d, p)["side"], mine, rtol=0, atol=1e-12)
    got = np.linalg.norm(st.points["side"].sim, axis=-1)
    np.testing.assert_allclose(got, mine, rtol=0, atol=1e-12)
    # the sources add up at the tool too: what the linearisation misses is small
    s = st.splits["side"]
    assert s["non_linearity"] < 1e-3 * s["total"]
    # the J6 zero is invisible at the measured point and moves the side tool:
    # tolerances are left there, not at the measured point
    assert s["tolerances"] > 0.05 * s["total"] > 1e3 * st.split["tolerances"]
    base = res.settings["base"]
    rms, fig = _figures(d, tool_errors_after(d, p)["side"])
    assert base["per_tool"]["side"]["after_rms_mm"] == pytest.approx(rms, rel=1e-12)
    assert base["figure_mm"] == pytest.approx(fig, rel=1e-12)      # judged on the tool


@pytest.mark.parametrize("factor,edit", [
    ("instrument_noise", ("noise: {position: 0.02 mm}", "noise: {position: 0.01 mm}")),
    ("drive_J2_stiffness", ("K1: 6.7e4 N*m/rad, K2: 1.1e5 N*m/rad, K3: 1.2e5 N*m/rad",
                            "K1: 13.4e4 N*m/rad, K2: 2.2e5 N*m/rad, K3: 2.4e5 N*m/rad"))])
def test_a_change_at_the_tool_matches_the_design_calibrated_again(side, factor, edit):
    tmp, d, p, _, _, res = side
    row = _row(res, factor, "J2 drive stiffness ×2" if factor.startswith("drive") else
               "instrument noise ×0.5")
    changed = _design(tmp, factor, edit)
    errs = tool_errors_after(changed, prepare_calibration(changed))["side"]
    rms, fig = _figures(changed, errs)
    got = row["per_tool"]["side"]
    assert got["after_rms_mm"] == pytest.approx(rms, rel=0.02)
    lo, hi = got["figure_ci_mm"]
    assert lo <= fig <= hi
    base = res.settings["base"]["per_tool"]["side"]["after_rms_mm"]
    assert got["change_rms_pct"] == pytest.approx(100 * (rms / base - 1), abs=2.0)


def test_a_6dof_instrument_at_the_tool_matches_the_design_measuring_orientation(side):
    tmp, d, p, _, _, res = side
    alt = {a["factor"]: a for a in res.measurement_alternatives}
    row = alt["instrument_6dof"]
    arcsec = float(re.search(r"σ ([0-9.]+) arcsec", row["change"]).group(1))
    changed = _design(tmp, "pose", ("measure: position", "measure: pose"),
                      ("noise: {position: 0.02 mm}",
                       f"noise: {{position: 0.02 mm, orientation: {arcsec} arcsec}}"))
    errs = tool_errors_after(changed, prepare_calibration(changed))["side"]
    rms, fig = _figures(changed, errs)
    got = row["per_tool"]["side"]
    # the text rounds σ to 3 digits: 2 % on the RMS
    assert got["after_rms_mm"] == pytest.approx(rms, rel=0.02)
    lo, hi = got["figure_ci_mm"]
    assert lo <= fig <= hi
    # measuring the orientation sees the J6 zero: the tool gains, clearly
    assert got["after_rms_mm"] < 0.9 * alt["as_designed"]["per_tool"]["side"]["after_rms_mm"]


def _fd_stack(model, q, offset, h=1e-7):
    """∂(target position)/∂δ at the measurement poses, central differences."""
    n = model.n_params
    pt = np.r_[offset, 1.0]
    cols = []
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        up, dn = model.tool_pose(q, e) @ pt, model.tool_pose(q, -e) @ pt
        cols.append(((up - dn)[:, :3] / (2 * h)).ravel())
    return np.array(cols).T


@pytest.mark.parametrize("K", [1, 2, 3])
def test_flange_targets_leave_at_the_tool_what_their_stack_cannot_see(side, K):
    # What calibration leaves of the tolerances at the tool, to first order,
    # with K targets: J_u·(δ − Π_K·δ) − J_u·(I − Π_K)·μ … for the directions the
    # identification fits; Π_K the Σ-weighted projection on what the K targets'
    # stack sees. Written here from finite differences of the model.
    _, d, p, _, st, res = side
    model, tol, val = d.model, d.tolerances, p.validation
    offsets = [np.zeros(3), [TARGET_SPACING, 0, 0], [0, TARGET_SPACING, 0]][:K]
    A = np.vstack([_fd_stack(model, p.q, np.asarray(o, float)) for o in offsets])
    S, mu = tol.delta_cov, tol.delta_mean
    Pi = S @ A.T @ np.linalg.pinv(A @ S @ A.T, rcond=1e-10) @ A
    off = np.array([0.1, 0.0, 0.0])                                  # the side tool, measured frame
    Ju = _fd_stack(model, val, off).reshape(val.shape[0], 3, -1)
    delta = st.deltas
    hat = mu + (delta @ Pi.T - mu @ Pi.T)                            # noise-free, completed
    mine = np.einsum("vip,rp->rvi", Ju, delta - hat)
    got = st._after_all(st._target_estimator(K), st._target_side(K), {},
                        only="tolerances")["side"]
    mount = st.points["side"].tolerances - np.einsum("vip,rp->rvi", Ju, delta)
    scale = np.sqrt(np.mean(mine ** 2))
    before = np.sqrt(np.mean(np.einsum("vip,rp->rvi", Ju, delta - mu) ** 2))
    np.testing.assert_allclose(got - mount, mine, rtol=0, atol=2e-3 * scale + 1e-7 * before)
    j6 = tol.names.index("link5.dgamma")
    c = tol.coefficient_matrix[j6]
    left = np.linalg.norm(Ju @ (c - Pi @ c)) / np.linalg.norm(Ju @ c)
    if K == 1:               # the measured point alone: the J6 zero stays whole at the tool
        assert left == pytest.approx(1.0, abs=1e-6) and scale > 0.02 * before
        return
    # two targets 100 mm apart see the J6 zero (a turn about the flange axis)
    assert left < 1e-9
    row = next(a for a in res.measurement_alternatives if a["change"].startswith(f"{K} targets"))
    assert "not_simulated" not in row
    assert row["per_tool"]["side"]["after_rms_mm"] < \
        res.settings["base"]["per_tool"]["side"]["after_rms_mm"]


@pytest.mark.parametrize("K", [2, 3])
def test_flange_targets_are_confirmed_by_simulation(side, K):
    # first order (the K targets' stack, each source's displacement at every
    # target) against the same robots measured at K targets and identified
    # from all their rows (their noise the same draws)
    _, d, p, _, st, _ = side
    var = next(v for v in st.measurement_variants() if v.targets == K)
    assert st.simulable(var) is None
    pred, sim = st.predict_all(var), st.simulate_all(var)
    for k in (None, "side"):
        a, b = np.sqrt(np.mean(pred[k] ** 2)), np.sqrt(np.mean(sim[k] ** 2))
        assert a == pytest.approx(b, rel=0.02), (k, a, b)
        assert np.max(np.abs(pred[k] - sim[k])) < 0.02 * np.max(sim[k])
    # and the targets see the J6 zero: the side tool gains on the design's one point
    assert np.sqrt(np.mean(sim["side"] ** 2)) < 0.9 * np.sqrt(np.mean(
        np.sum(st.points["side"].sim ** 2, axis=-1)))


@pytest.mark.parametrize("factor,change", [("link_side_encoders", "encoders on the link side"),
                                           ("base_bearing_stiffness",
                                            "base-bearing stiffness ×0.5")])
def test_bearing_and_link_side_encoders_are_confirmed_by_simulation(side, factor, change):
    # first order (each drive's deflection, the bearing's tilt, recombined)
    # against the same robots simulated with those drives (calibrated again)
    _, d, p, _, st, _ = side
    var = next(v for v in st.variants() if v.factor == factor and v.change.startswith(change))
    assert st.simulable(var) is None
    pred, sim = st.predict_all(var), st.simulate_all(var)
    for k in (None, "side"):
        a, b = np.sqrt(np.mean(pred[k] ** 2)), np.sqrt(np.mean(sim[k] ** 2))
        assert a == pytest.approx(b, rel=0.02), (k, a, b)
    base = np.sqrt(np.mean(np.sum(st.sim_after ** 2, axis=-1)))
    moved = np.sqrt(np.mean(sim[None] ** 2))
    assert abs(moved / base - 1) > 0.01          # the change matters here
