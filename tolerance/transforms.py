"""Homogeneous transforms as pure array functions (SI, radians).

All functions broadcast over leading dimensions: ``(..., 4, 4)``.
"""
from __future__ import annotations

import numpy as np

PARAM_KINDS = ("dalpha", "dbeta", "dgamma", "da", "db", "dc")


def rot_x(a):
    """Rotation about x, shape (..., 3, 3).

    >>> np.round(rot_x(np.pi / 2) @ [0, 1, 0], 12)
    array([0., 0., 1.])
    """
    a = np.asarray(a, dtype=float)
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(a), np.zeros_like(a)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1),
                     np.stack([z, s, c], -1)], -2)


def rot_y(b):
    b = np.asarray(b, dtype=float)
    c, s = np.cos(b), np.sin(b)
    o, z = np.ones_like(b), np.zeros_like(b)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1),
                     np.stack([-s, z, c], -1)], -2)


def rot_z(g):
    g = np.asarray(g, dtype=float)
    c, s = np.cos(g), np.sin(g)
    o, z = np.ones_like(g), np.zeros_like(g)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1),
                     np.stack([z, z, o], -1)], -2)


def homogeneous(R, t):
    """Stack R (..., 3, 3) and t (..., 3) into (..., 4, 4)."""
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def trans(x, y, z):
    return homogeneous(np.eye(3), np.stack(np.broadcast_arrays(
        np.asarray(x, float), np.asarray(y, float), np.asarray(z, float)), -1))


def shape_transform(a, b, c, alpha, beta, gamma):
    """The seed's shape matrix As = Trans(a,b,c)·Rx(α)·Ry(β)·Rz(γ), (..., 4, 4).

    >>> T = shape_transform(1, 2, 3, 0, 0, np.pi / 2)
    >>> np.round(T[:3, 3], 12), np.round(T[:3, 0], 12)
    (array([1., 2., 3.]), array([0., 1., 0.]))
    """
    R = rot_x(alpha) @ rot_y(beta) @ rot_z(gamma)
    t = np.stack(np.broadcast_arrays(np.asarray(a, float), np.asarray(b, float),
                                     np.asarray(c, float)), -1)
    return homogeneous(R, t)


def error_transform(delta):
    """E(δ) = Trans(δa,δb,δc)·Rx(δα)·Ry(δβ)·Rz(δγ) for δ = [δα,δβ,δγ,δa,δb,δc].

    delta : (..., 6)  [rad, m]  →  (..., 4, 4)
    """
    delta = np.asarray(delta, dtype=float)
    return shape_transform(delta[..., 3], delta[..., 4], delta[..., 5],
                           delta[..., 0], delta[..., 1], delta[..., 2])


def rpy_matrix(rpy):
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    rpy = np.asarray(rpy, dtype=float)
    return rot_z(rpy[..., 2]) @ rot_y(rpy[..., 1]) @ rot_x(rpy[..., 0])


def pose_from_xyz_rpy(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)):
    """4×4 pose from a translation [m] and URDF roll-pitch-yaw [rad].

    >>> pose_from_xyz_rpy([0, 0, 1], [0, 0, 0])[:3, 3]
    array([0., 0., 1.])
    """
    return homogeneous(rpy_matrix(rpy), np.asarray(xyz, dtype=float))


def axis_rotation(axis, q):
    """Rotation by q about the unit axis (Rodrigues), shape q.shape + (3, 3)."""
    axis = np.asarray(axis, dtype=float)
    q = np.asarray(q, dtype=float)
    x, y, z = axis
    c, s = np.cos(q), np.sin(q)
    v = 1.0 - c
    return np.stack([
        np.stack([c + x * x * v, x * y * v - z * s, x * z * v + y * s], -1),
        np.stack([y * x * v + z * s, c + y * y * v, y * z * v - x * s], -1),
        np.stack([z * x * v - y * s, z * y * v + x * s, c + z * z * v], -1)], -2)


def inverse(T):
    """Inverse of rigid transforms (..., 4, 4)."""
    R = T[..., :3, :3]
    Rt = np.swapaxes(R, -1, -2)
    return homogeneous(Rt, -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3]))


def rotation_log(R):
    """Rotation vector (axis·angle) of R (..., 3, 3), robust near 0 and π."""
    R = np.asarray(R, dtype=float)
    cos = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], -1)
    s = np.sin(angle)
    small = s < 1e-6
    scale = np.where(small, 0.5 + angle**2 / 12.0, angle / (2.0 * np.where(small, 1.0, s)))
    out = w * scale[..., None]
    near_pi = (angle > np.pi - 1e-3)
    if np.any(near_pi):
        # Near π the antisymmetric part vanishes: read the axis off R + I.
        Rp = R[near_pi]
        B = (Rp + np.eye(3)) / 2.0
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        col = np.take_along_axis(B, k[:, None, None].repeat(3, axis=1), axis=2)[..., 0]
        axis_ = col / np.linalg.norm(col, axis=-1, keepdims=True)
        sign = np.sign(np.einsum("...i,...i->...", axis_, w[near_pi]))
        sign = np.where(sign == 0, 1.0, sign)
        out[near_pi] = axis_ * (sign * angle[near_pi])[..., None]
    return out
