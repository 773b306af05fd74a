"""Sobol sensitivity after calibration (`tolerance.sensitivity_calibrated`):
against the closed form of a linear output, and against brute force — every
row's robot measured, identified and validated again by code written here."""
from pathlib import Path

import numpy as np
import pytest
from SALib.analyze import sobol as sobol_analyze
from SALib.sample import sobol as sobol_sample

import tolerance
from calibration.identify import identify_population, tool_poses
from calibration.simulate import simulate_measurements
from calibration.studies import prepare_calibration
from calibration.transfer import calibration_transfer
from helpers import SIDE_DESIGN
from tolerance.sampling import Stream, block_rng
from tolerance.sensitivity import group_labels
from tolerance.sensitivity_calibrated import (
    NON_TOLERANCE,
    after_calibration_sensitivity,
)

ROOT = Path(__file__).resolve().parents[2]


def _design(tmp, validation=50, robots=40):
    """The UR5 example measured at 12 poses with a 0.2 mm instrument: weak
    directions are left out of the fit, so tolerances stay after calibration
    beside the noise."""
    src = (ROOT / "examples/ur5.yaml").read_text()
    src += ("\ncalibration:\n  measurements: 12\n  measure: position\n"
            "  noise: {position: 0.2 mm}\n"
            "  instrument: {known: true, xyz: [2000, 0, 0], rpy: [0, 0, 180], "
            "units: {length: mm, angle: deg}}\n"
            f"  poses: {{select: random}}\n  validation_poses: {validation}\n"
            f"  robots: {robots}\n")
    path = Path(tmp) / "ur5_noisy.yaml"
    path.write_text(src)
    return tolerance.load_design(path)


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    d = _design(tmp_path_factory.mktemp("s"))
    p = prepare_calibration(d)
    case = p.case
    tr = calibration_transfer(d.model, p.q, p.validation, measure=case.measure,
                              noise_position=case.noise_position,
                              tolerance_cov=d.tolerances.delta_cov)
    return d, p, tr


def test_one_coordinate_at_one_pose_against_the_closed_form(calibrated):
    d, p, tr = calibrated
    v, i = 7, 2
    res = after_calibration_sensitivity(d, p, tr, n=4096, output="coordinate", pose=v,
                                        coordinate="z", seed=3)
    tol = d.tolerances
    # linear output: each input's variance share; the robot index is uniform
    # over the R robots, so their non-tolerance parts enter with ddof = 0
    a = tol.coefficient_matrix @ tr.after[v, i]                        # (D,) [m per unit]
    part = a ** 2 * tol.input_sigma ** 2
    e_robot = _vectors(d, p)[:, v, i] - p.main.deltas_true @ tr.after[v, i]
    var = part.sum() + np.var(e_robot)
    share = np.append(part, np.var(e_robot)) / var
    assert res.names[-1] == NON_TOLERANCE
    assert share[-1] > 0.2 and share[:-1].max() > 0.05               # both kinds matter
    for est, conf in ((res.S1, res.S1_conf), (res.ST, res.ST_conf)):
        # 3σ of each estimate (its 95 % half-width is 1.96σ)
        assert np.all(np.abs(est - share) <= 1.53 * conf + 1e-6), np.abs(est - share) / conf


def _vectors(d, p):
    """The simulated robots' after-calibration error vectors, rebuilt here."""
    val = p.validation
    truth = np.stack([d.model.tool_position(val, delta) for delta in p.main.deltas_true])
    pred = tool_poses(d.model, val, p.main.deltas_hat)[1]
    e = truth - pred
    assert np.allclose(np.linalg.norm(e, axis=-1), p.main.error_after, atol=1e-12)
    return e


