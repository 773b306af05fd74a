"""The identification's fast paths against a plain Gauss–Newton written here.

The reference solves the problem the module docstring of calibration.identify
states, the straightforward way: whitened residuals from the public numpy
model (``tool_pose(..., backend="numpy")``, rotation residuals by scipy's
rotation vector), the scaled stack A = W·J·D⁻¹ with J from
``error_jacobian(..., backend="numpy")`` (checked against Pinocchio and finite
differences elsewhere) and central finite differences for the compliance
columns, the fitted subspace from numpy's SVD of the nominal stack (rank at
1e-8·s₁, weak directions dropped by the stated std-vs-spread test), then full
Gauss–Newton steps by ``numpy.linalg.lstsq`` until they stop changing.
identify and identify_population must land on its fixed point to 1e-9
relative: the parameters, the compliances and, for identify, the parameter
std (the covariance within the fitted subspace at the estimate).
"""
from __future__ import annotations

import numpy as np
import pytest
from helpers import DEG, puma, uniform_tolerances
from model_zoo import MODELS, random_deltas, random_q
from scipy.spatial.transform import Rotation

from calibration.exact_positions import SharedPositions
from calibration.identify import identify, identify_population
from tolerance.jit import HAVE_NUMBA

RTOL = 1e-9
RANK_RTOL = 1e-8


