"""The drives' fixed point of many robots at shared commanded configurations.

A simulated robot is commanded to the configurations q (P, n) every robot of
a population shares; its motors end at q + e (encoder quantisation, its own
per pose) and its masses differ from the model's by a few per cent. The
equilibrium is that of :meth:`ComplianceModel.deflect`,
``x = T(x) = [q + e − φ(g(x)), −M(x)/k_b]`` (link values x and bearing tilt),
solved per robot and configuration — but started from a prediction and
iterated with a Newton matrix, both taken once per configuration from the
model's own arm:

- the nominal solution X₀(q) (e = 0, the model's masses) and its first-order
  change with e and with each mass, X ≈ X₀ + P_e·e + P_m·Δm (the implicit
  function theorem: dX = (I − T_x)⁻¹·(T_e·de + T_m·dm));
- passes X ← Y − (K − I)·(X − Y), Y = T(X), K = (I − T_x)⁻¹ at X₀ (rows of
  rigid joints zero: there Y is q + e, as in the plain passes).

The plain passes contract by |T_x| ≈ 1e-3 a pass from q + e (4 passes to the
stopping rule); here the start is within ~1e-9 rad and a pass contracts by
|T_x(robot) − T_x(X₀)| ≈ 5e-5, so two passes meet the same rule
(largest update below PASS_TOL) and leave ~1e-17 rad instead of ~1e-15.
Robots far from the model (a harmonic drive past another knee than the
nominal arm's) take more passes, never a different answer. Each robot and
configuration is solved on its own: results do not depend on the batch.
"""
from __future__ import annotations

import threading

import numpy as np

from .jit import HAVE_NUMBA, njit

__all__ = ["Reference", "reference", "deflect_near"]

_LOCK = threading.Lock()      # one thread builds a model's reference, the others wait for it

_H_STATE = 1e-7      # [rad, m] central-difference step of T in the link values and tilt
_H_TORQUE = 1e-6     # [N·m] central-difference step of φ


class Reference:
    """Per configuration: X₀ (P, N), P_e (P, N, n), P_m (P, N, n + 1),
    K − I (P, N, N), θ_ref = q + offsets and its cosines and sines (P, n);
    N = n + 2 (link values, then the bearing tilt)."""

    def __init__(self, X0, Pe, Pm, Kc, th0, c0, s0):
        self.X0, self.Pe, self.Pm, self.Kc = X0, Pe, Pm, Kc
        self.th0, self.c0, self.s0 = th0, c0, s0


def _unit_mass_arrays(cm):
    """Chain arrays of the model's arm with one unit point mass at a time:
    links 0 … n−1 at their centres, then the payload at its own (n + 1 sets)."""
    g = cm.gravity
    shapes, axes, prismatic, _, _ = g._chain_arrays
    n = g.model.n_joints
    coms = g.coms.reshape(n, 3)
    out = []
    for k in range(n + 1):
        m = np.zeros(n)
        c = coms.copy()
        if k < n:
            m[k] = 1.0
        else:
            m[-1] = 1.0
            c[-1] = np.asarray(g.payload[1], dtype=float) if g.payload is not None else 0.0
        out.append((shapes, axes, prismatic, m, np.ascontiguousarray(c)))
    return out


def _T(cm, q, X):
    """The plain pass T (K, N) at states X (K, N) for commanded q (K, n),
    e = 0, the model's masses (numpy around the compiled statics)."""
    n = cm.n_joints
    g = cm.gravity._gravity(np.concatenate([X[:, n:], X[:, :n] + cm.gravity.model.offsets], 1))
    out = np.empty_like(X)
    out[:, :n] = q - cm._phi(g[:, 2:])
    kb = cm.bearing_stiffness
    out[:, n:] = 0.0 if kb is None else -g[:, :2] / np.asarray(kb)
    return out


