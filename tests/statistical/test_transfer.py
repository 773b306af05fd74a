"""The first-order post-calibration transfer against the real (iterated,
non-linear) identification of simulated robots: `identify_population` on
measurements made by the exact model."""
import numpy as np
import pytest

from helpers import puma, uniform_tolerances
from calibration.identify import identify_population
from calibration.transfer import calibration_transfer
from tolerance.sampling import workspace_poses

MODEL = puma((0.05, 0.03, 0.1))          # tool point off the last axis
QM = workspace_poses(MODEL.limits, 60, "random", seed=1)
QV = workspace_poses(MODEL.limits, 50, "random", seed=2)
SIGMA = 5e-5


def _after_mc(deltas, meas, **kw):
    pop = identify_population(MODEL, QM, meas, noise_position=SIGMA, **kw)
    return (MODEL.tool_position(QV[None], deltas[:, None])
            - MODEL.tool_position(QV[None], pop.delta[:, None])), pop


def test_a_generic_pose_set_removes_every_geometric_error_to_first_order():
    # The null space of the position stack is structural (the same at any
    # generic poses), so nothing of δ is left at fresh poses: the real
    # identification agrees (its residue is second order and rounding).
    tr = calibration_transfer(MODEL, QM, QV, noise_position=SIGMA)
    assert tr.n_identifiable == 27
    assert np.abs(tr.after).max() < 1e-9 * np.abs(tr.before).max()
    d = np.random.default_rng(0).normal(0, 1e-6, (10, MODEL.n_params))
    after, _ = _after_mc(d, MODEL.tool_position(QM[None], d[:, None]))
    before = np.einsum("vip,sp->svi", tr.before, d)
    assert np.abs(after).max() < 1e-6 * np.abs(before).max()


def test_weak_directions_left_out_of_the_fit_stay_robot_by_robot():
    tol = uniform_tolerances(MODEL)
    sig = np.sqrt(np.diag(tol.delta_cov)).copy()
    sig[:6] *= 1e-4                       # the base tightly toleranced: its directions are weak
    cov = np.diag(sig ** 2)
    tr = calibration_transfer(MODEL, QM, QV, noise_position=SIGMA, tolerance_cov=cov)
    assert tr.n_fitted < tr.n_identifiable
    d = np.random.default_rng(1).normal(0, 1, (20, MODEL.n_params)) * sig * 1e-2
    after, pop = _after_mc(d, MODEL.tool_position(QM[None], d[:, None]), tolerance_cov=cov)
    assert pop.n_fitted == tr.n_fitted
    lin = np.einsum("vip,sp->svi", tr.after, d)
    assert np.abs(lin).max() > 1e-8                       # something is left to compare
    np.testing.assert_allclose(after, lin, rtol=0, atol=1e-4 * np.abs(lin).max())


@pytest.mark.parametrize("compliance", [False, True])
def test_noise_left_at_the_validation_poses(compliance):
    # Robots without errors, measured with noise σ: the mean square error the
    # estimate leaves over the validation poses, Monte Carlo vs trace formula.
    rng = np.random.default_rng(2)
    R = 400
    kw, kt = {}, {}
    if compliance:
        joints = np.array([1, 2])
        tau = lambda q: np.column_stack([40 * np.cos(q[:, 1]), 15 * np.cos(q[:, 1] + q[:, 2])])
        kw = dict(compliance_torques=tau(QM), compliance_joints=joints)
        # heavier payload in use than when measured: other torques, other scale
        tau_v = 3.0 * tau(QV)
        kt = dict(kw, compliance_torques_validation=tau_v)
    tr = calibration_transfer(MODEL, QM, QV, noise_position=SIGMA, **kt)
    meas = MODEL.tool_position(QM)[None] + rng.normal(0, SIGMA, (R, QM.shape[0], 3))
    pop = identify_population(MODEL, QM, meas, noise_position=SIGMA, **kw)
    qv = np.broadcast_to(QV, (R,) + QV.shape).copy()
    if compliance:
        qv[..., joints] -= pop.compliance[:, None, :] * tau_v[None]
    e = MODEL.tool_position(qv, pop.delta[:, None]) - MODEL.tool_position(QV)[None]
    per_robot = np.mean(np.sum(e ** 2, -1), 1)            # independent across robots
    z = (per_robot.mean() - tr.noise_ms.mean()) / (per_robot.std(ddof=1) / np.sqrt(R))
    assert abs(z) < 4, z
    assert tr.noise_ms.mean() > 0


def test_pose_measurements_and_bad_arguments():
    tr = calibration_transfer(MODEL, QM, QV, measure="pose", noise_position=SIGMA,
                              noise_orientation=1e-5)
    assert tr.n_identifiable == 30 and tr.after.shape == (50, 3, MODEL.n_params)
    with pytest.raises(ValueError, match="measure"):
        calibration_transfer(MODEL, QM, QV, measure="angle", noise_position=SIGMA)
    with pytest.raises(ValueError, match="compliance_torques_validation"):
        calibration_transfer(MODEL, QM, QV, noise_position=SIGMA,
                             compliance_torques=np.ones((60, 1)), compliance_joints=[1])


def test_pose_measurement_noise_left_at_the_validation_poses():
    """Pose measurements (6-DoF instrument): robots without errors measured
    with position noise σp and orientation noise σo per axis; the real
    identification's error at the validation poses, Monte Carlo vs the
    transfer's trace formula, and below what positions alone leave."""
    from scipy.spatial.transform import Rotation
    rng = np.random.default_rng(7)
    R, sig_o = 300, 2e-5
    tr = calibration_transfer(MODEL, QM, QV, measure="pose", noise_position=SIGMA,
                              noise_orientation=sig_o)
    nominal = MODEL.tool_pose(QM)
    pos = nominal[None, :, :3, 3] + rng.normal(0, SIGMA, (R, QM.shape[0], 3))
    turn = Rotation.from_rotvec(rng.normal(0, sig_o, (R * QM.shape[0], 3))).as_matrix()
    rot = turn.reshape(R, QM.shape[0], 3, 3) @ nominal[None, :, :3, :3]
    pop = identify_population(MODEL, QM, pos, measured_rotations=rot, noise_position=SIGMA,
                              noise_orientation=sig_o)
    e = MODEL.tool_position(QV[None], pop.delta[:, None]) - MODEL.tool_position(QV)[None]
    per_robot = np.mean(np.sum(e ** 2, -1), 1)
    z = (per_robot.mean() - tr.noise_ms.mean()) / (per_robot.std(ddof=1) / np.sqrt(R))
    assert abs(z) < 4, z
    positions_only = calibration_transfer(MODEL, QM, QV, noise_position=SIGMA)
    assert tr.noise_ms.mean() < positions_only.noise_ms.mean()
