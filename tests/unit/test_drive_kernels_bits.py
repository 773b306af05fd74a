"""The drives' compiled fixed points and statics give, bit for bit, what the
kernels they replaced gave (bc74032: the statics called as a function, its
drive map too). Those kernels are copied below as the reference, compiled
here without a cache; every output (link values, tilt, torques and moments,
passes, last update) must be equal to the last bit, on chains with revolute
and prismatic joints, axes along ±x, ±y, ±z and general ones, linear and
harmonic drives, with and without a base bearing, for an odd number of
robots and whatever range the robots are split into."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from tolerance.jit import HAVE_NUMBA

if not HAVE_NUMBA:
    pytest.skip("compares compiled kernels", allow_module_level=True)

from numba import njit  # noqa: E402

import tolerance  # noqa: E402
from calibration.studies import Simulator  # noqa: E402
from model_zoo import MODELS, random_q  # noqa: E402
from tolerance.compliance import (MAX_PASSES, PASS_TOL, ComplianceModel,  # noqa: E402
                                  HarmonicDriveStiffness, LinearStiffness, _cos_sin_near,
                                  _store_nb, deflection_outputs)
from tolerance.deflect_near import deflect_near, reference  # noqa: E402
from tolerance.gravity import GravityModel  # noqa: E402
from tolerance.kinematics import KinematicModel  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


# -- the reference: the kernels as they were (bc74032), uncached ------------------
@njit(nogil=True)
def _old_gravity_cs(cx, sx, cy, sy, qq, CQ, SQ, shapes, axes, prismatic, masses, coms, gvec,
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
    same products in the same order, so the same bits."""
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

@njit(nogil=True)
def _old_phi(tau, kind, hd):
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

