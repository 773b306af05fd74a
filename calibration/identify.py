"""Identification of the configuration-independent errors (and joint
compliances) from measured tool positions, optionally orientations
(DOMAIN.md §5, the seed's calibration algorithm).

Unknowns
--------
θ = [δ (n_params), c (k compliances), e (k_e extra parameters)]:

* δ, the six-parameter errors of every shape transform, ordered as
  ``model.param_names`` [rad, m];
* c_j, the linear compliance of joint ``compliance_joints[j]`` [rad/(N·m), or
  m/N for a prismatic joint]: the model predicts the tool at the deflected
  configuration ``q − c·τ(q)``, τ the given joint torques (the torque the
  drive supplies, so the link lags), and the column of c_j is
  ``∂(measurement)/∂q_j · (−τ_j)``, with ∂/∂q_j the exact analytic joint
  Jacobian of the chain at the current estimate (:func:`joint_jacobian`);
* e, parameters of a user hook ``extra_columns`` that enter the prediction
  linearly: ``prediction = f(q, δ) + X(q, δ)·e`` (e.g. a known systematic effect
  of the instrument).

Column scaling (every unknown as a length)
-----------------------------------------
Rank, condition number, observability indices and "weak" directions are all
computed on the scaled, whitened stack

    A = W · J · D⁻¹,       x = D · θ,

J = ∂(measurement rows)/∂θ stacked over the configurations, and

* ``D = 1`` for a translation [m];
* ``D = L`` for an angle [rad], L = ``scale_length`` or
  ``model.characteristic_length()`` (the sum of the nominal link
  translations): a rotation δ is worth the displacement δ·L;
* ``D = L·τ_rms,j`` for the compliance of joint j, τ_rms,j the RMS of the
  given torque of that joint over the measurement configurations (1 if it is 0);
* ``D = extra_scale`` for an extra parameter (default: the RMS over the
  position rows of its column at the nominal — the displacement one unit causes);
* W whitens the rows by the instrument noise of their kind: ``1/σ_pos`` for
  position rows, ``1/σ_rot`` for orientation rows (``σ_rot`` defaults to
  ``σ_pos / L``).

So x is in metres, A in 1/m, and the standard deviation of the estimate along
a unit direction v of x is ``1/s_v`` [m] (s_v the singular value of A along v).
Row weights do not change the row space of A, so the identifiable subspace
depends on D alone; D (not the units the caller uses) fixes which
representative of an unidentifiable family is the "minimum-norm" one.

Algorithm
---------
1. The identifiable subspace is the row space of the NOMINAL stack (δ = 0,
   c = 0, e = 0): the right singular vectors of A with
   ``s > rank_rtol · s_1``. With ``tolerance_cov`` (Σ_δ) the *weak* directions —
   singular directions v whose estimate std ``1/s_v`` exceeds the spread the
   tolerances give them, ``√(vᵀ D Σ_δ D v)`` — are reported and left out of the
   fit (the tolerances know them better than the data); parameters without a
   prior (compliances, extras) never make a direction weak.
2. Gauss–Newton from θ = 0. At every iteration the Jacobian is evaluated at the
   current estimate (``E(δ̂)·E(Δ) ≠ E(δ̂ + Δ)``), the step is the least-squares
   solution inside the subspace (coefficients on its basis: the minimum-norm
   step in x within the subspace), and the iteration stops when the correction
   is below ``tol · ‖x̂‖`` or below the rounding floor of the residuals (the
   step that double-precision positions of a ~L-sized arm can still resolve),
   or after ``max_iter`` steps (``success=False``).
3. Orientation residuals are the relative rotation ``log(R_meas · R_model(δ̂)ᵀ)``
   in the base frame, never differences of logs.

Unidentifiable combinations in words
------------------------------------
QR with column pivoting in a FIXED order on the scaled nominal stack: the
columns are taken transform by transform, base first; within a transform the
translations (da, db, dc) before the rotations (dα, dβ, dγ); compliances and
extra parameters last. A column is kept when its residual after projection on
the kept columns exceeds ``rank_rtol · s_1``; otherwise it is written as a
combination of the kept ones, coefficients unscaled to the parameters' own
units: ``tool.dc ≡ +1·link5.dc`` means "a change of tool.dc acts on the
measurements (to first order, at the nominal) like the same change of
link5.dc". Lengths are kept before angles because a tilt acting as a
translation is the special-geometry case one wants to read as such
(``link5.dalpha ≡ -0.1 m/rad·link5.db``). Columns of norm ``≤ rank_rtol · s_1``
have "no effect on the measured quantity".
"""
from __future__ import annotations

import threading
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Optional

import numpy as np
from scipy.linalg import cho_factor, cho_solve, solve_triangular
from scipy.linalg.lapack import dposv, dpotrf, dpotrs

from tolerance.chain import (SharedChain, _chain, _chain_fast, _chain_numpy,  # noqa: F401
                             _cross, _joint_shapes, joint_jacobian, tool_poses)
from tolerance.jit import HAVE_NUMBA, in_pool, pool, stopping, threads
from tolerance.transforms import PARAM_KINDS, rotation_log

from .exact_positions import SharedPositions
from .observability import observability_indices

if HAVE_NUMBA:      # the old names of the compiled chain, for callers that still use them
    from tolerance.chain import (LANES, _chain_pose_nb, _error_rotations_nb,  # noqa: F401
                                 _poses_rows_nb)

__all__ = ["IdentificationResult", "PopulationIdentification", "WeakDirection",
           "ScaledStack", "identify", "identify_population", "joint_jacobian",
           "scaled_stack", "generic_identifiable_count", "unidentifiable_combinations",
           "MEASURES"]

MEASURES = ("position", "pose")
_EPS = np.finfo(float).eps
_ANGLE_KINDS = ("dalpha", "dbeta", "dgamma")
# Fixed keep-order within one transform (indices into PARAM_KINDS): da, db, dc, dα, dβ, dγ.
_KEEP_ORDER_IN_TRANSFORM = (3, 4, 5, 0, 1, 2)
# Round-off floor of the convergence test: this many units of the rounding of the
# whitened residuals, propagated through the step (see _Problem.rounding_floor).
_FLOOR_FACTOR = 64.0
# Components smaller than this (relative to the largest) are left out of the words.
_WORD_RTOL = 1e-9
# Below this condition number of the fitted block, Gauss–Newton steps use the
# normal equations (see _lsq).
_NORMAL_EQ_COND = 1e4


# ----------------------------------------------------------------------------
# Small helpers
# ----------------------------------------------------------------------------
def generic_identifiable_count(model, measure: str = "position") -> int:
    """The literature count of identifiable geometric parameters for a generic
    tool point: ``4R + 2P + 6`` (full pose) or ``4R + 2P + 3`` (position only).

    Used only to explain a computed rank that falls short of it; the rank
    itself is always computed.

    >>> from tolerance.kinematics import KinematicModel
    >>> generic_identifiable_count(KinematicModel.from_dh([0.1, 0], [0.3, 0.2], [0, 0]))
    11
    """
    measure = _check_measure(measure)
    return 4 * model.n_revolute + 2 * model.n_prismatic + (6 if measure == "pose" else 3)


def _check_measure(measure):
    if measure not in MEASURES:
        raise ValueError(f"measure must be one of {MEASURES}, got {measure!r}")
    return measure


def _check_positive(value, name):
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    return value


def _check_settings(measured_rotations, noise_position, noise_orientation, scale_length):
    """What identify and identify_population check alike."""
    measure = "pose" if measured_rotations is not None else "position"
    noise_position = _check_positive(noise_position, "noise_position")
    if noise_orientation is not None:
        noise_orientation = _check_positive(noise_orientation, "noise_orientation")
    if scale_length is not None:
        scale_length = _check_positive(scale_length, "scale_length")
    return measure, noise_position, noise_orientation, scale_length


def _kind_of(name: str) -> str:
    """'length' | 'angle' | 'compliance' | 'extra' of an unknown's name."""
    if name.startswith("compliance."):
        return "compliance"
    if name.startswith("extra."):
        return "extra"
    return "angle" if name.split(".")[-1] in _ANGLE_KINDS else "length"


@lru_cache(maxsize=64)
def _units(names: tuple) -> list:
    return [_unit_of(nm) for nm in names]


def _unit_of(name: str) -> str:
    kind = _kind_of(name)
    if kind == "length":
        return "m"
    if kind == "angle":
        return "rad"
    if kind == "compliance":
        return "m/N" if name.endswith("(prismatic)") else "rad/(N·m)"
    return "1"


