"""Simulated measurements: each effect alone against what it must do.

Seeded; tolerances are absolute SI with their reason next to them. The
statistical checks use 99.9 % intervals (chi-square for σ, the sampling
spread of a mean square for the RMS), each at a fixed seed.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from tolerance.compliance import (ComplianceModel, GravityModel, HarmonicDriveStiffness,
                                    LinearStiffness)
from calibration.simulate import (draw_encoder_errors, encoder_resolution,
                                  simulate_measurements, true_poses, true_positions)
from helpers import puma
from tolerance.sampling import Stream, block_rng
from tolerance.transforms import homogeneous, rot_x, rot_y, rotation_log, shape_transform

MODEL = puma()
RES_SEED = encoder_resolution(2500, 100)             # the seed's encoders [rad]
HD25 = HarmonicDriveStiffness(14.0, 48.0, 3.1e4, 5.0e4, 5.7e4)
HD32 = HarmonicDriveStiffness(29.0, 108.0, 6.7e4, 1.1e5, 1.2e5)
# PUMA 560 (Armstrong et al. 1986 via Corke's toolbox), coms converted to the
# joint frames (row_i · r_DH); see tests/unit/test_compliance.py
PUMA_LINKS = [(0.0, (0.0, 0.0, 0.6718)), (17.4, (0.068, 0.006, 0.2275)),
              (4.8, (0.0, 0.070, 0.16415)), (0.82, (0.0, 0.0, 0.4508)),
              (0.34, (0.0, 0.0, 0.0)), (0.09, (0.0, 0.0, 0.032))]
TOOL = MODEL.shapes[-1][:3, 3]


def _q(m, seed=0):
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, (m, 6))


def _deltas(seed=1):
    d = np.random.default_rng(seed).normal(0.0, 1.0, MODEL.n_params)
    d[np.arange(MODEL.n_params) % 6 < 3] *= 1e-4     # rad
    d[np.arange(MODEL.n_params) % 6 >= 3] *= 1e-4    # m
    return d


def _T_instrument_base():
    return shape_transform(1.5, -0.4, 0.2, 0.1, -0.2, 2.0)


def _compliance(payload=2.0, bearing=None):
    gm = GravityModel(MODEL, PUMA_LINKS, payload=(payload, TOOL))
    return ComplianceModel(gm, {1: HD32, 2: HD25}, bearing_stiffness=bearing)


def test_all_effects_off_gives_the_exact_model():
    q, d, T_ib = _q(50), _deltas(), _T_instrument_base()
    meas = simulate_measurements(MODEL, d, q, measure="pose", T_instrument_base=T_ib)
    T = T_ib @ MODEL.tool_pose(q, d)
    np.testing.assert_allclose(meas.positions, T[:, :3, 3], rtol=0, atol=1e-15)  # rounding
    np.testing.assert_allclose(meas.rotations, T[:, :3, :3], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(meas.positions, meas.true_positions)
    np.testing.assert_array_equal(meas.q_read, q)
    np.testing.assert_array_equal(meas.q_link, q)
    np.testing.assert_array_equal(meas.encoder_errors, 0.0)
    np.testing.assert_array_equal(meas.tilt, 0.0)
    # the simulator's compiled chain: the same exact arithmetic in another order
    np.testing.assert_allclose(meas.true_positions_base, MODEL.tool_position(q, d), rtol=0,
                               atol=1e-15)
    # with an rng but every effect at zero the result is the same
    again = simulate_measurements(MODEL, d, q, measure="pose", T_instrument_base=T_ib,
                                  encoder_resolution=[None] * 6, noise_position=0.0,
                                  rng=np.random.default_rng(0))
    np.testing.assert_array_equal(again.positions, meas.positions)
    assert meas.rotations is not None
    assert simulate_measurements(MODEL, d, q).rotations is None


def test_encoder_resolution_of_the_seed():
    assert RES_SEED == pytest.approx(2 * np.pi / 250000, rel=1e-15)


def test_quantisation_alone():
    m = 4000
    q, d = _q(m, 2), _deltas()
    meas = simulate_measurements(MODEL, d, q, encoder_resolution=RES_SEED,
                                 rng=block_rng(7, Stream.NOISE, 0))
    e = meas.encoder_errors
    assert np.all(np.abs(e) <= RES_SEED / 2)
    # RMS of U(±a): a/√3 = res/√12; the mean square of N draws has relative
    # sd √(0.8/N) (var(e²) = 4a⁴/45); 3.3 sd ≈ 99.9 %.
    N = e.size
    ratio = np.mean(e ** 2) / (RES_SEED ** 2 / 12)
    assert abs(ratio - 1) < 3.3 * np.sqrt(0.8 / N), ratio
    assert np.max(np.abs(e)) > 0.49 * RES_SEED
    # the measured points are the exact model at the motor positions
    np.testing.assert_allclose(meas.positions, MODEL.tool_position(q + e, d), rtol=0,
                               atol=1e-15)


def test_implied_joint_errors_from_pose_measurements():
    """Recover the joint errors from the measured poses (Newton on the exact
    model): they lie within ±res/2 and equal the stored draws."""
    q, d = _q(40, 3), _deltas()
    meas = simulate_measurements(MODEL, d, q, encoder_resolution=RES_SEED, measure="pose",
                                 rng=np.random.default_rng(12))
    h = 1e-6
    checked = 0
    for k in range(q.shape[0]):
        target = homogeneous(meas.rotations[k], meas.positions[k])
        e = np.zeros(6)
        for _ in range(3):
            T = MODEL.tool_pose(q[k] + e, d)
            r = np.r_[target[:3, 3] - T[:3, 3], rotation_log(target[:3, :3] @ T[:3, :3].T)]
            J = np.empty((6, 6))
            for j in range(6):
                Tp = MODEL.tool_pose(q[k] + e + h * np.eye(6)[j], d)
                Tm = MODEL.tool_pose(q[k] + e - h * np.eye(6)[j], d)
                J[:3, j] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
                J[3:, j] = rotation_log(Tp[:3, :3] @ Tm[:3, :3].T) / (2 * h)
            if np.linalg.cond(J) > 1e6:
                break                                   # near a singularity: skip
            e = e + np.linalg.solve(J, r)
        else:
            assert np.all(np.abs(e) <= RES_SEED / 2 + 1e-10)
            np.testing.assert_allclose(e, meas.encoder_errors[k], rtol=0, atol=1e-10)
            checked += 1
    assert checked >= 30

def test_noise_alone_has_the_requested_sigma():
    m = 3000
    q, d, T_ib = _q(m, 4), _deltas(), _T_instrument_base()
    sp, so = np.array([5e-5, 2e-5, 1e-4]), 1e-4
    meas = simulate_measurements(MODEL, d, q, measure="pose", noise_position=sp,
                                 noise_orientation=so, T_instrument_base=T_ib,
                                 rng=block_rng(3, Stream.NOISE, 0))
    np.testing.assert_array_equal(meas.encoder_errors, 0.0)
    res_p = meas.positions - meas.true_positions            # instrument axes
    res_o = rotation_log(meas.rotations @ np.swapaxes(meas.true_rotations, -1, -2))
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], m - 1)
    for res, sig in ((res_p, sp), (res_o, np.full(3, so))):
        s2 = np.var(res, axis=0, ddof=1)
        chi = (m - 1) * s2 / sig ** 2
        assert np.all((lo < chi) & (chi < hi)), chi / (m - 1)
        assert np.all(np.abs(res.mean(axis=0)) < 3.3 * sig / np.sqrt(m))
    np.testing.assert_allclose(meas.true_positions,
                               (T_ib @ MODEL.tool_pose(q, d))[:, :3, 3], rtol=0, atol=1e-15)


def test_compliance_alone_and_payload():
    q, d = _q(64, 5), _deltas()
    err = []
    for mp in (0.0, 1.0, 2.0, 5.0):
        meas = simulate_measurements(MODEL, d, q, compliance=_compliance(mp))
        dp = meas.positions - MODEL.tool_position(q, d)
        err.append(np.sqrt(np.mean(np.sum(dp ** 2, axis=1))))
        np.testing.assert_array_equal(meas.q_link[:, [0, 3, 4, 5]], q[:, [0, 3, 4, 5]])
        assert meas.settings.compliance
    assert np.all(np.diff(err) > 0), err
    # one step of the compliance written out here: the link angles q − φ(τ(q)) with
    # τ from the gravity model and φ the catalogue curves; the simulator's fixed
    # point differs by τ's change over the deflection (~1e-3 rad), 1e-4 relative
    c2 = _compliance(2.0)
    tau2 = c2.gravity.torques(q)
    phi = np.zeros_like(q)
    phi[:, 1], phi[:, 2] = HD32.deflection(tau2[:, 1]), HD25.deflection(tau2[:, 2])
    step = MODEL.tool_position(q - phi, d) - MODEL.tool_position(q, d)
    assert err[2] == pytest.approx(np.sqrt(np.mean(np.sum(step ** 2, axis=1))), rel=1e-3)
    assert 1e-4 < err[2] < 2e-3        # PUMA-size arm, harmonic drives: tenths of a mm
    tau = _compliance().gravity.torques(q)
    assert np.max(np.abs(tau[:, 0])) < 1e-12                # vertical first axis


def test_bearing_tilt_is_applied_before_the_base():
    q, d = _q(20, 6), _deltas()
    comp = _compliance(bearing=5e5)
    meas = simulate_measurements(MODEL, d, q, compliance=comp)
    dfl = comp.deflect(q)
    np.testing.assert_array_equal(meas.tilt, dfl.tilt)
    R = rot_x(dfl.tilt[:, 0]) @ rot_y(dfl.tilt[:, 1])
    want = np.einsum("pij,pj->pi", R, MODEL.tool_position(dfl.q_link, d))
    np.testing.assert_allclose(meas.positions, want, rtol=0, atol=1e-15)
    assert np.all(np.abs(meas.tilt) > 0)


def test_compliance_sits_behind_the_encoder():
    """The link angle is the motor's (reading + quantisation) minus the drive
    deflection evaluated there."""
    q, d = _q(30, 7), _deltas()
    comp = _compliance()
    meas = simulate_measurements(MODEL, d, q, compliance=comp, encoder_resolution=RES_SEED,
                                 rng=np.random.default_rng(1))
    dfl = comp.deflect(q + meas.encoder_errors)
    np.testing.assert_array_equal(meas.q_link, dfl.q_link)
    np.testing.assert_array_equal(meas.q_read, q)


def test_same_rng_same_measurements_and_common_random_numbers():
    q, d = _q(30, 8), _deltas()
    kw = dict(encoder_resolution=RES_SEED, noise_position=5e-5, measure="pose",
              noise_orientation=1e-4)
    a = simulate_measurements(MODEL, d, q, rng=block_rng(1, Stream.NOISE, 0), **kw)
    b = simulate_measurements(MODEL, d, q, rng=block_rng(1, Stream.NOISE, 0), **kw)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.rotations, b.rotations)
    # switching the noise off leaves the encoder draws; switching the encoders
    # off leaves the noise draws
    c = simulate_measurements(MODEL, d, q, rng=block_rng(1, Stream.NOISE, 0),
                              encoder_resolution=RES_SEED, measure="pose")
    np.testing.assert_array_equal(c.encoder_errors, a.encoder_errors)
    e = simulate_measurements(MODEL, d, q, rng=block_rng(1, Stream.NOISE, 0),
                              **{**kw, "encoder_resolution": None})
    np.testing.assert_array_equal(e.positions - e.true_positions,
                                  a.positions - a.true_positions)
    # given errors replace the draw and leave the noise alone
    f = simulate_measurements(MODEL, d, q, rng=block_rng(1, Stream.NOISE, 0),
                              encoder_errors=np.zeros((30, 6)), **kw)
    np.testing.assert_array_equal(f.positions - f.true_positions,
                                  a.positions - a.true_positions)
    np.testing.assert_array_equal(f.q_link, q)


def test_true_positions_match_the_campaign():
    q, d, T_ib = _q(25, 9), _deltas(), _T_instrument_base()
    comp = _compliance(bearing=1e6)
    meas = simulate_measurements(MODEL, d, q, compliance=comp, encoder_resolution=RES_SEED,
                                 noise_position=5e-5, T_instrument_base=T_ib,
                                 rng=block_rng(2, Stream.NOISE, 0))
    p = true_positions(MODEL, d, q, compliance=comp, encoder_errors=meas.encoder_errors)
    np.testing.assert_array_equal(p, meas.true_positions_base)
    np.testing.assert_allclose(T_ib[:3, :3] @ p.T + T_ib[:3, 3:], meas.true_positions.T,
                               rtol=0, atol=1e-15)
    # own draw: the same numbers as draw_encoder_errors from the same stream
    p1 = true_positions(MODEL, d, q, compliance=comp, encoder_resolution=RES_SEED,
                        rng=block_rng(2, Stream.ENCODER, 0))
    e = draw_encoder_errors(np.full(6, RES_SEED), q.shape, rng=block_rng(2, Stream.ENCODER, 0))
    np.testing.assert_array_equal(p1, true_positions(MODEL, d, q, compliance=comp,
                                                     encoder_errors=e))
    T, q_link, tilt = true_poses(MODEL, d, q)
    # the compiled chain against the model's own: equal to rounding (1 m arm)
    np.testing.assert_allclose(T, MODEL.tool_pose(q, d), rtol=0, atol=1e-15)


def test_results_do_not_depend_on_the_batch():
    q, d = _q(40, 10), _deltas()
    comp = _compliance(bearing=1e6)
    full = simulate_measurements(MODEL, d, q, compliance=comp)
    part = simulate_measurements(MODEL, d, q[13:29], compliance=comp)
    np.testing.assert_array_equal(part.positions, full.positions[13:29])


def test_per_joint_resolution_and_off_joints():
    q, d = _q(200, 11), _deltas()
    res = [RES_SEED, None, 0.0, 2 * RES_SEED, RES_SEED, None]
    meas = simulate_measurements(MODEL, d, q, encoder_resolution=res,
                                 rng=np.random.default_rng(3))
    np.testing.assert_array_equal(meas.encoder_errors[:, [1, 2, 5]], 0.0)
    assert np.all(np.abs(meas.encoder_errors[:, 3]) <= RES_SEED)
    assert np.max(np.abs(meas.encoder_errors[:, 3])) > RES_SEED / 2
    np.testing.assert_array_equal(meas.settings.encoder_resolution,
                                  [RES_SEED, 0, 0, 2 * RES_SEED, RES_SEED, 0])


@pytest.mark.parametrize("kw, match", [
    (dict(noise_position=1e-5), "rng"),
    (dict(encoder_resolution=1e-5), "rng"),
    (dict(measure="orientation"), "measure must be one of"),
    (dict(noise_orientation=1e-4, rng=np.random.default_rng(0)), "measure='pose' only"),
    (dict(noise_position=-1.0, rng=np.random.default_rng(0)), "noise_position"),
    (dict(encoder_resolution=[1e-5] * 5, rng=np.random.default_rng(0)), "one entry per joint"),
    (dict(T_instrument_base=np.diag([1.0, 1.0, -1.0, 1.0])), "rigid transform"),
    (dict(encoder_errors=np.zeros((3, 6))), "encoder_errors must have shape"),
    (dict(noise_position=1e-5, rng=0), "numpy.random.Generator"),
    (dict(compliance=LinearStiffness(1.0)), "ComplianceModel"),
])
def test_simulate_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        simulate_measurements(MODEL, _deltas(), _q(4), **kw)


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="true_deltas must have shape"):
        simulate_measurements(MODEL, np.zeros(6), _q(4))
    with pytest.raises(ValueError, match="q_cmd must have shape"):
        simulate_measurements(MODEL, _deltas(), np.zeros(6))


def test_to_frame():
    meas = simulate_measurements(MODEL, _deltas(), _q(3))
    df = meas.to_frame()
    assert list(df.columns[-3:]) == ["x_mm", "y_mm", "z_mm"]
    np.testing.assert_allclose(df["x_mm"].to_numpy(), meas.positions[:, 0] * 1e3)
    assert meas.n_configurations == 3
