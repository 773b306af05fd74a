"""What calibration leaves of each error: the first-order map from a robot's
true errors δ (and the instrument's noise) to the tool-position errors that
remain at validation poses after the identification.

The identification (`identify`) fits x = D·θ inside the fitted subspace V_f
of the scaled, whitened nominal stack A_m (measurement poses). To first order
its estimate is x̂ = V_f·B⁺·(A_m·x + n), B = A_m·V_f, n the whitened noise
(unit variance per row). The calibrated model predicts P_v·x̂ at a validation
pose, P_v the position rows of the model's Jacobian there (in the same
scaled coordinates), and the robot is really off by J_v·δ; so

    after(δ) = J_v·δ − P_v·V_f·B⁺·A_m·(D·δ)          (tolerances)
    E|after(n)|² = trace(P_v·V_f (BᵀB)⁻¹ V_fᵀ·P_vᵀ)  (instrument noise)

This is what decides which tolerances are worth tightening once robots are
calibrated (DOMAIN.md §5): an error the identification removes leaves
nothing, whatever its tolerance; what it cannot see stays. Compliance and
encoder quantisation of the real robot are not tolerance inputs: the
Monte-Carlo calibration (`studies`) gives their share. Lengths in m.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from .identify import (_check_cov, _check_settings, _compliance_spec, _Problem, _subspace,
                       check_configurations)


@dataclass(frozen=True)
class CalibrationTransfer:
    """First-order position errors at V validation poses, per unit error.

    before : (V, 3, n_params) — the forward error Jacobian J_v [m per m, m per rad].
    after : (V, 3, n_params) — what is left after the identification.
    noise_ms : (V,) mean square position error at each validation pose that
        the instrument noise leaves through the estimate [m²].
    n_identifiable, n_fitted : rank of the nominal stack, dimension fitted.
    """
    before: np.ndarray
    after: np.ndarray
    noise_ms: np.ndarray
    n_identifiable: int
    n_fitted: int
    measure: str

    def mean_square(self, columns, second_moments, *, after: bool = True) -> np.ndarray:
        """Mean over the validation poses of E|dp|² that each column c_k (an
        input's direction in δ) brings with E[x_k²] = second_moments[k]:
        E[x²]·mean_v |T_v·c|², columns (K, n_params) → (K,) [m²]."""
        T = self.after if after else self.before
        C = np.atleast_2d(np.asarray(columns, dtype=float))
        e = np.einsum("vip,kp->kvi", T, C)
        return np.asarray(second_moments, dtype=float) * np.mean(np.sum(e * e, axis=2), axis=1)


@dataclass(frozen=True)
class LinearEstimator:
    """The identification to first order at the nominal: θ̂ = E·(A·x + n) in
    SI unknowns θ = [δ, compliances], x = D·θ scaled, n the whitened noise
    (unit variance per row).

    E : (n_unknowns, m·rows) — D⁻¹·V_f·B⁺; A : (m·rows, n_unknowns) the scaled,
    whitened nominal stack; D : (n_unknowns,) column scale; n_params : how
    many unknowns are geometric (the first ones); rank, fitted : counts.
    """
    E: np.ndarray
    A: np.ndarray
    D: np.ndarray
    n_params: int
    rank: int
    fitted: int
    problem: object

    @property
    def geometric_gain(self) -> np.ndarray:
        """M (n_params, n_params): δ̂ = M·δ + noise, when the robot's
        compliances (if identified) are taken up by their own columns."""
        k = self.n_params
        return self.E[:k] @ (self.A[:, :k] * self.D[:k])


def linear_estimator(model, q, *, measure: str = "position", noise_position: float,
                     noise_orientation: Optional[float] = None, tolerance_cov=None,
                     compliance_torques=None, compliance_joints=None, scale_length=None,
                     rank_rtol: float = 1e-8) -> LinearEstimator:
    """`identify`'s estimate linearised at the nominal, for the configurations q."""
    if measure not in ("position", "pose"):
        raise ValueError(f"measure must be 'position' or 'pose', got {measure!r}")
    qm = check_configurations(model, q, "q_measured", "m")
    rot = np.zeros((1, 3, 3)) if measure == "pose" else None
    measure, noise_position, noise_orientation, scale_length = _check_settings(
        rot, noise_position, noise_orientation, scale_length)
    tau, joints = _compliance_spec(model, compliance_torques, compliance_joints, qm.shape[0])
    pm = _Problem(model, qm, measure=measure, noise_position=noise_position,
                  noise_orientation=noise_orientation, scale_length=scale_length, tau=tau,
                  joints=joints)
    cov = _check_cov(tolerance_cov, pm)
    _, A = pm.evaluate(np.zeros((1, pm.n)), np.zeros((1, pm.m, 3)), _zero_rot(pm),
                       jacobian=True)
    A = A[0]
    sub = _subspace(pm, A, cov, rank_rtol)
    Vf = sub.fit
    return LinearEstimator(estimator_map(A, Vf, pm.D), A, pm.D, pm.n_params, int(sub.rank),
                           int(Vf.shape[1]), pm)


def estimator_map(A, Vf, D) -> np.ndarray:
    """The linearised identification's map E (n, rows), θ̂ = E·y: the least-squares
    fit of the scaled stack A (x = D·θ) within the fitted subspace Vf, in θ."""
    if not Vf.shape[1]:
        return np.zeros((D.size, A.shape[0]))
    Q, Rb = np.linalg.qr(A @ Vf)
    return (Vf @ np.linalg.solve(Rb, Q.T)) / D[:, None]


def calibration_transfer(model, q_measured, q_validation, *, measure: str = "position",
                         noise_position: float, noise_orientation: Optional[float] = None,
                         tolerance_cov=None, compliance_torques=None,
                         compliance_torques_validation=None, compliance_joints=None,
                         scale_length=None, rank_rtol: float = 1e-8) -> CalibrationTransfer:
    """The linearised identification of `identify` between measurement and
    validation poses (module docstring).

    q_measured : (m, n) measurement configurations [rad, m].
    q_validation : (V, n) configurations the accuracy is judged at.
    measure : "position" or "pose" (orientation rows measured too).
    noise_position, noise_orientation : instrument σ per axis [m, rad] (the
        weights, and the noise that `noise_ms` propagates).
    tolerance_cov : Σ_δ — with it, weak directions are left out of the fit as
        `identify` does.
    compliance_torques (m, k), compliance_torques_validation (V, k),
    compliance_joints (k,) : identify a linear compliance per joint too; the
        calibrated model then predicts the validation poses with it.
    """
    qv = check_configurations(model, q_validation, "q_validation", "V")
    est = linear_estimator(model, q_measured, measure=measure, noise_position=noise_position,
                           noise_orientation=noise_orientation, tolerance_cov=tolerance_cov,
                           compliance_torques=compliance_torques,
                           compliance_joints=compliance_joints, scale_length=scale_length,
                           rank_rtol=rank_rtol)
    pm = est.problem
    tau_v, _ = _compliance_spec(model, compliance_torques_validation,
                                None if compliance_torques_validation is None else pm.joints,
                                qv.shape[0])
    if pm.joints.size and tau_v is None:
        raise ValueError("identified compliance needs compliance_torques_validation (V, k) too")
    pv = _Problem(model, qv, measure=pm.measure, noise_position=pm.noise_position,
                  noise_orientation=pm.noise_orientation, scale_length=pm.L, tau=tau_v,
                  joints=pm.joints)
    _, A_v = pv.evaluate(np.zeros((1, pv.n)), np.zeros((1, pv.m, 3)), _zero_rot(pv),
                         jacobian=True)
    # Position rows at the validation poses in SI unknowns: the raw Jacobian
    # (unwhitened, unscaled), so that the scale of the compliance columns —
    # an RMS torque over each pose set — cancels.
    Jv = A_v[0].reshape(pv.m, pv.rows, pv.n)[:, :3] / pv.w[None, :3, None] * pv.D
    J = Jv[..., :pm.n_params]                                  # [m per unit δ]
    k = pm.n_params
    # θ̂ = E·(A·D⁻¹... ) : the estimate's response to δ, and its noise gain
    G = est.E @ (est.A[:, :k] * est.D[:k])                     # (n_unknowns, n_params)
    after = J - np.einsum("vin,np->vip", Jv, G)
    H = np.einsum("vin,nr->vir", Jv, est.E)                   # noise gain per whitened row
    noise_ms = np.sum(H * H, axis=(1, 2))
    measure = pm.measure
    sub_rank, fitted = est.rank, est.fitted
    return CalibrationTransfer(before=J, after=after, noise_ms=noise_ms,
                               n_identifiable=sub_rank, n_fitted=fitted, measure=measure)


def _zero_rot(prob):
    return np.broadcast_to(np.eye(3), (1, prob.m, 3, 3)) if prob.pose else None
