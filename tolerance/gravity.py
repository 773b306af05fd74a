"""Static joint torques and base-bearing moments of an arm under gravity and
payload (DOMAIN.md §5): :class:`GravityModel`, computed by Pinocchio
(``pin.computeGeneralizedGravity``) on a ``pin.Model`` built here from the
chain's shape transforms, with a compiled point-mass twin of the same
statics; :func:`perturb_masses` for arms whose masses differ by a tolerance.

Sign conventions (verified in ``tests/unit/test_compliance.py``): ``g(q) =
∂V/∂q`` with ``V = −Σ m·g_vec·r_com``, the torque the drive must *supply* to
hold the arm still (Pinocchio's ``τ = M·a + C·v + g``). The base bearing is
two passive revolute joints about x and y at the mounting origin, placed
before ``As_0``; their generalized gravity is the moment the bearing
supplies, ``M = Σ m_i·(g_vec × r_com,i)``. A vertical first axis carries no
gravity torque.

Frames: the robot's mounting frame unless a name says otherwise; a link's
centre of mass is in the frame of the joint that moves it, *after* the joint
motion, the payload's in the frame of the last joint. The model uses the
chain it is given (the nominal one by default; the configuration-independent
errors ``δ`` change the torques only to second order, but ``deltas=`` builds
it on an actual geometry if wanted).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import pinocchio as pin

from .jit import HAVE_NUMBA, njit
from .kinematics import KinematicModel
from .transforms import error_transform

__all__ = ["GravityModel", "perturb_masses", "STANDARD_GRAVITY"]

STANDARD_GRAVITY = (0.0, 0.0, -9.81)   # [m/s²] along −z of the mounting frame
_POINT_INERTIA = 1e-9                  # [kg·m²] rotational inertia of the point masses
_AXES = {(1.0, 0.0, 0.0): ("RX", "PX"), (0.0, 1.0, 0.0): ("RY", "PY"),
         (0.0, 0.0, 1.0): ("RZ", "PZ")}


def _check_q(model, q, what="q"):
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (model.n_joints,):
        raise ValueError(f"{what} must have shape (..., {model.n_joints}), got {q.shape}")
    return q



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