# ----------------------------------------------------------------------------
# Scaling and the scaled stack
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class ScaledStack:
    """The scaled, whitened stack A = W·J·D⁻¹ at some estimate.

    A : (m·rows, n_unknowns) [1/m]; rows pose by pose ([p (3), ω (3)] per pose).
    column_scale : D, (n_unknowns,) — x = D·θ is in metres.
    row_weight : (rows,) — 1/σ of the kind of each row within one pose.
    names : names of the unknowns.
    measure : "position" | "pose"; m : number of configurations.
    """

    A: np.ndarray
    column_scale: np.ndarray
    row_weight: np.ndarray
    names: tuple
    measure: str
    m: int
    scale_length: float


def _compliance_spec(model, compliance_torques, compliance_joints, m):
    if compliance_torques is None and compliance_joints is None:
        return None, np.zeros(0, int)
    if compliance_torques is None or compliance_joints is None:
        raise ValueError("compliance needs both compliance_torques (m, k) and "
                         "compliance_joints (k,)")
    joints = np.atleast_1d(np.asarray(compliance_joints))
    if joints.ndim != 1 or not np.issubdtype(joints.dtype, np.integer):
        raise ValueError(f"compliance_joints must be a 1-D array of joint indices, got {joints!r}")
    bad = np.any((joints < 0) | (joints >= model.n_joints))
    if bad or len(set(joints.tolist())) != joints.size:
        raise ValueError(f"compliance_joints must be distinct indices in 0…{model.n_joints - 1}, "
                         f"got {joints.tolist()}")
    tau = np.asarray(compliance_torques, dtype=float)
    if tau.shape != (m, joints.size):
        raise ValueError(f"compliance_torques must have shape ({m}, {joints.size}) "
                         f"(configurations, compliance joints), got {tau.shape}")
    if not np.all(np.isfinite(tau)):
        raise ValueError("compliance_torques must be finite")
    return tau, joints


def _names(model, joints, k_extra):
    names = list(model.param_names)
    for j in joints:
        suffix = " (prismatic)" if model.prismatic[j] else ""
        names.append(f"compliance.{model.joint_names[j]}{suffix}")
    names += [f"extra.{i}" for i in range(k_extra)]
    return tuple(names)


@lru_cache(maxsize=64)
def _angle_mask(param_names: tuple) -> np.ndarray:
    mask = np.array([PARAM_KINDS.index(p.split(".")[1]) < 3 for p in param_names])
    mask.flags.writeable = False
    return mask


def _column_scale(model, L, tau, joints, extra_scale):
    D = np.where(_angle_mask(tuple(model.param_names)), L, 1.0)
    if joints.size:
        rms = np.sqrt(np.mean(tau ** 2, axis=0))
        D = np.concatenate([D, L * np.where(rms > 0, rms, 1.0)])
    if extra_scale is not None:
        D = np.concatenate([D, extra_scale])
    return D


def _row_weight(measure, noise_position, noise_orientation):
    w = [1.0 / noise_position] * 3
    if measure == "pose":
        w += [1.0 / noise_orientation] * 3
    return np.array(w)


def _keep_order(model, n_unknowns):
    order = [6 * i + j for i in range(model.n_joints + 1) for j in _KEEP_ORDER_IN_TRANSFORM]
    return order + list(range(model.n_params, n_unknowns))


