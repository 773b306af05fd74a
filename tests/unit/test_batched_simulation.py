"""The simulated calibration's robots computed all at once (Simulator.run,
ComplianceModel.deflect_robots, identify.tool_poses, the O1 scores of pose
selection).

References: a fixed point written here on Pinocchio's
computeGeneralizedGravity (independent of the compiled statics), Pinocchio-
free forward kinematics of `KinematicModel.tool_pose` (numpy, itself checked
against Pinocchio), the eigenvalues of M + BᵀB for the determinant lemma, and
for the batching contract the one-robot-at-a-time paths bit for bit (robot r
must not depend on which robots are computed with it).
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import tolerance
from tolerance.compliance import HarmonicDriveStiffness, LinearStiffness
from tolerance.kinematics import COMPILED_MIN
from calibration.identify import _chain, tool_poses
from calibration.poses import _score, _scores_added
from calibration.studies import Simulator
from model_zoo import MODELS, random_deltas, random_q

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def sim():
    return Simulator(tolerance.load_design(ROOT / "examples/puma560.yaml"))


def _pinocchio_fixed_point(cm, links, payload, q_motor):
    """q_link = q_motor − φ(g(q_link, t)), t = −M/k_b, by passes until nothing
    moves (Pinocchio's gravity on the robot's own masses)."""
    g = dataclasses.replace(cm.gravity, links=links, payload=payload)
    pm, data = g.pin_model, g.pin_model.createData()
    kb = None if cm.bearing_stiffness is None else np.asarray(cm.bearing_stiffness)
    out = np.empty_like(q_motor)
    tilts = np.empty((q_motor.shape[0], 2))
    for k, qm in enumerate(q_motor):
        ql, t = qm.copy(), np.zeros(2)
        for _ in range(60):
            gg = pin.computeGeneralizedGravity(pm, data, np.r_[t, ql + g.model.offsets])
            phi = np.zeros_like(ql)
            for j, s in cm.drives.items():
                phi[j] = s.deflection(gg[2 + j])
            ql_new, t_new = qm - phi, (np.zeros(2) if kb is None else -gg[:2] / kb)
            done = max(np.max(np.abs(ql_new - ql)), np.max(np.abs(t_new - t))) < 1e-16
            ql, t = ql_new, t_new
            if done:
                break
        out[k], tilts[k] = ql, t
    return out, tilts


def test_deflect_robots_is_each_robots_fixed_point(sim):
    cm = sim.compliance
    assert cm is not None and cm.bearing_stiffness is not None
    assert any(isinstance(s, HarmonicDriveStiffness) for s in cm.drives.values())
    _, _, lm, pm = sim.population(5)
    rng = np.random.default_rng(3)
    q = random_q(sim.model, rng, 5 * 13).reshape(5, 13, -1)    # 13: not a multiple of the lanes
    got = cm.deflect_robots(q, lm, pm)
    assert got.q_link.shape == q.shape and got.tilt.shape == (5, 13, 2)
    com_payload = cm.gravity.payload[1]
    for r in range(5):
        links = tuple((m, c) for m, (_, c) in zip(lm[r], cm.gravity.links))
        ref_q, ref_t = _pinocchio_fixed_point(cm, links, (pm[r], com_payload), q[r])
        # the compiled passes stop at an update of 1e-12 rad; the map contracts
        # by ~1e-3, so they sit within ~1e-15 rad of the fixed point
        np.testing.assert_allclose(got.q_link[r], ref_q, rtol=0, atol=1e-13)
        np.testing.assert_allclose(got.tilt[r], ref_t, rtol=0, atol=1e-13)
    assert np.max(np.abs(got.q_link - q)) > 1e-5                  # the drives do deflect


def test_deflect_robots_is_bit_identical_to_one_robot_at_a_time(sim):
    """The batching contract: robot r's bits whatever robots are computed
    together (linear drives too); and `deflect` on each robot's own model
    (the numpy passes over the compiled statics, libm's sines at every pass)
    to rounding."""
    cm = dataclasses.replace(sim.compliance, drives={**sim.compliance.drives,
                                                     0: LinearStiffness(2e4)})
    _, _, lm, pm = sim.population(6)
    q = random_q(sim.model, np.random.default_rng(4), 6 * 11).reshape(6, 11, -1)
    together = cm.deflect_robots(q, lm, pm)
    for r in range(6):
        links = tuple((m, c) for m, (_, c) in zip(lm[r], cm.gravity.links))
        g = dataclasses.replace(cm.gravity, links=links,
                                payload=(pm[r], cm.gravity.payload[1]))
        ref = dataclasses.replace(cm, gravity=g).deflect(q[r])
        np.testing.assert_allclose(together.q_link[r], ref.q_link, rtol=0, atol=2e-15)
        np.testing.assert_allclose(together.tilt[r], ref.tilt, rtol=0, atol=1e-18)
        np.testing.assert_allclose(together.torques[r], ref.torques, rtol=1e-12, atol=1e-12)
        assert np.array_equal(together.iterations[r], ref.iterations)
        again = cm.deflect_robots(q[r:r + 1], lm[r:r + 1], pm[r:r + 1])
        assert np.array_equal(again.q_link[0], together.q_link[r])


@pytest.mark.parametrize("name", ["arm7", "prismatic-mdh", "gantry"])
def test_tool_poses_match_the_reference_chain(name):
    model = MODELS[name]()
    rng = np.random.default_rng(5)
    S, P = 3, 21
    q = random_q(model, rng, S * P).reshape(S, P, -1)
    d = random_deltas(model, rng, S)
    R, p = tool_poses(model, q, d)
    T = model.tool_pose(q, d[:, None, :])
    np.testing.assert_allclose(p, T[..., :3, 3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(R, T[..., :3, :3], rtol=0, atol=1e-12)
    # the identification's Jacobian kernel carries the same pose, bit for bit
    Rj, pj, _, _ = _chain(model, q, d, pose=True, joint=True)
    assert np.array_equal(R, Rj) and np.array_equal(p, pj)
    # one pose set for every robot
    R1, p1 = tool_poses(model, q[0], d)
    np.testing.assert_allclose(p1, model.tool_pose(q[0][None], d[:, None, :])[..., :3, 3],
                               rtol=0, atol=1e-12)


def test_run_does_not_depend_on_the_robots_computed_with_it(sim):
    case = dataclasses.replace(sim.base_case(), select="random")
    q = sim.measurement_poses(case)
    val = sim.validation_poses(40)
    a = sim.run(case, 7, val, q_measured=q, block=3)
    b = sim.run(case, 7, val, q_measured=q)
    c = sim.run(case, 4, val, q_measured=q)
    for k in ("error_before", "error_after", "deltas_true", "deltas_hat"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
        assert np.array_equal(getattr(c, k), getattr(b, k)[:4]), k
    # the population's rows are robot(r)'s
    _, d, lm, _ = sim.population(7)
    for r in (0, 6):
        delta, cm = sim.robot(r)
        assert np.array_equal(d[r], delta)
        assert np.array_equal(lm[r], cm.gravity.masses)
    assert np.median(b.error_after) < 0.2 * np.median(b.error_before)


def test_run_does_not_depend_on_the_block_across_the_backend_threshold(sim):
    """64 robots × 80 poses in one block are past the size where the chain's
    automatic backend turns compiled, 8 or 5 robots a block are not: the
    simulator's chains do not switch with the size (`near_chain` for the
    positions), so robot r's bits do not depend on its block."""
    case = sim.base_case()
    q = workspace = sim.measurement_poses(dataclasses.replace(case, select="random"))
    val = sim.validation_poses(20)
    runs = [sim.run(case, 64, val, q_measured=q, block=b) for b in (64, 8, 5)]
    for r in runs[1:]:
        for k in ("error_before", "error_after", "deltas_hat", "compliance_hat"):
            assert np.array_equal(getattr(r, k), getattr(runs[0], k)), k
    assert workspace.shape[0] * 8 < COMPILED_MIN <= workspace.shape[0] * 64


