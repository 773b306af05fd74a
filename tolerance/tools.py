"""Tools the robot is used with (`robot.tools`), carried rigidly on the
measured tool frame:

    T_base_u = T_base_tool(q, δ) · T_tool⁻¹ · T_u · E(δ_u)

so the chain's parameters keep their meaning and δ_u = [dα, dβ, dγ, da, db, dc]
is the tool's own mount error (inputs `tools.<u>.*`, drawn from their own
stream; calibration of the robot never identifies them).

Tool u's position is exactly the tool point of the same chain with its last
shape transform As_n·T_rel (T_rel = T_tool⁻¹·T_u) and its last error
E(δ'_n) = T_rel⁻¹·E(δ_n)·T_rel·E(δ_u): the forward kernels then give each
tool's exact positions with every drive effect. SI inside.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .sampling import Stream, draw_inputs
from .transforms import error_transform, inverse


@dataclass(frozen=True, eq=False)
class UsedTool:
    """One used tool: its pose in the measured tool frame, and how it is set up."""
    name: str
    T_rel: np.ndarray            # (4, 4) T_tool⁻¹·T_u [m]
    index: int                   # its mount parameters are tool_mounts' 6·index … 6·index+5
    tcp_calibration: str         # none | position (the integrator teaches its point)
    tcp_noise: float = 0.0       # σ per axis of that teach [m]

    @property
    def offset(self) -> np.ndarray:
        """The tool point in the measured tool frame (3,) [m]."""
        return self.T_rel[:3, 3]


def error_parameters(T) -> np.ndarray:
    """δ with E(δ) = T (the inverse of `transforms.error_transform`), for
    rotations away from β = ±90°: T (..., 4, 4) → (..., 6) [rad, m].

    >>> d = np.array([0.01, -0.02, 0.03, 1e-3, 2e-3, -3e-3])
    >>> bool(np.allclose(error_parameters(error_transform(d)), d, rtol=0, atol=1e-15))
    True
    """
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    # R = Rx(α)·Ry(β)·Rz(γ): R02 = sin β, R12 = −sin α cos β, R22 = cos α cos β,
    # R01 = −cos β sin γ, R00 = cos β cos γ
    a = np.arctan2(-R[..., 1, 2], R[..., 2, 2])
    b = np.arcsin(np.clip(R[..., 0, 2], -1.0, 1.0))
    g = np.arctan2(-R[..., 0, 1], R[..., 0, 0])
    return np.concatenate([np.stack([a, b, g], axis=-1), T[..., :3, 3]], axis=-1)


def tool_model(model, tool: UsedTool):
    """The chain whose tool point is tool u (last shape transform As_n·T_rel)."""
    m = copy.copy(model)
    shapes = np.array(model.shapes, copy=True)
    shapes[-1] = shapes[-1] @ tool.T_rel
    m.shapes = shapes
    return m


def tool_deltas(deltas, tool: UsedTool, mount=None) -> np.ndarray:
    """Errors δ' of `tool_model` that place tool u exactly where
    T_base_tool(q, δ)·T_rel·E(δ_u) does: the last six replaced by
    E⁻¹(T_rel⁻¹·E(δ_n)·T_rel·E(δ_u)). deltas (S, n_params), mount (S, 6) or None."""
    d = np.array(np.atleast_2d(deltas), dtype=float, copy=True)
    M = inverse(tool.T_rel) @ error_transform(d[:, -6:]) @ tool.T_rel
    if mount is not None:
        M = M @ error_transform(np.atleast_2d(mount))
    d[:, -6:] = error_parameters(M)
    return d


def from_tool_deltas(deltas_u, tool: UsedTool) -> np.ndarray:
    """The inverse of `tool_deltas` without a mount: the chain's own errors δ
    of a `tool_model` estimate δ' (S, n_params), the last six replaced by
    E⁻¹(T_rel·E(δ'_n)·T_rel⁻¹) — what an identification at tool u says of
    the chain's tool transform (its mount error included)."""
    d = np.array(np.atleast_2d(deltas_u), dtype=float, copy=True)
    d[:, -6:] = error_parameters(tool.T_rel @ error_transform(d[:, -6:]) @ inverse(tool.T_rel))
    return d


def measured_map(n_params: int, tool: Optional[UsedTool]) -> np.ndarray:
    """M = ∂δ'/∂δ at δ = 0 (n_params, n_params): identity but for the last
    six, the adjoint of T_rel⁻¹ — for X⁻¹·E(δ)·X with X = (R, p): ω' = Rᵀω,
    t' = Rᵀ(t − p × ω). Identity without a measured used tool."""
    M = np.eye(n_params)
    if tool is None:
        return M
    R, p = tool.T_rel[:3, :3], tool.T_rel[:3, 3]
    px = np.array([[0.0, -p[2], p[1]], [p[2], 0.0, -p[0]], [-p[1], p[0], 0.0]])
    M[-6:-3, -6:-3] = R.T
    M[-3:, -6:-3] = -R.T @ px
    M[-3:, -3:] = R.T
    return M


def measured_tool(design) -> Optional[UsedTool]:
    """The used tool the robot is measured at (`calibration.tool` naming one
    of `robot.tools`), or None: the measured point is robot.tool."""
    cal = getattr(design, "calibration", None)
    name = getattr(cal, "tool", "tool") if cal is not None else "tool"
    return next((t for t in getattr(design, "tools", ()) or () if t.name == name), None)


def measured_prior(design, cov=None, *, mean: bool = False):
    """The prior of the measured chain's errors δ' (`tool_model` at the
    measured tool u): Σ' = M·Σ·Mᵀ + Σ_u on the last six (u's own mount, which
    the measurement sees), μ' = δ'(μ, μ_u). cov: Σ_δ (default the design's).
    Returns Σ', or (Σ', μ') with mean=True; the design's own without u."""
    tol = design.tolerances
    cov = tol.delta_cov if cov is None else np.asarray(cov, dtype=float)
    u = measured_tool(design)
    if u is None:
        return (cov, tol.delta_mean) if mean else cov
    M = measured_map(cov.shape[0], u)
    out = M @ cov @ M.T
    out = 0.5 * (out + out.T)                  # symmetric to the bit, as Σ is
    mounts = design.tool_mounts
    mu_m = None
    if mounts is not None and mounts.n_inputs:
        k = slice(6 * u.index, 6 * u.index + 6)
        out[-6:, -6:] += mounts.delta_cov[k, k]
        mu_m = mounts.delta_mean[k][None]
    if not mean:
        return out
    return out, tool_deltas(tol.delta_mean[None], u, mu_m)[0]


def mount_deltas(tool_mounts, *, seed: int, start: int, stop: int) -> np.ndarray:
    """Mount errors of every used tool for robots start … stop−1,
    (stop − start, 6·n_tools), from their own stream: robot r's depend only
    on (seed, TOOL_MOUNTS, r)."""
    if tool_mounts is None or tool_mounts.n_inputs == 0:
        n = 0 if tool_mounts is None else tool_mounts.n_params
        return np.zeros((stop - start, n))
    x = draw_inputs(tool_mounts, seed=seed, start=start, stop=stop, stream=Stream.TOOL_MOUNTS)
    return tool_mounts.to_deltas(x)


def mount_of(mounts, tool: UsedTool) -> np.ndarray:
    """Tool u's columns of `mount_deltas` (S, 6)."""
    return mounts[:, 6 * tool.index:6 * tool.index + 6]


def forward_tool_metrics(design, poses, *, samples: int, seed: int, metric: str,
                         effects=None, chunk: int = 4096) -> dict:
    """Each used tool's robot-level metric over the poses, uncalibrated:
    {name: (samples,) [m]} — the forward Monte Carlo's robots (stream ROBOTS,
    same quantisation draws) with their tool mounts."""
    from .kernels import ChainKernel
    from .propagate import robot_deltas
    out = {t.name: np.empty(samples) for t in design.tools}
    kernels = {t.name: ChainKernel(tool_model(design.model, t)) for t in design.tools}
    for start in range(0, samples, chunk):
        stop = min(samples, start + chunk)
        d = robot_deltas(design.tolerances, seed, start, stop)
        mounts = mount_deltas(design.tool_mounts, seed=seed, start=start, stop=stop)
        for t in design.tools:
            st = kernels[t.name].evaluate(poses, tool_deltas(d, t, mount_of(mounts, t)), metric,
                                          effects=effects, robot0=start)
            out[t.name][start:stop] = st.metric
    return out
