"""First-order (RSS) propagation of tolerances through the error Jacobian.

Per pose, dp ≈ J δ with δ = x C: mean J μ_δ, covariance J Σ_δ Jᵀ (the RSS
method of tolerance-analysis tools). DOMAIN.md §3 says what to compare with
what: E|dp|² = tr Σ_p + |J μ|² against the Monte-Carlo mean square at a pose.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LinearResult:
    """Analytic first-order figures over the workspace poses.

    mean : (P, 3) J μ [m];  cov : (P, 3, 3) J Σ Jᵀ [m²]
    mean_square : (P,) E|dp|² [m²];  rss_sigma : (P, 3) per-axis σ [m]
    worst_case : (P,) ‖Jμ‖ + Σ_k ‖J c_k‖ t_k [m];  worst_case_axis : (P, 3) [m]
    variance_share : (P, n_inputs) ‖J c_k‖² σ_k² / Σ_j ‖J c_j‖² σ_j² per pose
    linear_share : (n_inputs,) the same pooled over the poses — the first-order
        share of the mean-square error (not a Sobol index of max or RMS).
    mean_offset : (n_inputs,) RMS over poses of ‖J c_k‖ |μ_k| [m]: the mean
        offset each input causes, reported beside its share.
    """
    mean: np.ndarray
    cov: np.ndarray
    mean_square: np.ndarray
    rss_sigma: np.ndarray
    worst_case: np.ndarray
    worst_case_axis: np.ndarray
    variance_share: np.ndarray
    linear_share: np.ndarray
    mean_offset: np.ndarray
    input_names: tuple


def input_jacobians(model, tolerances, poses, deltas=None):
    """∂p/∂x_k at each pose, shape (P, 3, n_inputs) [m per unit of input]."""
    J = model.error_jacobian(poses, deltas)                  # (P, 3, n_params)
    return J @ tolerances.coefficient_matrix.T


def linear_propagation(model, tolerances, poses, effects=None) -> LinearResult:
    """First-order figures; with `effects` (drive deflection, bearing tilt,
    encoder quantisation) the deterministic offset of the deflected robot
    joins the mean and the quantisation (uniform, σ = q/√12) the covariance;
    the shares stay those of the tolerance inputs."""
    if effects is None:
        Jx = input_jacobians(model, tolerances, poses)       # (P, 3, D)
        offset = np.zeros((np.atleast_2d(poses).shape[0], 3))
    else:
        R = np.eye(3) if effects.tilt is None else effects.tilt
        Jx = R @ input_jacobians(model, tolerances, effects.q_actual)
        offset = np.einsum("...ij,...j->...i", R, model.tool_position(effects.q_actual)) \
            - model.tool_position(poses)
    mu = tolerances.input_mean
    sig = tolerances.input_sigma
    t = np.array([inp.half_width for inp in tolerances.inputs])
    mean = Jx @ mu + offset
    cov = (Jx * sig**2) @ np.swapaxes(Jx, -1, -2)
    if effects is not None and effects.resolution is not None:
        Jq = R @ model.joint_jacobian(effects.q_actual)    # (P, 3, n)
        cov = cov + (Jq * (np.asarray(effects.resolution) ** 2 / 12.0)) @ np.swapaxes(Jq, -1, -2)
    mean_square = np.trace(cov, axis1=-2, axis2=-1) + np.sum(mean**2, -1)
    col_norm = np.linalg.norm(Jx, axis=1)                    # (P, D)
    var_k = col_norm**2 * sig**2
    tot = var_k.sum(-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(tot > 0, var_k / np.where(tot > 0, tot, 1.0), 0.0)
    pooled = var_k.sum(0)
    linear_share = pooled / pooled.sum() if pooled.sum() > 0 else np.zeros_like(pooled)
    worst = np.linalg.norm(mean, axis=-1) + col_norm @ t
    worst_axis = np.abs(mean) + np.abs(Jx) @ t
    if effects is not None and effects.resolution is not None:
        half_q = np.asarray(effects.resolution) / 2.0
        worst = worst + np.linalg.norm(Jq, axis=1) @ half_q
        worst_axis = worst_axis + np.abs(Jq) @ half_q
    offset = np.sqrt(np.mean((col_norm * np.abs(mu))**2, axis=0))
    return LinearResult(mean, cov, mean_square, np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1)),
                        worst, worst_axis, share, linear_share, offset,
                        tuple(tolerances.names))