def test_o1_scores_follow_the_eigenvalues():
    rng = np.random.default_rng(6)
    L, N, rows, m = 7, 40, 3, 5
    A = rng.normal(size=(20, L))
    M = A.T @ A
    B = rng.normal(size=(N, rows, L))
    info = np.swapaxes(B, -1, -2) @ B
    got = _scores_added(M, B, info, "O1", m, None)
    lam = np.linalg.eigvalsh(M + info)
    ref = np.exp(np.mean(np.log(np.sqrt(lam)), axis=-1)) / np.sqrt(m)
    np.testing.assert_allclose(got, ref, rtol=1e-10)
    np.testing.assert_allclose(got, _score(M + info, "O1", m), rtol=1e-10)


def test_a_copy_with_other_drives_does_not_reuse_the_deflections(sim):
    """What-if studies copy the simulator and change its drives: the kept
    deflections belong to the model that made them."""
    import copy
    from tolerance.compliance import ComplianceModel
    case = dataclasses.replace(sim.base_case(), select="random")
    q = sim.measurement_poses(case)
    val = sim.validation_poses(30)
    cm = sim.compliance
    softer = ComplianceModel(cm.gravity, {j: LinearStiffness(2e3) for j in cm.drives},
                             cm.bearing_stiffness)
    a = sim.run(case, 3, val, q_measured=q)
    other = copy.copy(sim)
    other.compliance = softer
    b = other.run(case, 3, val, q_measured=q)
    fresh = Simulator(sim.design)
    fresh.compliance = softer
    c = fresh.run(case, 3, val, q_measured=q)
    assert np.array_equal(b.error_after, c.error_after)
    assert np.array_equal(b.error_before, c.error_before)
    assert not np.allclose(a.error_before, b.error_before, rtol=1e-3, atol=0)


