"""What calibration leaves at the tools the robot is used with (`robot.tools`),
measured at one point (`robot.tool`, or the used tool u `calibration.tool`
names) and used with others:

    T_base_u = T_base_tool(q, δ) · T_tool⁻¹ · T_u · E(δ_u)   (`tolerance.tools`)

The identification sees δ only through the measured point: along null(A)
(A the nominal stack at the measurement poses) it has no information, and
the minimum-norm estimate's choice there depends on the column scaling.
The calibrated model is completed by the most probable representative under
the tolerances — the Σ-weighted minimum-norm estimate

    δ̂* = μ + Π (δ̂ − μ),   Π = Σ Aᵀ (A Σ Aᵀ)⁺ A

(the same at the measured point, independent of column scaling) — and
predicts tool u with its nominal mount. What is left of an input at tool u,
to first order: J_u (I − Π) c at the validation poses (J_u the tool point's
position Jacobian); a mount input is never identified: J_mount c.

`tcp_calibration: position` — the integrator teaches tool u's point — removes
the part of its remaining error that is constant in tool u's frame (least
squares over the validation poses; an ideal teach, plus `tcp_noise`), not
its orientation.

Measured at a used tool u, the measurements see the chain whose tool is u
(`tolerance.tools.tool_model`) with errors δ' = δ'(δ, δ_u): A is that chain's
stack, Σ' = M·Σ·Mᵀ + Σ_u its prior (M = ∂δ'/∂δ), the completion is made
there and mapped back to δ; u's own mount is seen (identified into the
chain's tool transform), the other tools' are not. Lengths in m.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tolerance.sampling import Stream, block_rng
from tolerance.tools import (from_tool_deltas, measured_map, measured_prior, measured_tool,
                             mount_deltas, mount_of, tool_deltas, tool_model)
from tolerance.transforms import error_transform

from .identify import tool_poses

INVISIBLE_RTOL = 1e-10    # an effect at the measured point below this × the largest: exactly zero


def _sqrt_psd(S):
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    return (V * np.sqrt(np.clip(w, 0.0, None))) @ V.T


def measurement_stack(model, q, measure: str = "position", targets=None) -> np.ndarray:
    """The nominal error-effect stack at the measurement poses, (m·rows, n_params):
    position rows (and rotation rows when orientation is measured); with
    targets (K, 3) on the tool frame, each target's position rows."""
    q = np.asarray(q, dtype=float)
    if targets is not None:
        J = model.error_jacobian(q, pose=True)                        # (m, 6, n_params)
        r = np.einsum("mij,kj->mki", model.tool_pose(q)[:, :3, :3], np.asarray(targets))
        rows = J[:, None, :3] - np.cross(r[..., None], J[:, None, 3:], axisa=-2, axisb=-2,
                                         axisc=-2)
        return rows.reshape(-1, model.n_params)
    J = model.error_jacobian(q, pose=measure == "pose")
    return J.reshape(-1, model.n_params)


def completion(A, cov) -> np.ndarray:
    """Π = Σ Aᵀ (A Σ Aᵀ)⁺ A (n_params, n_params), as L·(A L)⁺·A with L = Σ^½,
    so that a singular Σ (zero bands) keeps those parameters at their mean."""
    L = _sqrt_psd(np.asarray(cov, dtype=float))
    B = A @ L
    s = np.linalg.svd(B, compute_uv=False)
    rcond = 1e-10 if s.size == 0 or s[0] == 0 else 1e-10
    return L @ np.linalg.pinv(B, rcond=rcond) @ A


def complete(deltas_hat, A, cov, mean) -> np.ndarray:
    """δ̂* = μ + Π (δ̂ − μ) of each robot (R, n_params)."""
    P = completion(A, cov)
    return mean + (np.atleast_2d(deltas_hat) - mean) @ P.T


def measured_chain(design):
    """(chain, u): the model the robot is measured on — the design's, or
    the chain whose tool is the measured used tool u (then u, else None)."""
    u = measured_tool(design)
    return (design.model if u is None else tool_model(design.model, u)), u


def measured_stack(design, q, measure: str = "position") -> np.ndarray:
    """`measurement_stack` at the measured point in the chain's own errors δ
    (the measured chain's stack times M = ∂δ'/∂δ)."""
    chain, u = measured_chain(design)
    A = measurement_stack(chain, q, measure)
    return A if u is None else A @ measured_map(A.shape[1], u)


def completed_estimate(design, deltas_hat, q, measure: str = "position",
                       targets=None) -> np.ndarray:
    """δ̂* of each robot (R, n_params) from its estimate δ̂ (chain errors):
    completed on the measured chain, with its stack and prior (Σ', μ'), and
    mapped back — so that it is the same whichever frame describes the
    measured point."""
    chain, u = measured_chain(design)
    A = measurement_stack(chain, q, measure, targets)
    cov, mean = measured_prior(design, mean=True)
    if u is None:
        return complete(deltas_hat, A, cov, mean)
    return from_tool_deltas(complete(tool_deltas(deltas_hat, u), A, cov, mean), u)