class _Problem:
    """Measurements in the base frame, weights and scaling of one identification."""

    def __init__(self, model, q, *, measure, noise_position, noise_orientation, scale_length,
                 tau, joints, extra_columns=None, extra_scale=None, targets=None):
        self.model = model
        self.q = q
        self.m = q.shape[0]
        self.measure = measure
        self.pose = measure == "pose"
        # K targets on the tool frame (K, 3) [m], each measured in position: 3K rows a pose
        self.targets = None if targets is None else np.asarray(targets, dtype=float).reshape(-1, 3)
        if self.targets is not None and (self.pose or extra_columns is not None):
            raise ValueError("targets are measured in position, without extra columns")
        self.rows = 6 if self.pose else 3 if self.targets is None else 3 * len(self.targets)
        self.L = float(scale_length) if scale_length is not None else model.characteristic_length()
        self.noise_position = noise_position
        self.noise_orientation = (noise_orientation if noise_orientation is not None
                                  else noise_position / self.L)
        self.tau, self.joints = tau, joints
        self.k_c = joints.size
        self.extra = extra_columns
        self.k_e = 0
        if extra_columns is not None:
            X0 = self._extra(np.zeros(model.n_params))
            self.k_e = X0.shape[-1]
            if extra_scale is None:
                pos = X0.reshape(self.m, self.rows, self.k_e)[:, :3]
                extra_scale = np.sqrt(np.mean(pos ** 2, axis=(0, 1)))
                extra_scale = np.where(extra_scale > 0, extra_scale, 1.0)
            extra_scale = np.asarray(extra_scale, dtype=float).reshape(-1)
            if extra_scale.shape != (self.k_e,) or np.any(~(extra_scale > 0)):
                raise ValueError(f"extra_scale must hold {self.k_e} positive values, "
                                 f"got {extra_scale!r}")
        self.n_params = model.n_params
        self.n = model.n_params + self.k_c + self.k_e
        self.D = _column_scale(model, self.L, tau, joints, extra_scale if self.k_e else None)
        self.w = _row_weight(measure, self.noise_position, self.noise_orientation)
        if self.targets is not None:
            self.w = np.tile(self.w, len(self.targets))
        self.uniform = bool(np.all(self.w == self.w[0]))     # one σ for every row
        self._w_rows = None
        self._positions = None
        self._shared = None
        self.names = _names(model, joints, self.k_e)

    @property
    def w_rows(self):
        """The weight of every row of r (m·rows,)."""
        if self._w_rows is None:
            self._w_rows = np.tile(self.w, self.m)
        return self._w_rows

    # -- pieces of θ ---------------------------------------------------------
    def split(self, theta):
        """θ (S, n) → δ (S, n_params), c (S, k_c), e (S, k_e)."""
        a, b = self.n_params, self.n_params + self.k_c
        return theta[:, :a], theta[:, a:b], theta[:, b:]

    def _extra(self, delta):
        X = self.extra(self.q, delta) if callable(self.extra) else self.extra
        X = np.asarray(X, dtype=float)
        if X.ndim == 3:
            X = X.reshape(X.shape[0] * X.shape[1], X.shape[2])
        if X.ndim != 2 or X.shape[0] != self.m * self.rows:
            raise ValueError(f"extra_columns must have shape ({self.m * self.rows}, k) "
                             f"(configurations × rows, extra parameters), got {X.shape}")
        return X

    def q_eff(self, c):
        """Deflected configurations q − c·τ: (P, n) if no compliance, else (S, P, n)."""
        if not self.k_c:
            return self.q
        qe = np.broadcast_to(self.q, (c.shape[0],) + self.q.shape).copy()
        qe[:, :, self.joints] -= c[:, None, :] * self.tau[None]
        return qe

    # -- evaluation ------------------------------------------------------------
    def residuals(self, theta, meas_p, meas_R, *, chain=False):
        """Whitened residuals r (S, m·rows) alone.

        chain=True: the chain without its Jacobians (numba: the same bits as
        with them, a third of the work). Otherwise positions alone (no
        orientation, compliance, extras or targets) are
        ``model.positions``' (compiled, the same bits: `SharedPositions`),
        as the population's fixed-Jacobian phase has always taken them.
        """
        if chain or self.pose or self.k_c or self.k_e or self.targets is not None:
            return self._evaluate(theta, meas_p, meas_R, jacobian=False)[0]
        if self._positions is None:
            self._positions = SharedPositions(self.model, self.q)
        r = (meas_p - self._positions(theta[:, :self.n_params])) * self.w[:3]
        return r.reshape(theta.shape[0], -1)

    def evaluate(self, theta, meas_p, meas_R, *, jacobian):
        """Whitened residuals r (S, m·rows) and, with jacobian, A (S, m·rows, n)."""
        r, blocks = self._evaluate(theta, meas_p, meas_R, jacobian=jacobian)
        if not jacobian:
            return r, None
        return r, self.scaled(blocks, theta.shape[0])

    def scaled(self, blocks, S):
        """A (S, m·rows, n) from `_evaluate`'s column blocks."""
        # A = (J·w)/D column block by column block into one array: the same
        # products as on the concatenated J, without building it
        A = np.empty((S, self.m, self.rows, self.n))
        wr = self.w[:, None]
        for a, J in blocks:
            np.multiply(J, wr, out=A[..., a:a + J.shape[-1]])
        A /= self.D
        return A.reshape(S, self.m * self.rows, self.n)

    def fit_basis(self, Vf):
        """Vf in θ (unscaled) coordinates, D⁻¹·Vf: the argument of `fitted`."""
        return Vf / self.D[:, None]

    def fitted(self, theta, meas_p, meas_R, Vs):
        """Residuals r (S, m·rows) and the fitted block B = A·Vf (S, m·rows,
        r_fit) as W·(J·D⁻¹Vf), Vs = D⁻¹Vf (`fit_basis`): one product of each
        Jacobian block with the few fitted columns instead of scaling all of
        A first (the same matrix to rounding)."""
        r, blocks = self._evaluate(theta, meas_p, meas_R, jacobian=True)
        S, M = theta.shape[0], self.m * self.rows
        if self.uniform:                                 # the one weight into Vs
            Vs = Vs * self.w[0]
        B = None
        for a, J in blocks:
            k = J.shape[-1]
            part = np.ascontiguousarray(J).reshape(S, M, k) @ Vs[a:a + k]
            B = part if B is None else np.add(B, part, out=B)
        if not self.uniform:
            B *= self.w_rows[:, None]
        return r, B

    def normal_equations(self, theta, meas_p, meas_R, Vs):
        """Residuals r (S, m·rows) and the normal equations of the fitted
        block, N = BᵀB (S, r_fit, r_fit) and g = Bᵀr (S, r_fit), B = A·Vf, from
        the Gram matrices of the Jacobian blocks: N = Σ Vs_aᵀ (J_aᵀJ_b) Vs_b
        (weights folded in), fewer products than forming B first."""
        r, blocks = self._evaluate(theta, meas_p, meas_R, jacobian=True)
        S, M = theta.shape[0], self.m * self.rows
        Js = [(a, np.ascontiguousarray(J).reshape(S, M, J.shape[-1])) for a, J in blocks]
        if not self.uniform:
            Js = [(a, J * self.w_rows[:, None]) for a, J in Js]
        V = [Vs[a:a + J.shape[-1]] for a, J in Js]
        N = None
        g = None
        # every product batched robot by robot (a 3-D operand): a robot's
        # numbers must not depend on which robots share the call
        for i, (_, Ji) in enumerate(Js):
            JiT = np.swapaxes(Ji, -1, -2)
            gi = (V[i].T @ (JiT @ r[..., None]))[..., 0]
            g = gi if g is None else g + gi
            for j in range(i, len(Js)):
                P = V[i].T @ (JiT @ Js[j][1]) @ V[j]
                if j != i:
                    P = P + np.swapaxes(P, -1, -2)
                N = P if N is None else N + P
        if self.uniform:
            N = N * self.w[0] ** 2
            g = g * self.w[0]
        return r, N, g

    def _evaluate(self, theta, meas_p, meas_R, *, jacobian):
        """r (S, m·rows) and, with jacobian, the unweighted, unscaled column
        blocks [(first column, J (S, m, rows, k))] of ∂(measurement)/∂θ."""
        return self.from_chain(theta, self.chain(theta, jacobian=jacobian), meas_p, meas_R)

    def chain(self, theta, *, jacobian):
        """The chain at θ (S, n): tool poses R (S, m, 3, 3), p (S, m, 3) and,
        with jacobian, J_δ and (with compliance) J_q's columns of the
        compliance joints (S, m, 6, k), else None."""
        delta, c, _ = self.split(theta)
        pose = self.pose or self.targets is not None
        if HAVE_NUMBA and not self.k_c:
            # the shared configurations' factors once. A deflected robot's
            # configurations are its own: _chain_fast below (a kernel forming
            # only the compliance joints' factors again took ~9 s to compile
            # for ~0.1 ms a robot's identification)
            if self._shared is None:
                self._shared = SharedChain(self.model, self.q)
            return self._shared(delta, (6 if pose else 3) if jacobian else 0)
        R, p, Jd, Jq = _chain(self.model, self.q_eff(c), delta, pose=pose, joint=self.k_c > 0)
        return R, p, Jd, (Jq[..., self.joints] if self.k_c else None)

    def from_chain(self, theta, chain, meas_p, meas_R):
        """`_evaluate` from the chain at θ (`chain`)."""
        Rt, pt, Jd, Jq = chain
        delta, _, e = self.split(theta)
        S = theta.shape[0]
        jacobian = Jd is not None
        if self.targets is not None:
            return self._evaluate_targets(Rt, pt, Jd, Jq, meas_p)
        r = self.pose_residuals(Rt, pt, meas_p, meas_R)
        if self.k_e:
            X = np.stack([self._extra(delta[s]) for s in range(S)])          # (S, M, k_e)
            r = r - np.einsum("smk,sk->sm", X, e) * self.w_rows
        if not jacobian:
            return r, None
        blocks = [(0, Jd)]
        a, b = self.n_params, self.n_params + self.k_c
        if self.k_c:
            blocks.append((a, Jq[:, :, :self.rows] * -self.tau[None, :, None, :]))
        if self.k_e:
            blocks.append((b, X.reshape(S, self.m, self.rows, self.k_e)))
        return r, blocks

    def pose_residuals(self, Rt, pt, meas_p, meas_R):
        """Whitened residuals (S, m·rows) of measurements against tool poses
        (no targets, no extra columns)."""
        res = np.empty((max(meas_p.shape[0], pt.shape[0]), self.m, self.rows))
        res[..., :3] = meas_p - pt
        if self.pose:
            res[..., 3:] = rotation_log(meas_R @ np.swapaxes(Rt, -1, -2))
        res *= self.w
        return res.reshape(res.shape[0], -1)

    def _evaluate_targets(self, Rt, pt, Jd, Jq, meas_p):
        """`_evaluate` with K targets t_k on the tool frame: p_k = p + R·t_k,
        ∂p_k/∂θ = J_p − (R·t_k) × J_ω; meas_p (S, m, K, 3)."""
        S = Rt.shape[0]
        r_k = np.einsum("smij,kj->smki", Rt, self.targets)                  # (S, m, K, 3)
        res = (meas_p - (pt[:, :, None] + r_k)).reshape(S, self.m, self.rows) * self.w
        r = res.reshape(S, -1)
        if Jd is None:
            return r, None

        def at(J):                                   # (S, m, 6, k) → (S, m, 3K, k)
            out = J[:, :, None, :3] - np.cross(r_k[..., None], J[:, :, None, 3:],
                                                axisa=-2, axisb=-2, axisc=-2)
            return out.reshape(S, self.m, self.rows, J.shape[-1])

        blocks = [(0, at(Jd))]
        if self.k_c:
            blocks.append((self.n_params, at(Jq * -self.tau[None, :, None, :])))
        return r, blocks

    def rms(self, r):
        """RMS position [m] (and orientation [rad]) error per robot from whitened r."""
        # np.add.reduce and a division: np.mean's and np.sum's arithmetic
        # without their Python layers (one robot's identification asks twice)
        if self.targets is not None:
            res = r.reshape(r.shape[0], -1, 3) / self.w[:3]
            sq = np.add.reduce(res * res, -1)
            return {"position": np.sqrt(np.add.reduce(sq, -1) / sq.shape[-1])}
        res = r.reshape(r.shape[0], self.m, self.rows) / self.w
        res = res * res
        out = {"position": np.sqrt(np.add.reduce(np.add.reduce(res[..., :3], -1), -1) / self.m)}
        if self.pose:
            out["orientation"] = np.sqrt(np.add.reduce(np.add.reduce(res[..., 3:], -1), -1)
                                         / self.m)
        return out

    def rounding_floor(self, s_min):
        """Size [m] of the step that rounding of the residuals alone produces.

        Positions of an arm of size ~L carry a rounding error ~ε·L per row; after
        whitening and the least-squares solve (‖pinv‖ = 1/s_min) that is
        ε·L·√(m·rows)·max(W)/s_min.
        """
        return _FLOOR_FACTOR * _EPS * self.L * np.sqrt(self.m * self.rows) * \
            float(np.max(self.w)) / max(s_min, 1e-300)


