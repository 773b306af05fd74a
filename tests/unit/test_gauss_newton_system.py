"""The population identification's Gauss–Newton system B = A·V_f
(`_Problem.gauss_newton_system`), formed without the full scaled stack A.

References: central finite differences of the exact whitened residuals
(`_Problem.evaluate` without Jacobians, itself the measurement model) along
each fitted direction, and the full stack of `evaluate` with its Jacobian
times V_f. Position and pose measurements, with identified compliances, on
the PUMA and on a 7-joint arm with a prismatic joint.
"""
from __future__ import annotations

import numpy as np
import pytest

from calibration.identify import _Problem
from helpers import puma
from model_zoo import MODELS, random_deltas, random_q


def _problem(model, measure, rng, m=12):
    q = random_q(model, rng, m)
    joints = np.array([1, 2])
    tau = rng.normal(0.0, 30.0, (m, joints.size))
    return _Problem(model, q, measure=measure, noise_position=5e-5, noise_orientation=None,
                    scale_length=None, tau=tau, joints=joints)


@pytest.mark.parametrize("name", ["puma", "arm7"])
@pytest.mark.parametrize("measure", ["position", "pose"])
def test_gauss_newton_system_is_the_residuals_derivative(name, measure):
    model = puma((0.05, 0.03, 0.1)) if name == "puma" else MODELS[name]()
    rng = np.random.default_rng(11)
    prob = _problem(model, measure, rng)
    S = 3
    theta = np.zeros((S, prob.n))
    theta[:, :model.n_params] = random_deltas(model, rng, S)
    theta[:, model.n_params:] = rng.uniform(1e-6, 3e-5, (S, prob.k_c))   # rad/(N·m)
    # measurements near the robots' own poses; orientations exactly theirs:
    # the orientation rows' Jacobian is the geometric one, the derivative of
    # the residual log(R_meas·R(x)ᵀ) where that residual vanishes
    r0, _ = prob.evaluate(theta, np.zeros((S, prob.m, 3)),
                          np.broadcast_to(np.eye(3), (S, prob.m, 3, 3)) if prob.pose else None,
                          jacobian=False)
    meas_p = -r0.reshape(S, prob.m, prob.rows)[..., :3] / prob.w[:3] \
        + rng.normal(0.0, 5e-5, (S, prob.m, 3))
    meas_R = None
    if prob.pose:
        from calibration.identify import tool_poses
        q_eff = prob.q_eff(theta[:, model.n_params:])
        Rt, _ = tool_poses(model, q_eff, theta[:, :model.n_params])
        meas_R = Rt.copy()
    Vf = np.linalg.qr(rng.normal(size=(prob.n, 9)))[0]               # 9 fitted directions
    r, B = prob.gauss_newton_system(theta, meas_p, meas_R, Vf)
    assert B.shape == (S, prob.m * prob.rows, 9)

    # the same residuals as evaluate, and B = A·V_f of its full stack
    r_ref, A = prob.evaluate(theta, meas_p, meas_R, jacobian=True)
    np.testing.assert_array_equal(r, r_ref)
    np.testing.assert_allclose(B, A @ Vf, rtol=0, atol=1e-10 * np.max(np.abs(B)))

    # A = ∂(prediction)/∂x = −∂r/∂x with x = D·θ: central differences along V_f
    h = 1e-6              # [m] in scaled units (angles × L): second-order error ~h²·curvature
    for k in range(Vf.shape[1]):
        step = (h * Vf[:, k] / prob.D)[None]
        rp, _ = prob.evaluate(theta + step, meas_p, meas_R, jacobian=False)
        rm, _ = prob.evaluate(theta - step, meas_p, meas_R, jacobian=False)
        fd = -(rp - rm) / (2 * h)
        np.testing.assert_allclose(B[..., k], fd, rtol=0, atol=1e-6 * np.max(np.abs(B)))


def test_gauss_newton_system_of_a_robot_does_not_depend_on_its_neighbours():
    model = puma((0.05, 0.03, 0.1))
    rng = np.random.default_rng(12)
    prob = _problem(model, "position", rng)
    theta = np.zeros((5, prob.n))
    theta[:, :model.n_params] = random_deltas(model, rng, 5)
    meas_p = rng.normal(0.0, 1e-3, (5, prob.m, 3)) + model.tool_position(prob.q)[None]
    Vf = np.linalg.qr(rng.normal(size=(prob.n, 7)))[0]
    r, B = prob.gauss_newton_system(theta, meas_p, None, Vf)
    r1, B1 = prob.gauss_newton_system(theta[3:4], meas_p[3:4], None, Vf)
    assert np.array_equal(r[3], r1[0]) and np.array_equal(B[3], B1[0])
