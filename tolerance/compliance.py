"""Joint and base-bearing compliance under gravity and payload (DOMAIN.md §5).

:class:`ComplianceModel`: the link angles the arm actually takes when its
motors are at ``q_motor`` and the tilt of the whole arm on its bearing, from
the drives' stiffness models (:mod:`tolerance.stiffness`) loaded by the
static torques of the arm (:class:`~tolerance.gravity.GravityModel`). Those
names are importable from here too.

Sign conventions (verified in ``tests/unit/test_compliance.py``)
-----------------------------------------------------------------
- A drive is a torsional spring between motor and link carrying the torque
  it supplies, ``K·(q_motor − q_link) = g(q_link)``, so the link lags by
  ``−φ(g)``: ``q_link = q_motor − φ(g(q_link))``. A horizontal arm sags: its
  tip goes down.
- The base bearing is modelled by two passive revolute joints about x and y
  at the mounting origin, placed before ``As_0``: the mounting frame of the
  tilted arm is ``Rx(t_x)·Ry(t_y)``. The bearing is a spring ``−k·t = M``
  for the moment M it supplies, so ``t = −M/k``. An arm reaching along +x
  tilts with ``t_y > 0``, which moves +x towards −z: it leans over.
- A vertical first axis (parallel to gravity) carries no gravity torque: its
  drive's stiffness does not matter, only the bearing's.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Mapping, Optional

import numpy as np

from .gravity import STANDARD_GRAVITY, GravityModel, _check_q, perturb_masses
from .jit import HAVE_NUMBA, njit
from .stiffness import (HarmonicDriveStiffness, LinearStiffness, _check_stiffness,
                        encoder_resolution)

__all__ = ["LinearStiffness", "HarmonicDriveStiffness", "GravityModel", "ComplianceModel",
           "Deflection", "perturb_masses", "encoder_resolution", "MAX_PASSES", "PASS_TOL",
           "STANDARD_GRAVITY"]

MAX_PASSES = 10                        # fixed-point passes of ComplianceModel.deflect
PASS_TOL = 1e-12                       # [rad] stop when the largest update is below this

if HAVE_NUMBA:
    from .gravity import _gravity_cs_nb
    from .kernels import _SMALL, _cos_series, _sin_series

    @njit(cache=True, nogil=True, inline="always")
    def _cos_sin_near(th, th0, c0, s0):
        """cos and sin of th from those of th0 (c0, s0): the addition theorem
        with the series of the small step (exact to double precision below
        1/64, `kernels._SMALL`), libm past it. The drives' passes move the
        joints by their deflections (≲ 1e-3 rad) from the first pass's angles,
        so every pass after the first needs no libm call (a third of a pass)."""
        d = th - th0
        if abs(d) < _SMALL:
            cd, sd = _cos_series(d), _sin_series(d)
            return c0 * cd - s0 * sd, s0 * cd + c0 * sd
        return np.cos(th), np.sin(th)

    @njit(cache=True, nogil=True, inline="always")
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

    @njit(cache=True, nogil=True, inline="always")
    def _store_nb(s, p, it, change, G, X, t0, t1, q_link, tilt, gen, iters, resid):
        """One configuration's solution into the outputs of `deflection_outputs`."""
        n = q_link.shape[2]
        iters[s, p], resid[s, p] = it, change
        for j in range(n + 2):
            gen[s, p, j] = G[j]
        for j in range(n):
            q_link[s, p, j] = X[j]
        tilt[s, p, 0], tilt[s, p, 1] = t0, t1

    @njit(cache=True, nogil=True)
    def _deflect_robots_nb(a, b, q_motor, shapes, axes, prismatic, masses, coms, gvec,
                           offsets, kind, hd, kb, q_link, tilt, gen, iters, resid):
        """`ComplianceModel._deflect` of robots a … b−1 (q_motor (R, P, n),
        robot r with its own masses and centres), one configuration at a time:
        the same passes and stopping rule per configuration, the joints'
        sines and cosines after the first pass carried from it
        (`_cos_sin_near`: to rounding, within a few units of the last place)."""
        n = axes.shape[0]
        P = q_motor.shape[1]
        G = np.empty(n + 2)
        AX = np.empty(3 * (n + 2))
        ORG = np.empty(3 * (n + 2))
        FIRST = np.empty(3 * n)
        QL = np.empty(n)
        TH = np.empty(n)
        TH0, C0, S0 = np.empty(n), np.empty(n), np.empty(n)
        CQ, SQ = np.empty(n), np.empty(n)
        for s in range(a, b):
            ms, cs = masses[s], coms[s]
            for p in range(P):
                for j in range(n):
                    QL[j] = q_motor[s, p, j]
                    TH0[j] = QL[j] + offsets[j]
                    C0[j], S0[j] = np.cos(TH0[j]), np.sin(TH0[j])
                T0, T1 = 0.0, 0.0
                change = 0.0
                it = 0
                for it in range(1, MAX_PASSES + 1):
                    for j in range(n):
                        TH[j] = QL[j] + offsets[j]
                        CQ[j], SQ[j] = _cos_sin_near(TH[j], TH0[j], C0[j], S0[j])
                    cx, sx = _cos_sin_near(T0, 0.0, 1.0, 0.0)
                    cy, sy = _cos_sin_near(T1, 0.0, 1.0, 0.0)
                    _gravity_cs_nb(cx, sx, cy, sy, TH, CQ, SQ, shapes, axes, prismatic, ms, cs,
                                   gvec, G, AX, ORG, FIRST)
                    change = 0.0
                    for j in range(n):
                        new = q_motor[s, p, j] - _phi_nb(G[2 + j], kind[j], hd[j])
                        change = max(change, abs(new - QL[j]))
                        QL[j] = new
                    if kb[0] > 0.0:
                        n0, n1 = -G[0] / kb[0], -G[1] / kb[1]
                        change = max(change, max(abs(n0 - T0), abs(n1 - T1)))
                        T0, T1 = n0, n1
                    if change < PASS_TOL:
                        break
                _store_nb(s, p, it, change, G, QL, T0, T1, q_link, tilt, gen, iters, resid)