def check_configurations(model, q, what="q", rows="m"):
    """Joint configurations as a finite (rows, n_joints) float array."""
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != model.n_joints:
        raise ValueError(f"{what} must have shape ({rows}, {model.n_joints}), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"{what} must be finite")
    return q


def _prepare(model, q, measured_positions, measured_rotations, T_instrument_base, *,
             batch):
    """Validate the measurements and express them in the mounting (base) frame."""
    q = check_configurations(model, q, "q", "m")
    m = q.shape[0]
    p = np.asarray(measured_positions, dtype=float)
    want = ("R", m, 3) if batch else (m, 3)
    if p.ndim != len(want) or p.shape[-2:] != (m, 3):
        raise ValueError(f"measured_positions must have shape {want}, got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("measured_positions must be finite")
    R = None
    if measured_rotations is not None:
        R = np.asarray(measured_rotations, dtype=float)
        if R.shape != p.shape[:-1] + (3, 3):
            raise ValueError(f"measured_rotations must have shape {p.shape[:-1] + (3, 3)}, "
                             f"got {R.shape}")
        if not np.all(np.isfinite(R)):
            raise ValueError("measured_rotations must be finite")
    if T_instrument_base is not None:
        T = np.asarray(T_instrument_base, dtype=float)
        if T.shape != (4, 4):
            raise ValueError(f"T_instrument_base must be a 4×4 transform, got shape {T.shape}")
        Rb, tb = T[:3, :3], T[:3, 3]
        if not np.allclose(Rb.T @ Rb, np.eye(3), atol=1e-9):
            raise ValueError("T_instrument_base must have an orthonormal rotation block")
        p = (p - tb) @ Rb                      # Rbᵀ(p − t), row-wise
        if R is not None:
            R = Rb.T @ R
    if not batch:
        p = p[None]
        R = None if R is None else R[None]
    return q, p, R


def _check_cov(tolerance_cov, prob):
    if tolerance_cov is None:
        return None
    C = np.asarray(tolerance_cov, dtype=float)
    if C.shape not in ((prob.n_params,) * 2, (prob.n,) * 2):
        raise ValueError(f"tolerance_cov must have shape ({prob.n_params}, {prob.n_params}) "
                         f"(Σ_δ) or ({prob.n}, {prob.n}), got {C.shape}")
    if not np.all(np.isfinite(C)) or not np.allclose(C, C.T, rtol=1e-10, atol=0.0):
        raise ValueError("tolerance_cov must be a finite symmetric matrix")
    return C


# ----------------------------------------------------------------------------
# Words
# ----------------------------------------------------------------------------
def _format_coef(c, unit_num, unit_den):
    txt = f"{c:+.4g}"
    if unit_num != unit_den:
        txt += f" {unit_num}/{unit_den}"
    return txt


def unidentifiable_combinations(A, names, column_scale, *, order=None, rank_rtol=1e-8,
                                measured="position", s1=None):
    """Dependent parameters of a scaled stack, in words.

    A : (rows, n) scaled stack; names, column_scale : (n,); order : the fixed
    keep-order (default: the columns' order).
    Returns (kept indices, dependent indices, zero indices, lines): one line per
    dependent column, ``"<name> ≡ <c>·<kept> …"`` with unscaled coefficients
    (unit [kept]/[name] when the kinds differ), and ``"<name>: no effect on the
    measured quantity (<measured>)"`` per zero column.

    >>> A = np.array([[1.0, 0.0, 2.0], [0.0, 1.0, 0.0]])
    >>> unidentifiable_combinations(A, ["a.da", "a.db", "b.da"], np.ones(3))[3]
    ['b.da ≡ +2·a.da']
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[1]
    order = list(range(n)) if order is None else list(order)
    if s1 is None:
        s1 = np.linalg.norm(A, 2) if A.size else 0.0
    tol = rank_rtol * s1
    # The same greedy Gram–Schmidt on the triangular factor of A: Q₀ is
    # orthonormal, so norms and projections of the columns are those of A.
    C = np.linalg.qr(A, mode="r") if A.shape[0] > n else A
    Q = np.zeros((n, C.shape[0]))          # kept orthonormal directions, as rows
    nq = 0
    norms = np.sqrt(np.einsum("ij,ij->j", C, C))
    kept, dep, zero = [], [], []
    for k in order:
        if norms[k] <= tol:
            zero.append(k)
            continue
        col = C[:, k]
        Qk = Q[:nq]
        r = col - (Qk @ col) @ Qk
        r = r - (Qk @ r) @ Qk
        nr = float(np.sqrt(r @ r))
        if nr > tol:
            kept.append(k)
            Q[nq] = r / nr
            nq += 1
        else:
            dep.append(k)
    lines = []
    units = _units(tuple(names))
    if dep:
        W, *_ = np.linalg.lstsq(C[:, kept], C[:, dep], rcond=None)
    for jd, k in enumerate(dep):
        w = W[:, jd]
        coef = w * column_scale[k] / column_scale[kept]
        big = np.abs(w) > _WORD_RTOL * np.max(np.abs(w))
        terms = [f"{_format_coef(coef[i], units[kept[i]], units[k])}·{names[kept[i]]}"
                 for i in np.flatnonzero(big)]
        lines.append(f"{names[k]} ≡ " + " ".join(terms))
    for k in zero:
        lines.append(f"{names[k]}: no effect on the measured quantity ({measured})")
    return kept, dep, zero, lines


def _norm(v):
    """np.linalg.norm of a vector (its arithmetic: √(v·v)) without its checks."""
    return float(np.sqrt(v.dot(v)))


def _lsq(B, r, normal_eq):
    """Least-squares coefficients of B·y ≈ r (B full column rank).

    Normal equations by Cholesky when B is well conditioned (the error of a
    Gauss–Newton step is then ~cond²·ε relative to the step itself, and the
    next iteration corrects it, since residuals are always exact); QR otherwise.
    """
    if normal_eq:
        # One LAPACK call (Cholesky and solve): the matrices are tiny, so the
        # wrappers' checks would cost more than the arithmetic.
        _, y, info = dposv(B.T @ B, B.T @ r)
        if info == 0:
            return y
        return cho_solve(cho_factor(B.T @ B), B.T @ r)      # raises LinAlgError with a reason
    Q, R = np.linalg.qr(B)
    return solve_triangular(R, Q.T @ r)


def _describe_direction(v, names, k_max=4):
    """The largest components of a direction in words. ±v is one direction,
    and a singular vector's sign (or the order of two equal components)
    turns with the last bits of the data: the components are ordered by
    their shown magnitude, then by parameter, and the first is shown positive.

    >>> _describe_direction(np.array([0.7071, -0.7071, 0.01]), ["a", "b", "c"])
    '+0.71·a, -0.71·b'
    >>> _describe_direction(np.array([-0.70710678, 0.70710679, 0.0]), ["a", "b", "c"])
    '+0.71·a, -0.71·b'
    """
    v = np.asarray(v, dtype=float)
    order = sorted(range(v.size), key=lambda i: (-round(abs(float(v[i])), 2), i))
    if v[order[0]] < 0:
        v = -v
    big = [i for i in order[:k_max] if abs(v[i]) >= 0.25 * abs(v[order[0]])]
    return ", ".join(f"{v[i]:+.2f}·{names[i]}" for i in big)


# ----------------------------------------------------------------------------
# Results
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class WeakDirection:
    """A direction of the scaled unknowns x = D·θ that the data see worse
    than the tolerances do.

    vector : (n_unknowns,) unit vector in scaled coordinates.
    std : estimate std along it under the instrument noise, 1/s_v [m].
    spread : tolerance spread √(vᵀ D Σ_δ D v) [m].
    at_nominal : True if it belongs to the nominal identifiable subspace (it
        was left out of the fit); False if it is invisible at δ = 0 and only
        becomes visible at the estimate (never fitted).
    description : the words (largest components).
    """

    vector: np.ndarray
    std: float
    spread: float
    at_nominal: bool
    description: str

    def __str__(self):
        return self.description


@dataclass(frozen=True)
class IdentificationResult:
    """Result of :func:`identify`.

    delta : (n_params,) identified errors [rad, m] (model.param_names order).
    compliance : (k,) identified joint compliances [rad/(N·m)] or None.
    extra : (k_e,) extra parameters of the ``extra_columns`` hook or None.
    success, message : convergence of Gauss–Newton.
    iterations : Gauss–Newton steps taken.
    n_params_total : number of unknowns (n_params + k + k_e).
    n_identifiable : rank of the scaled nominal stack.
    n_fitted : dimension of the subspace actually fitted (rank minus weak).
    generic_count : the literature count 4R+2P+3 (+6 with orientation), for comparison.
    singular_values : (min(rows, n),) of the scaled nominal stack [1/m].
    condition_number : s_1 / s_rank of the scaled nominal stack.
    identifiable_basis : (n_unknowns, rank) orthonormal, scaled coordinates.
    null_space : (n_unknowns, n_unknowns − rank) orthonormal, scaled coordinates.
    column_scale : D (n_unknowns,), x = D·θ [m]; names : names of the unknowns.
    nominal_stack : (m·rows, n_unknowns) the scaled, whitened nominal stack A [1/m].
    unidentifiable : (property, computed on first use from ``nominal_stack``)
        lines in words (see the module docstring).
    kept : (property) names kept by the fixed-order QR.
    weak_directions : tuple of :class:`WeakDirection` (empty without tolerance_cov).
    param_std : (n_unknowns,) std of each unknown's estimate within the fitted
        subspace under the stated noise [rad, m, …] (0 for an unknown that the
        subspace does not move).
    residual_rms_before, residual_rms_after : {"position": [m], "orientation": [rad]}
        RMS over the configurations of |residual| at the nominal and at the estimate.
    notes : remarks on the rank (special geometry) and on directions that
        become visible away from the nominal.
    """

    delta: np.ndarray
    compliance: Optional[np.ndarray]
    extra: Optional[np.ndarray]
    success: bool
    message: str
    iterations: int
    n_params_total: int
    n_identifiable: int
    n_fitted: int
    generic_count: int
    singular_values: np.ndarray
    condition_number: float
    identifiable_basis: np.ndarray
    null_space: np.ndarray
    column_scale: np.ndarray
    names: tuple
    nominal_stack: np.ndarray
    residual_rms_before: dict
    residual_rms_after: dict
    measure: str = "position"
    scale_length: float = 1.0
    m: int = 0
    rank_rtol: float = 1e-8
    keep_order: tuple = ()
    # What the diagnostics below are computed from, on first use: most
    # callers read only the estimate, and the diagnostics cost as much again.
    _late: Optional["_Diagnostics"] = field(default=None, repr=False, compare=False)

    @cached_property
    def _diagnosed(self):
        return self._late.run()

    @property
    def weak_directions(self) -> tuple:
        return self._diagnosed[0]

    @property
    def param_std(self) -> np.ndarray:
        return self._diagnosed[1]

    @property
    def notes(self) -> tuple:
        return self._diagnosed[2]

    @cached_property
    def _words(self):
        kept, _, _, lines = unidentifiable_combinations(
            self.nominal_stack, self.names, self.column_scale, order=self.keep_order,
            rank_rtol=self.rank_rtol,
            measured="position" if self.measure == "position" else "position and orientation",
            s1=float(self.singular_values[0]) if self.singular_values.size else 0.0)
        if len(kept) != self.n_identifiable:
            lines = lines + [f"(the fixed-order QR kept {len(kept)} columns, the SVD rank is "
                             f"{self.n_identifiable}: the gap at rank_rtol is not clean)"]
        return tuple(self.names[k] for k in kept), lines

    @property
    def unidentifiable(self) -> list:
        """Unidentifiable combinations in words (module docstring)."""
        return list(self._words[1])

    @property
    def kept(self) -> tuple:
        """Names of the unknowns the fixed-order QR keeps."""
        return self._words[0]

    def observability(self) -> dict:
        """Observability indices O1–O5 and the condition number of the scaled
        nominal stack (:func:`calibration.observability.observability_indices`)."""
        return observability_indices(self.nominal_stack, rank=self.n_identifiable, m=self.m)

    @property
    def theta(self) -> np.ndarray:
        """All unknowns [δ, c, e] in SI."""
        parts = [self.delta] + [p for p in (self.compliance, self.extra) if p is not None]
        return np.concatenate(parts)

    def project(self, theta) -> np.ndarray:
        """Orthogonal projection (in scaled coordinates) of unknowns θ on the
        identifiable subspace, returned unscaled: D⁻¹·V Vᵀ·D·θ. Accepts δ alone
        (compliance/extras taken as 0) or the full θ."""
        theta = np.asarray(theta, dtype=float)
        full = np.zeros(self.n_params_total)
        full[:theta.shape[-1]] = theta
        V = self.identifiable_basis
        return ((V @ (V.T @ (self.column_scale * full))) / self.column_scale)[:theta.shape[-1]]

    def table(self) -> dict:
        """Per unknown (in `names` order): kind, unit, estimate and std in that
        unit (lengths in mm, angles in deg, compliances in rad/(N·m)), kept flag."""
        kinds = [_kind_of(nm) for nm in self.names]
        conv = np.array([1e3 if k == "length" else 180.0 / np.pi if k == "angle" else 1.0
                         for k in kinds])
        unit = ["mm" if k == "length" else "deg" if k == "angle" else _unit_of(nm)
                for k, nm in zip(kinds, self.names)]
        return {"kind": kinds, "unit": unit, "estimate": self.theta * conv,
                "std": self.param_std * conv, "kept": [nm in self.kept for nm in self.names]}

    def to_frame(self) -> "pd.DataFrame":
        """`table` as a pandas DataFrame indexed by the unknowns' names."""
        import pandas as pd            # only here: a third of a second to import
        return pd.DataFrame(self.table(), index=list(self.names))


# ----------------------------------------------------------------------------
# Subspace analysis shared by identify and identify_population
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class _Subspace:
    s: np.ndarray
    V: np.ndarray          # identifiable basis (n, r)
    N: np.ndarray          # null space (n, n − r)
    rank: int
    fit: np.ndarray        # basis actually fitted (n, r_fit)
    s_fit: np.ndarray      # its nominal singular values
    rtol: float
    weak: tuple
    cov_x: Optional[np.ndarray]


def _spread(v, cov_x):
    """√(vᵀ Σ_x v); infinite if v leans on an unknown without a prior."""
    k = cov_x.shape[0]
    if k < v.size and np.linalg.norm(v[k:]) > 1e-6:
        return np.inf
    vv = v[:k]
    return float(np.sqrt(max(vv @ cov_x @ vv, 0.0)))


def _subspace(prob, A0, cov, rank_rtol):
    # A tall stack: the SVD of its triangular factor has the same singular
    # values and right vectors, at a fraction of the cost. Otherwise the full
    # SVD gives all n right singular vectors.
    if A0.shape[0] >= A0.shape[1]:
        _, s, Vt = np.linalg.svd(np.linalg.qr(A0, mode="r"))
    else:
        _, s, Vt = np.linalg.svd(A0, full_matrices=True)
    rank = int(np.sum(s > rank_rtol * s[0])) if s.size and s[0] > 0 else 0
    V, N = Vt[:rank].T, Vt[rank:].T
    weak, keep = [], np.ones(rank, bool)
    cov_x = None
    if cov is not None:
        Dp = prob.D[:cov.shape[0]]
        cov_x = (cov * Dp[:, None]) * Dp[None, :]
        for i in range(rank):
            v = V[:, i]
            std = 1.0 / s[i]
            spread = _spread(v, cov_x)
            if std > spread:
                keep[i] = False
                weak.append(WeakDirection(
                    v.copy(), std, spread, True,
                    f"identifiable but weak (left out of the fit): estimate std "
                    f"{std * 1e3:.3g} mm > tolerance spread {spread * 1e3:.3g} mm "
                    f"(scaled, as lengths); largest components "
                    f"{_describe_direction(v, prob.names)}"))
    return _Subspace(s, V, N, rank, V[:, keep], s[:rank][keep], rank_rtol, tuple(weak),
                     cov_x)


def _visible_at_estimate(prob, A_hat, sub, rank_rtol):
    """Directions of the nominal null space that the stack at the estimate sees:
    SVD of the part of A_hat·N orthogonal to the range of A_hat·V."""
    if sub.N.shape[1] == 0:
        return np.zeros(0), np.zeros((prob.n, 0))
    B = A_hat @ sub.V
    Qb, _ = np.linalg.qr(B)
    C = A_hat @ sub.N
    C = C - Qb @ (Qb.T @ C)
    # Same singular values and right vectors as C, from its small triangular factor.
    Rc = np.linalg.qr(C, mode="r") if C.shape[0] > C.shape[1] else C
    _, sc, Wt = np.linalg.svd(Rc, full_matrices=False)
    vis = sc > rank_rtol * sub.s[0]
    return sc[vis], sub.N @ Wt[vis].T


def _notes(prob, sub, s_vis, V_vis, A0):
    notes = []
    model = prob.model
    geo = generic_identifiable_count(model, prob.measure)
    rank_geo = sub.rank
    if prob.k_c or prob.k_e:
        sg = np.linalg.svd(A0[:, :prob.n_params], compute_uv=False)
        rank_geo = int(np.sum(sg > sub.rtol * sub.s[0]))
        notes.append(f"rank {sub.rank} = {rank_geo} geometric + {sub.rank - rank_geo} of "
                     f"{prob.k_c + prob.k_e} non-geometric unknowns (compliance, extra)")
    if rank_geo != geo:
        notes.append(f"geometric identifiable count {rank_geo} differs from the generic count "
                     f"{geo} (4R+2P+{6 if prob.pose else 3}) by {rank_geo - geo:+d}: "
                     f"special geometry")
    # Tool point on the last joint's axis (position-only measurements).
    last = model.n_joints - 1
    if not prob.pose and not model.prismatic[last]:
        t = model.shapes[-1, :3, 3]
        a = model.axes[last]
        dist = float(np.linalg.norm(t - (t @ a) * a))
        if dist <= 1e-9 * prob.L:
            notes.append(
                f"tool point on the last joint's ({model.joint_names[last]}) axis "
                f"(distance {dist:.2g} m): the two tilts of that axis act as translations of "
                f"the tool point, so the position-only count drops by two, and the joint's "
                f"zero offset has no effect on it")
    if s_vis.size:
        notes.append(f"{s_vis.size} direction(s) invisible at the nominal become visible at "
                     f"the estimate (largest s = {s_vis[0]:.3g} 1/m, std "
                     f"{1e3 / s_vis[0]:.3g} mm): not fitted")
    return tuple(notes)


# ----------------------------------------------------------------------------
# What an identification computes before it reads the measurements
# ----------------------------------------------------------------------------
class _Setup:
    """The problem, the scaled nominal stack and its subspace analysis for
    one (model, q, settings): none of them reads the measurements, so
    identifications at the same configurations share them (`_setup`). The
    arrays are read-only: results hand them out."""

    def __init__(self, model, q, *, measure, noise_position, noise_orientation, scale_length,
                 tau, joints, tolerance_cov, rank_rtol, extra_columns=None, extra_scale=None,
                 targets=None):
        prob = _Problem(model, q, measure=measure, noise_position=noise_position,
                        noise_orientation=noise_orientation, scale_length=scale_length,
                        tau=tau, joints=joints, extra_columns=extra_columns,
                        extra_scale=extra_scale, targets=targets)
        self.prob = prob
        self.cov = _check_cov(tolerance_cov, prob)
        self.rank_rtol = float(rank_rtol)
        theta = np.zeros((1, prob.n))
        chain = prob.chain(theta, jacobian=True)
        self._poses0 = chain[:2]
        shape = (1, prob.m) + ((len(prob.targets), 3) if prob.targets is not None else (3,))
        dummy_R = np.broadcast_to(np.eye(3), (1, prob.m, 3, 3)) if prob.pose else None
        blocks = prob.from_chain(theta, chain, np.zeros(shape), dummy_R)[1]
        self._analyse(prob.scaled(blocks, 1)[0])
        # computed from the caller's arrays as they are (a reduction's order,
        # so its bits, follow their memory layout), kept as copies: the
        # caller may change them once the setup is kept
        prob.q = _frozen(prob.q)
        prob.tau = None if prob.tau is None else _frozen(prob.tau)
        prob.joints = _frozen(prob.joints)
        prob.targets = None if prob.targets is None else _frozen(prob.targets)
        self.cov = None if self.cov is None else _frozen(self.cov)

    def _analyse(self, A0):
        self.A0 = A0
        self.sub = _subspace(self.prob, A0, self.cov, self.rank_rtol)
        self.keep_order = tuple(_keep_order(self.prob.model, self.prob.n))
        Vf = self.sub.fit
        self._factor = None
        if Vf.shape[1]:
            self.floor = self.prob.rounding_floor(float(self.sub.s_fit[-1]))
            self.normal_eq = bool(self.sub.s_fit[0] / self.sub.s_fit[-1] < _NORMAL_EQ_COND)
            self.B0 = A0 @ Vf
            self.Vs = self.prob.fit_basis(Vf)
        for a in (A0, self.sub.s, self.sub.V, self.sub.N, Vf, self.sub.s_fit, self.prob.D,
                  getattr(self, "B0", None), getattr(self, "Vs", None)):
            if a is not None:
                a.flags.writeable = False

    def nominal_residuals(self, meas_p, meas_R):
        """r (1, m·rows) at θ = 0: the nominal tool poses' (kept) residuals."""
        Rt, pt = self._poses0
        if self.prob.k_e:            # the extra columns' term too (zero, as computed)
            return self.prob.from_chain(np.zeros((1, self.prob.n)), self._poses0 + (None, None),
                                        meas_p, meas_R)[0]
        if self.prob.targets is not None:
            return self.prob._evaluate_targets(Rt, pt, None, None, meas_p)[0]
        return self.prob.pose_residuals(Rt, pt, meas_p, meas_R)

    def first_step(self, r):
        """`_lsq(B0, r, normal_eq)` with B0's normal matrix and its Cholesky
        factor kept (dposv is dpotrf then dpotrs: the same bits)."""
        if not self.normal_eq:
            return _lsq(self.B0, r, False)
        if self._factor is None:
            c, info = dpotrf(self.B0.T @ self.B0, lower=0, clean=0)
            self._factor = (c, info)
        c, info = self._factor
        if info != 0:
            return _lsq(self.B0, r, True)          # raises LinAlgError with a reason
        y, info = dpotrs(c, self.B0.T @ r, lower=0)
        return y

    @cached_property
    def population(self):
        """The shared factorisation of the fixed-Jacobian phase: the
        pseudo-inverse of B0 = A0·Vf and its rounding floor."""
        Qb, Rb = np.linalg.qr(self.B0)
        Pinv = np.linalg.solve(Rb, Qb.T)                      # (r_fit, M)
        Pinv.flags.writeable = False
        return Pinv, self.prob.rounding_floor(np.linalg.svd(Rb, compute_uv=False)[-1])


_SETUPS: dict = {}
_SETUPS_KEPT = 8
_SETUPS_LOCK = threading.Lock()


def _frozen(a):
    a = a.copy(order="K")
    a.flags.writeable = False
    return a


def _bytes(a):
    """What a kept setup's key holds of an array: values and memory layout."""
    if a is None:
        return None
    a = np.asarray(a)
    return a.shape, a.strides, a.dtype.str, a.tobytes()


def _setup(model, q, **kw):
    """The `_Setup` of (model, q, settings), kept for the last few asked
    (and built afresh with extra columns, which may read δ)."""
    if kw.get("extra_columns") is not None:
        return _Setup(model, q, **kw)
    key = (id(model), model.shapes.tobytes(), model.axes.tobytes(),
           np.asarray(model.offsets, dtype=float).tobytes(), model.prismatic.tobytes(),
           tuple(model.joint_names), _bytes(q), kw["measure"], kw["noise_position"],
           kw["noise_orientation"], kw["scale_length"], _bytes(kw["tau"]),
           _bytes(kw["joints"]), _bytes(kw.get("targets")), _bytes(kw["tolerance_cov"]),
           float(kw["rank_rtol"]))
    with _SETUPS_LOCK:
        hit = _SETUPS.get(key)
    if hit is not None and hit.prob.model is model:
        return hit
    made = _Setup(model, q, **kw)
    with _SETUPS_LOCK:
        if len(_SETUPS) >= _SETUPS_KEPT:
            _SETUPS.pop(next(iter(_SETUPS)))
        _SETUPS[key] = made
    return made


# ----------------------------------------------------------------------------
# identify
# ----------------------------------------------------------------------------
def identify(model, q, measured_positions, *, measured_rotations=None, noise_position=5e-5,
             noise_orientation=None, tolerance_cov=None, compliance_torques=None,
             compliance_joints=None, extra_columns=None, extra_scale=None,
             T_instrument_base=None, scale_length=None, max_iter=30, tol=1e-12,
             rank_rtol=1e-8) -> IdentificationResult:
    """Identify the errors δ (and compliances) of one robot by Gauss–Newton
    inside the identifiable subspace of the nominal stack.

    Parameters
    ----------
    model : KinematicModel
    q : ndarray (m, n)  [rad, m]
        Joint readings of the m measurement configurations.
    measured_positions : ndarray (m, 3)  [m]
        Tool points in the instrument frame (the mounting frame if
        ``T_instrument_base`` is None).
    measured_rotations : ndarray (m, 3, 3), optional
        Tool orientations, same frame: full-pose identification (6 rows per
        configuration, orientation residual ``log(R_meas·R_model(δ̂)ᵀ)``).
    noise_position : float  [m]
        Instrument σ per position axis: the weight of position rows.
    noise_orientation : float, optional  [rad]
        σ per orientation axis; default ``noise_position / L``.
    tolerance_cov : ndarray (n_params, n_params), optional  [rad², m², m·rad]
        Σ_δ of the tolerances: enables the weak-direction test (module docstring).
    compliance_torques : ndarray (m, k), optional  [N·m or N]
        Torque the drive of each compliance joint supplies at each configuration.
    compliance_joints : ndarray (k,) of int
        Joint indices whose linear compliance is identified.
    extra_columns : ndarray (m·rows, k_e) or callable (q, δ) -> (m·rows, k_e)
        Columns of extra parameters entering the prediction linearly (rows pose
        by pose, [p (3), ω (3)] per pose).
    extra_scale : ndarray (k_e,), optional  [m per unit]
        Column scale of the extra parameters (default: RMS position effect).
    T_instrument_base : ndarray (4, 4), optional
        Known pose of the mounting frame in the instrument frame.
    scale_length : float, optional  [m]
        L of the column scaling; default ``model.characteristic_length()``.
    max_iter, tol : Gauss–Newton cap and relative correction for convergence.
    rank_rtol : float
        Singular values ``> rank_rtol·s_1`` of the scaled nominal stack count.

    Returns
    -------
    IdentificationResult

    >>> from tolerance.kinematics import KinematicModel
    >>> m = KinematicModel.from_dh([0.3, 0.0], [0.4, 0.3], [np.pi / 2, 0.0])
    >>> q = np.random.default_rng(0).uniform(-3, 3, (20, 2))
    >>> d = np.zeros(m.n_params); d[9] = 1e-4          # link1.da
    >>> res = identify(m, q, m.tool_position(q, d))
    >>> bool(res.success), res.n_identifiable
    (True, 11)
    """
    measure, noise_position, noise_orientation, scale_length = _check_settings(
        measured_rotations, noise_position, noise_orientation, scale_length)
    if int(max_iter) < 1:
        raise ValueError(f"max_iter must be at least 1, got {max_iter!r}")
    q, meas_p, meas_R = _prepare(model, q, measured_positions, measured_rotations,
                                 T_instrument_base, batch=False)
    tau, joints = _compliance_spec(model, compliance_torques, compliance_joints, q.shape[0])
    setup = _setup(model, q, measure=measure, noise_position=noise_position,
                   noise_orientation=noise_orientation, scale_length=scale_length, tau=tau,
                   joints=joints, tolerance_cov=tolerance_cov, rank_rtol=rank_rtol,
                   extra_columns=extra_columns, extra_scale=extra_scale)
    prob, sub, A0, cov = setup.prob, setup.sub, setup.A0, setup.cov
    r = setup.nominal_residuals(meas_p, meas_R)
    rms_before = {k: float(v[0]) for k, v in prob.rms(r).items()}
    x = np.zeros(prob.n)
    success, it, step = False, 0, np.inf
    Vf = sub.fit
    message = ""
    theta_r = None                   # where r was last evaluated (None: the nominal)
    if Vf.shape[1] == 0:
        success, message = True, "nothing identifiable to fit"
        floor, normal_eq = np.inf, False
    else:
        floor, normal_eq, B, Vs = setup.floor, setup.normal_eq, setup.B0, setup.Vs
    for it in range(1, int(max_iter) + 1):
        if Vf.shape[1] == 0:
            it = 0
            break
        dx = Vf @ (setup.first_step(r[0]) if it == 1 else _lsq(B, r[0], normal_eq))
        x = x + dx
        step = _norm(dx)
        if not np.all(np.isfinite(x)):
            message = f"non-finite estimate at iteration {it}"
            break
        theta_r = (x / prob.D)[None]
        if step <= tol * _norm(x) or step <= floor:
            # the last residuals need no Jacobian (the diagnostics take it when asked)
            r = prob.residuals(theta_r, meas_p, meas_R, chain=True)
            success = True
            message = (f"converged in {it} iterations (last relative correction "
                       f"{step / max(np.linalg.norm(x), 1e-300):.2g})")
            break
        if it == int(max_iter):
            r = prob.residuals(theta_r, meas_p, meas_R, chain=True)
        else:
            r, B = prob.fitted(theta_r, meas_p, meas_R, Vs)
            B = B[0]
    else:
        message = (f"no convergence in {max_iter} iterations (last correction {step:.3g} m, "
                   f"relative {step / max(np.linalg.norm(x), 1e-300):.2g})")
    rms_after = {k: float(v[0]) for k, v in prob.rms(r).items()}
    delta, c, e = prob.split((x / prob.D)[None])
    return IdentificationResult(
        delta=delta[0], compliance=c[0] if prob.k_c else None,
        extra=e[0] if prob.k_e else None, success=success, message=message,
        iterations=it, n_params_total=prob.n, n_identifiable=sub.rank,
        n_fitted=Vf.shape[1], generic_count=generic_identifiable_count(model, measure),
        singular_values=sub.s,
        condition_number=float(sub.s[0] / sub.s[sub.rank - 1]) if sub.rank else np.inf,
        identifiable_basis=sub.V, null_space=sub.N, column_scale=prob.D, names=prob.names,
        nominal_stack=A0, residual_rms_before=rms_before,
        residual_rms_after=rms_after, measure=measure,
        scale_length=prob.L, m=prob.m, rank_rtol=float(rank_rtol),
        keep_order=setup.keep_order,
        _late=_Diagnostics(prob, sub, A0, theta_r, meas_p, meas_R, cov, float(rank_rtol)))


@dataclass(frozen=True)
class _Diagnostics:
    """Weak directions, parameter std and notes of one identification."""
    prob: "_Problem"
    sub: _Subspace
    A0: np.ndarray
    theta_hat: Optional[np.ndarray]    # (1, n) where the stack A_hat is taken (None: the nominal)
    meas_p: np.ndarray
    meas_R: Optional[np.ndarray]
    cov: Optional[np.ndarray]
    rank_rtol: float

    def run(self):
        prob, sub, Vf = self.prob, self.sub, self.sub.fit
        A_hat = self.A0 if self.theta_hat is None else \
            prob.evaluate(self.theta_hat, self.meas_p, self.meas_R, jacobian=True)[1][0]
        # Covariance of the estimate within the fitted subspace, at the estimate:
        # Cov_x = Vf (BᵀB)⁻¹ Vfᵀ = (Vf R⁻¹)(Vf R⁻¹)ᵀ with B = QR.
        if Vf.shape[1]:
            Rb = np.linalg.qr(A_hat @ Vf, mode="r")
            G = Vf @ solve_triangular(Rb, np.eye(Rb.shape[0]))
            param_std = np.sqrt(np.sum(G ** 2, axis=1)) / prob.D
        else:
            param_std = np.zeros(prob.n)
        s_vis, V_vis = _visible_at_estimate(prob, A_hat, sub, self.rank_rtol)
        weak = list(sub.weak)
        if self.cov is not None:
            for sv, v in zip(s_vis, V_vis.T):
                std, spread = 1.0 / sv, _spread(v, sub.cov_x)
                if std > spread:
                    weak.append(WeakDirection(
                        v.copy(), std, spread, False,
                        f"invisible at the nominal, weakly visible at the estimate (not "
                        f"fitted): estimate std {std * 1e3:.3g} mm > tolerance spread "
                        f"{spread * 1e3:.3g} mm (scaled, as lengths); largest components "
                        f"{_describe_direction(v, prob.names)}"))
        return tuple(weak), param_std, _notes(prob, sub, s_vis, V_vis, self.A0)


# ----------------------------------------------------------------------------
# identify_population
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class PopulationIdentification:
    """Result of :func:`identify_population` for R robots.

    delta : (R, n_params) [rad, m]; compliance : (R, k) or None.
    converged : (R,) bool — the fixed-Jacobian phase converged (relative
        correction ≤ tol or the rounding floor) and the estimated distance left
        to Gauss–Newton's fixed point after the last full step — last step ×
        (last / previous step) with two or more steps, the last step itself with
        one — is ≤ tol·‖x̂‖ (or the rounding floor).
    success, message : all robots converged?
    iterations : fixed-Jacobian iterations per robot (R,).
    gn_steps : full Gauss–Newton steps taken per robot.
    last_step : (R,) size of the last Gauss–Newton correction [m, scaled].
    n_identifiable, n_fitted, identifiable_basis, column_scale, names : as in
        :class:`IdentificationResult` (shared by all robots).
    residual_rms_before, residual_rms_after : {"position": (R,) [m], "orientation": (R,) [rad]}.
    """

    delta: np.ndarray
    compliance: Optional[np.ndarray]
    converged: np.ndarray
    success: bool
    message: str
    iterations: np.ndarray
    gn_steps: int
    last_step: np.ndarray
    n_identifiable: int
    n_fitted: int
    identifiable_basis: np.ndarray
    column_scale: np.ndarray
    names: tuple
    residual_rms_before: dict
    residual_rms_after: dict


def _chunks(fn, n, chunk):
    """fn(a, b) on the chunks of n robots, side by side on the kernels' pool
    (their numpy and LAPACK work releases the GIL, and their compiled loops
    then run inline); in this thread when called from the pool or with one
    chunk. Each chunk writes its own rows, so no result depends on the order."""
    spans = [(a, min(n, a + chunk)) for a in range(0, n, chunk)]
    if len(spans) < 2 or threads() < 2 or in_pool():
        for a, b in spans:
            fn(a, b)
        return
    futures = [pool().submit(fn, a, b) for a, b in spans]
    with stopping(futures):
        for f in futures:
            f.result()


def identify_population(model, q, measured_positions, *, measured_rotations=None,
                        noise_position=5e-5, noise_orientation=None, tolerance_cov=None,
                        compliance_torques=None, compliance_joints=None,
                        T_instrument_base=None, scale_length=None, max_iter=30, tol=1e-12,
                        rank_rtol=1e-8, gn_steps=2,
                        chunk=128, targets=None) -> PopulationIdentification:
    """Identify R robots measured at the same configurations.

    One factorisation of the nominal scaled stack restricted to the
    identifiable subspace is shared: fixed-Jacobian Newton iterations with each
    robot's exact residual, all robots at once as a matrix right-hand side,
    until each robot's correction is below ``tol·‖x̂‖`` (or the rounding
    floor). Its fixed point (residual orthogonal to the NOMINAL columns) is not
    Gauss–Newton's (orthogonal to the columns at the estimate) unless the
    residual vanishes, so ``gn_steps`` full Gauss–Newton steps per robot follow
    (Jacobian at its estimate, normal equations solved in one batched LAPACK
    call — they only solve for a correction far below the estimate). Near the
    solution Gauss–Newton's rate is ~ residual × curvature (≈ σ_noise/L;
    measured ≈ 1e-5…1e-6 for the PUMA at σ = 5–50 µm), so the first step
    lands within that fraction of its own length of the fixed point, and the
    second step measures the rate that the convergence flag uses.

    Parameters as :func:`identify`; measured_positions (R, m, 3) [m],
    measured_rotations (R, m, 3, 3); compliance torques are the model's,
    shared by the robots (m, k). ``chunk`` robots are evaluated at once.
    ``targets`` (K, 3) [m]: K points on the tool frame measured in position
    at every configuration, measured_positions then (R, m, K, 3).

    Returns
    -------
    PopulationIdentification
    """
    measure, noise_position, noise_orientation, scale_length = _check_settings(
        measured_rotations, noise_position, noise_orientation, scale_length)
    if int(gn_steps) < 0 or int(max_iter) < 1 or int(chunk) < 1:
        raise ValueError(f"need gn_steps ≥ 0, max_iter ≥ 1 and chunk ≥ 1, got "
                         f"{gn_steps}, {max_iter}, {chunk}")
    if targets is None:
        q, meas_p, meas_R = _prepare(model, q, measured_positions, measured_rotations,
                                     T_instrument_base, batch=True)
    else:                            # every target's rows checked and moved as one pose's
        K = np.asarray(targets).reshape(-1, 3).shape[0]
        p = np.asarray(measured_positions, dtype=float)
        if p.ndim != 4 or p.shape[2:] != (K, 3) or measured_rotations is not None:
            raise ValueError(f"with {K} targets measured_positions must have shape "
                             f"(R, m, {K}, 3) and no rotations, got {p.shape}")
        q0 = check_configurations(model, q, "q", "m")
        _, meas_p, meas_R = _prepare(model, np.repeat(q0, K, axis=0),
                                     p.reshape(p.shape[0], -1, 3), None, T_instrument_base,
                                     batch=True)
        q, meas_p = q0, meas_p.reshape(p.shape)
    tau, joints = _compliance_spec(model, compliance_torques, compliance_joints, q.shape[0])
    setup = _setup(model, q, measure=measure, noise_position=noise_position,
                   noise_orientation=noise_orientation, scale_length=scale_length, tau=tau,
                   joints=joints, tolerance_cov=tolerance_cov, rank_rtol=rank_rtol,
                   targets=targets)
    prob, sub = setup.prob, setup.sub
    R_rob = meas_p.shape[0]
    chunk = int(chunk)

    def residuals(theta, idx):
        out = np.empty((idx.size, prob.m * prob.rows))

        def part(a, b):
            sl = idx[a:b]
            out[a:b] = prob.residuals(theta[a:b], meas_p[sl],
                                      None if meas_R is None else meas_R[sl])
        _chunks(part, idx.size, chunk)
        return out

    Vf = sub.fit
    X = np.zeros((R_rob, prob.n))
    all_idx = np.arange(R_rob)
    r = residuals(X, all_idx)
    rms_before = prob.rms(r)
    iterations = np.zeros(R_rob, int)
    conv = np.zeros(R_rob, bool)
    if Vf.shape[1]:
        Pinv, floor = setup.population
        active = all_idx.copy()
        ra = r
        for it in range(1, int(max_iter) + 1):
            # einsum, not BLAS: a robot's row must not depend on which robots
            # share the matrix (gemm's blocking follows the row count)
            dX = np.einsum("sf,nf->sn", np.einsum("sm,fm->sf", ra, Pinv), Vf)   # (S, n)
            X[active] += dX
            iterations[active] = it
            step = np.linalg.norm(dX, axis=1)
            done = (step <= tol * np.linalg.norm(X[active], axis=1)) | (step <= floor)
            conv[active[done]] = True
            active = active[~done]
            if not active.size:
                break
            ra = residuals(X[active] / prob.D, active)
        last = np.zeros(R_rob)
        prev = np.zeros(R_rob)
        Vs = setup.Vs
        def gauss_newton(a, b):
            sl = slice(a, b)
            _, Nrm, g = prob.normal_equations(X[sl] / prob.D, meas_p[sl],
                                              None if meas_R is None else meas_R[sl], Vs)
            y = np.linalg.solve(Nrm, g[..., None])[..., 0]
            dX = np.einsum("sf,nf->sn", y, Vf)
            X[sl] += dX
            last[sl] = np.linalg.norm(dX, axis=1)

        for _ in range(int(gn_steps)):
            prev = last.copy()
            _chunks(gauss_newton, R_rob, chunk)
        if gn_steps:
            # Distance left to Gauss–Newton's fixed point: with two or more
            # steps, the last step times the observed rate (last / previous);
            # with one step, the step itself.
            if gn_steps >= 2:
                with np.errstate(divide="ignore", invalid="ignore"):
                    left = np.where(prev > 0, last * last / prev, last)
            else:
                left = last
            conv &= (left <= tol * np.linalg.norm(X, axis=1)) | (left <= floor)
        r = residuals(X / prob.D, all_idx)
    else:
        conv[:] = True
        last = np.zeros(R_rob)
    theta = X / prob.D
    delta, c, _ = prob.split(theta)
    ok = bool(np.all(conv))
    msg = ("all robots converged" if ok else
           f"{int(np.sum(~conv))} of {R_rob} robots did not converge")
    return PopulationIdentification(
        delta=delta, compliance=c if prob.k_c else None, converged=conv, success=ok,
        message=msg, iterations=iterations, gn_steps=int(gn_steps), last_step=last,
        n_identifiable=sub.rank, n_fitted=Vf.shape[1], identifiable_basis=sub.V,
        column_scale=prob.D, names=prob.names, residual_rms_before=rms_before,
        residual_rms_after=prob.rms(r))


# ----------------------------------------------------------------------------
# Scaled stack for observability and pose selection
# ----------------------------------------------------------------------------
def scaled_stack(model, q, deltas=None, *, measure="position", noise_position=5e-5,
                 noise_orientation=None, scale_length=None, compliance_torques=None,
                 compliance_joints=None, compliance=None) -> ScaledStack:
    """The scaled, whitened stack A = W·J·D⁻¹ at (q, δ) — the matrix whose
    rank, condition number and observability indices are reported.

    q : (m, n) [rad, m]; deltas : (n_params,) or None; compliance : (k,) or None
    (the estimate at which the compliance columns are evaluated).
    Returns :class:`ScaledStack` (A shape (m·rows, n_unknowns) [1/m]).

    >>> from tolerance.kinematics import KinematicModel
    >>> m = KinematicModel.from_dh([0.3, 0.0], [0.4, 0.3], [np.pi / 2, 0.0])
    >>> st = scaled_stack(m, np.zeros((4, 2)))
    >>> st.A.shape, float(st.column_scale[0])     # an angle column: L = 0.3 + 0.5 m
    ((12, 18), 0.8)
    """
    measure = _check_measure(measure)
    noise_position = _check_positive(noise_position, "noise_position")
    if noise_orientation is not None:
        noise_orientation = _check_positive(noise_orientation, "noise_orientation")
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != model.n_joints:
        raise ValueError(f"q must have shape (m, {model.n_joints}), got {q.shape}")
    tau, joints = _compliance_spec(model, compliance_torques, compliance_joints, q.shape[0])
    prob = _Problem(model, q, measure=measure, noise_position=noise_position,
                    noise_orientation=noise_orientation, scale_length=scale_length,
                    tau=tau, joints=joints)
    theta = np.zeros((1, prob.n))
    theta[0, :model.n_params] = model._check_deltas(deltas)
    if compliance is not None:
        theta[0, model.n_params:] = np.asarray(compliance, dtype=float).reshape(prob.k_c)
    dummy_p = np.zeros((1, prob.m, 3))
    dummy_R = np.broadcast_to(np.eye(3), (1, prob.m, 3, 3)) if prob.pose else None
    _, A = prob.evaluate(theta, dummy_p, dummy_R, jacobian=True)
    return ScaledStack(A[0], prob.D, prob.w, prob.names, measure, prob.m, prob.L)