def reference(cm, q) -> Reference:
    """`Reference` of the compliance model `cm` at configurations q (P, n)
    (numba: the statics of unit masses come from its compiled rows)."""
    from .gravity import _gravity_nb
    q = np.ascontiguousarray(q, dtype=float)
    P, n = q.shape
    N = n + 2
    d = cm.deflect(q)
    X0 = np.concatenate([d.q_link, d.tilt], axis=1)
    # T_x by central differences, all configurations and columns at once
    steps = np.eye(N) * _H_STATE
    Xp = (X0[:, None, :] + steps[None]).reshape(-1, N)
    Xm = (X0[:, None, :] - steps[None]).reshape(-1, N)
    qq = np.repeat(q, N, axis=0)
    Tx = ((_T(cm, qq, Xp) - _T(cm, qq, Xm)) / (2 * _H_STATE)).reshape(P, N, N)
    Tx = np.swapaxes(Tx, 1, 2)                                   # [p, output, input]
    rigid = np.ones(N, dtype=bool)
    rigid[list(cm.drives)] = False
    if cm.bearing_stiffness is not None:
        rigid[n:] = False
    Tx[:, rigid, :] = 0.0
    K = np.linalg.inv(np.eye(N)[None] - Tx)
    Kc = K - np.eye(N)[None]
    Kc[:, rigid, :] = 0.0
    # T_e = [I; 0]; T_m: −φ'(τ₀)·g_k for the joints, −M_k/k_b for the tilt
    Pe = K[:, :, :n].copy()
    tau0 = d.torques
    dphi = (cm._phi(tau0 + _H_TORQUE) - cm._phi(tau0 - _H_TORQUE)) / (2 * _H_TORQUE)
    rows = np.concatenate([X0[:, n:], X0[:, :n] + cm.gravity.model.offsets], axis=1)
    rows = np.ascontiguousarray(rows)
    gvec = np.asarray(cm.gravity.gravity, dtype=float)
    Tm = np.zeros((P, N, n + 1))
    kb = cm.bearing_stiffness
    for k, arrays in enumerate(_unit_mass_arrays(cm)):
        gk = np.empty_like(rows)
        _gravity_nb(rows, arrays, gvec, gk)
        Tm[:, :n, k] = -dphi * gk[:, 2:]
        if kb is not None:
            Tm[:, n:, k] = -gk[:, :2] / np.asarray(kb)
    Tm[:, rigid, :] = 0.0
    Pm = K @ Tm
    th0 = q + cm.gravity.model.offsets
    return Reference(np.ascontiguousarray(X0), np.ascontiguousarray(Pe), np.ascontiguousarray(Pm),
                     np.ascontiguousarray(Kc), np.ascontiguousarray(th0), np.cos(th0), np.sin(th0))


if HAVE_NUMBA:
    from .compliance import MAX_PASSES, PASS_TOL, _cos_sin_near, _phi_nb, _store_nb
    from .gravity import _statics

    @njit(cache=True, nogil=True)
    def _deflect_near_nb(a, b, q, e, dm, shapes, axes, prismatic, masses, coms, gvec, offsets,
                         kind, hd, kb, X0, Pe, Pm, Kc, th0, c0, s0, q_link, tilt, gen, iters,
                         resid):
        """Robots a … b−1 at configurations q (P, n), motors at q + e[s]
        (R, P, n), masses Δm = dm[s] (R, n + 1) off the model's (lumped:
        masses, coms (R, n, ·)); the module docstring's passes. The statics
        are inlined (`gravity._statics`): a call with its dozen arrays cost a
        third of it. The products with P_e, P_m and K − I go four rows at a
        time, each row's sum in the order of the single-row loop (what this
        kernel did before, bit for bit: tests/unit/test_drive_kernels_bits.py)."""
        n = axes.shape[0]
        P = q.shape[0]
        N = n + 2
        G = np.empty(n + 2)
        AX = np.empty(3 * (n + 2))
        ORG = np.empty(3 * (n + 2))
        FIRST = np.empty(3 * n)
        X = np.empty(N)
        Y = np.empty(N)
        D = np.empty(N)
        Z = np.empty(N)
        TH = np.empty(n)
        CQ, SQ = np.empty(n), np.empty(n)
        bearing = kb[0] > 0.0
        for s in range(a, b):
            ms, cs = masses[s], coms[s]
            for p in range(P):
                # four rows at a time: four independent sums (each in its own
                # order, so the same bits) for the processor to overlap
                i0 = 0
                while i0 + 3 < N:
                    a0, a1, a2, a3 = X0[p, i0], X0[p, i0 + 1], X0[p, i0 + 2], X0[p, i0 + 3]
                    for j in range(n):
                        ej = e[s, p, j]
                        a0 += Pe[p, i0, j] * ej
                        a1 += Pe[p, i0 + 1, j] * ej
                        a2 += Pe[p, i0 + 2, j] * ej
                        a3 += Pe[p, i0 + 3, j] * ej
                    for k in range(n + 1):
                        dk = dm[s, k]
                        a0 += Pm[p, i0, k] * dk
                        a1 += Pm[p, i0 + 1, k] * dk
                        a2 += Pm[p, i0 + 2, k] * dk
                        a3 += Pm[p, i0 + 3, k] * dk
                    X[i0], X[i0 + 1], X[i0 + 2], X[i0 + 3] = a0, a1, a2, a3
                    i0 += 4
                for i in range(i0, N):
                    acc = X0[p, i]
                    for j in range(n):
                        acc += Pe[p, i, j] * e[s, p, j]
                    for k in range(n + 1):
                        acc += Pm[p, i, k] * dm[s, k]
                    X[i] = acc
                change = 0.0
                it = 0
                for it in range(1, MAX_PASSES + 1):
                    for j in range(n):
                        TH[j] = X[j] + offsets[j]
                        if prismatic[j]:
                            CQ[j], SQ[j] = 1.0, 0.0
                        else:
                            CQ[j], SQ[j] = _cos_sin_near(TH[j], th0[p, j], c0[p, j], s0[p, j])
                    cx, sx = _cos_sin_near(X[n], 0.0, 1.0, 0.0)
                    cy, sy = _cos_sin_near(X[n + 1], 0.0, 1.0, 0.0)
                    _statics(cx, sx, cy, sy, TH, CQ, SQ, shapes, axes, prismatic, ms, cs, gvec,
                             G, AX, ORG, FIRST)
                    for j in range(n):
                        Y[j] = (q[p, j] + e[s, p, j]) - _phi_nb(G[2 + j], kind[j], hd[j])
                    if bearing:
                        Y[n], Y[n + 1] = -G[0] / kb[0], -G[1] / kb[1]
                    else:
                        Y[n], Y[n + 1] = 0.0, 0.0
                    for i in range(N):
                        D[i] = X[i] - Y[i]
                    i0 = 0
                    while i0 + 3 < N:
                        a0, a1, a2, a3 = Y[i0], Y[i0 + 1], Y[i0 + 2], Y[i0 + 3]
                        for k in range(N):
                            dk = D[k]
                            a0 -= Kc[p, i0, k] * dk
                            a1 -= Kc[p, i0 + 1, k] * dk
                            a2 -= Kc[p, i0 + 2, k] * dk
                            a3 -= Kc[p, i0 + 3, k] * dk
                        Z[i0], Z[i0 + 1], Z[i0 + 2], Z[i0 + 3] = a0, a1, a2, a3
                        i0 += 4
                    for i in range(i0, N):
                        acc = Y[i]
                        for k in range(N):
                            acc -= Kc[p, i, k] * D[k]
                        Z[i] = acc
                    change = 0.0
                    for i in range(N):
                        change = max(change, abs(Z[i] - X[i]))
                        X[i] = Z[i]
                    if change < PASS_TOL:
                        break
                _store_nb(s, p, it, change, G, X, X[n], X[n + 1], q_link, tilt, gen, iters, resid)