def measured_transfer(design, q_measured, q_validation, **kw):
    """`calibration.transfer.calibration_transfer` at the measured point, per
    unit chain error δ (its before/after columns times M at a measured used
    tool; the identification's prior the measured chain's)."""
    import dataclasses
    from .transfer import calibration_transfer
    chain, u = measured_chain(design)
    kw.setdefault("tolerance_cov", design.tolerances.delta_cov)
    if u is None:
        return calibration_transfer(chain, q_measured, q_validation, **kw)
    kw["tolerance_cov"] = measured_prior(design, kw["tolerance_cov"])
    tr = calibration_transfer(chain, q_measured, q_validation, **kw)
    M = measured_map(chain.n_params, u)
    return dataclasses.replace(tr, before=tr.before @ M, after=tr.after @ M)


def teach(e, R_u, noise=None):
    """Remove from e (…, V, 3) the part constant in the tool frame R_u
    (…, V, 3, 3): c = mean_v R_vᵀ e_v (least squares, R_v orthonormal),
    taught with noise (…, 3); leading dimensions are robots."""
    c = np.einsum("...vji,...vj->...i", R_u, e) / e.shape[-2]
    if noise is not None:
        c = c + noise
    return e - np.einsum("...vij,...j->...vi", R_u, c)


def teach_noise(seed, tools, start, stop) -> np.ndarray:
    """(stop − start, n_tools, 3) unit normal draws of the taught points of
    robots start … stop−1 (Stream.TCP_TEACH, one block per robot)."""
    return np.array([block_rng(seed, Stream.TCP_TEACH, r).standard_normal((len(tools), 3))
                     for r in range(start, stop)]).reshape(stop - start, len(tools), 3)


BLOCK = 256               # robots evaluated at once (memory only: each robot's rows are its own)


def tool_errors_after(design, prepared, main=None, *, scale_mounts=None) -> dict:
    """Each used tool's position error after calibration at the validation
    poses, {name: (R, V) [m]}: the calibrated robots of `prepared` (or `main`,
    a CaseResult on the same robots), each true robot's tool frame (its
    compliance, encoder errors from its own ENCODER block, instrument frame
    as the measured point's — the simulation's own robots, `Simulator._state`)
    carrying its mount, against the calibrated model completed by the
    Σ-weighted representative with the nominal mount; robots in blocks."""
    sim, case, val = prepared.sim, prepared.case, prepared.validation
    main = prepared.main if main is None else main
    model, tools = design.model, design.tools
    R = main.deltas_true.shape[0]
    hat = completed_estimate(design, main.deltas_hat, prepared.q, case.measure,
                             getattr(case, "targets", None))
    mounts = mount_deltas(design.tool_mounts, seed=sim.seed, start=0, stop=R)
    if scale_mounts is not None:
        mounts = mounts * scale_mounts
    T_ib = sim.cal.T_instrument_base
    D = None
    if not case.instrument_known:
        D = np.linalg.solve(T_ib, sim.instrument_true())
    tau = sim._torques(val) if main.compliance_hat is not None else None
    taught = [t for t in tools if t.tcp_calibration == "position" and t.tcp_noise > 0]
    out = {t.name: np.empty((R, val.shape[0])) for t in tools}
    for a in range(0, R, BLOCK):
        b = min(R, a + BLOCK)
        st = sim._state(case, "validation", val, a, b)
        tilt = st.tilt if st.tilt is not None and np.any(st.tilt) else None
        T = sim._mounted(model, st.q_link, tilt, main.deltas_true[a:b])     # (B, V, 4, 4)
        if D is not None:
            T = D @ T
        q_val = np.broadcast_to(val, (b - a,) + val.shape).copy()
        if tau is not None:
            q_val[..., sim.drive_joints] -= main.compliance_hat[a:b, None, :] * tau[None]
        R_hat, p_hat = tool_poses(model, q_val, hat[a:b])                # (B, V, 3, 3), (B, V, 3)
        noise = teach_noise(sim.seed, tools, a, b) if taught else None
        for t in tools:
            Tu = T @ t.T_rel @ error_transform(mount_of(mounts[a:b], t))[:, None]
            e = Tu[..., :3, 3] - (p_hat + np.einsum("rvij,j->rvi", R_hat, t.offset))
            if t.tcp_calibration == "position":
                n = None if noise is None or t.tcp_noise <= 0 else \
                    noise[:, t.index] * t.tcp_noise
                e = teach(e, R_hat @ t.T_rel[:3, :3], n)
            out[t.name][a:b] = np.linalg.norm(e, axis=-1)
    return out


