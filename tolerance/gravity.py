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
    def _gravity_one_nb(tx, ty, qq, shapes, axes, prismatic, masses, coms, gvec, G, AX, ORG,
                        FIRST, CQ, SQ):
        """`_gravity_cs_nb` at bearing tilt (tx, ty) and link values with their
        offsets qq (n,), the sines and cosines from libm (CQ, SQ (n,) scratch)."""
        for i in range(qq.shape[0]):
            CQ[i], SQ[i] = np.cos(qq[i]), np.sin(qq[i])
        _gravity_cs_nb(np.cos(tx), np.sin(tx), np.cos(ty), np.sin(ty), qq, CQ, SQ, shapes, axes,
                       prismatic, masses, coms, gvec, G, AX, ORG, FIRST)

    @njit(cache=True, nogil=True)
    def _gravity_cs_nb(cx, sx, cy, sy, qq, CQ, SQ, shapes, axes, prismatic, masses, coms, gvec,
                       G, AX, ORG, FIRST):
        """`_statics` as a function: one compiled copy for the callers whose
        statics are not their hot loop (each inlined copy costs compiling)."""
        _statics(cx, sx, cy, sy, qq, CQ, SQ, shapes, axes, prismatic, masses, coms, gvec,
                 G, AX, ORG, FIRST)

    @njit(cache=True, nogil=True, inline="always")
    def _statics(cx, sx, cy, sy, qq, CQ, SQ, shapes, axes, prismatic, masses, coms, gvec,
                 G, AX, ORG, FIRST):
        """Point-mass statics of one configuration: bearing tilt (tx, ty) by its
        cosines and sines (cx, sx, cy, sy), link values with their offsets qq
        (n,) and their cosines and sines CQ, SQ (revolute joints); G (n + 2,)
        ← [M_x, M_y, τ]. Callers give the sines and cosines so that the drives'
        fixed point can carry them from pass to pass (`compliance`). The
        torque of a joint is −(a × (S − M·o))·g for a revolute joint (a, o its
        axis and origin, M the mass beyond it, S that mass's first moment) and
        −M·(a·g) for a prismatic one; the bearing joints (about x, then the
        tilted y, at the mounting origin) carry all of it. The frame is carried
        in scalars (no stores per joint but the axes, origins and first moments
        the backward sweep needs: AX, ORG (3·(n + 2),), FIRST (3·n,) scratch),
        so one configuration costs a few hundred ns; every caller runs these
        same products in the same order, so the same bits. Inlined into the
        drives' passes (a call with its dozen arrays cost a third of them)."""
        n = axes.shape[0]
        R00, R01, R02 = cy, 0.0, sy
        R10, R11, R12 = sx * sy, cx, -sx * cy
        R20, R21, R22 = -cx * sy, sx, cx * cy
        t0, t1, t2 = 0.0, 0.0, 0.0
        AX[0], AX[1], AX[2] = 1.0, 0.0, 0.0
        AX[3], AX[4], AX[5] = 0.0, cx, sx
        for k in range(6):
            ORG[k] = 0.0
        for i in range(n):
            S00, S01, S02, S03 = shapes[i, 0, 0], shapes[i, 0, 1], shapes[i, 0, 2], shapes[i, 0, 3]
            S10, S11, S12, S13 = shapes[i, 1, 0], shapes[i, 1, 1], shapes[i, 1, 2], shapes[i, 1, 3]
            S20, S21, S22, S23 = shapes[i, 2, 0], shapes[i, 2, 1], shapes[i, 2, 2], shapes[i, 2, 3]
            b0, b1, b2 = axes[i, 0], axes[i, 1], axes[i, 2]
            th = qq[i]
            N00 = R00 * S00 + R01 * S10 + R02 * S20
            N01 = R00 * S01 + R01 * S11 + R02 * S21
            N02 = R00 * S02 + R01 * S12 + R02 * S22
            o0 = t0 + R00 * S03 + R01 * S13 + R02 * S23
            N10 = R10 * S00 + R11 * S10 + R12 * S20
            N11 = R10 * S01 + R11 * S11 + R12 * S21
            N12 = R10 * S02 + R11 * S12 + R12 * S22
            o1 = t1 + R10 * S03 + R11 * S13 + R12 * S23
            N20 = R20 * S00 + R21 * S10 + R22 * S20
            N21 = R20 * S01 + R21 * S11 + R22 * S21
            N22 = R20 * S02 + R21 * S12 + R22 * S22
            o2 = t2 + R20 * S03 + R21 * S13 + R22 * S23
            a0 = N00 * b0 + N01 * b1 + N02 * b2
            a1 = N10 * b0 + N11 * b1 + N12 * b2
            a2 = N20 * b0 + N21 * b1 + N22 * b2
            k = 3 * (i + 2)
            AX[k], AX[k + 1], AX[k + 2] = a0, a1, a2
            ORG[k], ORG[k + 1], ORG[k + 2] = o0, o1, o2
            if prismatic[i]:
                t0, t1, t2 = o0 + a0 * th, o1 + a1 * th, o2 + a2 * th
                R00, R01, R02 = N00, N01, N02
                R10, R11, R12 = N10, N11, N12
                R20, R21, R22 = N20, N21, N22
            elif b0 == 0.0 and b1 == 0.0:
                # about the local ±z (every DH joint): J·N = N·Rz(±θ), two columns mix
                sz = SQ[i] * b2
                cq = CQ[i]
                R00, R01, R02 = N00 * cq + N01 * sz, N01 * cq - N00 * sz, N02
                R10, R11, R12 = N10 * cq + N11 * sz, N11 * cq - N10 * sz, N12
                R20, R21, R22 = N20 * cq + N21 * sz, N21 * cq - N20 * sz, N22
                t0, t1, t2 = o0, o1, o2
            elif b1 == 0.0 and b2 == 0.0:
                sx_ = SQ[i] * b0                                   # local ±x
                cq = CQ[i]
                R00, R01, R02 = N00, N01 * cq + N02 * sx_, N02 * cq - N01 * sx_
                R10, R11, R12 = N10, N11 * cq + N12 * sx_, N12 * cq - N11 * sx_
                R20, R21, R22 = N20, N21 * cq + N22 * sx_, N22 * cq - N21 * sx_
                t0, t1, t2 = o0, o1, o2
            elif b0 == 0.0 and b2 == 0.0:
                sy_ = SQ[i] * b1                                   # local ±y
                cq = CQ[i]
                R00, R01, R02 = N00 * cq - N02 * sy_, N01, N00 * sy_ + N02 * cq
                R10, R11, R12 = N10 * cq - N12 * sy_, N11, N10 * sy_ + N12 * cq
                R20, R21, R22 = N20 * cq - N22 * sy_, N21, N20 * sy_ + N22 * cq
                t0, t1, t2 = o0, o1, o2
            else:
                cq, sq = CQ[i], SQ[i]
                v = 1.0 - cq
                J00, J01, J02 = cq + a0 * a0 * v, a0 * a1 * v - a2 * sq, a0 * a2 * v + a1 * sq
                J10, J11, J12 = a1 * a0 * v + a2 * sq, cq + a1 * a1 * v, a1 * a2 * v - a0 * sq
                J20, J21, J22 = a2 * a0 * v - a1 * sq, a2 * a1 * v + a0 * sq, cq + a2 * a2 * v
                R00 = J00 * N00 + J01 * N10 + J02 * N20
                R10 = J10 * N00 + J11 * N10 + J12 * N20
                R20 = J20 * N00 + J21 * N10 + J22 * N20
                R01 = J00 * N01 + J01 * N11 + J02 * N21
                R11 = J10 * N01 + J11 * N11 + J12 * N21
                R21 = J20 * N01 + J21 * N11 + J22 * N21
                R02 = J00 * N02 + J01 * N12 + J02 * N22
                R12 = J10 * N02 + J11 * N12 + J12 * N22
                R22 = J20 * N02 + J21 * N12 + J22 * N22
                t0, t1, t2 = o0, o1, o2
            m_i = masses[i]
            c0, c1, c2 = coms[i, 0], coms[i, 1], coms[i, 2]
            FIRST[3 * i] = m_i * (t0 + R00 * c0 + R01 * c1 + R02 * c2)
            FIRST[3 * i + 1] = m_i * (t1 + R10 * c0 + R11 * c1 + R12 * c2)
            FIRST[3 * i + 2] = m_i * (t2 + R20 * c0 + R21 * c1 + R22 * c2)
        g0, g1, g2 = gvec[0], gvec[1], gvec[2]
        Sx, Sy, Sz, Mb = 0.0, 0.0, 0.0, 0.0
        for j in range(n + 1, -1, -1):
            k = 3 * j
            if j >= 2:
                Sx += FIRST[k - 6]
                Sy += FIRST[k - 5]
                Sz += FIRST[k - 4]
                Mb += masses[j - 2]
            if j >= 2 and prismatic[j - 2]:
                G[j] = 0.0 - Mb * (AX[k] * g0 + AX[k + 1] * g1 + AX[k + 2] * g2)
            else:
                lx = Sx - Mb * ORG[k]
                ly = Sy - Mb * ORG[k + 1]
                lz = Sz - Mb * ORG[k + 2]
                cx_ = AX[k + 1] * lz - AX[k + 2] * ly
                cy_ = AX[k + 2] * lx - AX[k] * lz
                cz_ = AX[k] * ly - AX[k + 1] * lx
                G[j] = 0.0 - (cx_ * g0 + cy_ * g1 + cz_ * g2)

    @njit(cache=True, nogil=True)
    def _gravity_nb(qq, chain, gvec, out):
        """[M_x, M_y, τ] row by row (`_gravity_one_nb`) for rows qq =
        [t_x, t_y, q + offsets]."""
        shapes, axes, prismatic, masses, coms = chain
        n = axes.shape[0]
        AX = np.empty(3 * (n + 2))
        ORG = np.empty(3 * (n + 2))
        FIRST = np.empty(3 * n)
        CQ, SQ = np.empty(n), np.empty(n)
        for k in range(qq.shape[0]):
            _gravity_one_nb(qq[k, 0], qq[k, 1], qq[k, 2:], shapes, axes, prismatic, masses, coms,
                            gvec, out[k], AX, ORG, FIRST, CQ, SQ)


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
