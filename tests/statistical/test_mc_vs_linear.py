"""Monte Carlo against the analytic first-order figures (small tolerances)."""
import numpy as np

from helpers import DEG, puma, uniform_tolerances
from tolerance.linear import linear_propagation
from tolerance.propagate import propagate
from tolerance.sampling import draw_inputs, workspace_poses
from tolerance.tolerances import ToleranceInput

MODEL = puma()
POSES = workspace_poses(MODEL.limits, 16, "random", seed=7)


def _tolerances():
    # One-sided (non-zero mean) and uniform inputs plus a feature, tiny so that
    # the first-order model is exact to far below the Monte-Carlo noise.
    extra = (ToleranceInput("tool_offset", "length", "uniform", -1e-6, 3e-6,
                            coefficients={"tool.dc": 1.0, "tool.da": 0.5}, feature=True),
             ToleranceInput("bore", "angle", "normal", -2e-6, 2e-6,
                            coefficients={"link1.dalpha": 1.0, "link2.dalpha": -1.0},
                            feature=True))
    return uniform_tolerances(MODEL, length=1e-6, angle=1e-6, features=extra)


def test_mean_square_per_pose_matches_trace_plus_bias():
    tol = _tolerances()
    r = propagate(MODEL, tol, POSES, samples=20000, seed=3, accuracy=1.0)
    an = r.analytic
    z = (r.pose_map.mean_square - an.mean_square) / r.pose_map.mean_square_se
    # 16 poses, each z ~ N(0, 1): |z| < 4.5 fails by chance with p < 1e-4
    assert np.all(np.abs(z) < 4.5), z


def test_mean_error_per_pose_matches_J_mu():
    tol = _tolerances()
    r = propagate(MODEL, tol, POSES, samples=20000, seed=4, accuracy=1.0)
    an = r.analytic
    se = np.sqrt(np.diagonal(an.cov, axis1=-2, axis2=-1) / 20000)
    z = (r.pose_map.mean_error - an.mean) / se
    assert np.all(np.abs(z) < 4.5), z
    assert np.max(np.abs(an.mean)) > 5 * np.max(se)   # the bias is really there


def test_sampled_moments_of_inputs():
    tol = _tolerances()
    x = draw_inputs(tol, seed=9, start=0, stop=40000)
    mu, sig = tol.input_mean, tol.input_sigma
    np.testing.assert_allclose(x.mean(0), mu, atol=5 * sig.max() / np.sqrt(40000))
    np.testing.assert_allclose(x.std(0), sig, rtol=0.03)
    uni = [i for i, t in enumerate(tol.inputs) if t.distribution == "uniform"]
    assert np.all(x[:, uni] >= -1e-6) and np.all(x[:, uni] <= 3e-6)


def test_worst_case_bounds_every_robot_at_every_pose():
    tol = uniform_tolerances(MODEL, length=1e-6, angle=1e-6, distribution="uniform")
    an = linear_propagation(MODEL, tol, POSES)
    x = draw_inputs(tol, seed=1, start=0, stop=2000)
    dp = MODEL.positions(POSES, tol.to_deltas(x)) - MODEL.positions(POSES, np.zeros((1, 42)))
    # first order is exact to ~1e-12 relative here; allow that much slack
    assert np.all(np.linalg.norm(dp, axis=-1) <= an.worst_case * (1 + 1e-6))
    assert np.all(np.abs(dp) <= an.worst_case_axis * (1 + 1e-6))


def test_contribution_shares_against_central_differences_of_the_exact_model():
    """‖J c_k‖² σ_k² from central differences of the exact forward kinematics
    (`MODEL.positions`, not the error Jacobian the shares are built from),
    one input at a time: per pose and pooled over the poses."""
    tol = _tolerances()
    an = linear_propagation(MODEL, tol, POSES)
    h = 1e-7
    D = len(tol.inputs)
    var = np.empty((POSES.shape[0], D))
    for k in range(D):
        x = np.zeros((2, D))
        x[0, k], x[1, k] = h, -h
        p = MODEL.positions(POSES, tol.to_deltas(x))
        var[:, k] = np.sum(((p[0] - p[1]) / (2 * h)) ** 2, -1) * tol.input_sigma[k] ** 2
    np.testing.assert_allclose(an.variance_share, var / var.sum(1, keepdims=True),
                               rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(an.linear_share, var.sum(0) / var.sum(), rtol=1e-6, atol=1e-12)
    assert an.linear_share.max() < 0.5           # several inputs share the error: not trivial