@dataclass(frozen=True)
class ToolTransfer:
    """First-order position errors per unit input at each used tool.

    before, after : {tool: (V, 3, n_inputs)} — the inputs of the design's
        tolerances, then the tools' mount inputs (`names`).
    invisible : (n_inputs,) bool — no effect at all at the measured point's
        measurement rows (mount inputs always).
    orientation_visible : (n_inputs,) bool — an effect on the measured frame's
        orientation at the measurement poses (what a 6-DoF instrument, or 2–3
        targets on the flange, would see).
    """
    names: tuple
    before: dict
    after: dict
    invisible: np.ndarray
    orientation_visible: np.ndarray
    second_moments: np.ndarray

    def mean_square(self, tool: str, *, after: bool = True) -> np.ndarray:
        """(n_inputs,) E[x²]·mean_v |T_v c|² at that tool [m²]."""
        T = (self.after if after else self.before)[tool]
        return self.second_moments * np.mean(np.sum(T * T, axis=1), axis=0)


def tool_transfer(design, q_measured, q_validation, measure: str = "position") -> ToolTransfer:
    """`ToolTransfer` of the design's used tools (module docstring). Measured
    at a used tool u, the stack is u's chain's (δ' = M·δ + δ_u), the
    completion Π' is made there; tool v's prediction columns per unit δ' are
    J_v·M⁻¹, and u's own mount is seen: its rows A'·S (S puts δ_u on the
    last six) are estimated as any error is."""
    model, tol, tools = design.model, design.tolerances, design.tools
    mounts = design.tool_mounts
    chain, u = measured_chain(design)
    n = model.n_params
    C = tol.coefficient_matrix                                         # (K, n_params)
    K = tol.n_inputs
    Km = 0 if mounts is None else mounts.n_inputs
    M = measured_map(n, u)
    Mi = np.linalg.inv(M)
    # every input's direction in δ' (K + Km, n_params): the chain's through M,
    # the measured tool's mount straight onto the last six, the others' nowhere
    Cq = C @ M.T
    Cm_u = np.zeros((Km, n))
    if Km and u is not None:
        Cm_u[:, -6:] = mounts.coefficient_matrix[:, 6 * u.index:6 * u.index + 6]
    D = np.concatenate([Cq, Cm_u]) if K + Km else np.zeros((0, n))
    A = measurement_stack(chain, q_measured, measure)
    P = completion(A, measured_prior(design))
    Jm = chain.error_jacobian(np.asarray(q_measured, dtype=float), pose=True)
    eff_meas = np.abs(A @ D.T).max(axis=0) if K + Km else np.zeros(0)
    scale = max(float(eff_meas[:K].max()) if K else 0.0, 1e-300)
    invisible = eff_meas <= INVISIBLE_RTOL * scale
    rot = np.abs(Jm[:, 3:].reshape(-1, n) @ D.T).max(axis=0) if K + Km else np.zeros(0)
    rot_scale = max(float(rot[:K].max()) if K else 0.0, 1e-300)
    orient = rot > INVISIBLE_RTOL * rot_scale
    qv = np.asarray(q_validation, dtype=float)
    J = model.error_jacobian(qv, pose=True)                           # (V, 6, n_params)
    T0 = model.tool_pose(qv)                                          # (V, 4, 4)
    before, after = {}, {}
    for t in tools:
        r = T0[:, :3, :3] @ t.offset                                  # robot.tool frame → tool t
        Ju = J[:, :3] - np.cross(r[:, :, None], J[:, 3:], axisa=1, axisb=1, axisc=1)
        Ru = T0[:, :3, :3] @ t.T_rel[:3, :3]                          # tool t's frame
        Mu = np.zeros((qv.shape[0], 3, Km))
        if Km:
            Cm = mounts.coefficient_matrix[:, 6 * t.index:6 * t.index + 6]   # (Km, 6)
            Mu = np.einsum("vij,kj->vik", Ru, Cm[:, 3:])              # translations in tool t's frame
        b = np.concatenate([np.einsum("vip,kp->vik", Ju, C), Mu], axis=2)
        a = b - np.einsum("vip,kp->vik", Ju @ Mi @ P, D)              # less the prediction
        if t.tcp_calibration == "position":
            c = np.einsum("vji,vjk->ik", Ru, a) / qv.shape[0]          # constant in tool t's frame
            a = a - np.einsum("vij,jk->vik", Ru, c)
        before[t.name], after[t.name] = b, a
    m2 = np.r_[tol.input_mean ** 2 + tol.input_sigma ** 2,
               (mounts.input_mean ** 2 + mounts.input_sigma ** 2) if Km else np.zeros(0)]
    names = tuple(tol.names) + (tuple(mounts.names) if Km else ())
    return ToolTransfer(names, before, after, invisible, orient, m2)
