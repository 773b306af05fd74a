"""error_jacobian against central finite differences of tool_pose.

The reference is the exact error model (tool_pose at δ ± h·e_k), so the
Jacobian is checked at δ = 0 and at δ ≠ 0 (Gauss-Newton evaluates it at the
current estimate, DOMAIN.md §2). Rotation rows: the small rotation in the
base frame, (log(R(δ+h e_k)·R(δ)ᵀ) − log(R(δ−h e_k)·R(δ)ᵀ)) / 2h, with
Pinocchio's log3 as the log.

Tolerance: with h = 1e-5 the central difference has a truncation error
h²/6·|∂³p| ≈ 2e-11 m on a ~1 m arm and a rounding error ε·|p|/h ≈ 2e-11;
ATOL = 1e-9 (m/rad, m/m, rad/rad) leaves a factor of ~20 and is still
1e6 times below a wrong entry (a Jacobian entry is ~0.1–1).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from model_zoo import BASE, MODELS, PI, TOOL, random_deltas, random_q  # noqa: F401
from tolerance.kinematics import KinematicModel
from tolerance.transforms import pose_from_xyz_rpy

ROOT = Path(__file__).resolve().parents[2]
URDF_DIR = ROOT / "tests" / "data" / "urdf"
H = 1e-5
ATOL = 1e-9       # see the module docstring




def fd_jacobian(model, q, delta, h=H):
    """Central differences of the exact model at (q, δ): (6, n_params),
    rows [dp; ω] in the mounting frame."""
    K = model.n_params
    Tp = model.tool_pose(q, delta + h * np.eye(K))          # (K, 4, 4)
    Tm = model.tool_pose(q, delta - h * np.eye(K))
    T0 = model.tool_pose(q, delta)
    dp = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
    R0t = T0[:3, :3].T
    w = np.array([(pin.log3(Tp[k, :3, :3] @ R0t) - pin.log3(Tm[k, :3, :3] @ R0t)) / (2 * h)
                  for k in range(K)])
    return np.concatenate([dp, w], axis=1).T


@pytest.mark.parametrize("name", sorted(MODELS))
@pytest.mark.parametrize("at", ["zero", "assembly", "large"])
def test_error_jacobian_matches_finite_differences(name, at):
    model = MODELS[name]()
    rng = np.random.default_rng([3, len(name), sum(map(ord, name + at))])
    qs = random_q(model, rng, 6)
    scale = {"zero": 0.0, "assembly": 1.0, "large": 15.0}[at]   # large: 0.3 rad, 75 mm
    deltas = scale * random_deltas(model, rng, len(qs))
    worst = 0.0
    for q, delta in zip(qs, deltas):
        J_fd = fd_jacobian(model, q, delta)
        J = model.error_jacobian(q, delta if at != "zero" else None, pose=True)
        np.testing.assert_allclose(J, J_fd, rtol=0, atol=ATOL)   # FD error ~h², see docstring
        np.testing.assert_array_equal(model.error_jacobian(q, delta, pose=False), J[:3])
        worst = max(worst, np.max(np.abs(J - J_fd)))
    assert worst <= ATOL


def test_jacobian_at_the_estimate_is_not_the_jacobian_at_zero():
    """The check above has power: at δ of 0.3 rad the Jacobian differs from
    the one at 0 by far more than ATOL, and only J(δ) predicts the step."""
    model = MODELS["arm6"]()
    rng = np.random.default_rng(11)
    q = random_q(model, rng, 1)[0]
    delta = 15.0 * random_deltas(model, rng, 1)[0]
    J0, Jd = model.error_jacobian(q), model.error_jacobian(q, delta)
    assert np.max(np.abs(Jd - J0)) > 1e-2
    step = 1e-6 * rng.normal(size=model.n_params)
    dp = model.tool_position(q, delta + step) - model.tool_position(q, delta)
    np.testing.assert_allclose(Jd @ step, dp, rtol=0, atol=1e-11)  # second order ~|step|²
    assert np.max(np.abs(J0 @ step - dp)) > 1e-8


# Batch layout may change which matmul kernel runs; the arithmetic is the
# same, so results agree to a few ulp of values ≤ ~2 m.
BATCH_ATOL = 1e-14


@pytest.mark.parametrize("name", ["arm6", "mixed_chain", "prismatic-mdh"])
@pytest.mark.parametrize("pose", [False, True])
def test_error_jacobian_broadcasts_over_q_and_deltas(name, pose):
    model = MODELS[name]()
    rng = np.random.default_rng([4, len(name)])
    P, S, K, r = 5, 4, model.n_params, 6 if pose else 3
    q = random_q(model, rng, P)
    d = random_deltas(model, rng, S)

    one = np.array([[model.error_jacobian(q[p], d[s], pose=pose) for s in range(S)]
                    for p in range(P)])                                   # (P, S, r, K)
    assert one.shape == (P, S, r, K)

    J = model.error_jacobian(q, d[0], pose=pose)                        # poses, one robot
    assert J.shape == (P, r, K)
    np.testing.assert_allclose(J, one[:, 0], rtol=0, atol=BATCH_ATOL)

    J = model.error_jacobian(q[0], d, pose=pose)                        # one pose, robots
    assert J.shape == (S, r, K)
    np.testing.assert_allclose(J, one[0], rtol=0, atol=BATCH_ATOL)

    J = model.error_jacobian(q[:, None], d[None], pose=pose)            # outer product
    assert J.shape == (P, S, r, K)
    np.testing.assert_allclose(J, one, rtol=0, atol=BATCH_ATOL)

    dq = random_deltas(model, rng, P)                                   # paired rows
    J = model.error_jacobian(q, dq, pose=pose)
    assert J.shape == (P, r, K)
    np.testing.assert_allclose(J, [model.error_jacobian(a, b, pose=pose) for a, b in zip(q, dq)],
                               rtol=0, atol=BATCH_ATOL)

    J0 = model.error_jacobian(q, None, pose=pose)
    np.testing.assert_array_equal(J0, model.error_jacobian(q, np.zeros(K), pose=pose))
    np.testing.assert_allclose(J0, np.array([model.error_jacobian(x, pose=pose) for x in q]),
                               rtol=0, atol=BATCH_ATOL)


def test_batched_finite_differences_over_q_and_deltas():
    """The FD reference itself broadcast: (P, S) pairs of q and δ in one call."""
    model = MODELS["mixed_chain"]()
    rng = np.random.default_rng(5)
    q = random_q(model, rng, 3)
    d = random_deltas(model, rng, 2)
    J = model.error_jacobian(q[:, None], d[None], pose=True)
    for p in range(3):
        for s in range(2):
            np.testing.assert_allclose(J[p, s], fd_jacobian(model, q[p], d[s]), rtol=0, atol=ATOL)
