"""Identification by Gauss–Newton in the identifiable subspace (DOMAIN.md §5).

"Measurements" are made here directly with the exact model,
``model.tool_pose(q, δ_true)`` (+ seeded Gaussian noise), so these tests do not
depend on calibration.simulate.

Which projection the estimate matches (noise-free). Gauss–Newton starts at
θ = 0 and every step lies in the row space of the NOMINAL scaled stack
A₀ = W·J(0)·D⁻¹, so x̂ = D·δ̂ stays in that subspace. To first order the data
fix only A₀·x_true = A₀·P·x_true, with P the orthogonal projection (in the
SCALED coordinates x = D·δ) onto the row space of A₀; the one point of the
subspace with that image is P·x_true. Hence x̂ = P·x_true + O(|x|²/L): the
reference is D⁻¹·P·D·δ_true — orthogonal in scaled units (in raw units
metres and radians would be mixed and the "projection" would depend on the
unit system), onto the nominal row space (not the one at δ_true, which is
where the O(|x|²) difference comes from); row weights do not change a row
space. The reference P is built here from ``model.error_jacobian`` at δ = 0
(itself checked against finite differences in test_jacobian.py), not from
identify's own basis. At tolerance size (|x| ≈ 8e-4 m on an L ≈ 1.7 m arm) the
second-order term is ~|x|/L·c ≈ 5e-5 relative; halving δ halves it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from calibration.identify import (_chain_fast, _chain_numpy, identify,
                                  identify_population, joint_jacobian)
from helpers import DEG, puma, uniform_tolerances
from tolerance.kinematics import KinematicModel
from tolerance.transforms import pose_from_xyz_rpy, rotation_log

ROOT = Path(__file__).resolve().parents[2]
MODEL = puma((0.05, 0.03, 0.1))          # tool point off the last axis
TOL = np.tile([0.01 * DEG] * 3 + [5e-5] * 3, MODEL.n_joints + 1)   # ±0.01°, ±0.05 mm
M_CAL, M_VAL = 80, 200
VALIDATION_ATOL = 1e-9    # [m] noise-free: exact redundancies ⇒ exact fit; rounding ~1e-15
PROJECTION_RTOL = 1e-4    # second order at tolerance size, see the module docstring


def _q(rng, n, model=MODEL):
    lo, hi = np.maximum(model.limits[:, 0], -np.pi), np.minimum(model.limits[:, 1], np.pi)
    return rng.uniform(lo, hi, size=(n, model.n_joints))


def _truth(seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, MODEL.n_params) * TOL


def _scaled(model, delta):
    ang = np.array([p.split(".")[1] in ("dalpha", "dbeta", "dgamma") for p in model.param_names])
    return delta * np.where(ang, model.characteristic_length(), 1.0), \
        np.where(ang, model.characteristic_length(), 1.0)


def _projection(model, q, delta, pose):
    """D⁻¹·P·D·δ with P onto the row space of the nominal scaled stack."""
    J = model.error_jacobian(q, pose=pose).reshape(-1, model.n_params)
    x, D = _scaled(model, delta)
    _, s, Vt = np.linalg.svd(J / D, full_matrices=False)
    V = Vt[s > 1e-8 * s[0]].T
    return (V @ (V.T @ x)) / D


def _near_pi_configurations(model, rng, n):
    """Configurations whose tool rotation angle is within 0.05 rad of π: where
    differences of logs would jump (the residual must be the relative rotation)."""
    out = []
    while len(out) < n:
        q = _q(rng, 4000, model)
        ang = np.linalg.norm(rotation_log(model.tool_pose(q)[:, :3, :3]), axis=-1)
        out.extend(q[ang > np.pi - 0.05])
    return np.array(out[:n])


# -- the fast chain against the model ------------------------------------------------
@pytest.mark.parametrize("chain", [_chain_fast, _chain_numpy], ids=["numba", "numpy"])
@pytest.mark.parametrize("name", ["puma", "mixed_chain"])
def test_chain_matches_model(chain, name):
    model = MODEL if name == "puma" else KinematicModel.from_urdf(
        ROOT / "tests" / "data" / "urdf" / "mixed_chain.urdf", base="mount", tip="tcp")
    rng = np.random.default_rng(1)
    q = _q(rng, 7, model)
    deltas = rng.normal(size=(3, model.n_params)) * 0.02
    for qq in (q, np.stack([_q(rng, 7, model) for _ in range(3)])):   # shared / per robot
        R, p, Jd, Jq = chain(model, qq, deltas, pose=True, joint=True)
        for s in range(3):
            qs = qq if qq.ndim == 2 else qq[s]
            T = model.tool_pose(qs, deltas[s])
            np.testing.assert_allclose(R[s], T[:, :3, :3], atol=1e-14)
            np.testing.assert_allclose(p[s], T[:, :3, 3], atol=1e-14)
            np.testing.assert_allclose(Jd[s], model.error_jacobian(qs, deltas[s], pose=True),
                                       atol=1e-14)
            np.testing.assert_allclose(Jq[s], joint_jacobian(model, qs, deltas[s]), atol=1e-14)


def test_joint_jacobian_matches_finite_differences():
    # Central differences, h = 1e-6: truncation h²/6·|p'''| ≈ 2e-13, rounding
    # ε·|p|/h ≈ 2e-10 → ATOL 1e-8 (an entry is ~0.1–1).
    model = KinematicModel.from_urdf(ROOT / "tests" / "data" / "urdf" / "mixed_chain.urdf",
                                     base="mount", tip="tcp")
    rng = np.random.default_rng(2)
    q = _q(rng, 5, model)
    delta = rng.normal(size=model.n_params) * 0.01
    h = 1e-6
    J = joint_jacobian(model, q, delta)
    T0 = model.tool_pose(q, delta)
    for j in range(model.n_joints):
        e = np.zeros(model.n_joints)
        e[j] = h
        Tp, Tm = model.tool_pose(q + e, delta), model.tool_pose(q - e, delta)
        dp = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        R0t = np.swapaxes(T0[:, :3, :3], -1, -2)
        w = (rotation_log(Tp[:, :3, :3] @ R0t) - rotation_log(Tm[:, :3, :3] @ R0t)) / (2 * h)
        np.testing.assert_allclose(J[:, :3, j], dp, atol=1e-8)
        np.testing.assert_allclose(J[:, 3:, j], w, atol=1e-8)


# -- noise-free identification -------------------------------------------------------
@pytest.mark.parametrize("pose", [False, True], ids=["position", "pose"])
def test_noise_free_identification_is_exact(pose):
    rng = np.random.default_rng(3)
    delta = _truth(3)
    q = _q(rng, M_CAL)
    if pose:   # a quarter of the configurations with the tool rotated by ~π
        q[:20] = _near_pi_configurations(MODEL, rng, 20)
    T = MODEL.tool_pose(q, delta)
    res = identify(MODEL, q, T[:, :3, 3], measured_rotations=T[:, :3, :3] if pose else None)
    assert res.success, res.message
    assert res.n_identifiable == (30 if pose else 27)
    assert res.residual_rms_after["position"] < 1e-12 < res.residual_rms_before["position"]
    qv = _q(rng, M_VAL)
    err = np.linalg.norm(MODEL.tool_position(qv, res.delta) - MODEL.tool_position(qv, delta),
                         axis=-1)
    assert err.max() < VALIDATION_ATOL
    if pose:
        Rv = MODEL.tool_pose(qv, res.delta)[:, :3, :3]
        Rt = MODEL.tool_pose(qv, delta)[:, :3, :3]
        assert np.abs(rotation_log(Rv @ np.swapaxes(Rt, -1, -2))).max() < 1e-12
    ref = _projection(MODEL, q, delta, pose)
    x_hat, _ = _scaled(MODEL, res.delta)
    x_ref, _ = _scaled(MODEL, ref)
    rel = np.linalg.norm(x_hat - x_ref) / np.linalg.norm(x_ref)
    assert rel < PROJECTION_RTOL
    # identify's own projection helper agrees with the independent one
    np.testing.assert_allclose(res.project(delta), ref, atol=1e-12 * np.abs(ref).max())


def test_projection_error_is_second_order():
    rng = np.random.default_rng(4)
    q = _q(rng, M_CAL)
    rels = []
    for scale in (1.0, 0.5):
        delta = _truth(4) * scale
        res = identify(MODEL, q, MODEL.tool_position(q, delta))
        x_hat, _ = _scaled(MODEL, res.delta)
        x_ref, _ = _scaled(MODEL, _projection(MODEL, q, delta, False))
        rels.append(np.linalg.norm(x_hat - x_ref) / np.linalg.norm(x_ref))
    assert rels[0] / rels[1] == pytest.approx(2.0, rel=0.1)


def test_jacobian_is_taken_at_the_estimate():
    # Large errors (±0.5°, ±5 mm): a Jacobian frozen at δ = 0 would converge
    # linearly at rate ~|x|/L ≈ 0.05; Gauss–Newton at the estimate converges
    # quadratically to the exact fit in a few steps.
    rng = np.random.default_rng(5)
    big = np.tile([0.5 * DEG] * 3 + [5e-3] * 3, MODEL.n_joints + 1)
    delta = rng.uniform(-1, 1, MODEL.n_params) * big
    q = _q(rng, M_CAL)
    res = identify(MODEL, q, MODEL.tool_position(q, delta))
    assert res.success and res.iterations <= 6, res.message
    qv = _q(rng, M_VAL)
    assert np.abs(MODEL.tool_position(qv, res.delta)
                  - MODEL.tool_position(qv, delta)).max() < VALIDATION_ATOL


# -- noise ---------------------------------------------------------------------------
def test_post_calibration_error_scales_linearly_with_noise():
    rng = np.random.default_rng(6)
    delta = _truth(6)
    q, qv = _q(rng, M_CAL), _q(rng, M_VAL)
    p = MODEL.tool_position(q, delta)
    z = rng.standard_normal(p.shape)          # the same draws, scaled
    rms = []
    for sigma in (1e-5, 4e-5):
        res = identify(MODEL, q, p + sigma * z, noise_position=sigma)
        assert res.success, res.message
        e = MODEL.tool_position(qv, res.delta) - MODEL.tool_position(qv, delta)
        rms.append(np.sqrt(np.mean(np.sum(e ** 2, -1))))
    # identification is linear in the noise to first order: the same draws ×4 give
    # an error ×4; the second-order part is O(σ·δ) against O(σ), ~1e-5 here
    assert rms[1] / rms[0] == pytest.approx(4.0, rel=1e-3)
    # param_std is the std under the stated noise: it scales with sigma exactly
    r1 = identify(MODEL, q, p, noise_position=1e-5)
    r4 = identify(MODEL, q, p, noise_position=4e-5)
    np.testing.assert_allclose(r4.param_std, 4 * r1.param_std, rtol=1e-9, atol=1e-300)


# -- population ----------------------------------------------------------------------
@pytest.mark.parametrize("sigma", [0.0, 1e-5])
def test_population_matches_single_identification(sigma):
    rng = np.random.default_rng(7)
    R = 6
    deltas = rng.uniform(-1, 1, (R, MODEL.n_params)) * TOL
    q, qv = _q(rng, M_CAL), _q(rng, M_VAL)
    meas = MODEL.positions(q, deltas) + sigma * rng.standard_normal((R, M_CAL, 3))
    pop = identify_population(MODEL, q, meas, noise_position=max(sigma, 5e-5), chunk=4)
    assert pop.success and pop.converged.all(), pop.message
    assert pop.delta.shape == (R, MODEL.n_params)
    for k in range(R):
        one = identify(MODEL, q, meas[k], noise_position=max(sigma, 5e-5))
        a = MODEL.tool_position(qv, pop.delta[k])
        b = MODEL.tool_position(qv, one.delta)
        before = np.abs(MODEL.tool_position(qv, deltas[k]) - MODEL.tool_position(qv)).max()
        if sigma == 0.0:
            assert np.abs(a - b).max() <= 1e-9 * before
        else:
            assert np.abs(a - b).max() <= 1e-3 * sigma       # far below the noise


def test_population_full_pose_compliance_and_instrument_frame():
    rng = np.random.default_rng(8)
    R = 3
    deltas = rng.uniform(-1, 1, (R, MODEL.n_params)) * TOL
    q = _q(rng, 60)
    tau, c, joints = _torques(q), np.array([2e-5, 3e-5]), np.array([1, 2])
    qe = q.copy()
    qe[:, joints] -= c * tau
    T_ib = pose_from_xyz_rpy([1.0, 0.5, -0.2], [0.1, 0.2, 0.3])
    T = T_ib @ np.stack([MODEL.tool_pose(qe, d) for d in deltas])
    kw = dict(compliance_torques=tau, compliance_joints=joints, T_instrument_base=T_ib)
    pop = identify_population(MODEL, q, T[..., :3, 3], measured_rotations=T[..., :3, :3], **kw)
    assert pop.success, pop.message
    for k in range(R):
        one = identify(MODEL, q, T[k, :, :3, 3], measured_rotations=T[k, :, :3, :3], **kw)
        np.testing.assert_allclose(pop.compliance[k], one.compliance, rtol=1e-9)
        np.testing.assert_allclose(pop.compliance[k], c, rtol=1e-8)
        np.testing.assert_allclose(pop.delta[k], one.delta, atol=1e-14)


# -- compliance, instrument frame, extra columns -------------------------------------
def _torques(q):
    """Gravity-like drive torques of joints 2 and 3 [N·m]."""
    return np.stack([60 * np.cos(q[:, 1]) + 20 * np.cos(q[:, 1] + q[:, 2]),
                     20 * np.cos(q[:, 1] + q[:, 2])], -1)


def test_compliance_is_identified_with_the_geometry():
    rng = np.random.default_rng(9)
    delta = _truth(9)
    c, joints = np.array([2e-5, 3e-5]), np.array([1, 2])      # rad/(N·m), harmonic-drive size
    q, qv = _q(rng, M_CAL), _q(rng, M_VAL)

    def deflected(qq, cc):
        out = qq.copy()
        out[:, joints] -= cc * _torques(qq)
        return out

    res = identify(MODEL, q, MODEL.tool_position(deflected(q, c), delta),
                   compliance_torques=_torques(q), compliance_joints=joints)
    assert res.success, res.message
    assert res.n_identifiable == 29 and res.n_params_total == MODEL.n_params + 2
    np.testing.assert_allclose(res.compliance, c, rtol=1e-8)
    err = MODEL.tool_position(deflected(qv, res.compliance), res.delta) \
        - MODEL.tool_position(deflected(qv, c), delta)
    assert np.abs(err).max() < VALIDATION_ATOL
    assert any("27 geometric + 2" in n for n in res.notes)
    assert res.column_scale[-2] == pytest.approx(
        MODEL.characteristic_length() * np.sqrt(np.mean(_torques(q)[:, 0] ** 2)))
    assert "compliance.J2" in res.to_frame().index


def test_instrument_frame_is_transformed_back():
    rng = np.random.default_rng(10)
    delta = _truth(10)
    q = _q(rng, M_CAL)
    T = MODEL.tool_pose(q, delta)
    T_ib = pose_from_xyz_rpy([2.0, -1.0, 0.3], [0.3, -0.2, 1.0])
    Ti = T_ib @ T
    a = identify(MODEL, q, T[:, :3, 3], measured_rotations=T[:, :3, :3])
    b = identify(MODEL, q, Ti[:, :3, 3], measured_rotations=Ti[:, :3, :3], T_instrument_base=T_ib)
    np.testing.assert_allclose(a.delta, b.delta, atol=1e-13)


def test_extra_columns_hook():
    # An additive effect e·g(q) on the x coordinate (not in the span of the geometry).
    rng = np.random.default_rng(11)
    delta = _truth(11)
    q = _q(rng, M_CAL)
    g = np.zeros((M_CAL, 3, 1))
    g[:, 0, 0] = np.sin(2 * q[:, 0]) * np.cos(3 * q[:, 1])
    e = 3e-5
    meas = MODEL.tool_position(q, delta) + e * g[..., 0]
    res = identify(MODEL, q, meas, extra_columns=lambda qq, d: g.reshape(-1, 1))
    assert res.success, res.message
    assert res.extra[0] == pytest.approx(e, rel=1e-8)
    assert res.n_identifiable == 28


# -- weak directions -----------------------------------------------------------------
def test_weak_identifiable_directions_are_left_out_with_tolerances():
    # σ = 0.05 mm against ±0.05 mm / ±0.01° tolerances: some identifiable
    # directions are seen worse by the data than by the tolerances.
    rng = np.random.default_rng(12)
    delta = _truth(12)
    q = _q(rng, M_CAL)
    meas = MODEL.tool_position(q, delta) + 5e-5 * rng.standard_normal((M_CAL, 3))
    cov = uniform_tolerances(MODEL).delta_cov
    res = identify(MODEL, q, meas, noise_position=5e-5, tolerance_cov=cov)
    weak = [w for w in res.weak_directions if w.at_nominal]
    assert weak and res.n_fitted == res.n_identifiable - len(weak)
    x_hat = res.column_scale * res.theta
    for w in weak:
        assert w.std > w.spread
        assert abs(w.vector @ x_hat) < 1e-12          # not fitted
        assert "largest components" in w.description
    none = identify(MODEL, q, meas, noise_position=5e-5)
    assert none.weak_directions == () and none.n_fitted == none.n_identifiable


# -- validation ------------------------------------------------------------------------
def test_non_convergence_is_reported():
    rng = np.random.default_rng(13)
    q = _q(rng, M_CAL)
    res = identify(MODEL, q, MODEL.tool_position(q, _truth(13)), max_iter=1)
    assert not res.success and "no convergence in 1 iterations" in res.message


@pytest.mark.parametrize("kwargs, match", [
    (dict(q=np.zeros((5, 5))), r"q must have shape \(m, 6\)"),
    (dict(measured_positions=np.zeros((4, 3))), r"measured_positions must have shape \(5, 3\)"),
    (dict(measured_rotations=np.zeros((5, 3))), r"measured_rotations must have shape \(5, 3, 3\)"),
    (dict(noise_position=0.0), "noise_position must be a positive number"),
    (dict(compliance_joints=[1]), "compliance needs both"),
    (dict(compliance_joints=[1, 9], compliance_torques=np.zeros((5, 2))),
     "compliance_joints must be distinct indices in 0…5"),
    (dict(compliance_joints=[1], compliance_torques=np.zeros((4, 1))),
     r"compliance_torques must have shape \(5, 1\)"),
    (dict(tolerance_cov=np.eye(3)), r"tolerance_cov must have shape \(42, 42\)"),
    (dict(T_instrument_base=np.eye(3)), "T_instrument_base must be a 4×4 transform"),
    (dict(max_iter=0), "max_iter must be at least 1"),
])
def test_identify_validation(kwargs, match):
    args = dict(q=np.zeros((5, 6)), measured_positions=np.zeros((5, 3)))
    args.update(kwargs)
    q, p = args.pop("q"), args.pop("measured_positions")
    with pytest.raises(ValueError, match=match):
        identify(MODEL, q, p, **args)