@njit(nogil=True)
def _old_deflect_robots(a, b, q_motor, shapes, axes, prismatic, masses, coms, gvec,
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
                _old_gravity_cs(cx, sx, cy, sy, TH, CQ, SQ, shapes, axes, prismatic, ms, cs,
                               gvec, G, AX, ORG, FIRST)
                change = 0.0
                for j in range(n):
                    new = q_motor[s, p, j] - _old_phi(G[2 + j], kind[j], hd[j])
                    change = max(change, abs(new - QL[j]))
                    QL[j] = new
                if kb[0] > 0.0:
                    n0, n1 = -G[0] / kb[0], -G[1] / kb[1]
                    change = max(change, max(abs(n0 - T0), abs(n1 - T1)))
                    T0, T1 = n0, n1
                if change < PASS_TOL:
                    break
            _store_nb(s, p, it, change, G, QL, T0, T1, q_link, tilt, gen, iters, resid)

@njit(nogil=True)
def _old_deflect_near(a, b, q, e, dm, shapes, axes, prismatic, masses, coms, gvec, offsets,
                     kind, hd, kb, X0, Pe, Pm, Kc, th0, c0, s0, q_link, tilt, gen, iters,
                     resid):
    """Robots a … b−1 at configurations q (P, n), motors at q + e[s]
    (R, P, n), masses Δm = dm[s] (R, n + 1) off the model's (lumped:
    masses, coms (R, n, ·)); the module docstring's passes."""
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
    TH = np.empty(n)
    CQ, SQ = np.empty(n), np.empty(n)
    bearing = kb[0] > 0.0
    for s in range(a, b):
        ms, cs = masses[s], coms[s]
        for p in range(P):
            for i in range(N):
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
                _old_gravity_cs(cx, sx, cy, sy, TH, CQ, SQ, shapes, axes, prismatic, ms, cs,
                               gvec, G, AX, ORG, FIRST)
                for j in range(n):
                    Y[j] = (q[p, j] + e[s, p, j]) - _old_phi(G[2 + j], kind[j], hd[j])
                if bearing:
                    Y[n], Y[n + 1] = -G[0] / kb[0], -G[1] / kb[1]
                else:
                    Y[n], Y[n + 1] = 0.0, 0.0
                for i in range(N):
                    D[i] = X[i] - Y[i]
                change = 0.0
                for i in range(N):
                    acc = Y[i]
                    for k in range(N):
                        acc -= Kc[p, i, k] * D[k]
                    change = max(change, abs(acc - X[i]))
                    X[i] = acc
                if change < PASS_TOL:
                    break
            _store_nb(s, p, it, change, G, X, X[n], X[n + 1], q_link, tilt, gen, iters, resid)


@njit(nogil=True)
def _old_gravity_rows(qq, chain, gvec, out):
    shapes, axes, prismatic, masses, coms = chain
    n = axes.shape[0]
    AX = np.empty(3 * (n + 2))
    ORG = np.empty(3 * (n + 2))
    FIRST = np.empty(3 * n)
    CQ, SQ = np.empty(n), np.empty(n)
    for k in range(qq.shape[0]):
        t = qq[k, 2:]
        for i in range(n):
            CQ[i], SQ[i] = np.cos(t[i]), np.sin(t[i])
        _old_gravity_cs(np.cos(qq[k, 0]), np.sin(qq[k, 0]), np.cos(qq[k, 1]), np.sin(qq[k, 1]),
                        t, CQ, SQ, shapes, axes, prismatic, masses, coms, gvec, out[k], AX, ORG,
                        FIRST)


# -- the cases ------------------------------------------------------------------
def _flipped_arm6():
    """arm6 with every axis reversed: joints about −z, −y, +y, −x, −y, −x."""
    m = MODELS["arm6"]()
    return KinematicModel(m.shapes, ["revolute"] * m.n_joints, -np.asarray(m.axes))


def _zoo_case(model, *, linear, bearing, seed):
    n = model.n_joints
    rng = np.random.default_rng(seed)
    links = [(float(rng.uniform(1, 8)), tuple(rng.uniform(-0.2, 0.2, 3))) for _ in range(n)]
    g = GravityModel(model, links, payload=(3.0, tuple(model.shapes[-1][:3, 3])))
    drives = {}
    for j in range(n - 1):
        if model.prismatic[j]:
            drives[j] = LinearStiffness(2e5)
        elif linear:
            drives[j] = LinearStiffness(float(rng.uniform(1e4, 4e4)))
        else:
            drives[j] = HarmonicDriveStiffness(10.0, 40.0, 2e4, 3.5e4, 4e4)
    return ComplianceModel(g, drives, 5e6 if bearing else None), random_q(model, rng, 19)


@pytest.fixture(scope="module")
def cases():
    sim = Simulator(tolerance.load_design(ROOT / "examples/puma560.yaml"))
    out = {"puma560": (sim.compliance, sim.validation_poses(23))}
    for name, model, linear, bearing in [("arm6", MODELS["arm6"](), False, True),
                                         ("arm6-flipped", _flipped_arm6(), True, False),
                                         ("gantry", MODELS["gantry"](), False, True),
                                         ("mixed_chain", MODELS["mixed_chain"](), True, True)]:
        out[name] = _zoo_case(model, linear=linear, bearing=bearing, seed=len(out))
    return out


def _robots(cm, q, R, seed):
    n = cm.n_joints
    rng = np.random.default_rng(seed)
    e = rng.normal(0.0, 2e-5, (R, q.shape[0], n))
    e[0] = 0.0                                        # one robot at the model's motors
    lm = cm.gravity.masses * (1 + rng.uniform(-0.1, 0.1, (R, n)))
    lm[1] *= 1.4                                      # one far from the model: more passes
    pm = cm.gravity.payload_mass * (1 + rng.uniform(-0.1, 0.1, R))
    return e, lm, pm


def _assert_same(got, want):
    for name, g, w in zip(("q_link", "tilt", "generalized gravity", "passes", "last update"),
                          got, want):
        assert g.dtype == w.dtype and np.array_equal(g, w), name


CASES = ["puma560", "arm6", "arm6-flipped", "gantry", "mixed_chain"]


@pytest.mark.parametrize("name", CASES)
def test_deflect_near_bit_for_bit(cases, name):
    cm, q = cases[name]
    q = np.ascontiguousarray(q, dtype=float)
    R, P, n = 7, q.shape[0], cm.n_joints
    e, lm, pm = _robots(cm, q, R, 5)
    got = deflect_near(cm, q, e, lm, pm)
    # the reference kernel on the same arguments, robots in uneven ranges
    g = cm.gravity
    ref = reference(cm, q)
    masses, coms = cm.robot_masses(lm, pm)
    dm = np.zeros((R, n + 1))
    dm[:, :n] = lm - g.masses
    dm[:, n] = pm - g.payload_mass
    kind, hd, kb = cm._drive_arrays()
    shapes, axes, prismatic = g._chain_arrays[:3]
    outs = deflection_outputs(R, P, n)
    for a, b in [(0, 3), (3, 4), (4, 7)]:
        _old_deflect_near(a, b, q, e, dm, shapes, axes, prismatic, masses,
                          np.ascontiguousarray(coms), np.asarray(g.gravity, dtype=float),
                          np.asarray(g.model.offsets, dtype=float), kind, hd, kb, ref.X0, ref.Pe,
                          ref.Pm, ref.Kc, ref.th0, ref.c0, ref.s0, *outs)
    assert np.min(outs[3]) >= 2                                    # the passes were run
    assert np.max(np.abs(outs[0] - q - e)) > 1e-7                  # the robots do deflect
    _assert_same((got.q_link, got.tilt,
                  np.concatenate([got.bearing_moments, got.torques], axis=-1), got.iterations,
                  got.residual), outs)
    # a robot alone, or with other neighbours, gets the same bits
    for r in (0, R - 1):
        one = deflect_near(cm, q, e[r:r + 1], lm[r:r + 1], pm[r:r + 1])
        assert np.array_equal(one.q_link[0], got.q_link[r])
        assert np.array_equal(one.torques[0], got.torques[r])


@pytest.mark.parametrize("name", CASES)
def test_plain_passes_and_statics_bit_for_bit(cases, name):
    """`deflect_robots` (the plain passes from q + e) and the compiled
    statics rows of `GravityModel._gravity` against the previous kernels."""
    cm, q = cases[name]
    q = np.ascontiguousarray(q, dtype=float)
    R, P, n = 3, q.shape[0], cm.n_joints
    e, lm, pm = _robots(cm, q, R, 6)
    qm = np.ascontiguousarray(q[None] + e)
    got = cm.deflect_robots(qm, lm, pm)
    g = cm.gravity
    masses, coms = cm.robot_masses(lm, pm)
    kind, hd, kb = cm._drive_arrays()
    shapes, axes, prismatic = g._chain_arrays[:3]
    outs = deflection_outputs(R, P, n)
    _old_deflect_robots(0, R, qm, shapes, axes, prismatic, masses, np.ascontiguousarray(coms),
                        np.asarray(g.gravity), np.asarray(g.model.offsets, dtype=float), kind, hd,
                        kb, *outs)
    _assert_same((got.q_link, got.tilt,
                  np.concatenate([got.bearing_moments, got.torques], axis=-1), got.iterations,
                  got.residual), outs)
    rows = np.concatenate([got.tilt[0], got.q_link[0] + g.model.offsets], axis=1)
    rows[0, :2] = (3e-3, -2e-3)                                   # a tilt libm must take
    new = g._gravity(rows)
    old = np.empty_like(rows)
    _old_gravity_rows(np.ascontiguousarray(rows), g._chain_arrays, np.asarray(g.gravity), old)
    assert np.array_equal(new, old)
    assert np.max(np.abs(new[:, 2:])) > 1.0                       # the arm does load its drives
