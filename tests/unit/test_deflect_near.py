"""Simulated robots near shared commanded configurations: the drives' fixed
point (tolerance.deflect_near), started from the model arm's first-order
prediction and iterated with its Newton matrix, must land on each robot's
own equilibrium; the tool positions (tolerance.near_chain) must be the
chain's. References: the fixed point of Pinocchio's
computeGeneralizedGravity on the robot's own masses, iterated here to 1e-16
rad (independent of the compiled statics), the plain passes, and the numpy
chain."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import tolerance
from calibration.studies import Simulator
from test_batched_simulation import _pinocchio_fixed_point
from tolerance.compliance import LinearStiffness
from tolerance.deflect_near import deflect_near
from tolerance.jit import HAVE_NUMBA
from tolerance.near_chain import near_positions
from model_zoo import MODELS, random_deltas, random_q

ROOT = Path(__file__).resolve().parents[2]
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="the Newton passes are compiled")


@pytest.fixture(scope="module")
def sim():
    return Simulator(tolerance.load_design(ROOT / "examples/puma560.yaml"))


def _robots(sim, R, P, seed, *, spread=1.0):
    _, _, lm, pm = sim.population(R)
    rng = np.random.default_rng(seed)
    q = sim.validation_poses(P)
    e = rng.uniform(-1.5e-5, 1.5e-5, (R, P, q.shape[1])) * spread
    return q, e, lm, pm


def _by_pinocchio(cm, q, e, lm, pm):
    """Each robot's (q_link, tilt) by `_pinocchio_fixed_point` on its own masses."""
    com_payload = cm.gravity.payload[1]
    return [_pinocchio_fixed_point(cm, tuple((m, c) for m, (_, c) in zip(lm[r], cm.gravity.links)),
                                   (pm[r], com_payload), q + e[r]) for r in range(len(lm))]


@needs_numba
def test_each_robots_equilibrium_by_pinocchio(sim):
    cm = sim.compliance
    q, e, lm, pm = _robots(sim, 4, 17, 1)
    got = deflect_near(cm, q, e, lm, pm)
    for r, (ref_q, ref_t) in enumerate(_by_pinocchio(cm, q, e, lm, pm)):
        np.testing.assert_allclose(got.q_link[r], ref_q, rtol=0, atol=1e-14)
        np.testing.assert_allclose(got.tilt[r], ref_t, rtol=0, atol=1e-16)
    # fewer passes than the plain ones (4 from q + e), the same rule met
    assert np.all(got.residual < 1e-12) and np.mean(got.iterations) < 3
    assert np.max(np.abs(got.q_link - q - e)) > 1e-5                   # they do deflect


@needs_numba
def test_the_plain_passes_agree_and_robots_do_not_depend_on_their_batch(sim):
    cm = sim.compliance
    q, e, lm, pm = _robots(sim, 6, 31, 2)
    near = deflect_near(cm, q, e, lm, pm)
    plain = cm.deflect_robots(np.ascontiguousarray(q[None] + e), lm, pm)
    np.testing.assert_allclose(near.q_link, plain.q_link, rtol=0, atol=2e-15)
    np.testing.assert_allclose(near.tilt, plain.tilt, rtol=0, atol=1e-17)
    part = deflect_near(cm, q, e[2:4], lm[2:4], pm[2:4])
    assert np.array_equal(part.q_link, near.q_link[2:4])
    assert np.array_equal(part.tilt, near.tilt[2:4])
    # no encoder error: motors at q
    zero = deflect_near(cm, q, None, lm[:2], pm[:2])
    ref = cm.deflect_robots(np.ascontiguousarray(np.broadcast_to(q, (2,) + q.shape)), lm[:2], pm[:2])
    np.testing.assert_allclose(zero.q_link, ref.q_link, rtol=0, atol=2e-15)


