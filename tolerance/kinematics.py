"""Kinematic model of a serial arm with the six-parameter error model.

Chain (DOMAIN.md §1–2, seed eq. 6): for n joints and n+1 shape transforms

    T_base_tool = As_0·E(δ_0) · J_1(q_1) · As_1·E(δ_1) · … · J_n(q_n) · As_n·E(δ_n)

with E(δ) = Trans(δa,δb,δc)·Rx(δα)·Ry(δβ)·Rz(δγ) acting on the right of its
shape transform, δ ordered [δα, δβ, δγ, δa, δb, δc], transform by transform,
base first. J_i is a rotation by (q_i + offset_i) about the joint's unit axis,
or a translation (q_i + offset_i)·axis for a prismatic joint. Values are SI.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .jit import HAVE_NUMBA
from .transforms import (PARAM_KINDS, axis_rotation, error_transform, homogeneous,
                         pose_from_xyz_rpy, rot_x, rot_y, rot_z, shape_transform, trans)
from .urdf import read_urdf_chain

__all__ = ["KinematicModel", "pose_from_xyz_rpy", "PARAM_KINDS"]

JOINT_TYPES = ("revolute", "continuous", "prismatic")
_EX, _EY, _EZ = np.eye(3)
# Robot-poses from which tool_pose, tool_position and error_jacobian run the
# compiled chain (when numba imports): the problem decides, never a cache.
COMPILED_MIN = 4096
BACKENDS = ("numpy", "numba")


def _as_pose(T, what):
    if T is None:
        return np.eye(4)
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"{what} must be a 4×4 homogeneous transform, got shape {T.shape}")
    return T


def _dh_table(d, a, alpha, offset, joint_types):
    """Checked columns of a DH/MDH table and its prismatic mask."""
    d, a, alpha = (np.atleast_1d(np.asarray(x, dtype=float)) for x in (d, a, alpha))
    n = d.size
    if a.size != n or alpha.size != n:
        raise ValueError(f"d, a and alpha must have one entry per joint, got "
                         f"{d.size}, {a.size}, {alpha.size}")
    offset = np.zeros(n) if offset is None else np.asarray(offset, float).reshape(n)
    joint_types = list(joint_types or ["revolute"] * n)
    pris = np.array([t == "prismatic" for t in joint_types], dtype=bool)
    return d, a, alpha, offset, joint_types, pris


def _grid(q, deltas):
    """The broadcast batch of (q, δ) as S robots × P poses: the leading axes
    along which δ varies are the robots, the trailing ones along which it does
    not are the poses. Returns (batch shape, δ (S, n_params), q (P, n) when
    shared by the robots or (S, P, n))."""
    B = np.broadcast_shapes(q.shape[:-1], deltas.shape[:-1])
    db = np.broadcast_to(deltas, B + deltas.shape[-1:])
    qb = np.broadcast_to(q, B + q.shape[-1:])
    k = len(B)
    while k and (B[k - 1] == 1 or db.strides[k - 1] == 0):
        k -= 1
    S = int(np.prod(B[:k], dtype=np.int64))
    d2 = db[(slice(None),) * k + (0,) * (len(B) - k)].reshape(S, -1)
    if all(B[j] == 1 or qb.strides[j] == 0 for j in range(k)):
        return B, d2, qb[(0,) * k].reshape(-1, q.shape[-1])
    return B, d2, qb.reshape(S, -1, q.shape[-1])


def _cross(a, b):
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], -1)


def _mv(R, v):
    """R (..., 3, 3) times v (..., 3), written out so that each result is
    bit-identical whatever the batch it is computed in."""
    return (R[..., :, 0] * v[..., None, 0] + R[..., :, 1] * v[..., None, 1]
            + R[..., :, 2] * v[..., None, 2])


class KinematicModel:
    """Nominal serial chain plus the configuration-independent error model.

    Parameters
    ----------
    shapes : ndarray (n+1, 4, 4)
        Nominal shape transforms As_0 … As_n (As_0 from the mounting frame to
        joint 1, As_n from joint n's frame to the tool point).
    joint_types : sequence of 'revolute' | 'continuous' | 'prismatic'
    axes : ndarray (n, 3)
        Joint axes in their joint frames (normalised here).
    offsets : ndarray (n,), optional
        Zero offsets added to the joint variables [rad or m].
    limits : ndarray (n, 2), optional
        Joint limits [rad or m]; revolute and continuous default to ±π.
    """

    def __init__(self, shapes, joint_types, axes=None, *, offsets=None, limits=None,
                 joint_names=None, aliases=None, convention="shape", urdf=None,
                 link_frames=None):
        shapes = np.array(shapes, dtype=float)
        if shapes.ndim != 3 or shapes.shape[1:] != (4, 4) or shapes.shape[0] < 2:
            raise ValueError(f"shapes must have shape (n+1, 4, 4) with n ≥ 1, got {shapes.shape}")
        n = shapes.shape[0] - 1
        joint_types = tuple(joint_types)
        if len(joint_types) != n:
            raise ValueError(f"{n} joints need {n} joint types, got {len(joint_types)}")
        for t in joint_types:
            if t not in JOINT_TYPES:
                raise ValueError(f"joint type must be one of {JOINT_TYPES}, got {t!r}")
        axes = np.tile(_EZ, (n, 1)) if axes is None else np.array(axes, dtype=float)
        if axes.shape != (n, 3):
            raise ValueError(f"axes must have shape ({n}, 3), got {axes.shape}")
        norms = np.linalg.norm(axes, axis=1)
        if np.any(norms < 1e-12):
            raise ValueError("joint axes must not be zero")
        self.shapes = shapes
        self.joint_types = joint_types
        self.axes = axes / norms[:, None]
        self.offsets = np.zeros(n) if offsets is None else np.array(offsets, float).reshape(n)
        if limits is None:
            limits = [(-np.pi, np.pi) if t != "prismatic" else (-np.inf, np.inf)
                      for t in joint_types]
        self.limits = np.array(limits, dtype=float).reshape(n, 2)
        if np.any(self.limits[:, 0] > self.limits[:, 1]):
            raise ValueError("joint limits must satisfy lower ≤ upper")
        self.joint_names = tuple(joint_names) if joint_names is not None else \
            tuple(f"J{i + 1}" for i in range(n))
        if len(self.joint_names) != n:
            raise ValueError(f"{n} joints need {n} joint names, got {len(self.joint_names)}")
        self.transform_names = tuple(["base"] + [f"link{i}" for i in range(1, n)] + ["tool"])
        self.aliases = dict(aliases or {})
        self.param_names = [f"{t}.{p}" for t in self.transform_names for p in PARAM_KINDS]
        self.convention = convention
        self.urdf = urdf  # (path, base, tip) for URDF-built models
        self.prismatic = np.array([t == "prismatic" for t in joint_types])
        # Pose of link i's own frame (where a design gives its centre of mass)
        # in joint i's frame: a DH row for dh, the joint frame otherwise.
        self.link_frames = np.tile(np.eye(4), (n, 1, 1)) if link_frames is None \
            else np.array(link_frames, dtype=float).reshape(n, 4, 4)

    # -- basic facts -------------------------------------------------------
    @property
    def n_joints(self) -> int:
        return self.shapes.shape[0] - 1

    @property
    def n_params(self) -> int:
        return 6 * (self.n_joints + 1)

    @property
    def n_revolute(self) -> int:
        return int(np.sum(~self.prismatic))

    @property
    def n_prismatic(self) -> int:
        return int(np.sum(self.prismatic))

    def transform_index(self, name: str) -> int:
        """Index of a transform by its name or alias."""
        name = self.aliases.get(name, name)
        try:
            return self.transform_names.index(name)
        except ValueError:
            raise ValueError(f"unknown transform {name!r}; expected one of "
                             f"{', '.join(self.transform_names)}") from None

    def characteristic_length(self) -> float:
        """Sum of the nominal link translations [m]: the scale of angles."""
        return float(np.sum(np.linalg.norm(self.shapes[:, :3, 3], axis=1))) or 1.0

    # -- constructors ------------------------------------------------------
    @classmethod
    def from_shape(cls, links, *, joint_types=None, limits=None, joint_names=None,
                   base=None, tool=None):
        """The seed's shape notation: As_i = Trans(a,b,c)·Rx(α)·Ry(β)·Rz(γ),
        joints Rz(θ) (Tz for prismatic). links : (n+1, 6) [a, b, c, α, β, γ]."""
        links = np.asarray(links, dtype=float)
        if links.ndim != 2 or links.shape[1] != 6 or links.shape[0] < 2:
            raise ValueError(f"links must have shape (n+1, 6), got {links.shape}")
        shapes = shape_transform(*links.T[:3], *links.T[3:])
        shapes[0] = _as_pose(base, "base") @ shapes[0]
        shapes[-1] = shapes[-1] @ _as_pose(tool, "tool")
        n = links.shape[0] - 1
        return cls(shapes, joint_types or ["revolute"] * n, None, limits=limits,
                   joint_names=joint_names, convention="shape")

    @classmethod
    def from_dh(cls, d, a, alpha, *, offset=None, joint_types=None, limits=None,
                joint_names=None, base=None, tool=None):
        """Standard DH, row i = Rz(θ_i)·Tz(d_i)·Tx(a_i)·Rx(α_i).

        As_0 = base, As_i = Tz(d_i)·Tx(a_i)·Rx(α_i), As_n = row n · tool. A
        revolute joint's offset is added to its variable; a prismatic joint's
        θ (its `offset`) is constant and joins the shape transform after it.
        """
        d, a, alpha, offset, joint_types, pris = _dh_table(d, a, alpha, offset, joint_types)
        rows = trans(a, 0.0, d) @ homogeneous(rot_x(alpha), np.zeros(3))
        rows[pris] = homogeneous(rot_z(offset[pris]), np.zeros(3)) @ rows[pris]
        shapes = np.concatenate([_as_pose(base, "base")[None], rows])
        shapes[-1] = shapes[-1] @ _as_pose(tool, "tool")
        return cls(shapes, joint_types, None, offsets=np.where(pris, 0.0, offset),
                   limits=limits, joint_names=joint_names, convention="dh", link_frames=rows)

    @classmethod
    def from_mdh(cls, d, a, alpha, *, offset=None, joint_types=None, limits=None,
                 joint_names=None, base=None, tool=None):
        """Modified DH (Craig), row i = Rx(α_{i-1})·Tx(a_{i-1})·Rz(θ_i)·Tz(d_i);
        entry i of `a` and `alpha` holds a_{i-1}, α_{i-1} as Craig writes them.

        As_0 = base·Rx(α_0)·Tx(a_0), As_i = Tz(d_i)·Rx(α_i)·Tx(a_i),
        As_n = Tz(d_n)·tool.
        """
        d, a, alpha, offset, joint_types, pris = _dh_table(d, a, alpha, offset, joint_types)
        n = d.size
        rx_tx = homogeneous(rot_x(alpha), np.zeros(3)) @ trans(a, 0.0, 0.0)   # (n, 4, 4)
        tz = trans(0.0, 0.0, d)
        tz[pris] = homogeneous(rot_z(offset[pris]), np.zeros(3)) @ tz[pris]
        shapes = np.empty((n + 1, 4, 4))
        shapes[0] = _as_pose(base, "base") @ rx_tx[0]
        shapes[1:n] = tz[:-1] @ rx_tx[1:]
        shapes[n] = tz[-1] @ _as_pose(tool, "tool")
        return cls(shapes, joint_types, None, offsets=np.where(pris, 0.0, offset),
                   limits=limits, joint_names=joint_names, convention="mdh")

    @classmethod
    def from_urdf(cls, path, *, base=None, tip=None, tool=None, mount=None):
        """Chain of a URDF file from link `base` to link `tip`; the errors act
        in the joint frames as the URDF writes them.

        tool : pose of the tool point in the tip frame; mount : pose of the
        base link in the mounting frame (both 4×4, default identity).
        """
        chain = read_urdf_chain(path, base=base, tip=tip)
        shapes = chain.shapes.copy()
        shapes[0] = _as_pose(mount, "mount") @ shapes[0]
        shapes[-1] = shapes[-1] @ _as_pose(tool, "tool")
        # every link of the chain names the transform it is rigid with, fixed-joint
        # links (tool0, flange) included
        names = ["base"] + [f"link{i}" for i in range(1, len(chain.joint_types))] + ["tool"]
        aliases = {link: name for name, group in zip(names, chain.link_groups) for link in group
                   if link not in names}     # a link named 'tool' elsewhere: the canonical wins
        model = cls(shapes, chain.joint_types, chain.axes, limits=chain.limits,
                    joint_names=chain.joint_names, aliases=aliases, convention="urdf",
                    urdf=(str(Path(path)), chain.base, chain.tip))
        model.link_groups = chain.link_groups
        return model

    # -- kinematics --------------------------------------------------------
    def _check_q(self, q):
        q = np.asarray(q, dtype=float)
        if q.shape[-1:] != (self.n_joints,):
            raise ValueError(f"q must have shape (..., {self.n_joints}), got {q.shape}")
        return q

    def _check_deltas(self, deltas):
        if deltas is None:
            return np.zeros(self.n_params)
        deltas = np.asarray(deltas, dtype=float)
        if deltas.shape[-1:] != (self.n_params,):
            raise ValueError(f"deltas must have shape (..., {self.n_params}), got {deltas.shape}")
        return deltas

    def joint_transforms(self, q):
        """J_i(q_i), shape (..., n, 4, 4)."""
        q = self._check_q(q) + self.offsets
        out = np.zeros(q.shape + (4, 4))
        out[..., :, :, :] = np.eye(4)
        for i in range(self.n_joints):
            if self.prismatic[i]:
                out[..., i, :3, 3] = q[..., i, None] * self.axes[i]
            else:
                out[..., i, :3, :3] = axis_rotation(self.axes[i], q[..., i])
        return out

    def link_transforms(self, deltas=None):
        """As_i·E(δ_i), shape (..., n+1, 4, 4)."""
        d = self._check_deltas(deltas).reshape(self._check_deltas(deltas).shape[:-1]
                                              + (self.n_joints + 1, 6))
        return self.shapes @ error_transform(d)

    def _compiled(self, q, deltas, backend):
        """(batch shape, δ (S, n_params), q) when the compiled chain is to run."""
        if backend not in (None, *BACKENDS):
            raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
        if backend == "numpy" or not HAVE_NUMBA:
            if backend == "numba":
                raise ValueError("backend 'numba' requested but numba is not importable")
            return None
        size = int(np.prod(np.broadcast_shapes(q.shape[:-1], deltas.shape[:-1]), dtype=np.int64))
        if backend is None and size < COMPILED_MIN:
            return None
        return _grid(q, deltas)

    def _grid_poses(self, q, deltas, backend, poses):
        grid = self._compiled(q, deltas, backend)
        if grid is None:
            return None
        from .kernels import ChainKernel
        B, d2, qq = grid
        out = ChainKernel(self, backend="numba").grid_poses(qq, d2, poses)
        return out.reshape(B + out.shape[2:])

    def tool_pose(self, q, deltas=None, *, backend=None):
        """T_base_tool, shape (..., 4, 4); q (..., n) [rad, m], deltas (..., n_params).

        backend : None (the compiled chain from COMPILED_MIN robot-poses on,
            where numba imports; numpy below), "numpy" (the reference) or "numba".
        """
        q = self._check_q(q)
        fast = self._grid_poses(q, self._check_deltas(deltas), backend, True)
        if fast is not None:
            return fast
        M = self.link_transforms(deltas)
        J = self.joint_transforms(q)
        T = M[..., 0, :, :]
        for i in range(self.n_joints):
            T = T @ J[..., i, :, :] @ M[..., i + 1, :, :]
        return T

    def tool_position(self, q, deltas=None, *, backend=None):
        """Tool point in the mounting frame, shape (..., 3) [m] (backend as
        in `tool_pose`)."""
        q = self._check_q(q)
        fast = self._grid_poses(q, self._check_deltas(deltas), backend, False)
        if fast is not None:
            return fast
        return self.tool_pose(q, deltas, backend="numpy")[..., :3, 3]

    def _frames(self, q, deltas):
        """F_i (pose of the end of As_i, before E_i), the tool pose, and E's factors."""
        q = self._check_q(q)
        deltas = self._check_deltas(deltas)
        d = deltas.reshape(deltas.shape[:-1] + (self.n_joints + 1, 6))
        J = self.joint_transforms(q)
        Rx, Ry, Rz = rot_x(d[..., 0]), rot_y(d[..., 1]), rot_z(d[..., 2])
        E = homogeneous(Rx @ Ry @ Rz, d[..., 3:])
        T = np.eye(4)
        F = []
        for i in range(self.n_joints + 1):
            Fi = T @ self.shapes[i]
            F.append(Fi)
            T = Fi @ E[..., i, :, :]
            if i < self.n_joints:
                T = T @ J[..., i, :, :]
        return F, T, d, Rx, Ry

    def error_jacobian(self, q, deltas=None, pose=False, *, backend=None):
        """∂p/∂δ at δ (exact at any δ, not only at 0), in the mounting frame.

        q : (..., n) [rad, m]; deltas : (..., n_params) or None (δ = 0).
        Returns (..., 3, n_params) [m/rad | m/m]; with pose=True (..., 6, n_params):
        rows 3–5 are the base-frame rotation ω_k with ∂R/∂δ_k · Rᵀ = [ω_k]×.
        backend as in `tool_pose` (compiled: `chain.error_jacobians`).

        With p = p_F + R_F (t + Rx Ry Rz r) and w = Rx Ry Rz r = R_Fᵀ(p − p_F) − t:
        ∂p/∂t = R_F, ∂p/∂α = R_F (e_x × w), ∂p/∂β = R_F Rx (e_y × Rxᵀ w),
        ∂p/∂γ = R_F Rx Ry (e_z × (Rx Ry)ᵀ w).
        """
        grid = self._compiled(self._check_q(q), self._check_deltas(deltas), backend)
        if grid is not None:
            from .chain import error_jacobians
            B, d2, qq = grid
            Jd = error_jacobians(self, qq, d2, pose=pose)
            return Jd.reshape(B + Jd.shape[-2:])
        F, T, d, Rx, Ry = self._frames(q, deltas)
        p = T[..., :3, 3]
        batch = np.broadcast_shapes(p.shape[:-1], d.shape[:-2])
        Jac = np.zeros(batch + ((6 if pose else 3), self.n_params))
        for i, Fi in enumerate(F):
            RF = Fi[..., :3, :3]
            rx, rxy = Rx[..., i, :, :], Rx[..., i, :, :] @ Ry[..., i, :, :]
            w = _mv(np.swapaxes(RF, -1, -2), p - Fi[..., :3, 3]) - d[..., i, 3:]
            RFx, RFxy = RF @ rx, RF @ rxy
            j = 6 * i
            Jac[..., :3, j] = _mv(RF, _cross(_EX, w))
            Jac[..., :3, j + 1] = _mv(RFx, _cross(_EY, _mv(np.swapaxes(rx, -1, -2), w)))
            Jac[..., :3, j + 2] = _mv(RFxy, _cross(_EZ, _mv(np.swapaxes(rxy, -1, -2), w)))
            Jac[..., :3, j + 3:j + 6] = RF
            if pose:
                Jac[..., 3:, j] = RF[..., :, 0]
                Jac[..., 3:, j + 1] = RFx[..., :, 1]
                Jac[..., 3:, j + 2] = RFxy[..., :, 2]
        return Jac

    def joint_jacobian(self, q, deltas=None, *, backend=None):
        """∂p/∂q of the tool point, (..., 3, n) [m/rad | m/m], mounting frame:
        ``a_j × (p − o_j)`` for a revolute joint, ``a_j`` for a prismatic one
        (a_j, o_j the joint's axis and origin in the mounting frame).
        backend as in `tool_pose` (compiled: `chain.joint_jacobians`, equal
        to this numpy reference to rounding, its running product formed in
        another order)."""
        q = self._check_q(q)
        deltas = self._check_deltas(deltas)
        grid = self._compiled(q, deltas, backend)
        if grid is not None:
            from .chain import joint_jacobians
            B, d2, qq = grid
            Jq = joint_jacobians(self, qq, d2)
            return Jq.reshape(B + Jq.shape[-2:])
        M = self.link_transforms(deltas)
        J = self.joint_transforms(q)
        T = M[..., 0, :, :]
        axes, origins = [], []
        for i in range(self.n_joints):
            axes.append(_mv(T[..., :3, :3], self.axes[i]))
            origins.append(T[..., :3, 3])
            T = T @ J[..., i, :, :] @ M[..., i + 1, :, :]
        p = T[..., :3, 3]
        cols = [a if self.prismatic[i] else _cross(a, p - o)
                for i, (a, o) in enumerate(zip(axes, origins))]
        return np.stack(np.broadcast_arrays(*cols), axis=-1)

    # -- hot path: many robots at the same poses -----------------------------
    def positions(self, q, deltas):
        """Tool positions of S robots at P poses, shape (S, P, 3) [m].

        q : (P, n); deltas : (S, n_params). Evaluated from the tool backwards,
        one affine map of a 3-vector per factor, element by element, so a
        robot's result does not depend on how many robots share the call.
        """
        q = np.atleast_2d(self._check_q(q))
        deltas = np.atleast_2d(self._check_deltas(deltas))
        M = self.link_transforms(deltas)                 # (S, n+1, 4, 4)
        J = self.joint_transforms(q)                     # (P, n, 4, 4)
        v = M[:, None, -1, :3, 3]                        # (S, 1, 3)
        for i in range(self.n_joints - 1, -1, -1):
            v = _mv(J[None, :, i, :3, :3], v) + J[None, :, i, :3, 3]
            v = _mv(M[:, None, i, :3, :3], v) + M[:, None, i, :3, 3]
        return v
