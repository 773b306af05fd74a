"""Joint and base-bearing compliance under gravity and payload (DOMAIN.md §5).

Three pieces, each usable on its own:

- stiffness models of one drive: :class:`LinearStiffness` and the
  three-segment harmonic-drive curve :class:`HarmonicDriveStiffness`,
  ``φ(T) = sign(T)·f(|T|)`` [rad] for a torque T [N·m];
- :class:`GravityModel`: the static joint torques g(q) [N·m] of the arm and
  the overturning moments of its base bearing, computed by Pinocchio
  (``pin.computeGeneralizedGravity``) on a ``pin.Model`` built here from the
  chain's shape transforms;
- :class:`ComplianceModel`: the link angles the arm actually takes when its
  motors are at ``q_motor`` and the tilt of the whole arm on its bearing.

Sign conventions (verified in ``tests/unit/test_compliance.py``)
-----------------------------------------------------------------
- ``g(q) = ∂V/∂q`` with ``V = −Σ m·g_vec·r_com``: the torque the drive must
  *supply* to hold the arm still (Pinocchio's ``τ = M·a + C·v + g``).
- A drive is a torsional spring between motor and link carrying that torque,
  ``K·(q_motor − q_link) = g(q_link)``, so the link lags by ``−φ(g)``:
  ``q_link = q_motor − φ(g(q_link))``. A horizontal arm sags: its tip goes
  down.
- The base bearing is modelled by two passive revolute joints about x and y
  at the mounting origin, placed before ``As_0``: the mounting frame of the
  tilted arm is ``Rx(t_x)·Ry(t_y)``. Their generalized gravity is the moment
  the bearing must supply, ``M = Σ m_i·(g_vec × r_com,i)`` (x and y
  components, about the mounting origin); the bearing is a spring
  ``−k·t = M``, so ``t = −M/k``. An arm reaching along +x tilts with
  ``t_y > 0``, which moves +x towards −z: it leans over.
- A vertical first axis (parallel to gravity) carries no gravity torque: its
  drive's stiffness does not matter, only the bearing's.

Frames: everything is in the robot's mounting frame unless a name says
otherwise; a link's centre of mass is given in the frame of the joint that
moves it, *after* the joint motion (the frame right after ``J_i`` in
``As_0·J_1·As_1·…``), the payload's in the frame of the last joint.
The gravity model uses the chain it is given (the nominal one by default; the
configuration-independent errors ``δ`` change the torques only to second
order, but ``deltas=`` builds it on an actual geometry if wanted).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Mapping, Optional

import numpy as np
import pinocchio as pin

from tolerance.jit import HAVE_NUMBA, njit
from tolerance.kinematics import KinematicModel
from tolerance.transforms import error_transform

__all__ = ["LinearStiffness", "HarmonicDriveStiffness", "GravityModel", "ComplianceModel",
           "Deflection", "perturb_masses", "encoder_resolution", "MAX_PASSES", "PASS_TOL",
           "STANDARD_GRAVITY"]

STANDARD_GRAVITY = (0.0, 0.0, -9.81)   # [m/s²] along −z of the mounting frame
MAX_PASSES = 10                        # fixed-point passes of ComplianceModel.deflect
PASS_TOL = 1e-12                       # [rad] stop when the largest update is below this
_POINT_INERTIA = 1e-9                  # [kg·m²] rotational inertia of the point masses
_AXES = {(1.0, 0.0, 0.0): ("RX", "PX"), (0.0, 1.0, 0.0): ("RY", "PY"),
         (0.0, 0.0, 1.0): ("RZ", "PZ")}


def _positive(value, name):
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


# -- encoders ---------------------------------------------------------------
def encoder_resolution(counts_per_rev, reduction=1.0):
    """Joint-side resolution of a motor encoder, 2π/(counts·reduction) [rad].

    counts_per_rev : float  counts per motor revolution
    reduction : float       motor revolutions per joint revolution (100 for 1:100)
    Returns the quantum q [rad]; the quantisation error is uniform in ±q/2
    (σ = q/√12).

    >>> float(encoder_resolution(2500, 100)) == 2 * np.pi / 250000
    True
    """
    c = _positive(counts_per_rev, "counts_per_rev")
    r = _positive(reduction, "reduction")
    return 2.0 * np.pi / (c * r)


# -- stiffness models ---------------------------------------------------------
@dataclass(frozen=True)
class LinearStiffness:
    """A drive of constant stiffness k [N·m/rad] (or [N/m] for a prismatic joint).

    >>> LinearStiffness(1e4).deflection([-20.0, 10.0])
    array([-0.002,  0.001])
    """
    k: float

    def __post_init__(self):
        object.__setattr__(self, "k", _positive(self.k, "k"))

    def deflection(self, T):
        """φ(T) = T/k [rad] for torques T (any shape) [N·m]."""
        return np.asarray(T, dtype=float) / self.k

    @property
    def linear_compliance(self) -> float:
        """1/k [rad/(N·m)], the compliance a linear identification reports."""
        return 1.0 / self.k


@dataclass(frozen=True)
class HarmonicDriveStiffness:
    """Three-segment torsional curve of a harmonic-drive catalogue.

    φ(T) = sign(T)·f(|T|) with
    f(T) = T/K1                                    for T ≤ T1,
    f(T) = T1/K1 + (T − T1)/K2                     for T1 < T ≤ T2,
    f(T) = T1/K1 + (T2 − T1)/K2 + (T − T2)/K3      beyond.

    T1, T2 : limit torques [N·m], 0 < T1 < T2
    K1, K2, K3 : segment stiffnesses [N·m/rad], positive

    >>> hd = HarmonicDriveStiffness(T1=14, T2=48, K1=3.1e4, K2=5.0e4, K3=5.7e4)  # size 25
    >>> bool(np.isclose(hd.deflection(14.0), 14 / 3.1e4))
    True
    """
    T1: float
    T2: float
    K1: float
    K2: float
    K3: float

    def __post_init__(self):
        for name in ("T1", "T2", "K1", "K2", "K3"):
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        if not self.T1 < self.T2:
            raise ValueError(f"the limit torques must satisfy T1 < T2, got T1={self.T1}, "
                             f"T2={self.T2}")

    def deflection(self, T):
        """φ(T) [rad] for torques T (any shape) [N·m]; odd in T."""
        T = np.asarray(T, dtype=float)
        a = np.abs(T)
        f1 = self.T1 / self.K1
        f2 = f1 + (self.T2 - self.T1) / self.K2
        f = np.where(a <= self.T1, a / self.K1,
                     np.where(a <= self.T2, f1 + (a - self.T1) / self.K2,
                              f2 + (a - self.T2) / self.K3))
        return np.sign(T) * f

    @property
    def linear_compliance(self) -> float:
        """1/K1 [rad/(N·m)], the small-torque compliance."""
        return 1.0 / self.K1


def _check_q(model, q, what="q"):
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (model.n_joints,):
        raise ValueError(f"{what} must have shape (..., {model.n_joints}), got {q.shape}")
    return q


def _check_stiffness(s, where):
    if s is None:
        return None
    if not (callable(getattr(s, "deflection", None)) and hasattr(s, "linear_compliance")):
        raise ValueError(f"{where} must be a stiffness model (LinearStiffness, "
                         f"HarmonicDriveStiffness) or None, got {type(s).__name__}")
    return s


# -- gravity ------------------------------------------------------------------
def _joint_model(axis, prismatic):
    key = tuple(float(v) for v in np.round(axis, 15))
    if key in _AXES:
        name = _AXES[key][1 if prismatic else 0]
        return getattr(pin, f"JointModel{name}")()
    if prismatic:
        return pin.JointModelPrismaticUnaligned(np.asarray(axis, float))
    return pin.JointModelRevoluteUnaligned(np.asarray(axis, float))


if HAVE_NUMBA:
    @njit(cache=True, nogil=True)
    def _gravity_row_nb(qq, shapes, axes, prismatic, masses, coms, gvec, out, R, Rn, t, ax,
                        org, first):
        """Point-mass statics of one row qq = [t_x, t_y, q + offsets]: the
        torque of a joint is −(a × (S − M·o))·g for a revolute joint (a, o its
        axis and origin, M the mass beyond it, S that mass's first moment) and
        −M·(a·g) for a prismatic one; the bearing joints (about x, then the
        tilted y, at the mounting origin) carry all of it. R … first: scratch."""
        n = axes.shape[0]
        cx, sx, cy, sy = np.cos(qq[0]), np.sin(qq[0]), np.cos(qq[1]), np.sin(qq[1])
        R[0, 0], R[0, 1], R[0, 2] = cy, 0.0, sy
        R[1, 0], R[1, 1], R[1, 2] = sx * sy, cx, -sx * cy
        R[2, 0], R[2, 1], R[2, 2] = -cx * sy, sx, cx * cy
        t[:] = 0.0
        ax[0, 0], ax[0, 1], ax[0, 2] = 1.0, 0.0, 0.0
        ax[1, 0], ax[1, 1], ax[1, 2] = 0.0, cx, sx
        for i in range(n):
            # frame before joint i: T·shape_i
            for r in range(3):
                for c in range(3):
                    Rn[r, c] = R[r, 0] * shapes[i, 0, c] + R[r, 1] * shapes[i, 1, c] \
                        + R[r, 2] * shapes[i, 2, c]
            for r in range(3):
                org[i + 2, r] = t[r] + R[r, 0] * shapes[i, 0, 3] + R[r, 1] * shapes[i, 1, 3] \
                    + R[r, 2] * shapes[i, 2, 3]
            for r in range(3):
                ax[i + 2, r] = Rn[r, 0] * axes[i, 0] + Rn[r, 1] * axes[i, 1] \
                    + Rn[r, 2] * axes[i, 2]
            a0, a1, a2 = ax[i + 2, 0], ax[i + 2, 1], ax[i + 2, 2]
            th = qq[2 + i]
            for r in range(3):
                t[r] = org[i + 2, r]
            if prismatic[i]:
                t[0] += a0 * th
                t[1] += a1 * th
                t[2] += a2 * th
                for r in range(3):
                    for c in range(3):
                        R[r, c] = Rn[r, c]
            else:
                cq, sq = np.cos(th), np.sin(th)
                v = 1.0 - cq
                J00, J01, J02 = cq + a0 * a0 * v, a0 * a1 * v - a2 * sq, a0 * a2 * v + a1 * sq
                J10, J11, J12 = a1 * a0 * v + a2 * sq, cq + a1 * a1 * v, a1 * a2 * v - a0 * sq
                J20, J21, J22 = a2 * a0 * v - a1 * sq, a2 * a1 * v + a0 * sq, cq + a2 * a2 * v
                for c in range(3):
                    x, y, z = Rn[0, c], Rn[1, c], Rn[2, c]
                    R[0, c] = J00 * x + J01 * y + J02 * z
                    R[1, c] = J10 * x + J11 * y + J12 * z
                    R[2, c] = J20 * x + J21 * y + J22 * z
            for r in range(3):
                first[i, r] = masses[i] * (t[r] + R[r, 0] * coms[i, 0] + R[r, 1] * coms[i, 1]
                                           + R[r, 2] * coms[i, 2])
        Sx, Sy, Sz, Mb = 0.0, 0.0, 0.0, 0.0
        for j in range(n + 1, -1, -1):
            if j >= 2:
                Sx += first[j - 2, 0]
                Sy += first[j - 2, 1]
                Sz += first[j - 2, 2]
                Mb += masses[j - 2]
            if j >= 2 and prismatic[j - 2]:
                # 0.0 − x, not −x: a torque that is zero is +0 (as Pinocchio's)
                out[j] = 0.0 - Mb * (ax[j, 0] * gvec[0] + ax[j, 1] * gvec[1]
                                        + ax[j, 2] * gvec[2])
            else:
                lx, ly, lz = Sx - Mb * org[j, 0], Sy - Mb * org[j, 1], Sz - Mb * org[j, 2]
                cx_ = ax[j, 1] * lz - ax[j, 2] * ly
                cy_ = ax[j, 2] * lx - ax[j, 0] * lz
                cz_ = ax[j, 0] * ly - ax[j, 1] * lx
                out[j] = 0.0 - (cx_ * gvec[0] + cy_ * gvec[1] + cz_ * gvec[2])


    LANES = 8     # configurations of one robot carried side by side

    @njit(cache=True, nogil=True)
    def _gravity_lanes_nb(T0, T1, QL, offsets, shapes, axes, prismatic, masses, coms, gvec,
                          G, R, Rn, t, AX, ORG, FIRST, cb, sb, th):
        """`_gravity_row_nb` for LANES configurations (tilts T0, T1, link
        values QL (n, L)) of one arm at once: the same products in the same
        order, lane by lane, so that they vectorise."""
        n = axes.shape[0]
        L = T0.shape[0]
        for l in range(L):
            cb[l] = np.cos(T0[l])
            sb[l] = np.sin(T0[l])
        for l in range(L):
            cx, sx = cb[l], sb[l]
            cy, sy = np.cos(T1[l]), np.sin(T1[l])
            R[0, l], R[1, l], R[2, l] = cy, 0.0, sy
            R[3, l], R[4, l], R[5, l] = sx * sy, cx, -sx * cy
            R[6, l], R[7, l], R[8, l] = -cx * sy, sx, cx * cy
            t[0, l], t[1, l], t[2, l] = 0.0, 0.0, 0.0
            AX[0, 0, l], AX[0, 1, l], AX[0, 2, l] = 1.0, 0.0, 0.0
            AX[1, 0, l], AX[1, 1, l], AX[1, 2, l] = 0.0, cx, sx
            for k in range(3):
                ORG[0, k, l] = 0.0
                ORG[1, k, l] = 0.0
        for i in range(n):
            S00, S01, S02, S03 = shapes[i, 0, 0], shapes[i, 0, 1], shapes[i, 0, 2], shapes[i, 0, 3]
            S10, S11, S12, S13 = shapes[i, 1, 0], shapes[i, 1, 1], shapes[i, 1, 2], shapes[i, 1, 3]
            S20, S21, S22, S23 = shapes[i, 2, 0], shapes[i, 2, 1], shapes[i, 2, 2], shapes[i, 2, 3]
            b0, b1, b2 = axes[i, 0], axes[i, 1], axes[i, 2]
            m_i = masses[i]
            c0, c1, c2 = coms[i, 0], coms[i, 1], coms[i, 2]
            pr = prismatic[i]
            for l in range(L):
                th[l] = QL[i, l] + offsets[i]
            if not pr:
                for l in range(L):
                    cb[l] = np.cos(th[l])
                    sb[l] = np.sin(th[l])
            for l in range(L):
                for r in range(3):
                    x0, x1, x2 = R[3 * r, l], R[3 * r + 1, l], R[3 * r + 2, l]
                    Rn[3 * r, l] = x0 * S00 + x1 * S10 + x2 * S20
                    Rn[3 * r + 1, l] = x0 * S01 + x1 * S11 + x2 * S21
                    Rn[3 * r + 2, l] = x0 * S02 + x1 * S12 + x2 * S22
                    ORG[i + 2, r, l] = t[r, l] + x0 * S03 + x1 * S13 + x2 * S23
                for r in range(3):
                    AX[i + 2, r, l] = Rn[3 * r, l] * b0 + Rn[3 * r + 1, l] * b1 \
                        + Rn[3 * r + 2, l] * b2
                a0, a1, a2 = AX[i + 2, 0, l], AX[i + 2, 1, l], AX[i + 2, 2, l]
                q_ = th[l]
                t0_, t1_, t2_ = ORG[i + 2, 0, l], ORG[i + 2, 1, l], ORG[i + 2, 2, l]
                if pr:
                    t0_ += a0 * q_
                    t1_ += a1 * q_
                    t2_ += a2 * q_
                    for k in range(9):
                        R[k, l] = Rn[k, l]
                else:
                    cq, sq = cb[l], sb[l]
                    v = 1.0 - cq
                    J00, J01, J02 = cq + a0 * a0 * v, a0 * a1 * v - a2 * sq, a0 * a2 * v + a1 * sq
                    J10, J11, J12 = a1 * a0 * v + a2 * sq, cq + a1 * a1 * v, a1 * a2 * v - a0 * sq
                    J20, J21, J22 = a2 * a0 * v - a1 * sq, a2 * a1 * v + a0 * sq, cq + a2 * a2 * v
                    for c in range(3):
                        x, y, z = Rn[c, l], Rn[3 + c, l], Rn[6 + c, l]
                        R[c, l] = J00 * x + J01 * y + J02 * z
                        R[3 + c, l] = J10 * x + J11 * y + J12 * z
                        R[6 + c, l] = J20 * x + J21 * y + J22 * z
                t[0, l], t[1, l], t[2, l] = t0_, t1_, t2_
                FIRST[i, 0, l] = m_i * (t0_ + R[0, l] * c0 + R[1, l] * c1 + R[2, l] * c2)
                FIRST[i, 1, l] = m_i * (t1_ + R[3, l] * c0 + R[4, l] * c1 + R[5, l] * c2)
                FIRST[i, 2, l] = m_i * (t2_ + R[6, l] * c0 + R[7, l] * c1 + R[8, l] * c2)
        g0, g1, g2 = gvec[0], gvec[1], gvec[2]
        for l in range(L):
            Sx, Sy, Sz, Mb = 0.0, 0.0, 0.0, 0.0
            for j in range(n + 1, -1, -1):
                if j >= 2:
                    Sx += FIRST[j - 2, 0, l]
                    Sy += FIRST[j - 2, 1, l]
                    Sz += FIRST[j - 2, 2, l]
                    Mb += masses[j - 2]
                if j >= 2 and prismatic[j - 2]:
                    G[j, l] = 0.0 - Mb * (AX[j, 0, l] * g0 + AX[j, 1, l] * g1 + AX[j, 2, l] * g2)
                else:
                    lx = Sx - Mb * ORG[j, 0, l]
                    ly = Sy - Mb * ORG[j, 1, l]
                    lz = Sz - Mb * ORG[j, 2, l]
                    cx_ = AX[j, 1, l] * lz - AX[j, 2, l] * ly
                    cy_ = AX[j, 2, l] * lx - AX[j, 0, l] * lz
                    cz_ = AX[j, 0, l] * ly - AX[j, 1, l] * lx
                    G[j, l] = 0.0 - (cx_ * g0 + cy_ * g1 + cz_ * g2)

    @njit(cache=True, nogil=True)
    def _phi_nb(tau, kind, hd):
        """A drive's deflection at torque tau: kind 1 linear (hd[0] = k),
        kind 2 the harmonic drive's three segments (hd: T1, T2, K1, K2, K3
        and the deflections at T1 and T2), else rigid."""
        if kind == 1:
            return tau / hd[0]
        if kind == 2:
            x = abs(tau)
            if x <= hd[0]:
                f = x / hd[2]
            elif x <= hd[1]:
                f = hd[5] + (x - hd[0]) / hd[3]
            else:
                f = hd[6] + (x - hd[1]) / hd[4]
            return np.sign(tau) * f
        return 0.0

    @njit(cache=True, nogil=True)
    def _deflect_robots_nb(a, b, q_motor, shapes, axes, prismatic, masses, coms, gvec,
                           offsets, kind, hd, kb, q_link, tilt, gen, iters, resid):
        """`ComplianceModel._deflect` of robots a … b−1 (q_motor (R, P, n),
        robot r with its own masses and centres), LANES configurations at a
        time: the same passes, arithmetic and stopping rule per configuration
        (a configuration that has stopped is carried along, not updated)."""
        n = axes.shape[0]
        P = q_motor.shape[1]
        L = LANES
        R = np.empty((9, L))
        Rn = np.empty((9, L))
        t = np.empty((3, L))
        AX = np.empty((n + 2, 3, L))
        ORG = np.empty((n + 2, 3, L))
        FIRST = np.empty((n, 3, L))
        cb, sb, th = np.empty(L), np.empty(L), np.empty(L)
        G = np.empty((n + 2, L))
        QL = np.empty((n, L))
        QM = np.empty((n, L))
        T0, T1 = np.empty(L), np.empty(L)
        live = np.empty(L, dtype=np.bool_)
        for s in range(a, b):
            for p0 in range(0, P, L):
                w = min(L, P - p0)
                for l in range(L):
                    pl = p0 + min(l, w - 1)
                    for j in range(n):
                        QM[j, l] = q_motor[s, pl, j]
                        QL[j, l] = q_motor[s, pl, j]
                    T0[l], T1[l] = 0.0, 0.0
                    live[l] = l < w
                for it in range(1, MAX_PASSES + 1):
                    _gravity_lanes_nb(T0, T1, QL, offsets, shapes, axes, prismatic, masses[s],
                                      coms[s], gvec, G, R, Rn, t, AX, ORG, FIRST, cb, sb, th)
                    more = False
                    for l in range(w):
                        if not live[l]:
                            continue
                        change = 0.0
                        for j in range(n):
                            tau = G[2 + j, l]
                            phi = _phi_nb(tau, kind[j], hd[j])
                            new = QM[j, l] - phi
                            change = max(change, abs(new - QL[j, l]))
                            QL[j, l] = new
                        if kb[0] > 0.0:
                            n0, n1 = -G[0, l] / kb[0], -G[1, l] / kb[1]
                            change = max(change, max(abs(n0 - T0[l]), abs(n1 - T1[l])))
                            T0[l], T1[l] = n0, n1
                        k = p0 + l
                        iters[s, k], resid[s, k] = it, change
                        for j in range(n + 2):
                            gen[s, k, j] = G[j, l]
                        if change >= PASS_TOL:
                            more = True
                        else:
                            live[l] = False
                    if not more:
                        break
                for l in range(w):
                    for j in range(n):
                        q_link[s, p0 + l, j] = QL[j, l]
                    tilt[s, p0 + l, 0], tilt[s, p0 + l, 1] = T0[l], T1[l]

    @njit(cache=True, nogil=True)
    def _gravity_nb(qq, chain, gvec, out):
        """[M_x, M_y, τ] row by row (`_gravity_row_nb`)."""
        shapes, axes, prismatic, masses, coms = chain
        n = axes.shape[0]
        R = np.empty((3, 3))
        Rn = np.empty((3, 3))
        t = np.empty(3)
        ax = np.empty((n + 2, 3))
        org = np.zeros((n + 2, 3))
        first = np.empty((n, 3))
        for k in range(qq.shape[0]):
            _gravity_row_nb(qq[k], shapes, axes, prismatic, masses, coms, gvec, out[k], R, Rn,
                            t, ax, org, first)

    @njit(cache=True, nogil=True)
    def _deflect_rows_nb(a, b, q_motor, robot, shapes, axes, prismatic, masses, coms, gvec,
                         offsets, kind, hd, kb, q_link, tilt, gen, iters, resid):
        """`ComplianceModel._deflect` for rows a … b−1, row k on robot robot[k]
        (its masses and centres): the same passes, the same arithmetic, the
        same stopping rule per row, in one compiled loop."""
        n = axes.shape[0]
        R = np.empty((3, 3))
        Rn = np.empty((3, 3))
        t = np.empty(3)
        ax = np.empty((n + 2, 3))
        org = np.zeros((n + 2, 3))
        first = np.empty((n, 3))
        qq = np.empty(n + 2)
        ql = np.empty(n)
        g = np.zeros(n + 2)
        for k in range(a, b):
            r = robot[k]
            for j in range(n):
                ql[j] = q_motor[k, j]
            t0, t1 = 0.0, 0.0
            for it in range(1, MAX_PASSES + 1):
                qq[0], qq[1] = t0, t1
                for j in range(n):
                    qq[2 + j] = ql[j] + offsets[j]
                _gravity_row_nb(qq, shapes, axes, prismatic, masses[r], coms[r], gvec, g, R,
                                Rn, t, ax, org, first)
                change = 0.0
                for j in range(n):
                    tau = g[2 + j]
                    phi = _phi_nb(tau, kind[j], hd[j])
                    new = q_motor[k, j] - phi
                    change = max(change, abs(new - ql[j]))
                    ql[j] = new
                if kb[0] > 0.0:
                    n0, n1 = -g[0] / kb[0], -g[1] / kb[1]
                    change = max(change, max(abs(n0 - t0), abs(n1 - t1)))
                    t0, t1 = n0, n1
                iters[k], resid[k] = it, change
                if not change >= PASS_TOL:
                    break
            for j in range(n):
                q_link[k, j] = ql[j]
            tilt[k, 0], tilt[k, 1] = t0, t1
            for j in range(n + 2):
                gen[k, j] = g[j]


def _inertia(mass, com):
    return pin.Inertia(float(mass), np.asarray(com, float), _POINT_INERTIA * np.eye(3))


@dataclass(frozen=True, eq=False)
class GravityModel:
    """Static joint torques and base-bearing moments of an arm, via Pinocchio.

    Parameters
    ----------
    model : KinematicModel
        The chain (its shape transforms, axes, offsets, prismatic flags).
    links : sequence of n pairs (mass [kg], com [m])
        Link i's point mass and centre of mass in the frame of joint i after
        its motion (the body that joint i moves), chain order.
    payload : (mass [kg], com [m]) or None
        Carried by the last joint, com in joint n's frame (the tool point is
        ``model.shapes[-1][:3, 3]`` there).
    gravity : (3,) [m/s²]
        Gravity in the mounting frame, default (0, 0, −9.81).
    deltas : (n_params,) or None
        Build the Pinocchio chain on ``As_i·E(δ_i)`` instead of the nominal
        ``As_i`` (None: nominal).

    The Pinocchio model has n + 2 joints: the passive bearing joints RX, RY at
    the mounting origin, then the chain, joint j+1 placed at ``As_j`` (·E(δ_j))
    relative to joint j. Point masses carry a negligible inertia (1e-9 kg·m²)
    that gravity terms do not use.

    >>> from tolerance.kinematics import KinematicModel
    >>> arm = KinematicModel(np.stack([np.eye(4)] * 2), ["revolute"], [[0, 1, 0]])
    >>> gm = GravityModel(arm, [(2.0, (0.5, 0.0, 0.0))])
    >>> np.round(gm.torques([0.0]), 6)    # the drive holds 2 kg at 0.5 m
    array([-9.81])
    """
    model: KinematicModel
    links: tuple
    payload: Optional[tuple] = None
    gravity: tuple = STANDARD_GRAVITY
    deltas: Optional[np.ndarray] = None
    _pin: object = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        n = self.model.n_joints
        links = list(self.links)
        if len(links) != n:
            raise ValueError(f"links needs one (mass, com) pair per joint ({n}), got "
                             f"{len(links)}")
        norm = []
        for i, entry in enumerate(links):
            norm.append(self._mass_com(entry, f"links[{i}]"))
        object.__setattr__(self, "links", tuple(norm))
        if self.payload is not None:
            object.__setattr__(self, "payload", self._mass_com(self.payload, "payload"))
        g = np.asarray(self.gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise ValueError(f"gravity must be a finite 3-vector [m/s²], got {self.gravity!r}")
        object.__setattr__(self, "gravity", tuple(float(v) for v in g))
        if self.deltas is not None:
            d = np.asarray(self.deltas, dtype=float)
            if d.shape != (self.model.n_params,):
                raise ValueError(f"deltas must have shape ({self.model.n_params},), got "
                                 f"{d.shape}")
            object.__setattr__(self, "deltas", d.copy())
        object.__setattr__(self, "_pin", self._build())
        object.__setattr__(self, "_chain_arrays", self._arrays())

    @staticmethod
    def _mass_com(entry, where):
        try:
            mass, com = entry
        except (TypeError, ValueError):
            raise ValueError(f"{where} must be a pair (mass [kg], com [m]), got {entry!r}") \
                from None
        mass = float(mass)
        if not np.isfinite(mass) or mass < 0.0:
            raise ValueError(f"{where}: mass must be ≥ 0 kg, got {mass!r}")
        com = np.asarray(com, dtype=float)
        if com.shape != (3,) or not np.all(np.isfinite(com)):
            raise ValueError(f"{where}: com must be a finite 3-vector [m], got {com!r}")
        return (mass, tuple(float(v) for v in com))

    def _arrays(self):
        """Shapes (n+1, 4, 4), axes (n, 3), prismatic (n,), masses (n,) and
        centres (n, 3) with the payload lumped into the last link (a point
        mass at their common centre: the same static torques)."""
        m = self.model
        shapes = m.shapes.copy()
        if self.deltas is not None:
            shapes = shapes @ error_transform(self.deltas.reshape(m.n_joints + 1, 6))
        masses = np.array([mc[0] for mc in self.links], dtype=float)
        coms = np.array([mc[1] for mc in self.links], dtype=float).reshape(-1, 3)
        if self.payload is not None and self.payload[0] > 0:
            mp, cp = self.payload[0], np.asarray(self.payload[1])
            total = masses[-1] + mp
            coms[-1] = (masses[-1] * coms[-1] + mp * cp) / total
            masses[-1] = total
        return (np.ascontiguousarray(shapes), np.ascontiguousarray(m.axes, dtype=float),
                np.asarray(m.prismatic, dtype=np.bool_), masses, np.ascontiguousarray(coms))

    def _build(self):
        m = self.model
        shapes = m.shapes.copy()
        if self.deltas is not None:
            shapes = shapes @ error_transform(self.deltas.reshape(m.n_joints + 1, 6))
        pm = pin.Model()
        pm.gravity = pin.Motion(np.r_[np.asarray(self.gravity), np.zeros(3)])
        jx = pm.addJoint(0, pin.JointModelRX(), pin.SE3.Identity(), "bearing_x")
        jy = pm.addJoint(jx, pin.JointModelRY(), pin.SE3.Identity(), "bearing_y")
        parent = jy
        for i in range(m.n_joints):
            placement = pin.SE3(shapes[i][:3, :3].copy(), shapes[i][:3, 3].copy())
            jm = _joint_model(m.axes[i], bool(m.prismatic[i]))
            jid = pm.addJoint(parent, jm, placement, m.joint_names[i])
            mass, com = self.links[i]
            pm.appendBodyToJoint(jid, _inertia(mass, com), pin.SE3.Identity())
            parent = jid
        if self.payload is not None:
            pm.appendBodyToJoint(parent, _inertia(*self.payload), pin.SE3.Identity())
        return pm

    # -- facts --------------------------------------------------------------
    @property
    def pin_model(self) -> "pin.Model":
        """The Pinocchio model (q = [t_x, t_y, q_1 + offset_1, …]); do not modify."""
        return self._pin

    @property
    def masses(self) -> np.ndarray:
        """Link masses (n,) [kg]."""
        return np.array([mc[0] for mc in self.links])

    @property
    def coms(self) -> np.ndarray:
        """Link centres of mass in their joint frames (n, 3) [m]."""
        return np.array([mc[1] for mc in self.links])

    @property
    def payload_mass(self) -> float:
        return 0.0 if self.payload is None else self.payload[0]

    def with_payload(self, mass, com) -> "GravityModel":
        """The same arm carrying another payload (mass [kg], com [m] in joint n's frame)."""
        return dataclasses.replace(self, payload=(mass, com))

    # -- computations ---------------------------------------------------------
    def generalized_gravity(self, q, tilt=None):
        """Bearing moments and joint torques together, shape (..., 2 + n).

        q : (..., n) joint values in chain order [rad, m] (offsets added here)
        tilt : (..., 2) bearing tilt (t_x, t_y) [rad], None = 0
        Returns [M_x, M_y, τ_1 … τ_n] [N·m] (N for prismatic joints): what the
        bearing and the drives must supply to hold the arm still.
        """
        q = _check_q(self.model, q)
        if tilt is None:
            tilt = np.zeros(q.shape[:-1] + (2,))
        tilt = np.asarray(tilt, dtype=float)
        if tilt.shape[-1:] != (2,):
            raise ValueError(f"tilt must have shape (..., 2), got {tilt.shape}")
        shape = np.broadcast_shapes(q.shape[:-1], tilt.shape[:-1])
        qq = np.concatenate([np.broadcast_to(tilt, shape + (2,)),
                             np.broadcast_to(q + self.model.offsets, shape + q.shape[-1:])],
                            axis=-1).reshape(-1, 2 + self.model.n_joints)
        return self._gravity(qq).reshape(shape + (2 + self.model.n_joints,))

    def _gravity(self, qq):
        """[M_x, M_y, τ] for rows qq = [t_x, t_y, q + offsets] (K, 2 + n): a
        compiled loop over the rows where numba is importable (the same
        point-mass statics, checked against Pinocchio's
        computeGeneralizedGravity in the tests), Pinocchio row by row otherwise."""
        qq = np.ascontiguousarray(qq, dtype=float)
        if HAVE_NUMBA:
            out = np.empty_like(qq)
            _gravity_nb(qq, self._chain_arrays, np.asarray(self.gravity), out)
            return out
        data = self._pin.createData()
        out = np.empty_like(qq)
        for k, row in enumerate(qq):
            out[k] = pin.computeGeneralizedGravity(self._pin, data, row)
        return out

    def torques(self, q, tilt=None):
        """Static joint torques g(q) the drives supply, shape (..., n) [N·m | N].

        >>> from tolerance.kinematics import KinematicModel
        >>> arm = KinematicModel(np.stack([np.eye(4)] * 2), ["revolute"])   # vertical axis
        >>> GravityModel(arm, [(3.0, (0.4, 0.1, 0.0))]).torques([0.7])
        array([0.])
        """
        return self.generalized_gravity(q, tilt)[..., 2:]

    def bearing_moments(self, q, tilt=None):
        """Moments (M_x, M_y) the base bearing supplies about the mounting
        origin, ``Σ m_i·(g_vec × r_com,i)``, shape (..., 2) [N·m]."""
        return self.generalized_gravity(q, tilt)[..., :2]


def perturb_masses(gravity, relative_tolerance, *, rng, payload_tolerance=None,
                   distribution="uniform", k=3.0):
    """A gravity model whose masses differ from `gravity`'s by a relative tolerance.

    Each link mass becomes ``m·(1 + ε)``, ε uniform on ±tol (``distribution=
    "uniform"``) or normal with σ = tol/k (``"normal"``), one draw per link in
    chain order, then one for the payload with ``payload_tolerance`` (default:
    the same tolerance). Centres of mass are kept. Masses are clipped at 0.

    gravity : GravityModel
    relative_tolerance, payload_tolerance : float ≥ 0 (0.1 = ±10 %)
    rng : numpy.random.Generator — callers use
        ``block_rng(seed, Stream.MASSES, robot_block)``.
    Returns a new GravityModel (the input is unchanged).
    """
    if not isinstance(gravity, GravityModel):
        raise ValueError(f"gravity must be a GravityModel, got {type(gravity).__name__}")
    tol = float(relative_tolerance)
    ptol = tol if payload_tolerance is None else float(payload_tolerance)
    if not (tol >= 0.0 and ptol >= 0.0):
        raise ValueError(f"tolerances must be ≥ 0, got {relative_tolerance!r}, "
                         f"{payload_tolerance!r}")
    if distribution not in ("uniform", "normal"):
        raise ValueError(f"distribution must be 'uniform' or 'normal', got {distribution!r}")
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    n = gravity.model.n_joints
    if distribution == "uniform":
        u = rng.uniform(-1.0, 1.0, n + 1)
        eps = u * np.r_[np.full(n, tol), ptol]
    else:
        eps = rng.standard_normal(n + 1) * np.r_[np.full(n, tol), ptol] / float(k)
    links = [(max(m * (1.0 + e), 0.0), c) for (m, c), e in zip(gravity.links, eps[:n])]
    payload = None
    if gravity.payload is not None:
        payload = (max(gravity.payload[0] * (1.0 + eps[n]), 0.0), gravity.payload[1])
    return dataclasses.replace(gravity, links=tuple(links), payload=payload)


# -- compliance -----------------------------------------------------------------
@dataclass(frozen=True)
class Deflection:
    """Where a compliant arm actually is, for motor positions q_motor.

    q_link : (..., n)        link angles [rad, m]
    tilt : (..., 2)          bearing tilt (t_x, t_y) [rad]; the arm's mounting
                             frame is Rx(t_x)·Ry(t_y) in the rigid one
    torques : (..., n)       drive torques g at the solution [N·m]
    bearing_moments : (..., 2) bearing moments at the solution [N·m]
    iterations : (...,) int  fixed-point passes used (≤ MAX_PASSES)
    residual : (...,)        largest update of the last pass [rad]; the error
                             of the solution is about c·residual, c ≈ |∂g/∂q|/K
                             (~1e-3 for industrial drives)
    """
    q_link: np.ndarray
    tilt: np.ndarray
    torques: np.ndarray
    bearing_moments: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray

    @property
    def converged(self) -> bool:
        """True if every configuration met PASS_TOL within MAX_PASSES passes."""
        return bool(np.all(self.residual < PASS_TOL))


_MEMO_SIZE = 4     # deflections kept per compliance model (measured and validation sets)


@dataclass(frozen=True, eq=False)
class ComplianceModel:
    """Compliant drives and base bearing of an arm under gravity.

    Parameters
    ----------
    gravity : GravityModel
        Masses of the arm this model describes (for a simulated "true" robot,
        see :func:`perturb_masses`).
    drives : mapping joint index (0-based, chain order) → stiffness model or None
        Joints not listed, or None, are rigid.
    bearing_stiffness : float, (2,) or None
        Moment stiffness of the base bearing about x and y [N·m/rad]; one value
        for both axes; None = rigid bearing.

    The equilibrium solved by :meth:`deflect`:
    ``q_link = q_motor − φ(g(q_link, t))``, ``t = −M(q_link, t)/k_b``,
    by fixed-point passes from ``q_link = q_motor, t = 0`` until the largest
    update is below PASS_TOL = 1e-12 rad or MAX_PASSES = 10 passes. The map
    contracts by about |∂g/∂q|/K (~1e-3 for harmonic drives on a PUMA-size
    arm), so 4–5 passes reach 1e-12 rad. Each configuration is solved on its
    own: results do not depend on the batch they are computed in.

    >>> from tolerance.kinematics import KinematicModel
    >>> arm = KinematicModel(np.stack([np.eye(4)] * 2), ["revolute"], [[0, 1, 0]])
    >>> cm = ComplianceModel(GravityModel(arm, [(2.0, (0.5, 0.0, 0.0))]),
    ...                      {0: LinearStiffness(1e4)})
    >>> d = cm.deflect([0.0])
    >>> bool(np.isclose(d.q_link[0], 9.81 / 1e4, rtol=1e-5))   # sags: +y rotation
    True
    """
    gravity: GravityModel
    drives: Mapping = field(default_factory=dict)
    bearing_stiffness: Optional[object] = None
    # The last few deflections, by configurations: what-if studies re-run the
    # same robots (same masses, same motor positions) with other errors δ,
    # which the deflection does not depend on. Not copied by `replace`.
    _memo: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        if not isinstance(self.gravity, GravityModel):
            raise ValueError(f"gravity must be a GravityModel, got "
                             f"{type(self.gravity).__name__}")
        n = self.gravity.model.n_joints
        drives = {}
        for j, s in dict(self.drives or {}).items():
            if not (isinstance(j, (int, np.integer)) and 0 <= int(j) < n):
                raise ValueError(f"drives: joint index must be an integer in 0 … {n - 1} "
                                 f"(0-based, chain order), got {j!r}")
            s = _check_stiffness(s, f"drives[{j}]")
            if s is not None:
                drives[int(j)] = s
        object.__setattr__(self, "drives", dict(sorted(drives.items())))
        kb = self.bearing_stiffness
        if kb is not None:
            kb = np.broadcast_to(np.asarray(kb, dtype=float), (2,)).copy() \
                if np.ndim(kb) <= 1 and np.size(kb) in (1, 2) else None
            if kb is None or not np.all(np.isfinite(kb)) or np.any(kb <= 0.0):
                raise ValueError(f"bearing_stiffness must be a positive number or a pair "
                                 f"(k_x, k_y) [N·m/rad], or None; got "
                                 f"{self.bearing_stiffness!r}")
            kb = tuple(float(v) for v in kb)
        object.__setattr__(self, "bearing_stiffness", kb)

    @property
    def n_joints(self) -> int:
        return self.gravity.model.n_joints

    @property
    def is_rigid(self) -> bool:
        return not self.drives and self.bearing_stiffness is None

    @property
    def linear_compliances(self) -> np.ndarray:
        """Small-torque compliance per joint (n,) [rad/(N·m)], 0 for rigid joints."""
        c = np.zeros(self.n_joints)
        for j, s in self.drives.items():
            c[j] = s.linear_compliance
        return c

    @property
    def bearing_compliance(self) -> np.ndarray:
        """1/k_b about x and y (2,) [rad/(N·m)], zeros for a rigid bearing."""
        if self.bearing_stiffness is None:
            return np.zeros(2)
        return 1.0 / np.asarray(self.bearing_stiffness)

    def perturbed(self, relative_tolerance, *, rng, payload_tolerance=None,
                  distribution="uniform") -> "ComplianceModel":
        """The same drives on an arm whose masses differ by a tolerance
        (:func:`perturb_masses`; rng from ``Stream.MASSES``)."""
        g = perturb_masses(self.gravity, relative_tolerance, rng=rng,
                           payload_tolerance=payload_tolerance, distribution=distribution)
        return dataclasses.replace(self, gravity=g)

    def _phi(self, tau):
        """Drive deflections φ(τ) (P, n) for torques (P, n)."""
        out = np.zeros_like(tau)
        for j, s in self.drives.items():
            out[:, j] = s.deflection(tau[:, j])
        return out

    def deflect(self, q_motor) -> Deflection:
        """Link angles and bearing tilt for motor positions q_motor (..., n).

        Returns a :class:`Deflection`; see the class docstring for the
        equations, the stopping rule and the sign conventions.
        """
        q_motor = _check_q(self.gravity.model, q_motor, "q_motor")
        key = (q_motor.shape, q_motor.tobytes())
        hit = self._memo.get(key)
        if hit is not None:
            return hit
        out = self._deflect(q_motor)
        for a in dataclasses.astuple(out):
            if isinstance(a, np.ndarray):
                a.setflags(write=False)         # shared with later calls
        if len(self._memo) >= _MEMO_SIZE:
            self._memo.pop(next(iter(self._memo)))
        self._memo[key] = out
        return out

    def robot_masses(self, link_masses, payload_masses=None):
        """Lumped point masses (R, n) and centres (R, n, 3) of R arms that
        differ from this one in their masses only, as `GravityModel` lumps
        them (payload into the last link)."""
        g = self.gravity
        n = self.n_joints
        masses = np.array(link_masses, dtype=float).reshape(-1, n)
        coms = np.broadcast_to(g.coms.reshape(n, 3), masses.shape + (3,)).copy()
        if g.payload is not None:
            mp = np.broadcast_to(np.asarray(g.payload[0] if payload_masses is None
                                            else payload_masses, dtype=float),
                                 masses.shape[:1])
            cp = np.asarray(g.payload[1], dtype=float)
            on = mp > 0
            total = masses[:, -1] + mp
            lumped = (masses[:, -1, None] * coms[:, -1] + mp[:, None] * cp) / \
                np.where(on, total, 1.0)[:, None]
            coms[:, -1] = np.where(on[:, None], lumped, coms[:, -1])
            masses[:, -1] = np.where(on, total, masses[:, -1])
        return masses, coms

    def deflect_robots(self, q_motor, link_masses, payload_masses=None) -> Deflection:
        """Deflections of R arms that differ from this one in their masses only.

        q_motor : (R, P, n) motor positions of each arm
        link_masses : (R, n) [kg]; payload_masses : (R,) [kg] or None (this
            model's payload)
        Returns a :class:`Deflection` of leading shape (R, P): robot r's rows
        are what ``deflect`` gives on its own model (`perturb_masses`), to the
        last bit — one compiled loop over all rows, spread over threads.
        """
        q_motor = _check_q(self.gravity.model, q_motor, "q_motor")
        n = self.n_joints
        if q_motor.ndim != 3:
            raise ValueError(f"q_motor must have shape (R, P, {n}), got {q_motor.shape}")
        R_rob, P = q_motor.shape[:2]
        masses, coms = self.robot_masses(link_masses, payload_masses)
        if masses.shape[0] != R_rob:
            raise ValueError(f"link_masses needs one row per robot ({R_rob}), got "
                             f"{masses.shape[0]}")
        if not HAVE_NUMBA or self.is_rigid or R_rob * P == 0:
            return self._deflect_each(q_motor, masses, coms)
        from tolerance.jit import DEFLECT_CALL_WORK, over_rows, rows_per_call
        shapes, axes, prismatic = self.gravity._chain_arrays[:3]
        kind = np.zeros(n, dtype=np.int64)
        hd = np.zeros((n, 7))
        for j, s in self.drives.items():
            if isinstance(s, LinearStiffness):
                kind[j], hd[j, 0] = 1, s.k
            elif isinstance(s, HarmonicDriveStiffness):
                f1 = s.T1 / s.K1
                kind[j] = 2
                hd[j] = (s.T1, s.T2, s.K1, s.K2, s.K3, f1, f1 + (s.T2 - s.T1) / s.K2)
            else:
                return self._deflect_each(q_motor, masses, coms)
        kb = np.zeros(2) if self.bearing_stiffness is None else np.asarray(self.bearing_stiffness)
        qm = np.ascontiguousarray(q_motor)
        q_link, tilt = np.empty((R_rob, P, n)), np.empty((R_rob, P, 2))
        gen, iters = np.empty((R_rob, P, n + 2)), np.empty((R_rob, P), dtype=np.int64)
        resid = np.empty((R_rob, P))
        over_rows(_deflect_robots_nb, R_rob, qm, shapes, axes, prismatic, masses,
                  np.ascontiguousarray(coms), np.asarray(self.gravity.gravity),
                  np.asarray(self.gravity.model.offsets, dtype=float), kind, hd, kb,
                  q_link, tilt, gen, iters, resid, min_rows=max(1, 2048 // max(P, 1)),
                  max_rows=rows_per_call(DEFLECT_CALL_WORK, P))
        return Deflection(q_link, tilt, gen[..., 2:], gen[..., :2], iters, resid)

    def _deflect_each(self, q_motor, masses, coms):
        """`deflect_robots` robot by robot through `_deflect` (numpy, rigid, or
        a stiffness model the compiled loop does not know)."""
        parts = []
        for r in range(q_motor.shape[0]):
            links = tuple((float(m), tuple(c)) for m, c in zip(masses[r], coms[r]))
            g = dataclasses.replace(self.gravity, links=links, payload=None)
            parts.append(dataclasses.replace(self, gravity=g)._deflect(q_motor[r]))
        return Deflection(*(np.stack([getattr(d, f.name) for d in parts])
                            for f in dataclasses.fields(Deflection)))

    def _deflect(self, q_motor) -> Deflection:
        n = self.n_joints
        flat = q_motor.reshape(-1, n)
        P = flat.shape[0]
        q_link = flat.copy()
        tilt = np.zeros((P, 2))
        torques = np.zeros((P, n))
        moments = np.zeros((P, 2))
        iters = np.zeros(P, dtype=int)
        resid = np.zeros(P)
        if self.is_rigid or P == 0:
            gg = self.gravity.generalized_gravity(flat)
            torques[:], moments[:] = gg[:, 2:], gg[:, :2]
            return self._pack(q_motor.shape, q_link, tilt, torques, moments, iters, resid)
        kb = None if self.bearing_stiffness is None else np.asarray(self.bearing_stiffness)
        offsets = self.gravity.model.offsets
        g = np.zeros((P, n + 2))
        active = np.arange(P)
        # Each configuration stops on its own test, so the batch does not matter.
        for it in range(1, MAX_PASSES + 1):
            qq = np.concatenate([tilt[active], q_link[active] + offsets], axis=1)
            g[active] = self.gravity._gravity(qq)
            ga = g[active]
            ql_new = flat[active] - self._phi(ga[:, 2:])
            t_new = -ga[:, :2] / kb if kb is not None else tilt[active]
            change = np.maximum(np.max(np.abs(ql_new - q_link[active]), axis=1),
                                np.max(np.abs(t_new - tilt[active]), axis=1))
            q_link[active], tilt[active] = ql_new, t_new
            iters[active], resid[active] = it, change
            active = active[change >= PASS_TOL]
            if active.size == 0:
                break
        torques[:], moments[:] = g[:, 2:], g[:, :2]
        return self._pack(q_motor.shape, q_link, tilt, torques, moments, iters, resid)

    @staticmethod
    def _pack(shape, q_link, tilt, torques, moments, iters, resid):
        b = shape[:-1]
        return Deflection(q_link.reshape(shape), tilt.reshape(b + (2,)),
                          torques.reshape(shape), moments.reshape(b + (2,)),
                          iters.reshape(b), resid.reshape(b))
