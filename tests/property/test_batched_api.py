"""The batched public methods (`tool_pose`, `tool_position`, `error_jacobian`)
on the compiled chain against the numpy reference, Pinocchio and finite
differences, on the model zoo and a 7-joint URDF arm.

References: the numpy methods (``backend="numpy"``, themselves checked against
Pinocchio in tests/reference/test_fk_pinocchio.py); a Pinocchio model of the
nominal chain with each joint placement replaced by ``nominal · E(δ_i)`` (E
built with ``pin.SE3`` here); central differences of the compiled tool pose
for the Jacobians.

Tolerances: 1e-12 m / rad for positions and rotations (double-precision FK of
a ~1 m chain rounds at ~1e-15; DOMAIN.md §1 asks 1e-12); the Jacobians to
1e-7 relative: central differences with h = 1e-6 rad/m truncate at
h²/6·|p'''| ≈ 2e-13 and round at ε·|p|/h ≈ 2e-10 of an entry of order 0.1–1.
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from model_zoo import MODELS, random_deltas, random_q
from tolerance.jit import HAVE_NUMBA
from tolerance.kinematics import COMPILED_MIN
from tolerance.transforms import rotation_log

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="the compiled chain needs numba")
ATOL = 1e-12
JAC_RTOL = 1e-7
S, P = 9, 13


def _cases(model, rng):
    """(q, δ) pairs in the broadcasting forms the methods document."""
    q = random_q(model, rng, P)
    d = random_deltas(model, rng, S)
    per_robot = np.stack([random_q(model, rng, P) for _ in range(S)])
    return {"robots x shared poses": (q[None], d[:, None]),
            "robots x own poses": (per_robot, d[:, None]),
            "one robot, many poses": (q, d[0]),
            "nominal": (q, None),
            "one pose, many robots": (q[0], d),
            "paired rows": (q[:S], d),
            "extra leading axis": (q[None, None], d.reshape(3, 3, 1, -1))}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_compiled_methods_equal_the_numpy_reference(name):
    model = MODELS[name]()
    rng = np.random.default_rng(11)
    for case, (q, d) in _cases(model, rng).items():
        for method in ("tool_pose", "tool_position"):
            fast = getattr(model, method)(q, d, backend="numba")
            ref = getattr(model, method)(q, d, backend="numpy")
            assert fast.shape == ref.shape, (case, method)
            np.testing.assert_allclose(fast, ref, rtol=0, atol=ATOL, err_msg=f"{case} {method}")
        for pose in (False, True):
            fast = model.error_jacobian(q, d, pose=pose, backend="numba")
            ref = model.error_jacobian(q, d, pose=pose, backend="numpy")
            assert fast.shape == ref.shape, case
            np.testing.assert_allclose(fast, ref, rtol=0, atol=ATOL, err_msg=case)


def _pinocchio_poses(model, q, deltas):
    """Tool poses (S, P, 4, 4) by Pinocchio: joint i+1 placed at As_i·E(δ_i)."""
    def E(d):
        R = pin.utils.rotate("x", d[0]) @ pin.utils.rotate("y", d[1]) @ pin.utils.rotate("z", d[2])
        return pin.SE3(R, np.array(d[3:6]))
    se3 = lambda T: pin.SE3(T[:3, :3], T[:3, 3])
    out = np.empty((len(deltas), len(q), 4, 4))
    for s, delta in enumerate(deltas):
        dd = delta.reshape(-1, 6)
        pm = pin.Model()
        parent = 0
        for j in range(model.n_joints):
            jm = (pin.JointModelPrismaticUnaligned(model.axes[j]) if model.prismatic[j]
                  else pin.JointModelRevoluteUnaligned(model.axes[j]))
            parent = pm.addJoint(parent, jm, se3(model.shapes[j]) * E(dd[j]), f"j{j}")
        fid = pm.addFrame(pin.Frame("tool", parent, 0, se3(model.shapes[-1]) * E(dd[-1]),
                                    pin.FrameType.OP_FRAME))
        data = pm.createData()
        for p, qp in enumerate(q + model.offsets):
            pin.forwardKinematics(pm, data, qp)
            pin.updateFramePlacement(pm, data, fid)
            out[s, p] = data.oMf[fid].homogeneous
    return out


@pytest.mark.parametrize("name", sorted(MODELS))
def test_compiled_tool_pose_equals_pinocchio(name):
    model = MODELS[name]()
    rng = np.random.default_rng(12)
    q, d = random_q(model, rng, P), random_deltas(model, rng, 4)
    ref = _pinocchio_poses(model, q, d)
    np.testing.assert_allclose(model.tool_pose(q[None], d[:, None], backend="numba"), ref,
                               rtol=0, atol=ATOL)
    np.testing.assert_allclose(model.tool_position(q[None], d[:, None], backend="numba"),
                               ref[..., :3, 3], rtol=0, atol=ATOL)


@pytest.mark.parametrize("name", ["arm7", "prismatic-mdh", "mixed_chain"])
def test_compiled_error_jacobian_equals_finite_differences(name):
    model = MODELS[name]()
    rng = np.random.default_rng(13)
    q, d = random_q(model, rng, 5), random_deltas(model, rng, 1)[0]
    J = model.error_jacobian(q, d, pose=True, backend="numba")           # (P, 6, n_params)
    h = 1e-6
    T0 = model.tool_pose(q, d, backend="numba")
    R0t = np.swapaxes(T0[:, :3, :3], -1, -2)
    for k in range(model.n_params):
        e = np.zeros(model.n_params)
        e[k] = h
        Tp, Tm = (model.tool_pose(q, d + s * e, backend="numba") for s in (1, -1))
        dp = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        w = (rotation_log(Tp[:, :3, :3] @ R0t) - rotation_log(Tm[:, :3, :3] @ R0t)) / (2 * h)
        fd = np.concatenate([dp, w], -1)
        scale = np.maximum(np.abs(fd).max(), 1.0)
        np.testing.assert_allclose(J[:, :, k], fd, rtol=0, atol=JAC_RTOL * scale,
                                   err_msg=model.param_names[k])


def test_the_problem_size_chooses_the_backend():
    """Below COMPILED_MIN robot-poses the numpy reference runs, from it on the
    compiled chain (bit for bit each), and a robot's compiled result does not
    depend on the robots sharing the call."""
    model = MODELS["puma560-dh"]()
    rng = np.random.default_rng(14)
    q = random_q(model, rng, 64)
    big = random_deltas(model, rng, -(-COMPILED_MIN // 64) + 3)
    small = big[:2]
    for method in ("tool_pose", "tool_position", "error_jacobian"):
        f = getattr(model, method)
        np.testing.assert_array_equal(f(q[None], small[:, None]),
                                      f(q[None], small[:, None], backend="numpy"))
        whole = f(q[None], big[:, None])
        np.testing.assert_array_equal(whole, f(q[None], big[:, None], backend="numba"))
        np.testing.assert_array_equal(whole[:2], f(q[None], small[:, None], backend="numba"))
    with pytest.raises(ValueError, match="backend"):
        model.tool_pose(q, backend="cuda")