def test_grouped_indices_against_brute_force(calibrated):
    d, p, tr = calibrated
    tol, cal = d.tolerances, d.calibration
    labels = group_labels(tol, "kind") + [NON_TOLERANCE]
    names = list(tol.names) + [NON_TOLERANCE]
    mine = after_calibration_sensitivity(d, p, tr, n=1024, output="rms", groupings=("kind",),
                                         seed=5)
    g = mine.groups["kind"]
    # brute force: the same kind of rows, every robot calibrated again
    problem = {"num_vars": len(names), "names": names, "bounds": [[0.0, 1.0]] * len(names),
               "groups": labels}
    U = sobol_sample.sample(problem, 256, calc_second_order=False, seed=11)
    x = tol.inputs_from_unit(U[:, :-1])
    r = np.minimum((U[:, -1] * p.robots).astype(int), p.robots - 1)
    deltas = tol.to_deltas(x)
    meas = np.stack([simulate_measurements(
        d.model, delta, p.q, noise_position=cal.noise_position,
        T_instrument_base=cal.T_instrument_base,
        rng=block_rng(p.sim.seed, Stream.NOISE, int(rr))).positions
        for delta, rr in zip(deltas, r)])
    pop = identify_population(d.model, p.q, meas, noise_position=cal.noise_position,
                              tolerance_cov=tol.delta_cov,
                              T_instrument_base=cal.T_instrument_base)
    truth = np.stack([d.model.tool_position(p.validation, delta) for delta in deltas])
    pred = tool_poses(d.model, p.validation, pop.delta)[1]
    y = np.sqrt(np.mean(np.sum((truth - pred) ** 2, axis=-1), axis=1))    # RMS over the poses
    bf = sobol_analyze.analyze(problem, y, calc_second_order=False, seed=13)
    order = list(dict.fromkeys(labels))
    for k, name in enumerate(order):
        j = g.names.index(name)
        for key in ("S1", "ST"):
            diff = abs(bf[key][k] - getattr(g, key)[j])
            # 3σ of the difference of two independent estimates
            bound = 1.53 * np.hypot(bf[f"{key}_conf"][k], getattr(g, f"{key}_conf")[j])
            assert diff <= bound, (name, key, bf[key][k], getattr(g, key)[j], bound)
    # what brute force says matters does matter here
    assert bf["ST"][order.index(NON_TOLERANCE)] > 0.1
    assert max(bf["ST"][order.index("length")], bf["ST"][order.index("angle")]) > 0.1


# -- at a used tool -----------------------------------------------------------------------


def test_grouped_indices_at_a_used_tool_against_brute_force(tmp_path):
    from tolerance.sensitivity_calibrated import design_transfer, tool_mount_set
    from tolerance.transforms import error_transform
    path = tmp_path / "side.yaml"
    path.write_text(SIDE_DESIGN)
    d = tolerance.load_design(path)
    p = prepare_calibration(d)
    tol, cal, model = d.tolerances, d.calibration, d.model
    mounts = tool_mount_set(d, "side")
    tr = design_transfer(d, p)
    mine = after_calibration_sensitivity(d, p, tr, n=512, output="rms", groupings=("kind",),
                                         seed=5, tool="side")
    g = mine.groups["kind"]
    assert list(mine.names[-3:]) == ["tools.side.da", "tools.side.db", NON_TOLERANCE]
    names = list(tol.names) + list(mounts.names) + [NON_TOLERANCE]
    labels = group_labels(tol, "kind") + ["length", "length", NON_TOLERANCE]
    problem = {"num_vars": len(names), "names": names, "bounds": [[0.0, 1.0]] * len(names),
               "groups": labels}
    U = sobol_sample.sample(problem, 256, calc_second_order=False, seed=11)
    D = tol.n_inputs
    deltas = tol.to_deltas(tol.inputs_from_unit(U[:, :D]))
    mount = mounts.to_deltas(mounts.inputs_from_unit(U[:, D:-1]))        # (rows, 6)
    r = np.minimum((U[:, -1] * p.robots).astype(int), p.robots - 1)
    meas = np.stack([simulate_measurements(
        model, delta, p.q, noise_position=cal.noise_position,
        T_instrument_base=cal.T_instrument_base,
        rng=block_rng(p.sim.seed, Stream.NOISE, int(rr))).positions
        for delta, rr in zip(deltas, r)])
    pop = identify_population(model, p.q, meas, noise_position=cal.noise_position,
                              tolerance_cov=tol.delta_cov,
                              T_instrument_base=cal.T_instrument_base)
    # the estimate completed by the Σ-weighted representative: finite-difference stack
    h, n = 1e-7, model.n_params
    A = np.array([((model.tool_position(p.q, e) - model.tool_position(p.q, -e)) / (2 * h)).ravel()
                  for e in np.eye(n) * h]).T
    S, mu = tol.delta_cov, tol.delta_mean
    Pi = S @ A.T @ np.linalg.pinv(A @ S @ A.T, rcond=1e-10) @ A
    hat = mu + (pop.delta - mu) @ Pi.T
    T_rel = np.eye(4)
    T_rel[0, 3] = 0.1                                      # the side tool in the measured frame
    truth = np.stack([(model.tool_pose(p.validation, delta) @ T_rel @ error_transform(m))[:, :3, 3]
                      for delta, m in zip(deltas, mount)])
    pred = np.stack([(model.tool_pose(p.validation, x) @ T_rel)[:, :3, 3] for x in hat])
    y = np.sqrt(np.mean(np.sum((truth - pred) ** 2, axis=-1), axis=1))
    bf = sobol_analyze.analyze(problem, y, calc_second_order=False, seed=13)
    order = list(dict.fromkeys(labels))
    for k, name in enumerate(order):
        j = g.names.index(name)
        for key in ("S1", "ST"):
            diff = abs(bf[key][k] - getattr(g, key)[j])
            bound = 1.53 * np.hypot(bf[f"{key}_conf"][k], getattr(g, f"{key}_conf")[j])
            assert diff <= bound, (name, key, bf[key][k], getattr(g, key)[j], bound)
    # at the tool the angles (the J6 zero) matter, at the measured point they do not
    assert bf["ST"][order.index("angle")] > 0.2
    here = after_calibration_sensitivity(d, p, tr, n=256, output="rms", groupings=("kind",),
                                         seed=5).groups["kind"]
    assert here.ST[here.names.index("angle")] < 0.5 * bf["ST"][order.index("angle")]