def deflect_near(cm, q, e, link_masses, payload_masses=None):
    """:meth:`ComplianceModel.deflect_robots` of R robots commanded to the
    same configurations q (P, n), motors at q + e (e (R, P, n), None: at q):
    a :class:`~tolerance.compliance.Deflection` of leading shape (R, P), the
    same equilibrium (within PASS_TOL's rule, ~1e-17 rad here) by the module
    docstring's passes. Without numba, or for a stiffness model the compiled
    loop does not know, the plain passes."""
    from .compliance import Deflection, deflection_outputs
    q = np.ascontiguousarray(q, dtype=float)
    g = cm.gravity
    n = cm.n_joints
    lm = np.asarray(link_masses, dtype=float).reshape(-1, n)
    R, P = lm.shape[0], q.shape[0]
    e = np.zeros((R, P, n)) if e is None else np.ascontiguousarray(e, dtype=float)
    arrays = cm._drive_arrays()
    if not HAVE_NUMBA or cm.is_rigid or arrays is None or R * P == 0:
        return cm.deflect_robots(np.ascontiguousarray(q[None] + e), lm, payload_masses)
    key = ("near", q.shape, q.tobytes())
    with _LOCK:
        ref = cm._memo.get(key)
        if ref is None:
            ref = reference(cm, q)
            cm._memo[key] = ref
    masses, coms = cm.robot_masses(lm, payload_masses)
    dm = np.zeros((R, n + 1))
    dm[:, :n] = lm - g.masses
    if g.payload is not None and payload_masses is not None:
        dm[:, n] = np.asarray(payload_masses, dtype=float) - g.payload_mass
    kind, hd, kb = arrays
    from .jit import DEFLECT_CALL_WORK, over_rows, rows_per_call
    shapes, axes, prismatic = g._chain_arrays[:3]
    outs = deflection_outputs(R, P, n)
    over_rows(_deflect_near_nb, R, q, e, dm, shapes, axes, prismatic, masses,
              np.ascontiguousarray(coms), np.asarray(g.gravity, dtype=float),
              np.asarray(g.model.offsets, dtype=float), kind, hd, kb, ref.X0, ref.Pe, ref.Pm,
              ref.Kc, ref.th0, ref.c0, ref.s0, *outs,
              min_rows=max(1, 2048 // max(P, 1)), max_rows=rows_per_call(DEFLECT_CALL_WORK, P))
    return Deflection.of_outputs(*outs)