@needs_numba
def test_linear_drives_without_bearing_and_robots_far_from_the_model(sim):
    """Linear drives on J1–J3, a rigid bearing, rigid wrist joints held at
    q + e to the bit; masses off by ±40 % and encoder errors ×100: more
    passes, the same equilibrium."""
    cm = dataclasses.replace(sim.compliance, drives={0: LinearStiffness(3e4),
                                                     1: LinearStiffness(2e4),
                                                     2: LinearStiffness(1e4)},
                             bearing_stiffness=None)
    q, e, lm, pm = _robots(sim, 3, 23, 3, spread=100.0)
    lm = lm * np.array([[1.4], [0.6], [1.0]])
    got = deflect_near(cm, q, e, lm, pm)
    for r, (ref_q, _) in enumerate(_by_pinocchio(cm, q, e, lm, pm)):
        np.testing.assert_allclose(got.q_link[r], ref_q, rtol=0, atol=1e-14)
        assert np.array_equal(got.q_link[r][:, 3:], (q + e[r])[:, 3:])
        assert np.all(got.tilt[r] == 0.0)
    assert np.all(got.residual < 1e-12)
    # far from the model arm the prediction is worse: more passes than the
    # robot with the model's masses
    passes = got.iterations.mean(axis=1)
    assert passes[0] > passes[2] and passes[1] > passes[2]


@pytest.mark.parametrize("name", sorted(MODELS))
def test_near_positions_are_the_chains_positions(name):
    """Tool positions near shared configurations (near_chain) against the
    numpy chain (itself checked against Pinocchio), every model of the zoo:
    robots 1e-3 rad off the shared poses, one of them 0.5 rad off (libm)."""
    model = MODELS[name]()
    rng = np.random.default_rng(11)
    R, P = 5, 37
    q_ref = random_q(model, rng, P)
    q = q_ref[None] + rng.uniform(-1e-3, 1e-3, (R, P, model.n_joints))
    q[1, 3] += 0.5
    d = random_deltas(model, rng, R)
    got = near_positions(model, q_ref, q, d)
    ref = model.tool_position(q, d[:, None, :], backend="numpy")
    np.testing.assert_allclose(got, ref, rtol=0, atol=2e-15)
    assert np.array_equal(near_positions(model, q_ref, q[2:4], d[2:4]), got[2:4])
    if HAVE_NUMBA:
        # the ±z joints' short Rodrigues gives the general formula's bits
        from tolerance.near_chain import _near_positions_nb
        th0 = q_ref + model.offsets
        M = np.ascontiguousarray(model.link_transforms(d)[..., :3, :])
        axes = np.ascontiguousarray(model.axes, dtype=float)
        general = np.empty_like(got)
        _near_positions_nb(0, R, q, th0, np.cos(th0), np.sin(th0), M, axes, model.prismatic,
                           np.zeros(model.n_joints, dtype=bool), model.offsets, general)
        assert np.array_equal(general, got)


@needs_numba
@pytest.mark.parametrize("name", ["gantry", "mixed_chain"])
def test_prismatic_and_unaligned_drives(name):
    """Any chain: a gantry (drives on prismatic axes, unaligned revolute
    wrist) and a mixed chain, linear and harmonic drives and a bearing,
    robots with ±5 % masses and ±10 % payload: the equilibrium of the plain
    passes (themselves checked against Pinocchio in test_batched_simulation)."""
    from tolerance.compliance import ComplianceModel, HarmonicDriveStiffness
    from tolerance.gravity import GravityModel
    model = MODELS[name]()
    n = model.n_joints
    rng = np.random.default_rng(21)
    links = [(float(rng.uniform(1, 8)), tuple(rng.uniform(-0.2, 0.2, 3))) for _ in range(n)]
    g = GravityModel(model, links, payload=(3.0, tuple(model.shapes[-1][:3, 3])))
    drives = {j: (LinearStiffness(2e5) if model.prismatic[j] else
                  HarmonicDriveStiffness(10.0, 40.0, 2e4, 3.5e4, 4e4)) for j in range(n - 1)}
    cm = ComplianceModel(g, drives, 5e6)
    R, P = 4, 29
    q = random_q(model, rng, P)
    e = rng.uniform(-2e-5, 2e-5, (R, P, n))
    lm = g.masses * (1 + rng.uniform(-0.05, 0.05, (R, n)))
    pm = 3.0 * (1 + rng.uniform(-0.1, 0.1, R))
    got = deflect_near(cm, q, e, lm, pm)
    ref = cm.deflect_robots(np.ascontiguousarray(q[None] + e), lm, pm)
    np.testing.assert_allclose(got.q_link, ref.q_link, rtol=0, atol=1e-14)
    np.testing.assert_allclose(got.tilt, ref.tilt, rtol=0, atol=1e-15)
    assert np.all(got.residual < 1e-12)
    assert np.max(np.abs(got.q_link - q - e)) > 1e-6                    # they do deflect
    assert np.array_equal(got.q_link[..., n - 1], (q + e)[..., n - 1])   # the rigid last joint