# -- measured at a used tool, judged at another -------------------------------------------
PROBE_DESIGN = SIDE_DESIGN.replace(
    "  tools:\n    side:\n",
    "  tools:\n    probe:\n      xyz: [0, 0, 150]\n      units: {length: mm}\n"
    "      mount: {da: ±0.15 mm, db: ±0.15 mm, dc: ±0.1 mm}\n    side:\n",
).replace("  robots: 48\n", "  robots: 48\n  tool: probe\n")


def _E(d):
    """E(δ) = Trans(δa, δb, δc)·Rx(δα)·Ry(δβ)·Rz(δγ) of rows d (..., 6), written out here."""
    d = np.asarray(d, dtype=float)
    c, s = np.cos(d[..., :3]), np.sin(d[..., :3])
    one, zero = np.ones(d.shape[:-1]), np.zeros(d.shape[:-1])
    Rx = np.stack([one, zero, zero, zero, c[..., 0], -s[..., 0], zero, s[..., 0], c[..., 0]], -1)
    Ry = np.stack([c[..., 1], zero, s[..., 1], zero, one, zero, -s[..., 1], zero, c[..., 1]], -1)
    Rz = np.stack([c[..., 2], -s[..., 2], zero, s[..., 2], c[..., 2], zero, zero, zero, one], -1)
    T = np.zeros(d.shape[:-1] + (4, 4))
    shape = d.shape[:-1] + (3, 3)
    T[..., :3, :3] = Rx.reshape(shape) @ Ry.reshape(shape) @ Rz.reshape(shape)
    T[..., :3, 3], T[..., 3, 3] = d[..., 3:], 1.0
    return T


def _E_inv(T):
    R = T[..., :3, :3]
    return np.concatenate([np.stack([np.arctan2(-R[..., 1, 2], R[..., 2, 2]),
                                     np.arcsin(R[..., 0, 2]),
                                     np.arctan2(-R[..., 0, 1], R[..., 0, 0])], -1),
                           T[..., :3, 3]], -1)


def _translation(xyz_mm):
    T = np.eye(4)
    T[:3, 3] = np.asarray(xyz_mm) * 1e-3
    return T