class Reference:
    """Plain Gauss–Newton on one robot (module docstring)."""

    def __init__(self, model, q, sigma, *, pose=False, sigma_rot=None, tau=None, joints=(),
                 targets=None, cov=None):
        self.model, self.q, self.pose = model, q, pose
        self.joints = list(joints)
        self.tau = tau
        self.targets = targets
        L = float(np.sum(np.linalg.norm(model.shapes[:, :3, 3], axis=1)))
        self.L = L
        angle = np.array([p.split(".")[1] in ("dalpha", "dbeta", "dgamma")
                          for p in model.param_names])
        D = np.where(angle, L, 1.0)
        if self.joints:
            rms = np.sqrt(np.mean(tau ** 2, axis=0))
            D = np.r_[D, L * np.where(rms > 0, rms, 1.0)]
        self.D = D
        sigma_rot = sigma / L if sigma_rot is None else sigma_rot
        per_pose = [1 / sigma] * 3 + ([1 / sigma_rot] * 3 if pose else [])
        if targets is not None:
            per_pose = [1 / sigma] * 3 * len(targets)
        self.w = np.tile(per_pose, q.shape[0])
        self.cov = cov

    def split(self, theta):
        n = self.model.n_params
        return theta[:n], theta[n:]

    def q_eff(self, c):
        qe = self.q.copy()
        for k, j in enumerate(self.joints):
            qe[:, j] -= c[k] * self.tau[:, k]
        return qe

    def predict(self, theta):
        """Measurement rows (m·rows,) of the model at θ, and the rotations."""
        delta, c = self.split(theta)
        T = self.model.tool_pose(self.q_eff(c), delta, backend="numpy")
        if self.targets is not None:
            return self._points(T), None
        return T[:, :3, 3], T[:, :3, :3]

    def _points(self, T):
        p = T[:, None, :3, 3] + np.einsum("mij,kj->mki", T[:, :3, :3], self.targets)
        return p.reshape(-1)

    def residual(self, theta, meas_p, meas_R=None):
        p, R = self.predict(theta)
        if self.targets is not None:
            return (meas_p.reshape(-1) - p) * self.w
        rows = [meas_p - p]
        if self.pose:
            rows.append(Rotation.from_matrix(meas_R @ np.swapaxes(R, -1, -2)).as_rotvec())
        return np.concatenate(rows, axis=1).reshape(-1) * self.w

    def stack(self, theta):
        """A = W·J·D⁻¹ (m·rows, n)."""
        delta, c = self.split(theta)
        qe = self.q_eff(c)
        J = self.model.error_jacobian(qe, delta, pose=self.pose or self.targets is not None,
                                      backend="numpy")                   # (m, 3|6, n_params)
        if self.targets is not None:
            R = self.model.tool_pose(qe, delta, backend="numpy")[:, :3, :3]
            Rt = np.einsum("mij,kj->mki", R, self.targets)               # (m, K, 3)
            J = J[:, None, :3] - np.cross(Rt[..., None], J[:, None, 3:], axisa=-2, axisb=-2,
                                          axisc=-2)                      # (m, K, 3, n)
        J = J.reshape(-1, self.model.n_params)
        cols = [J]
        for k, j in enumerate(self.joints):   # ∂/∂c_j = ∂p/∂q_j·(−τ_j), by differences
            h = 1e-6
            dq = np.zeros_like(self.q)
            dq[:, j] = h
            up = self.model.tool_pose(qe + dq, delta, backend="numpy")
            dn = self.model.tool_pose(qe - dq, delta, backend="numpy")
            if self.targets is not None:
                dp = (self._points(up) - self._points(dn)) / (2 * h)
            else:
                dp = (up[:, :3, 3] - dn[:, :3, 3]) / (2 * h)
                if self.pose:
                    w = Rotation.from_matrix(up[:, :3, :3] @ np.swapaxes(dn[:, :3, :3], -1, -2))
                    dp = np.concatenate([dp, w.as_rotvec() / (2 * h)], axis=1)
                dp = dp.reshape(-1)
            cols.append((dp * -self.tau[:, k].repeat(len(dp) // len(self.q)))[:, None])
        return np.hstack(cols) * self.w[:, None] / self.D

    def basis(self):
        """The fitted subspace: nominal identifiable directions minus the weak ones."""
        A0 = self.stack(np.zeros(self.D.size))
        _, s, Vt = np.linalg.svd(A0)
        rank = int(np.sum(s > RANK_RTOL * s[0]))
        keep = []
        for i in range(rank):
            v = Vt[i]
            if self.cov is None:
                keep.append(i)
                continue
            k = self.cov.shape[0]
            Dp = self.D[:k]
            spread = np.inf if np.linalg.norm(v[k:]) > 1e-6 else \
                np.sqrt(max(v[:k] @ (Dp[:, None] * self.cov * Dp[None]) @ v[:k], 0.0))
            if 1.0 / s[i] <= spread:
                keep.append(i)
        return Vt[keep].T

    def solve(self, meas_p, meas_R=None, steps=12):
        Vf = self.basis()
        x = np.zeros(self.D.size)
        for _ in range(steps):
            theta = x / self.D
            y = np.linalg.lstsq(self.stack(theta) @ Vf, self.residual(theta, meas_p, meas_R),
                                rcond=None)[0]
            x = x + Vf @ y
        theta = x / self.D
        B = self.stack(theta) @ Vf
        G = Vf @ np.linalg.inv(B.T @ B) @ Vf.T
        return theta, np.sqrt(np.diag(G)) / self.D, Vf.shape[1]


def rel(a, b):
    return np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b)


def _measured(model, q, deltas, rng, sigma, *, pose=False, sigma_rot=None, targets=None):
    T = model.tool_pose(q[None], deltas[:, None], backend="numpy")
    if targets is not None:
        p = T[..., None, :3, 3] + np.einsum("rmij,kj->rmki", T[..., :3, :3], targets)
        return p + rng.normal(0, sigma, p.shape), None
    p = T[..., :3, 3] + rng.normal(0, sigma, T.shape[:-2] + (3,))
    R = None
    if pose:
        noise = Rotation.from_rotvec(rng.normal(0, sigma_rot, (p.size // 3, 3))).as_matrix()
        R = noise.reshape(T.shape[:-2] + (3, 3)) @ T[..., :3, :3]
    return p, R


@pytest.fixture(scope="module")
def puma_case():
    m = puma((0.05, 0.03, 0.1))
    tol = uniform_tolerances(m)
    rng = np.random.default_rng(11)
    q = random_q(m, rng, 40)
    d = random_deltas(m, rng, 4, rot=0.01 * DEG, lin=5e-5)
    return m, tol, q, d, rng


def test_position_identify_and_population_match_plain_gauss_newton(puma_case):
    m, _, q, d, rng = puma_case
    p, _ = _measured(m, q, d, rng, 5e-5)
    ref = Reference(m, q, 5e-5)
    pop = identify_population(m, q, p, noise_position=5e-5)
    for r in range(len(d)):
        theta, std, n_fit = ref.solve(p[r])
        one = identify(m, q, p[r], noise_position=5e-5)
        assert one.success and one.n_fitted == n_fit
        assert rel(one.delta, theta) < RTOL
        assert rel(one.param_std, std) < RTOL
        assert rel(pop.delta[r], theta) < RTOL
    assert pop.converged.all()


def test_pose_measurement_matches_plain_gauss_newton(puma_case):
    m, _, q, d, rng = puma_case
    p, R = _measured(m, q, d[:2], rng, 5e-5, pose=True, sigma_rot=2e-5)
    ref = Reference(m, q, 5e-5, pose=True, sigma_rot=2e-5)
    pop = identify_population(m, q, p, measured_rotations=R, noise_position=5e-5,
                              noise_orientation=2e-5)
    for r in range(2):
        theta, std, _ = ref.solve(p[r], R[r])
        one = identify(m, q, p[r], measured_rotations=R[r], noise_position=5e-5,
                       noise_orientation=2e-5)
        assert rel(one.delta, theta) < RTOL
        assert rel(one.param_std, std) < RTOL
        assert rel(pop.delta[r], theta) < RTOL


def test_compliance_with_a_prior_matches_plain_gauss_newton(puma_case):
    """The Simulator's case: joint compliances identified with the geometry,
    tolerance covariance as the prior (weak directions left out)."""
    m, tol, q, d, rng = puma_case
    joints = np.array([1, 2])
    tau = rng.normal(0, 40.0, (q.shape[0], 2))
    c_true = np.array([2e-6, -1.5e-6])
    qe = q.copy()
    qe[:, joints] -= c_true * tau
    p, _ = _measured(m, qe, d[:3], rng, 5e-5)
    cov = tol.delta_cov * 0.05
    ref = Reference(m, q, 5e-5, tau=tau, joints=joints, cov=cov)
    kw = {"noise_position": 5e-5, "compliance_torques": tau, "compliance_joints": joints,
          "tolerance_cov": cov}
    pop = identify_population(m, q, p, **kw)
    for r in range(3):
        theta, std, n_fit = ref.solve(p[r])
        one = identify(m, q, p[r], **kw)
        assert one.n_fitted == n_fit == pop.n_fitted
        assert rel(one.delta, theta[:m.n_params]) < RTOL
        assert rel(one.compliance, theta[m.n_params:]) < RTOL
        assert rel(one.param_std, std) < RTOL
        assert rel(pop.delta[r], theta[:m.n_params]) < RTOL
        assert rel(pop.compliance[r], theta[m.n_params:]) < RTOL


def test_flange_targets_match_plain_gauss_newton(puma_case):
    m, _, q, d, rng = puma_case
    targets = np.array([[0.05, 0.0, 0.02], [-0.03, 0.04, 0.01], [0.0, -0.05, 0.03]])
    p, _ = _measured(m, q, d[:2], rng, 5e-5, targets=targets)
    ref = Reference(m, q, 5e-5, targets=targets)
    pop = identify_population(m, q, p, noise_position=5e-5, targets=targets)
    for r in range(2):
        theta, _, _ = ref.solve(p[r])
        assert rel(pop.delta[r], theta) < RTOL


def test_seven_joint_urdf_arm_matches_plain_gauss_newton():
    m = MODELS["arm7"]()
    tol = uniform_tolerances(m)
    rng = np.random.default_rng(7)
    q = random_q(m, rng, 40)
    d = random_deltas(m, rng, 2, rot=0.01 * DEG, lin=5e-5)
    p, _ = _measured(m, q, d, rng, 5e-5)
    cov = tol.delta_cov * 0.3             # a tight prior: weak directions left out
    ref = Reference(m, q, 5e-5, cov=cov)
    pop = identify_population(m, q, p, noise_position=5e-5, tolerance_cov=cov)
    for r in range(2):
        theta, std, n_fit = ref.solve(p[r])
        one = identify(m, q, p[r], noise_position=5e-5, tolerance_cov=cov)
        assert n_fit == one.n_fitted < one.n_identifiable
        assert rel(one.delta, theta) < RTOL
        assert rel(one.param_std, std) < RTOL
        assert rel(pop.delta[r], theta) < RTOL


def test_population_does_not_depend_on_the_chunk(puma_case):
    m, _, q, _, rng = puma_case
    p, _ = _measured(m, q, random_deltas(m, rng, 9, rot=0.01 * DEG, lin=5e-5), rng, 5e-5)
    a = identify_population(m, q, p, noise_position=5e-5, chunk=128)
    b = identify_population(m, q, p, noise_position=5e-5, chunk=4)
    assert np.array_equal(a.delta, b.delta)
    assert np.array_equal(a.converged, b.converged)
    assert np.array_equal(a.residual_rms_after["position"], b.residual_rms_after["position"])


@pytest.mark.parametrize("name", ["puma560-dh", "prismatic-mdh", "arm7", "shape"])
def test_shared_positions_have_the_bits_of_model_positions(name):
    m = MODELS[name]()
    rng = np.random.default_rng(3)
    q = random_q(m, rng, 23)
    d = random_deltas(m, rng, 37)
    assert np.array_equal(SharedPositions(m, q)(d), m.positions(q, d))


@pytest.mark.skipif(not HAVE_NUMBA, reason="the shared chain is compiled")
@pytest.mark.parametrize("name", sorted(MODELS))
def test_shared_chain_has_the_bits_of_the_chain(name):
    """SharedChain (the joints' factors once for shared poses) against the
    identification's per-pose kernel at the same configurations bit for bit,
    and the numpy chain to 1e-12, with a pose count past one lane block."""
    from tolerance.chain import POSE_BLOCK, SharedChain, _chain_fast, _chain_numpy
    m = MODELS[name]()
    rng = np.random.default_rng(5)
    S = 5
    d = random_deltas(m, rng, S)
    for P in (3, 41) + ((POSE_BLOCK + 9,) if name == "arm7" else ()):
        q = random_q(m, rng, P)
        chain = SharedChain(m, q)
        for rows in (0, 3, 6):
            R, p, J, Jq = chain(d, rows)
            R0, p0, J0, _ = _chain_fast(m, q, d, pose=rows == 6)
            assert np.array_equal(R, R0) and np.array_equal(p, p0) and Jq is None
            assert J is None if rows == 0 else np.array_equal(J, J0)
            Rn, pn, Jn, _ = _chain_numpy(m, q, d, pose=rows == 6)
            assert np.max(np.abs(p - pn)) < 1e-12 and np.max(np.abs(R - Rn)) < 1e-12
            if rows:
                assert np.max(np.abs(J - Jn)) < 1e-12


def _fresh(fn):
    """fn() with nothing kept from earlier identifications."""
    from calibration import identify as ident
    with ident._SETUPS_LOCK:
        ident._SETUPS.clear()
    return fn()


def test_kept_setup_gives_the_fresh_results_and_follows_the_inputs(puma_case):
    """Identifications at the same configurations share their nominal
    analysis: each result equals the one computed with nothing kept, the
    shared arrays are read-only, and a caller changing its configurations
    or prior in place gets the analysis of the new values."""
    m, tol, q, d, rng = puma_case
    p, _ = _measured(m, q, d, rng, 5e-5)
    cov = tol.delta_cov * 0.05
    q = q.copy()

    def same(a, b):
        assert np.array_equal(a.delta, b.delta) and a.iterations == b.iterations
        assert np.array_equal(a.identifiable_basis, b.identifiable_basis)
        assert np.array_equal(a.param_std, b.param_std) and a.notes == b.notes
        assert a.residual_rms_after == b.residual_rms_after

    first = _fresh(lambda: identify(m, q, p[0], tolerance_cov=cov))
    same(identify(m, q, p[0], tolerance_cov=cov), first)
    same(identify(m, q, p[1], tolerance_cov=cov),
         _fresh(lambda: identify(m, q, p[1], tolerance_cov=cov)))
    assert not first.nominal_stack.flags.writeable and not first.column_scale.flags.writeable
    pop = identify_population(m, q, p, tolerance_cov=cov)
    fresh = _fresh(lambda: identify_population(m, q, p, tolerance_cov=cov))
    assert np.array_equal(pop.delta, fresh.delta)
    assert np.array_equal(pop.converged, fresh.converged)
    q0 = q.copy()
    q[:, 1] += 0.3                        # the caller's arrays changed in place
    cov[0, 0] *= 4.0
    moved = identify(m, q, p[0], tolerance_cov=cov)
    same(moved, _fresh(lambda: identify(m, q.copy(), p[0], tolerance_cov=cov.copy())))
    assert not np.array_equal(moved.delta, first.delta)
    cov[0, 0] /= 4.0
    same(identify(m, q0, p[0], tolerance_cov=cov), first)