def deflection_outputs(R: int, P: int, n: int) -> tuple:
    """The compiled fixed points' outputs for R robots at P configurations:
    q_link (R, P, n), tilt (R, P, 2), [M, τ] (R, P, n + 2), passes, last update."""
    return (np.empty((R, P, n)), np.empty((R, P, 2)), np.empty((R, P, n + 2)),
            np.empty((R, P), dtype=np.int64), np.empty((R, P)))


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

    @classmethod
    def of_outputs(cls, q_link, tilt, gen, iterations, residual) -> "Deflection":
        """From the arrays of `deflection_outputs` ([M, τ] split)."""
        return cls(q_link, tilt, gen[..., 2:], gen[..., :2], iterations, residual)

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
        # the numpy passes over the compiled statics: the forward mode and one
        # robot's simulation need no compiled fixed point (2.4 s of compiling);
        # `deflect_robots` agrees with them to rounding
        out = self._deflect(q_motor)
        # Shared with later calls (which do not modify them) and left
        # writeable: a read-only array is another type to the compiled
        # kernels it goes into, one more compile.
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
        from .jit import DEFLECT_CALL_WORK, over_rows, rows_per_call
        shapes, axes, prismatic = self.gravity._chain_arrays[:3]
        arrays = self._drive_arrays()
        if arrays is None:
            return self._deflect_each(q_motor, masses, coms)
        kind, hd, kb = arrays
        qm = np.ascontiguousarray(q_motor)
        outs = deflection_outputs(R_rob, P, n)
        over_rows(_deflect_robots_nb, R_rob, qm, shapes, axes, prismatic, masses,
                  np.ascontiguousarray(coms), np.asarray(self.gravity.gravity),
                  np.asarray(self.gravity.model.offsets, dtype=float), kind, hd, kb,
                  *outs, min_rows=max(1, 2048 // max(P, 1)),
                  max_rows=rows_per_call(DEFLECT_CALL_WORK, P))
        return Deflection.of_outputs(*outs)

    def _drive_arrays(self):
        """(kind (n,), parameters (n, 7), bearing (2,)) of the compiled loops'
        drives — kind 1 linear, 2 harmonic drive, 0 rigid; None when a drive
        has a stiffness model they do not know."""
        n = self.n_joints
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
                return None
        kb = np.zeros(2) if self.bearing_stiffness is None else np.asarray(self.bearing_stiffness)
        return kind, hd, kb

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