def test_the_measured_tools_mount_is_a_group_of_its_own_at_another_tool(tmp_path):
    """Measured at a probe whose mount band dominates: the calibration reads
    the probe's mount as the flange's tool transform, so at the side tool the
    estimate is off by it — its own group `tools.probe` there, not the
    non-tolerance one. Brute force: every row's robot measured at the probe
    by the placement rule, identified by a Σ'-weighted Gauss–Newton on the
    probe chain's errors (finite-difference stack and map), all written here."""
    path = tmp_path / "probe.yaml"
    path.write_text(PROBE_DESIGN)
    d = tolerance.load_design(path)
    p = prepare_calibration(d)
    from tolerance.sensitivity_calibrated import design_transfer
    tr = design_transfer(d, p)
    mine = after_calibration_sensitivity(d, p, tr, n=512, output="rms",
                                         groupings=("transform",), seed=5, tool="side")
    g = mine.groups["transform"]
    assert list(mine.names[-6:]) == ["tools.probe.da", "tools.probe.db", "tools.probe.dc",
                                     "tools.side.da", "tools.side.db", NON_TOLERANCE]
    tol, cal, model = d.tolerances, d.calibration, d.model
    mounts = d.tool_mounts                                 # probe's three, then side's two
    D, Dm, n = tol.n_inputs, mounts.n_inputs, model.n_params
    names = list(tol.names) + list(mounts.names) + [NON_TOLERANCE]
    labels = group_labels(tol, "transform") + ["tools.probe"] * 3 + ["tools.side"] * 2 \
        + [NON_TOLERANCE]
    problem = {"num_vars": len(names), "names": names, "bounds": [[0.0, 1.0]] * len(names),
               "groups": labels}
    U = sobol_sample.sample(problem, 256, calc_second_order=False, seed=11)
    deltas = tol.to_deltas(tol.inputs_from_unit(U[:, :D]))
    m = mounts.to_deltas(mounts.inputs_from_unit(U[:, D:D + Dm]))     # (rows, 12)
    m_probe, m_side = m[:, :6], m[:, 6:]
    r = np.minimum((U[:, -1] * p.robots).astype(int), p.robots - 1)
    T_tool = _translation([0, 0, 100])
    X = np.linalg.inv(T_tool) @ _translation([0, 0, 150])             # the probe on the flange
    Y = np.linalg.inv(T_tool) @ _translation([100, 0, 100])           # the side tool
    Xi = np.linalg.inv(X)

    def to_probe(dl, mount):        # the probe chain's errors: E' = X⁻¹·E(δ_n)·X·E(δ_u)
        out = np.array(dl, dtype=float, copy=True)
        out[..., -6:] = _E_inv(Xi @ _E(dl[..., -6:]) @ X @ _E(mount))
        return out

    def from_probe(dl):
        out = np.array(dl, dtype=float, copy=True)
        out[..., -6:] = _E_inv(X @ _E(dl[..., -6:]) @ Xi)
        return out

    q, val = p.q, p.validation
    at = lambda qs, dl, F: (model.tool_pose(qs, dl[:, None, :]) @ F)[..., :3, 3]
    # measured at the probe (its mount on), with each robot index's own noise
    noise = np.random.default_rng(7).standard_normal((p.robots,) + q.shape[:1] + (3,))
    y = (model.tool_pose(q, deltas[:, None, :]) @ X @ _E(m_probe)[:, None])[..., :3, 3] \
        + noise[r] * cal.noise_position
    h = 1e-7
    Mfd = np.array([(to_probe(e, np.zeros(6)) - to_probe(-e, np.zeros(6))) / (2 * h)
                    for e in np.eye(n) * h]).T
    S = Mfd @ tol.delta_cov @ Mfd.T
    S[-6:, -6:] += mounts.delta_cov[:6, :6]
    mu = to_probe(tol.delta_mean, mounts.delta_mean[:6])
    f = lambda x: at(q, from_probe(x), X)                              # (rows, m, 3)
    A = np.array([(f((mu + e)[None]) - f((mu - e)[None]))[0].ravel() / (2 * h)
                  for e in np.eye(n) * h]).T
    K = S @ A.T @ np.linalg.pinv(A @ S @ A.T, rcond=1e-10)
    x = np.broadcast_to(mu, deltas.shape).copy()
    for _ in range(3):
        x = x + (y - f(x)).reshape(len(x), -1) @ K.T
    hat = from_probe(x)
    truth = (model.tool_pose(val, deltas[:, None, :]) @ Y @ _E(m_side)[:, None])[..., :3, 3]
    out = np.sqrt(np.mean(np.sum((truth - at(val, hat, Y)) ** 2, axis=-1), axis=1))
    bf = sobol_analyze.analyze(problem, out, calc_second_order=False, seed=13)
    order = list(dict.fromkeys(labels))
    for k, name in enumerate(order):
        j = g.names.index(name)
        for key in ("S1", "ST"):
            diff = abs(bf[key][k] - getattr(g, key)[j])
            # 3σ of the difference; groups that both routes put below 1e-3 (base: its
            # errors are identified away at every tool) agree as zero
            bound = 1.53 * np.hypot(bf[f"{key}_conf"][k], getattr(g, f"{key}_conf")[j])
            assert diff <= max(bound, 1e-3), (name, key, bf[key][k], getattr(g, key)[j], bound)
    k = order.index("tools.probe")
    assert bf["S1"][k] > 0.5 and g.S1[g.names.index("tools.probe")] > 0.5
    # not counted among the robots' noise any more: that group is small at the side tool
    assert g.ST[g.names.index(NON_TOLERANCE)] < 0.2
    # at the probe itself its own mount is identified away
    here = after_calibration_sensitivity(d, p, tr, n=256, output="rms",
                                         groupings=("transform",), seed=5).groups["transform"]
    assert here.ST[here.names.index("tools.probe")] < 0.05
