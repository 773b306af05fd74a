"""The exact chain of a serial arm for many robots at once: tool poses, the
error Jacobian ∂(p, ω)/∂δ and the joint Jacobian ∂(p, ω)/∂q in one pass.

The identification's Gauss–Newton and the measurement simulation evaluate the
chain here; the same formulas as `KinematicModel.tool_pose`, `error_jacobian`
and `joint_jacobian` (the numpy reference, tested against Pinocchio and
finite differences), written for S robots × P configurations. Two backends:
numba kernels (robots spread over threads) and a numpy twin used without
numba. `SharedChain` keeps the joints' factors of configurations that many
calls share (the identification's, and a deflected robot's but at its
compliance joints) and gives the same bits without their sines and cosines. This module belongs to the model layer and imports nothing from
`calibration/`.
"""
from __future__ import annotations

import numpy as np

from .jit import HAVE_NUMBA, njit, over_rows, rows_per_call
from .transforms import rot_x, rot_y, rot_z

__all__ = ["SharedChain", "chain_with_jacobians", "error_jacobians", "joint_jacobian", "joint_jacobians",
           "tool_poses"]


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], -1)


def _joint_shapes(model, q):
    """J_i(q_i)·As_i for all joints at once: rotations (..., n, 3, 3) and
    translations (..., n, 3). Rodrigues' formula, vectorised over the joints
    (the same transform as ``model.joint_transforms``, fewer array calls)."""
    qq = q + model.offsets
    a = model.axes                                                        # (n, 3)
    c, s = np.cos(qq), np.sin(qq)
    c = np.where(model.prismatic, 1.0, c)[..., None, None]
    s = np.where(model.prismatic, 0.0, s)[..., None, None]
    K = np.zeros((a.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
    K -= np.swapaxes(K, -1, -2)
    aaT = a[:, :, None] * a[:, None, :]
    R = c * np.eye(3) + s * K + (1.0 - c) * aaT                           # (..., n, 3, 3)
    tJ = np.where(model.prismatic[:, None], qq[..., None] * a, 0.0)        # (..., n, 3)
    SR, St = model.shapes[1:, :3, :3], model.shapes[1:, :3, 3]
    return R @ SR, np.einsum("...ij,...j->...i", R, St) + tJ


def _chain_numpy(model, q, deltas, *, pose, joint=False):
    """Tool pose and Jacobians of S robots at P configurations.

    q : (P, n) shared or (S, P, n); deltas : (S, n_params).
    Returns R_tool (S, P, 3, 3), p_tool (S, P, 3), J_delta (S, P, rows,
    n_params) and, with joint=True, J_q (S, P, 6, n) (rows [∂p/∂q; axis]).

    Same formulas as ``KinematicModel.error_jacobian`` (checked against it and
    against ``tool_pose`` in tests/property/test_identify.py), written for many
    robots at once: with u the vector from the point where E_k's rotation acts
    to the tool point, ∂p/∂(α, β, γ) = a_(α, β, γ) × u with the base-frame axes
    a_α = R_F e_x, a_β = R_F Rx e_y, a_γ = R_F Rx Ry e_z, and ∂p/∂t = R_F.
    """
    n, K = model.n_joints, model.n_joints + 1
    S = deltas.shape[0]
    P = q.shape[-2]
    d = deltas.reshape(S, K, 6)
    Rx, Ry = rot_x(d[..., 0]), rot_y(d[..., 1])
    Rxy = Rx @ Ry
    ER = Rxy @ rot_z(d[..., 2])                                           # (S, K, 3, 3)
    Et = d[..., 3:]                                                       # (S, K, 3)
    JR, Jt = _joint_shapes(model, q)                                      # (..., P, n, ...)
    RF = np.empty((S, P, K, 3, 3))
    pF = np.empty((S, P, K, 3))
    RF[:, :, 0] = model.shapes[0, :3, :3]
    pF[:, :, 0] = model.shapes[0, :3, 3]
    # T = As_0·E_0, then T ← T·(J_i·As_i) = F_i, T ← F_i·E_i.
    R = (model.shapes[0, :3, :3] @ ER[:, 0])[:, None]                     # (S, 1, 3, 3)
    t = (Et[:, 0] @ model.shapes[0, :3, :3].T + model.shapes[0, :3, 3])[:, None]
    if joint:
        z = np.empty((S, P, n, 3))
        o = np.empty((S, P, n, 3))
    for i in range(n):
        if joint:
            z[:, :, i] = R @ model.axes[i]
            o[:, :, i] = t
        tF = np.einsum("...ij,...j->...i", R, Jt[..., i, :]) + t
        RFi = R @ JR[..., i, :, :]
        RF[:, :, i + 1] = RFi
        pF[:, :, i + 1] = tF
        t = np.einsum("...ij,...j->...i", RFi, Et[:, None, i + 1]) + tF
        R = RFi @ ER[:, None, i + 1]
    p = t
    u = p[:, :, None, :] - pF - np.einsum("spkij,skj->spki", RF, Et)
    axes_local = np.empty((S, K, 3, 3))
    axes_local[..., :, 0] = (1.0, 0.0, 0.0)
    axes_local[..., :, 1] = Rx[..., :, 1]
    axes_local[..., :, 2] = Rxy[..., :, 2]
    a = RF @ axes_local[:, None]                                          # (S, P, K, 3, 3)
    rows = 6 if pose else 3
    Jd = np.zeros((S, P, rows, K, 6))
    Jd[:, :, :3, :, 0:3] = np.moveaxis(_cross(np.swapaxes(a, -1, -2), u[..., None, :]),
                                        (2, 3, 4), (3, 4, 2))
    Jd[:, :, :3, :, 3:6] = np.moveaxis(RF, 2, 3)
    if pose:
        Jd[:, :, 3:, :, 0:3] = np.moveaxis(a, 2, 3)
    Jd = Jd.reshape(S, P, rows, 6 * K)
    if not joint:
        return R, p, Jd, None
    lin = np.where(model.prismatic[:, None], z, _cross(z, p[:, :, None, :] - o))
    ang = np.where(model.prismatic[:, None], 0.0, z)
    Jq_out = np.concatenate([np.swapaxes(lin, -1, -2), np.swapaxes(ang, -1, -2)], -2)
    return R, p, Jd, Jq_out


# -- numba backend of _chain (same formulas, one pose at a time) -------------

if HAVE_NUMBA:
    @njit(cache=True)
    def _chain_pose_nb(s, p, q, shapes, axes, prismatic, offsets, ER, Et, AL,
                       rows, joint, Rout, pout, Jd, Jq, RF, pF, z, o):
        n = axes.shape[0]
        K = n + 1
        qi = np.int64(0)
        if q.shape[0] > 1:
            qi = np.int64(s)
        qs = q[qi, p]
        R = np.empty((3, 3))
        t = np.empty(3)
        JR = np.empty((3, 3))
        JSR = np.empty((3, 3))
        JSt = np.empty(3)
        for r in range(3):
            for c in range(3):
                RF[0, r, c] = shapes[0, r, c]
            pF[0, r] = shapes[0, r, 3]
        for r in range(3):
            for c in range(3):
                R[r, c] = (shapes[0, r, 0] * ER[s, 0, 0, c] + shapes[0, r, 1] * ER[s, 0, 1, c]
                           + shapes[0, r, 2] * ER[s, 0, 2, c])
            t[r] = (shapes[0, r, 0] * Et[s, 0, 0] + shapes[0, r, 1] * Et[s, 0, 1]
                    + shapes[0, r, 2] * Et[s, 0, 2] + shapes[0, r, 3])
        for i in range(n):
            ax, ay, az = axes[i, 0], axes[i, 1], axes[i, 2]
            if joint:
                for r in range(3):
                    z[i, r] = R[r, 0] * ax + R[r, 1] * ay + R[r, 2] * az
                    o[i, r] = t[r]
            th = qs[i] + offsets[i]
            tjx, tjy, tjz = 0.0, 0.0, 0.0
            if prismatic[i]:
                for r in range(3):
                    for c in range(3):
                        JR[r, c] = 1.0 if r == c else 0.0
                tjx, tjy, tjz = th * ax, th * ay, th * az
            else:
                cq, sq = np.cos(th), np.sin(th)
                v = 1.0 - cq
                JR[0, 0] = cq + ax * ax * v
                JR[0, 1] = ax * ay * v - az * sq
                JR[0, 2] = ax * az * v + ay * sq
                JR[1, 0] = ay * ax * v + az * sq
                JR[1, 1] = cq + ay * ay * v
                JR[1, 2] = ay * az * v - ax * sq
                JR[2, 0] = az * ax * v - ay * sq
                JR[2, 1] = az * ay * v + ax * sq
                JR[2, 2] = cq + az * az * v
            for r in range(3):
                for c in range(3):
                    JSR[r, c] = (JR[r, 0] * shapes[i + 1, 0, c] + JR[r, 1] * shapes[i + 1, 1, c]
                                 + JR[r, 2] * shapes[i + 1, 2, c])
            JSt[0] = (JR[0, 0] * shapes[i + 1, 0, 3] + JR[0, 1] * shapes[i + 1, 1, 3]
                      + JR[0, 2] * shapes[i + 1, 2, 3]) + tjx
            JSt[1] = (JR[1, 0] * shapes[i + 1, 0, 3] + JR[1, 1] * shapes[i + 1, 1, 3]
                      + JR[1, 2] * shapes[i + 1, 2, 3]) + tjy
            JSt[2] = (JR[2, 0] * shapes[i + 1, 0, 3] + JR[2, 1] * shapes[i + 1, 1, 3]
                      + JR[2, 2] * shapes[i + 1, 2, 3]) + tjz
            for r in range(3):
                for c in range(3):
                    RF[i + 1, r, c] = (R[r, 0] * JSR[0, c] + R[r, 1] * JSR[1, c]
                                       + R[r, 2] * JSR[2, c])
                pF[i + 1, r] = R[r, 0] * JSt[0] + R[r, 1] * JSt[1] + R[r, 2] * JSt[2] + t[r]
            for r in range(3):
                for c in range(3):
                    R[r, c] = (RF[i + 1, r, 0] * ER[s, i + 1, 0, c]
                               + RF[i + 1, r, 1] * ER[s, i + 1, 1, c]
                               + RF[i + 1, r, 2] * ER[s, i + 1, 2, c])
                t[r] = (RF[i + 1, r, 0] * Et[s, i + 1, 0] + RF[i + 1, r, 1] * Et[s, i + 1, 1]
                        + RF[i + 1, r, 2] * Et[s, i + 1, 2] + pF[i + 1, r])
        for r in range(3):
            for c in range(3):
                Rout[s, p, r, c] = R[r, c]
            pout[s, p, r] = t[r]
        for k in range(K if rows > 0 else 0):        # rows = 0: the pose only
            e0, e1, e2 = Et[s, k, 0], Et[s, k, 1], Et[s, k, 2]
            # u: from the point where E_k's rotation acts to the tool point
            ux = t[0] - pF[k, 0] - (RF[k, 0, 0] * e0 + RF[k, 0, 1] * e1 + RF[k, 0, 2] * e2)
            uy = t[1] - pF[k, 1] - (RF[k, 1, 0] * e0 + RF[k, 1, 1] * e1 + RF[k, 1, 2] * e2)
            uz = t[2] - pF[k, 2] - (RF[k, 2, 0] * e0 + RF[k, 2, 1] * e1 + RF[k, 2, 2] * e2)
            for j in range(3):
                # b: base-frame axis of the j-th elementary rotation of E_k
                a0, a1, a2 = AL[s, k, 0, j], AL[s, k, 1, j], AL[s, k, 2, j]
                bx = RF[k, 0, 0] * a0 + RF[k, 0, 1] * a1 + RF[k, 0, 2] * a2
                by = RF[k, 1, 0] * a0 + RF[k, 1, 1] * a1 + RF[k, 1, 2] * a2
                bz = RF[k, 2, 0] * a0 + RF[k, 2, 1] * a1 + RF[k, 2, 2] * a2
                Jd[s, p, 0, 6 * k + j] = by * uz - bz * uy
                Jd[s, p, 1, 6 * k + j] = bz * ux - bx * uz
                Jd[s, p, 2, 6 * k + j] = bx * uy - by * ux
                if rows == 6:
                    Jd[s, p, 3, 6 * k + j] = bx
                    Jd[s, p, 4, 6 * k + j] = by
                    Jd[s, p, 5, 6 * k + j] = bz
                for r in range(3):
                    Jd[s, p, r, 6 * k + 3 + j] = RF[k, r, j]
                    if rows == 6:
                        Jd[s, p, 3 + r, 6 * k + 3 + j] = 0.0
        if joint:
            for i in range(n):
                if prismatic[i]:
                    for r in range(3):
                        Jq[s, p, r, i] = z[i, r]
                        Jq[s, p, 3 + r, i] = 0.0
                else:
                    dx, dy, dz = t[0] - o[i, 0], t[1] - o[i, 1], t[2] - o[i, 2]
                    Jq[s, p, 0, i] = z[i, 1] * dz - z[i, 2] * dy
                    Jq[s, p, 1, i] = z[i, 2] * dx - z[i, 0] * dz
                    Jq[s, p, 2, i] = z[i, 0] * dy - z[i, 1] * dx
                    for r in range(3):
                        Jq[s, p, 3 + r, i] = z[i, r]

    @njit(cache=True)
    def _error_rotations_nb(deltas, ER, AL):
        """ER = Rx(α)·Ry(β)·Rz(γ) and AL = [e_x, Rx e_y, Rx Ry e_z] per transform."""
        for s in range(deltas.shape[0]):
            for k in range(ER.shape[1]):
                al, be, ga = deltas[s, 6 * k], deltas[s, 6 * k + 1], deltas[s, 6 * k + 2]
                ca, sa, cb, sb = np.cos(al), np.sin(al), np.cos(be), np.sin(be)
                cg, sg = np.cos(ga), np.sin(ga)
                ER[s, k, 0, 0] = cb * cg
                ER[s, k, 0, 1] = -cb * sg
                ER[s, k, 0, 2] = sb
                ER[s, k, 1, 0] = sa * sb * cg + ca * sg
                ER[s, k, 1, 1] = ca * cg - sa * sb * sg
                ER[s, k, 1, 2] = -sa * cb
                ER[s, k, 2, 0] = -ca * sb * cg + sa * sg
                ER[s, k, 2, 1] = sa * cg + ca * sb * sg
                ER[s, k, 2, 2] = ca * cb
                AL[s, k, 0, 0], AL[s, k, 1, 0], AL[s, k, 2, 0] = 1.0, 0.0, 0.0
                AL[s, k, 0, 1], AL[s, k, 1, 1], AL[s, k, 2, 1] = 0.0, ca, sa
                AL[s, k, 0, 2], AL[s, k, 1, 2], AL[s, k, 2, 2] = sb, -sa * cb, ca * cb

    @njit(cache=True, nogil=True)
    def _chain_nb_rows(a, b, q, shapes, axes, prismatic, offsets, ER, Et, AL, rows, joint,
                       Rout, pout, Jd, Jq):
        """The chain with its Jacobians (`_chain_pose_nb`) for robots a … b−1,
        every pose of each (a thread pool spreads the robots)."""
        n = axes.shape[0]
        RF = np.empty((n + 1, 3, 3))
        pF = np.empty((n + 1, 3))
        z = np.empty((n, 3))
        o = np.empty((n, 3))
        for s in range(a, b):
            for p in range(pout.shape[1]):
                _chain_pose_nb(s, p, q, shapes, axes, prismatic, offsets, ER, Et, AL, rows,
                               joint, Rout, pout, Jd, Jq, RF, pF, z, o)

    LANES = 8     # poses of one robot carried side by side (one AVX-512 register)
    POSE_BLOCK = 256   # poses at most in one row of the error Jacobian's pose-lane pass

    @njit(cache=True, nogil=True)
    def _poses_rows_nb(a, b, q, shapes, axes, prismatic, offsets, ER, Et, Rout, pout):
        """Tool poses of robots a … b−1 (`_chain_pose_nb` without Jacobians:
        the same products in the same order, so the same bits), LANES poses
        of a robot at a time so that the chain's products vectorise."""
        n = axes.shape[0]
        P = pout.shape[1]
        L = LANES
        R = np.empty((9, L))
        t = np.empty((3, L))
        cq = np.empty(L)
        sq = np.empty(L)
        th = np.empty(L)
        for s in range(a, b):
            qi = s if q.shape[0] > 1 else 0
            R0 = np.empty(9)
            t0 = np.empty(3)
            for r in range(3):
                for c in range(3):
                    R0[3 * r + c] = (shapes[0, r, 0] * ER[s, 0, 0, c] + shapes[0, r, 1] * ER[s, 0, 1, c]
                                     + shapes[0, r, 2] * ER[s, 0, 2, c])
                t0[r] = (shapes[0, r, 0] * Et[s, 0, 0] + shapes[0, r, 1] * Et[s, 0, 1]
                         + shapes[0, r, 2] * Et[s, 0, 2] + shapes[0, r, 3])
            for p0 in range(0, P, L):
                w = min(L, P - p0)
                for l in range(L):
                    for k in range(9):
                        R[k, l] = R0[k]
                    for k in range(3):
                        t[k, l] = t0[k]
                for i in range(n):
                    ax, ay, az = axes[i, 0], axes[i, 1], axes[i, 2]
                    for l in range(L):
                        th[l] = q[qi, p0 + min(l, w - 1), i] + offsets[i]
                    S00, S01, S02, S03 = shapes[i + 1, 0, 0], shapes[i + 1, 0, 1], shapes[i + 1, 0, 2], shapes[i + 1, 0, 3]
                    S10, S11, S12, S13 = shapes[i + 1, 1, 0], shapes[i + 1, 1, 1], shapes[i + 1, 1, 2], shapes[i + 1, 1, 3]
                    S20, S21, S22, S23 = shapes[i + 1, 2, 0], shapes[i + 1, 2, 1], shapes[i + 1, 2, 2], shapes[i + 1, 2, 3]
                    E00, E01, E02 = ER[s, i + 1, 0, 0], ER[s, i + 1, 0, 1], ER[s, i + 1, 0, 2]
                    E10, E11, E12 = ER[s, i + 1, 1, 0], ER[s, i + 1, 1, 1], ER[s, i + 1, 1, 2]
                    E20, E21, E22 = ER[s, i + 1, 2, 0], ER[s, i + 1, 2, 1], ER[s, i + 1, 2, 2]
                    e0, e1, e2 = Et[s, i + 1, 0], Et[s, i + 1, 1], Et[s, i + 1, 2]
                    pr = prismatic[i]
                    if not pr:
                        for l in range(L):
                            cq[l] = np.cos(th[l])
                            sq[l] = np.sin(th[l])
                    for l in range(L):
                        if pr:
                            J00, J01, J02 = 1.0, 0.0, 0.0
                            J10, J11, J12 = 0.0, 1.0, 0.0
                            J20, J21, J22 = 0.0, 0.0, 1.0
                            tjx, tjy, tjz = th[l] * ax, th[l] * ay, th[l] * az
                        else:
                            c_, s_ = cq[l], sq[l]
                            v = 1.0 - c_
                            J00 = c_ + ax * ax * v
                            J01 = ax * ay * v - az * s_
                            J02 = ax * az * v + ay * s_
                            J10 = ay * ax * v + az * s_
                            J11 = c_ + ay * ay * v
                            J12 = ay * az * v - ax * s_
                            J20 = az * ax * v - ay * s_
                            J21 = az * ay * v + ax * s_
                            J22 = c_ + az * az * v
                            tjx, tjy, tjz = 0.0, 0.0, 0.0
                        # JS = J·shape_{i+1}
                        A00 = J00 * S00 + J01 * S10 + J02 * S20
                        A01 = J00 * S01 + J01 * S11 + J02 * S21
                        A02 = J00 * S02 + J01 * S12 + J02 * S22
                        A10 = J10 * S00 + J11 * S10 + J12 * S20
                        A11 = J10 * S01 + J11 * S11 + J12 * S21
                        A12 = J10 * S02 + J11 * S12 + J12 * S22
                        A20 = J20 * S00 + J21 * S10 + J22 * S20
                        A21 = J20 * S01 + J21 * S11 + J22 * S21
                        A22 = J20 * S02 + J21 * S12 + J22 * S22
                        a0 = (J00 * S03 + J01 * S13 + J02 * S23) + tjx
                        a1 = (J10 * S03 + J11 * S13 + J12 * S23) + tjy
                        a2 = (J20 * S03 + J21 * S13 + J22 * S23) + tjz
                        for r in range(3):
                            x0, x1, x2 = R[3 * r, l], R[3 * r + 1, l], R[3 * r + 2, l]
                            # F = R·JS (RF), then R = F·E, t = F·e + pF
                            F0 = x0 * A00 + x1 * A10 + x2 * A20
                            F1 = x0 * A01 + x1 * A11 + x2 * A21
                            F2 = x0 * A02 + x1 * A12 + x2 * A22
                            pF = x0 * a0 + x1 * a1 + x2 * a2 + t[r, l]
                            R[3 * r, l] = F0 * E00 + F1 * E10 + F2 * E20
                            R[3 * r + 1, l] = F0 * E01 + F1 * E11 + F2 * E21
                            R[3 * r + 2, l] = F0 * E02 + F1 * E12 + F2 * E22
                            t[r, l] = F0 * e0 + F1 * e1 + F2 * e2 + pF
                for l in range(w):
                    for r in range(3):
                        for c in range(3):
                            Rout[s, p0 + l, r, c] = R[3 * r + c, l]
                        pout[s, p0 + l, r] = t[r, l]


    @njit(cache=True, nogil=True)
    def _joint_factor_nb(q, i, shapes, axes, prismatic, offsets, JS, row):
        """J_i(q)·As_i+1 of joint i at its value q into JS[row] (12,):
        rotation row-major, then translation; `_chain_pose_nb`'s products."""
        ax, ay, az = axes[i, 0], axes[i, 1], axes[i, 2]
        th = q + offsets[i]
        tjx, tjy, tjz = 0.0, 0.0, 0.0
        if prismatic[i]:
            J00, J01, J02, J10, J11, J12, J20, J21, J22 = \
                1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
            tjx, tjy, tjz = th * ax, th * ay, th * az
        else:
            cq, sq = np.cos(th), np.sin(th)
            v = 1.0 - cq
            J00 = cq + ax * ax * v
            J01 = ax * ay * v - az * sq
            J02 = ax * az * v + ay * sq
            J10 = ay * ax * v + az * sq
            J11 = cq + ay * ay * v
            J12 = ay * az * v - ax * sq
            J20 = az * ax * v - ay * sq
            J21 = az * ay * v + ax * sq
            J22 = cq + az * az * v
        for c in range(3):
            JS[row, c] = J00 * shapes[i + 1, 0, c] + J01 * shapes[i + 1, 1, c] \
                + J02 * shapes[i + 1, 2, c]
            JS[row, 3 + c] = J10 * shapes[i + 1, 0, c] + J11 * shapes[i + 1, 1, c] \
                + J12 * shapes[i + 1, 2, c]
            JS[row, 6 + c] = J20 * shapes[i + 1, 0, c] + J21 * shapes[i + 1, 1, c] \
                + J22 * shapes[i + 1, 2, c]
        JS[row, 9] = (J00 * shapes[i + 1, 0, 3] + J01 * shapes[i + 1, 1, 3]
                      + J02 * shapes[i + 1, 2, 3]) + tjx
        JS[row, 10] = (J10 * shapes[i + 1, 0, 3] + J11 * shapes[i + 1, 1, 3]
                       + J12 * shapes[i + 1, 2, 3]) + tjy
        JS[row, 11] = (J20 * shapes[i + 1, 0, 3] + J21 * shapes[i + 1, 1, 3]
                       + J22 * shapes[i + 1, 2, 3]) + tjz

    @njit(cache=True, nogil=True)
    def _joint_shapes_pose_nb(qs, shapes, axes, prismatic, offsets, JS):
        """J_i(q_i)·As_i+1 of one configuration qs (n,) into JS (n, 12)
        (`_joint_factor_nb` joint by joint)."""
        for i in range(axes.shape[0]):
            _joint_factor_nb(qs[i], i, shapes, axes, prismatic, offsets, JS, i)

    @njit(cache=True, nogil=True)
    def _joint_shapes_nb(q, shapes, axes, prismatic, offsets, JS):
        """`_joint_shapes_pose_nb` of every configuration q (P, n) into JS (P, n, 12)."""
        for p in range(q.shape[0]):
            _joint_shapes_pose_nb(q[p], shapes, axes, prismatic, offsets, JS[p])

    @njit(cache=True, nogil=True)
    def _joint_shapes_blocks_nb(a, b, q, shapes, axes, prismatic, offsets, JT):
        """`_joint_shapes_pose_nb` of the poses of blocks a … b−1 into JT
        (nb, n, 12, B), pose blk·B + l at [blk, :, :, l]; zeros past the last."""
        n, B = JT.shape[1], JT.shape[3]
        JS = np.empty((n, 12))
        for blk in range(a, b):
            for l in range(B):
                p = blk * B + l
                if p < q.shape[0]:
                    _joint_shapes_pose_nb(q[p], shapes, axes, prismatic, offsets, JS)
                else:
                    JS[:, :] = 0.0
                for i in range(n):
                    for m in range(12):
                        JT[blk, i, m, l] = JS[i, m]

    @njit(cache=True, nogil=True)
    def _error_jacobian_rows_nb(a, b, q, JS_shared, shapes, axes, prismatic, offsets,
                                ER, Et, AL, Jd, Jq, joint):
        """∂p/∂δ (rows 3 of Jd) or ∂(p, ω)/∂δ (6) of robots a … b−1 at every
        pose, written in place in Jd (S, P, rows, n_params), or with joint
        ∂p/∂q in Jq (S, P, 3, n) instead: `_chain_pose_nb`'s products in its
        order (so its bits) without the tool pose. The joints' J_i·As_i+1 come from
        JS_shared (P, n, 12) when the robots share their poses (q (1, P, n)),
        else are formed per robot and pose. The running product stays in
        registers; the frames F_k wait in a (K, 12) scratch for the columns."""
        n = axes.shape[0]
        K = n + 1
        P = Jq.shape[1] if joint else Jd.shape[1]
        rows = Jd.shape[2]
        shared = q.shape[0] == 1
        ZO = np.empty((n, 6))           # joint axes and origins in the base frame
        # arrays indexed in full, never sliced in the loops: a view there
        # costs a reference count (atomic) per use
        G = JS_shared if shared else np.empty((1, n, 12))
        F = np.empty((K, 12))           # R_F row-major, then p_F
        for r in range(3):
            for c in range(3):
                F[0, 3 * r + c] = shapes[0, r, c]
            F[0, 9 + r] = shapes[0, r, 3]
        for s in range(a, b):
            # R, t = As_0·E_0 (per robot)
            R00, R01, R02, R10, R11, R12, R20, R21, R22, t0, t1, t2 = \
                _first_factor(shapes, ER, Et, s)
            for p in range(P):
                g = p
                if not shared:
                    _joint_shapes_pose_nb(q[s, p], shapes, axes, prismatic, offsets, G[0])
                    g = 0
                r00, r01, r02, r10, r11, r12 = R00, R01, R02, R10, R11, R12
                r20, r21, r22, x0, x1, x2 = R20, R21, R22, t0, t1, t2
                for i in range(n):
                    if joint:
                        ax, ay, az = axes[i, 0], axes[i, 1], axes[i, 2]
                        ZO[i, 0] = r00 * ax + r01 * ay + r02 * az
                        ZO[i, 1] = r10 * ax + r11 * ay + r12 * az
                        ZO[i, 2] = r20 * ax + r21 * ay + r22 * az
                        ZO[i, 3], ZO[i, 4], ZO[i, 5] = x0, x1, x2
                    g0, g1, g2, g3 = G[g, i, 0], G[g, i, 1], G[g, i, 2], G[g, i, 3]
                    g4, g5, g6, g7 = G[g, i, 4], G[g, i, 5], G[g, i, 6], G[g, i, 7]
                    g8, g9, g10, g11 = G[g, i, 8], G[g, i, 9], G[g, i, 10], G[g, i, 11]
                    f0 = r00 * g0 + r01 * g3 + r02 * g6
                    f1 = r00 * g1 + r01 * g4 + r02 * g7
                    f2 = r00 * g2 + r01 * g5 + r02 * g8
                    f3 = r10 * g0 + r11 * g3 + r12 * g6
                    f4 = r10 * g1 + r11 * g4 + r12 * g7
                    f5 = r10 * g2 + r11 * g5 + r12 * g8
                    f6 = r20 * g0 + r21 * g3 + r22 * g6
                    f7 = r20 * g1 + r21 * g4 + r22 * g7
                    f8 = r20 * g2 + r21 * g5 + r22 * g8
                    f9 = r00 * g9 + r01 * g10 + r02 * g11 + x0
                    f10 = r10 * g9 + r11 * g10 + r12 * g11 + x1
                    f11 = r20 * g9 + r21 * g10 + r22 * g11 + x2
                    F[i + 1, 0], F[i + 1, 1], F[i + 1, 2], F[i + 1, 3] = f0, f1, f2, f3
                    F[i + 1, 4], F[i + 1, 5], F[i + 1, 6], F[i + 1, 7] = f4, f5, f6, f7
                    F[i + 1, 8], F[i + 1, 9], F[i + 1, 10], F[i + 1, 11] = f8, f9, f10, f11
                    e00, e01, e02 = ER[s, i + 1, 0, 0], ER[s, i + 1, 0, 1], ER[s, i + 1, 0, 2]
                    e10, e11, e12 = ER[s, i + 1, 1, 0], ER[s, i + 1, 1, 1], ER[s, i + 1, 1, 2]
                    e20, e21, e22 = ER[s, i + 1, 2, 0], ER[s, i + 1, 2, 1], ER[s, i + 1, 2, 2]
                    u0, u1, u2 = Et[s, i + 1, 0], Et[s, i + 1, 1], Et[s, i + 1, 2]
                    r00 = f0 * e00 + f1 * e10 + f2 * e20
                    r01 = f0 * e01 + f1 * e11 + f2 * e21
                    r02 = f0 * e02 + f1 * e12 + f2 * e22
                    r10 = f3 * e00 + f4 * e10 + f5 * e20
                    r11 = f3 * e01 + f4 * e11 + f5 * e21
                    r12 = f3 * e02 + f4 * e12 + f5 * e22
                    r20 = f6 * e00 + f7 * e10 + f8 * e20
                    r21 = f6 * e01 + f7 * e11 + f8 * e21
                    r22 = f6 * e02 + f7 * e12 + f8 * e22
                    x0 = f0 * u0 + f1 * u1 + f2 * u2 + f9
                    x1 = f3 * u0 + f4 * u1 + f5 * u2 + f10
                    x2 = f6 * u0 + f7 * u1 + f8 * u2 + f11
                if joint:
                    for i in range(n):
                        z0, z1, z2 = ZO[i, 0], ZO[i, 1], ZO[i, 2]
                        if prismatic[i]:
                            Jq[s, p, 0, i], Jq[s, p, 1, i], Jq[s, p, 2, i] = z0, z1, z2
                        else:
                            dx, dy, dz = x0 - ZO[i, 3], x1 - ZO[i, 4], x2 - ZO[i, 5]
                            Jq[s, p, 0, i] = z1 * dz - z2 * dy
                            Jq[s, p, 1, i] = z2 * dx - z0 * dz
                            Jq[s, p, 2, i] = z0 * dy - z1 * dx
                    continue
                for k in range(K):
                    e0, e1, e2 = Et[s, k, 0], Et[s, k, 1], Et[s, k, 2]
                    ux = x0 - F[k, 9] - (F[k, 0] * e0 + F[k, 1] * e1 + F[k, 2] * e2)
                    uy = x1 - F[k, 10] - (F[k, 3] * e0 + F[k, 4] * e1 + F[k, 5] * e2)
                    uz = x2 - F[k, 11] - (F[k, 6] * e0 + F[k, 7] * e1 + F[k, 8] * e2)
                    for j in range(3):
                        a0, a1, a2 = AL[s, k, 0, j], AL[s, k, 1, j], AL[s, k, 2, j]
                        bx = F[k, 0] * a0 + F[k, 1] * a1 + F[k, 2] * a2
                        by = F[k, 3] * a0 + F[k, 4] * a1 + F[k, 5] * a2
                        bz = F[k, 6] * a0 + F[k, 7] * a1 + F[k, 8] * a2
                        Jd[s, p, 0, 6 * k + j] = by * uz - bz * uy
                        Jd[s, p, 1, 6 * k + j] = bz * ux - bx * uz
                        Jd[s, p, 2, 6 * k + j] = bx * uy - by * ux
                        Jd[s, p, 0, 6 * k + 3 + j] = F[k, j]
                        Jd[s, p, 1, 6 * k + 3 + j] = F[k, 3 + j]
                        Jd[s, p, 2, 6 * k + 3 + j] = F[k, 6 + j]
                        if rows == 6:
                            Jd[s, p, 3, 6 * k + j] = bx
                            Jd[s, p, 4, 6 * k + j] = by
                            Jd[s, p, 5, 6 * k + j] = bz
                            Jd[s, p, 3, 6 * k + 3 + j] = 0.0
                            Jd[s, p, 4, 6 * k + 3 + j] = 0.0
                            Jd[s, p, 5, 6 * k + 3 + j] = 0.0

    @njit(cache=True, nogil=True)
    def _dot3_lanes(o, a0, a1, a2, b0, b1, b2):
        for p in range(o.size):
            o[p] = a0[p] * b0[p] + a1[p] * b1[p] + a2[p] * b2[p]

    @njit(cache=True, nogil=True)
    def _dot3_lanes_add(o, a0, a1, a2, b0, b1, b2, c):
        for p in range(o.size):
            o[p] = a0[p] * b0[p] + a1[p] * b1[p] + a2[p] * b2[p] + c[p]

    @njit(cache=True, nogil=True)
    def _dot3s_lanes(o, a0, a1, a2, s0, s1, s2):
        for p in range(o.size):
            o[p] = a0[p] * s0 + a1[p] * s1 + a2[p] * s2

    @njit(cache=True, nogil=True)
    def _dot3s_lanes_add(o, a0, a1, a2, s0, s1, s2, c):
        for p in range(o.size):
            o[p] = a0[p] * s0 + a1[p] * s1 + a2[p] * s2 + c[p]

    @njit(cache=True, nogil=True)
    def _frames_lanes_nb(s, JT, shapes, ER, Et, F, RX):
        """The frames F_k (K, 12, P) of robot s at the P shared poses, the
        poses side by side (JT (n, 12, P): the joints' J_i·As_i+1), and the
        final R, t in RX (12, P): `_error_jacobian_rows_nb`'s products in its
        order. Each loop writes one row and reads a few others (so LLVM's
        run-time alias checks suffice to vectorise it)."""
        n = JT.shape[0]
        f0 = _first_factor(shapes, ER, Et, s)
        for m in range(12):
            RX[m, :] = f0[m]
        for i in range(n):
            G, Fi = JT[i], F[i + 1]
            for r in range(3):
                for c in range(3):
                    _dot3_lanes(Fi[3 * r + c], RX[3 * r], RX[3 * r + 1], RX[3 * r + 2],
                                G[c], G[3 + c], G[6 + c])
                _dot3_lanes_add(Fi[9 + r], RX[3 * r], RX[3 * r + 1], RX[3 * r + 2],
                                G[9], G[10], G[11], RX[9 + r])
            for r in range(3):
                for c in range(3):
                    _dot3s_lanes(RX[3 * r + c], Fi[3 * r], Fi[3 * r + 1], Fi[3 * r + 2],
                                 ER[s, i + 1, 0, c], ER[s, i + 1, 1, c], ER[s, i + 1, 2, c])
                _dot3s_lanes_add(RX[9 + r], Fi[3 * r], Fi[3 * r + 1], Fi[3 * r + 2],
                                 Et[s, i + 1, 0], Et[s, i + 1, 1], Et[s, i + 1, 2], Fi[9 + r])

    @njit(cache=True, nogil=True)
    def _columns_lanes_nb(s, blk, F, RX, Et, AL, Jd):
        """The error Jacobian's columns of robot s at the poses of block blk
        from its frames F (K, 12, B) and tool pose RX (12, B)
        (`_frames_lanes_nb`), pose by pose."""
        K, B = F.shape[0], F.shape[2]
        P = Jd.shape[1]
        rows = Jd.shape[2]
        for pl in range(min(B, P - blk * B)):
            p = blk * B + pl
            x0, x1, x2 = RX[9, pl], RX[10, pl], RX[11, pl]
            for k in range(K):
                F0, F1, F2, F3 = F[k, 0, pl], F[k, 1, pl], F[k, 2, pl], F[k, 3, pl]
                F4, F5, F6, F7 = F[k, 4, pl], F[k, 5, pl], F[k, 6, pl], F[k, 7, pl]
                F8, F9, F10, F11 = F[k, 8, pl], F[k, 9, pl], F[k, 10, pl], F[k, 11, pl]
                e0, e1, e2 = Et[s, k, 0], Et[s, k, 1], Et[s, k, 2]
                ux = x0 - F9 - (F0 * e0 + F1 * e1 + F2 * e2)
                uy = x1 - F10 - (F3 * e0 + F4 * e1 + F5 * e2)
                uz = x2 - F11 - (F6 * e0 + F7 * e1 + F8 * e2)
                for j in range(3):
                    a0, a1, a2 = AL[s, k, 0, j], AL[s, k, 1, j], AL[s, k, 2, j]
                    bx = F0 * a0 + F1 * a1 + F2 * a2
                    by = F3 * a0 + F4 * a1 + F5 * a2
                    bz = F6 * a0 + F7 * a1 + F8 * a2
                    Jd[s, p, 0, 6 * k + j] = by * uz - bz * uy
                    Jd[s, p, 1, 6 * k + j] = bz * ux - bx * uz
                    Jd[s, p, 2, 6 * k + j] = bx * uy - by * ux
                    if rows == 6:
                        Jd[s, p, 3, 6 * k + j] = bx
                        Jd[s, p, 4, 6 * k + j] = by
                        Jd[s, p, 5, 6 * k + j] = bz
                Jd[s, p, 0, 6 * k + 3], Jd[s, p, 0, 6 * k + 4] = F0, F1
                Jd[s, p, 0, 6 * k + 5], Jd[s, p, 1, 6 * k + 3] = F2, F3
                Jd[s, p, 1, 6 * k + 4], Jd[s, p, 1, 6 * k + 5] = F4, F5
                Jd[s, p, 2, 6 * k + 3], Jd[s, p, 2, 6 * k + 4] = F6, F7
                Jd[s, p, 2, 6 * k + 5] = F8
                if rows == 6:
                    for r in range(3, 6):
                        for j in range(3, 6):
                            Jd[s, p, r, 6 * k + j] = 0.0

    @njit(cache=True, nogil=True)
    def _first_frame_lanes(shapes, F):
        for r in range(3):
            for c in range(3):
                F[0, 3 * r + c, :] = shapes[0, r, c]
            F[0, 9 + r, :] = shapes[0, r, 3]

    @njit(cache=True, nogil=True)
    def _error_jacobian_lanes_nb(a, b, JT, shapes, ER, Et, AL, Jd):
        """`_error_jacobian_rows_nb` (error Jacobian) at shared poses for rows
        a … b−1, row r robot r // nb at its block r % nb of B poses (JT (nb,
        n, 12, B), padded past the last pose): the frames formed with a
        block's poses side by side (`_frames_lanes_nb`), the columns pose by
        pose: the same bits."""
        nb, n, B = JT.shape[0], JT.shape[1], JT.shape[3]
        F = np.empty((n + 1, 12, B))
        RX = np.empty((12, B))
        _first_frame_lanes(shapes, F)
        for row in range(a, b):
            s, blk = row // nb, row % nb
            _frames_lanes_nb(s, JT[blk], shapes, ER, Et, F, RX)
            _columns_lanes_nb(s, blk, F, RX, Et, AL, Jd)

    @njit(cache=True, nogil=True)
    def _chain_lanes_nb(a, b, JT, shapes, ER, Et, AL, Rout, pout, Jd, columns):
        """`_chain_nb_rows` at shared poses (JT as in `_error_jacobian_lanes_nb`):
        the tool poses into Rout, pout and, with columns, the error Jacobian
        into Jd; the same products in the same order, so the same bits."""
        nb, n, B = JT.shape[0], JT.shape[1], JT.shape[3]
        P = pout.shape[1]
        F = np.empty((n + 1, 12, B))
        RX = np.empty((12, B))
        _first_frame_lanes(shapes, F)
        for row in range(a, b):
            s, blk = row // nb, row % nb
            _frames_lanes_nb(s, JT[blk], shapes, ER, Et, F, RX)
            for pl in range(min(B, P - blk * B)):
                p = blk * B + pl
                for r in range(3):
                    for c in range(3):
                        Rout[s, p, r, c] = RX[3 * r + c, pl]
                    pout[s, p, r] = RX[9 + r, pl]
            if columns:
                _columns_lanes_nb(s, blk, F, RX, Et, AL, Jd)

    @njit(cache=True, nogil=True, inline="always")
    def _first_factor(shapes, ER, Et, s):
        """As_0·E_0 of robot s as 12 numbers (R row-major, t): `_chain_pose_nb`'s products."""
        e = ER[s, 0]
        R00 = shapes[0, 0, 0] * e[0, 0] + shapes[0, 0, 1] * e[1, 0] + shapes[0, 0, 2] * e[2, 0]
        R01 = shapes[0, 0, 0] * e[0, 1] + shapes[0, 0, 1] * e[1, 1] + shapes[0, 0, 2] * e[2, 1]
        R02 = shapes[0, 0, 0] * e[0, 2] + shapes[0, 0, 1] * e[1, 2] + shapes[0, 0, 2] * e[2, 2]
        R10 = shapes[0, 1, 0] * e[0, 0] + shapes[0, 1, 1] * e[1, 0] + shapes[0, 1, 2] * e[2, 0]
        R11 = shapes[0, 1, 0] * e[0, 1] + shapes[0, 1, 1] * e[1, 1] + shapes[0, 1, 2] * e[2, 1]
        R12 = shapes[0, 1, 0] * e[0, 2] + shapes[0, 1, 1] * e[1, 2] + shapes[0, 1, 2] * e[2, 2]
        R20 = shapes[0, 2, 0] * e[0, 0] + shapes[0, 2, 1] * e[1, 0] + shapes[0, 2, 2] * e[2, 0]
        R21 = shapes[0, 2, 0] * e[0, 1] + shapes[0, 2, 1] * e[1, 1] + shapes[0, 2, 2] * e[2, 1]
        R22 = shapes[0, 2, 0] * e[0, 2] + shapes[0, 2, 1] * e[1, 2] + shapes[0, 2, 2] * e[2, 2]
        t0 = (shapes[0, 0, 0] * Et[s, 0, 0] + shapes[0, 0, 1] * Et[s, 0, 1]
              + shapes[0, 0, 2] * Et[s, 0, 2] + shapes[0, 0, 3])
        t1 = (shapes[0, 1, 0] * Et[s, 0, 0] + shapes[0, 1, 1] * Et[s, 0, 1]
              + shapes[0, 1, 2] * Et[s, 0, 2] + shapes[0, 1, 3])
        t2 = (shapes[0, 2, 0] * Et[s, 0, 0] + shapes[0, 2, 1] * Et[s, 0, 1]
              + shapes[0, 2, 2] * Et[s, 0, 2] + shapes[0, 2, 3])
        return R00, R01, R02, R10, R11, R12, R20, R21, R22, t0, t1, t2


def _batched(model, q, deltas, *, pose, joint):
    """The public Jacobians' compiled pass (see `error_jacobians`)."""
    from .jit import POSES_CALL_WORK, rows_per_call
    n, K = model.n_joints, model.n_joints + 1
    deltas = np.ascontiguousarray(deltas, dtype=float)
    S = deltas.shape[0]
    q3 = np.ascontiguousarray(q if q.ndim == 3 else q[None], dtype=float)
    P = q3.shape[1]
    ER = np.empty((S, K, 3, 3))
    AL = np.empty((S, K, 3, 3))
    Et = np.ascontiguousarray(deltas.reshape(S, K, 6)[..., 3:])
    _error_rotations_nb(deltas, ER, AL)
    shapes = np.ascontiguousarray(model.shapes)
    axes = np.ascontiguousarray(model.axes)
    offsets = np.asarray(model.offsets, dtype=float)
    prismatic = np.asarray(model.prismatic, dtype=np.bool_)
    lanes = q3.shape[0] == 1 and not joint and P >= LANES
    if q3.shape[0] == 1 and not lanes:
        JS = np.empty((P, n, 12))
        _joint_shapes_nb(q3[0], shapes, axes, prismatic, offsets, JS)
    else:
        JS = np.empty((1, n, 12))
    none = np.empty((1, 1, 3, 1))                       # the output not asked for
    Jd = none if joint else np.empty((S, P, 6 if pose else 3, 6 * K))
    Jq = np.empty((S, P, 3, n)) if joint else none
    rows_kw = dict(min_rows=max(1, 2048 // max(P, 1)), max_rows=rows_per_call(POSES_CALL_WORK, P))
    if lanes:
        # shared poses: the frames with a block's poses side by side (same
        # bits), blocks of at most POSE_BLOCK poses rows of their own
        nb = -(-P // POSE_BLOCK)
        B = -(-P // nb)
        JT = np.empty((nb, n, 12, B))
        over_rows(_joint_shapes_blocks_nb, nb, q3[0], shapes, axes, prismatic, offsets, JT,
                  min_rows=max(1, 512 // B))
        over_rows(_error_jacobian_lanes_nb, S * nb, JT, shapes, ER, Et, AL, Jd,
                  min_rows=max(1, 2048 // B), max_rows=rows_per_call(POSES_CALL_WORK, B))
    else:
        over_rows(_error_jacobian_rows_nb, S, q3, JS, shapes, axes, prismatic, offsets,
                  ER, Et, AL, Jd, Jq, bool(joint), **rows_kw)
    return Jq if joint else Jd


def error_jacobians(model, q, deltas, *, pose=False):
    """∂p/∂δ (S, P, 3, n_params), or with pose ∂(p, ω)/∂δ (S, P, 6, n_params),
    of S robots at q (P, n) shared or (S, P, n) their own: the public
    `KinematicModel.error_jacobian` on the compiled chain. The same numbers
    as `chain_with_jacobians(...)[2]` (the identification's), in one pass
    that writes only the Jacobian: robots' error rotations formed once, and
    the joints' factors once for all robots when they share the poses."""
    if not HAVE_NUMBA:
        return _chain_numpy(model, q, deltas, pose=pose)[2]
    return _batched(model, q, deltas, pose=pose, joint=False)


def joint_jacobians(model, q, deltas):
    """∂p/∂q (S, P, 3, n) of S robots at q (P, n) shared or (S, P, n) their
    own: the public `KinematicModel.joint_jacobian` on the compiled chain,
    the numbers of `chain_with_jacobians(..., joint=True)[3][..., :3, :]`
    in the pass of `error_jacobians`."""
    if not HAVE_NUMBA:
        return _chain_numpy(model, q, deltas, pose=False, joint=True)[3][..., :3, :]
    return _batched(model, q, deltas, pose=False, joint=True)


def _chain_fast(model, q, deltas, *, pose, joint=False):
    """:func:`_chain` by the numba kernel when numba is importable."""
    if not HAVE_NUMBA:
        return _chain_numpy(model, q, deltas, pose=pose, joint=joint)
    from .jit import POSES_CALL_WORK, rows_per_call
    n, K = model.n_joints, model.n_joints + 1
    S = deltas.shape[0]
    q3 = np.ascontiguousarray(q if q.ndim == 3 else q[None], dtype=float)
    P = q3.shape[1]
    ER = np.empty((S, K, 3, 3))
    AL = np.empty((S, K, 3, 3))
    Et = np.ascontiguousarray(deltas.reshape(S, K, 6)[..., 3:])
    _error_rotations_nb(np.ascontiguousarray(deltas, dtype=float), ER, AL)
    rows = 6 if pose else 3
    Rout = np.empty((S, P, 3, 3))
    pout = np.empty((S, P, 3))
    Jd = np.empty((S, P, rows, 6 * K))
    Jq = np.empty((S, P, 6, n)) if joint else np.empty((1, 1, 6, n))
    # robots spread over the thread pool (serial nogil kernel): the same
    # per-pose code as the serial kernel, so the same bits
    over_rows(_chain_nb_rows, S, q3, np.ascontiguousarray(model.shapes),
              np.ascontiguousarray(model.axes), model.prismatic,
              np.asarray(model.offsets, dtype=float), ER, Et, AL, rows, bool(joint),
              Rout, pout, Jd, Jq, min_rows=max(1, 2048 // max(P, 1)),
              max_rows=rows_per_call(POSES_CALL_WORK, P))
    return Rout, pout, Jd, (Jq if joint else None)


def tool_poses(model, q, deltas):
    """Tool rotations (S, P, 3, 3) and positions (S, P, 3) [m] of S robots,
    robot s at its own configurations q[s] (S, P, n) or all at q (P, n):
    the identification's exact chain without its Jacobians (numba, robots
    spread over threads; numpy without numba)."""
    deltas = np.atleast_2d(np.asarray(deltas, dtype=float))
    q = np.asarray(q, dtype=float)
    if not HAVE_NUMBA:
        T = model.tool_pose(q if q.ndim == 3 else q[None], deltas[:, None, :])
        return T[..., :3, :3], T[..., :3, 3]
    from .jit import POSES_CALL_WORK, rows_per_call
    K = model.n_joints + 1
    S = deltas.shape[0]
    q3 = np.ascontiguousarray(q if q.ndim == 3 else q[None], dtype=float)
    P = q3.shape[1]
    ER, AL = np.empty((S, K, 3, 3)), np.empty((S, K, 3, 3))
    _error_rotations_nb(np.ascontiguousarray(deltas), ER, AL)
    Et = np.ascontiguousarray(deltas.reshape(S, K, 6)[..., 3:])
    Rout, pout = np.empty((S, P, 3, 3)), np.empty((S, P, 3))
    over_rows(_poses_rows_nb, S, q3, np.ascontiguousarray(model.shapes),
              np.ascontiguousarray(model.axes), model.prismatic,
              np.asarray(model.offsets, dtype=float), ER, Et, Rout, pout,
              min_rows=max(1, 4096 // max(P, 1)), max_rows=rows_per_call(POSES_CALL_WORK, P))
    return Rout, pout


class SharedChain:
    """The exact chain of many robots at shared configurations q (P, n):
    the joints' factors J_i(q_i)·As_i+1 formed once (they depend on q
    alone), then per call each robot's tool poses and, if asked, its error
    Jacobian — `_chain_fast`'s numbers (pose=…, joint=False) bit for bit,
    without the per-pose sines and cosines. Needs numba."""

    def __init__(self, model, q):
        q = np.ascontiguousarray(q, dtype=float)
        self.n, self.K = model.n_joints, model.n_joints + 1
        self.P = q.shape[0]
        self.nb = -(-self.P // POSE_BLOCK)
        B = -(-self.P // self.nb)
        self.shapes = np.ascontiguousarray(model.shapes)
        self.axes = np.ascontiguousarray(model.axes, dtype=float)
        self.prismatic = np.asarray(model.prismatic, dtype=np.bool_)
        self.offsets = np.asarray(model.offsets, dtype=float)
        self.JT = np.empty((self.nb, self.n, 12, B))
        _joint_shapes_blocks_nb(0, self.nb, q, self.shapes, self.axes, self.prismatic,
                                self.offsets, self.JT)
        self._none = np.empty((1, 1, 3, 1))
        self.B = B

    def __call__(self, deltas, rows):
        """R (S, P, 3, 3), p (S, P, 3) [m], with rows 3 (∂p/∂δ) or 6
        (∂(p, ω)/∂δ) J_δ (S, P, rows, n_params) (rows 0: None), and None (no
        joint Jacobian: a deflected robot's configurations are not the
        shared ones, `_chain_fast` evaluates those)."""
        deltas = np.ascontiguousarray(deltas, dtype=float)
        S, K, P = deltas.shape[0], self.K, self.P
        ER = np.empty((S, K, 3, 3))
        AL = np.empty((S, K, 3, 3))
        _error_rotations_nb(deltas, ER, AL)
        Et = np.ascontiguousarray(deltas.reshape(S, K, 6)[..., 3:])
        Rout, pout = np.empty((S, P, 3, 3)), np.empty((S, P, 3))
        Jd = np.empty((S, P, rows, 6 * K)) if rows else self._none
        from . import jit              # the budget as it is now (tests change it)
        over_rows(_chain_lanes_nb, S * self.nb, self.JT, self.shapes, ER, Et, AL, Rout,
                  pout, Jd, rows > 0, min_rows=max(1, 2048 // self.B),
                  max_rows=rows_per_call(jit.POSES_CALL_WORK, self.B))
        return Rout, pout, (Jd if rows else None), None


def _chain(model, q, deltas, *, pose, joint=False):
    """Tool pose and Jacobians (see :func:`_chain_numpy`): numba when available."""
    return _chain_fast(model, q, deltas, pose=pose, joint=joint)


def joint_jacobian(model, q, deltas=None):
    """Geometric joint Jacobian of the exact chain at (q, δ), base frame.

    q : (P, n) [rad, m]; deltas : (n_params,) or None (δ = 0).
    Returns (P, 6, n): rows 0–2 ∂p/∂q_j [m/rad | m/m] (``z_j × (p − o_j)`` for a
    revolute joint, ``z_j`` for a prismatic one), rows 3–5 the base-frame
    angular velocity per unit joint rate (``z_j`` or 0).

    >>> from tolerance.kinematics import KinematicModel
    >>> m = KinematicModel.from_dh([0.0], [1.0], [0.0])
    >>> np.round(joint_jacobian(m, np.zeros((1, 1)))[0, :3, 0], 12)
    array([0., 1., 0.])
    """
    q = np.atleast_2d(model._check_q(q))
    deltas = model._check_deltas(deltas).reshape(1, model.n_params)
    return _chain(model, q, deltas, pose=False, joint=True)[3][0]


chain_with_jacobians = _chain