@pytest.mark.parametrize("rows", [3, 6, 9])       # position, pose, three targets
def test_o1_exchange_scores_follow_the_eigenvalues(rows):
    """The exchange phase's Woodbury update of the set without one member
    against the eigenvalues of (M − b_jᵀb_j) + B_kᵀB_k, formed directly; the
    compiled log-determinants against numpy's LU ones."""
    from calibration.poses import _O1Exchange, _logdet_without, _logdet_without_np
    rng = np.random.default_rng(7)
    L, N, m = {3: 6, 6: 10, 9: 12}[rows], 30, 4      # the set without one member keeps rank L
    B = rng.normal(size=(N, rows, L))
    info = np.swapaxes(B, -1, -2) @ B
    members = [0, 3, 5, 8]
    M = info[members].sum(0)
    ex = _O1Exchange(M, B)
    for j in members:
        got = ex.scores_without(j, B, info, m)
        lam = np.linalg.eigvalsh(M - info[j] + info)
        ref = np.exp(np.mean(np.log(np.sqrt(lam)), axis=-1)) / np.sqrt(m)
        np.testing.assert_allclose(got, ref, rtol=1e-9)
        b = np.ascontiguousarray(B[j])
        Sinv = np.linalg.inv(np.eye(rows) - ex.C[j] @ b.T)
        np.testing.assert_allclose(_logdet_without(ex.C, ex.G, b, Sinv),
                                   _logdet_without_np(ex.C, ex.G, b, Sinv), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("variant", ["position", "pose", "unknown_instrument"])
def test_rerun_carries_the_validation_to_first_order_in_the_change(sim, variant):
    """`Simulator.rerun` (bands ×scale, validation by the nominal Jacobians)
    against the exact `run` of the same robots with the same bands. Calibration
    removes the change of the geometry to first order, so the residuals move
    by a second-order amount and what rerun leaves out is of second order too:
    the tool's movement times the robots' distance from the nominal chain
    (deflections ~7e-4 rad, an unknown instrument ~1e-3 rad). Its deviation
    must stay within 2e-3 of how far the bands move the uncalibrated tool; and
    with nothing changed it is the base run exactly. With the identification
    carried by its linearised response as well (`rerun_gain`), the same bound."""
    case = dataclasses.replace(sim.base_case(), select="random")
    if variant == "pose":
        case = dataclasses.replace(case, measure="pose", noise_orientation=np.radians(0.002))
    if variant == "unknown_instrument":
        case = dataclasses.replace(case, instrument_known=False)
    q = sim.measurement_poses(case)
    val = sim.validation_poses(50)
    base = sim.run(case, 6, val, q_measured=q)
    n = sim.tolerances.n_inputs
    scale = np.ones(n)
    scale[::3] = 3.0
    cov = sim.tolerances.scaled(scale).delta_cov
    exact = sim.run(case, 6, val, q_measured=q, scale=scale, tolerance_cov=cov)
    first = sim.rerun(base, val, scale=scale, tolerance_cov=cov)
    assert np.array_equal(first.deltas_hat, exact.deltas_hat)      # identified exactly
    moved = np.max(np.abs(tool_poses(sim.model, val, exact.deltas_true)[1]
                          - tool_poses(sim.model, val, base.deltas_true)[1]))
    assert moved > 1e-4                                             # 0.54 mm here
    dev = np.max(np.abs(first.residual_after - exact.residual_after))
    assert dev < 2e-3 * moved, (dev, moved)
    np.testing.assert_allclose(first.error_after,
                               np.linalg.norm(first.residual_after, axis=-1), rtol=1e-15)
    same = sim.rerun(base, val, scale=np.ones(n))
    np.testing.assert_allclose(same.residual_after, base.residual_after, rtol=0, atol=1e-15)
    # the identification carried to first order too (the looser prior fits the
    # same directions here): the same order of deviation from the exact run,
    # the estimates within the change's second order of the exact ones
    gain = sim.rerun_gain(case, q, cov)
    assert gain is not None
    carried = sim.rerun(base, val, scale=scale, tolerance_cov=cov, gain=gain)
    dev_c = np.max(np.abs(carried.residual_after - exact.residual_after))
    assert dev_c < 2e-3 * moved, (dev_c, moved)
    step = np.max(np.abs(exact.deltas_hat - base.deltas_hat))
    assert np.max(np.abs(carried.deltas_hat - exact.deltas_hat)) < 1e-2 * step
    np.testing.assert_allclose(carried.error_after,
                               np.linalg.norm(carried.residual_after, axis=-1), rtol=1e-15)
    assert np.array_equal(carried.converged, base.converged)
