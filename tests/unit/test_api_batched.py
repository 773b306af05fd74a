"""The batched public methods at many poses: the compiled paths that carry a
robot's poses side by side (from `kernels.POSE_LANES` poses on) against the
numpy reference, Pinocchio and the tile kernel used below that many poses.

References: ``backend="numpy"`` (the written-out chain, itself checked
against Pinocchio in tests/reference/test_fk_pinocchio.py); a Pinocchio model
with each joint placement ``nominal · E(δ_i)`` (E built with ``pin.SE3``
here); the tile kernel (`_grid_poses_rows_nb`, robots as vector lanes), which
must give the same bits, since the same products are formed in both.

Tolerances: 1e-12 m / rad (double-precision FK of a ~1 m chain rounds at
~1e-15; DOMAIN.md §1 asks 1e-12).
"""
from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from model_zoo import MODELS, random_deltas, random_q
from tolerance.jit import HAVE_NUMBA

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="the compiled chain needs numba")
ATOL = 1e-12
S, P = 7, 40                 # P ≥ POSE_LANES; 7 robots: a tile only partly filled


def _pinocchio_poses(model, q, deltas):
    """Tool poses (S, P, 4, 4), robot s at q[s] (S, P, n) or all at q (P, n)."""
    def E(d):
        R = pin.utils.rotate("x", d[0]) @ pin.utils.rotate("y", d[1]) @ pin.utils.rotate("z", d[2])
        return pin.SE3(R, np.array(d[3:6]))
    se3 = lambda T: pin.SE3(T[:3, :3], T[:3, 3])
    out = np.empty((len(deltas), q.shape[-2], 4, 4))
    for s, delta in enumerate(deltas):
        dd = delta.reshape(-1, 6)
        pm, parent = pin.Model(), 0
        for j in range(model.n_joints):
            jm = (pin.JointModelPrismaticUnaligned(model.axes[j]) if model.prismatic[j]
                  else pin.JointModelRevoluteUnaligned(model.axes[j]))
            parent = pm.addJoint(parent, jm, se3(model.shapes[j]) * E(dd[j]), f"j{j}")
        fid = pm.addFrame(pin.Frame("tool", parent, 0, se3(model.shapes[-1]) * E(dd[-1]),
                                    pin.FrameType.OP_FRAME))
        data = pm.createData()
        for p, qp in enumerate((q[s] if q.ndim == 3 else q) + model.offsets):
            pin.forwardKinematics(pm, data, qp)
            pin.updateFramePlacement(pm, data, fid)
            out[s, p] = data.oMf[fid].homogeneous
    return out


@pytest.mark.parametrize("name", sorted(MODELS))
def test_many_poses_equal_pinocchio_numpy_and_the_tile_kernel(name):
    from tolerance.kernels import POSE_LANES
    assert P >= POSE_LANES > 5
    model = MODELS[name]()
    rng = np.random.default_rng(21)
    d = random_deltas(model, rng, S)
    shared = random_q(model, rng, P)
    own = np.stack([random_q(model, rng, P) for _ in range(S)])
    for q, qb in ((shared, shared[None]), (own, own)):
        ref = _pinocchio_poses(model, q, d)
        T = model.tool_pose(qb, d[:, None], backend="numba")
        np.testing.assert_allclose(T, ref, rtol=0, atol=ATOL)
        np.testing.assert_allclose(T, model.tool_pose(qb, d[:, None], backend="numpy"),
                                   rtol=0, atol=ATOL)
        p = model.tool_position(qb, d[:, None], backend="numba")
        np.testing.assert_allclose(p, ref[..., :3, 3], rtol=0, atol=ATOL)
        np.testing.assert_array_equal(p, T[..., :3, 3])
        # five poses at a time run the tile kernel: the same bits
        for a in range(0, P, 5):
            part = qb[..., a:a + 5, :]
            np.testing.assert_array_equal(model.tool_pose(part, d[:, None], backend="numba"),
                                          T[:, a:a + 5])
            np.testing.assert_array_equal(model.tool_position(part, d[:, None], backend="numba"),
                                          p[:, a:a + 5])


@pytest.mark.parametrize("name", sorted(MODELS))
def test_error_jacobians_equal_the_identifications_chain_and_numpy(name):
    """The public error Jacobian's own pass (chain.error_jacobians) gives the
    identification's numbers (chain_with_jacobians, the same products) bit
    for bit, and the numpy reference to 1e-12, shared poses or own."""
    from tolerance.chain import chain_with_jacobians, error_jacobians
    model = MODELS[name]()
    rng = np.random.default_rng(22)
    d = random_deltas(model, rng, S)
    shared = random_q(model, rng, P)
    own = np.stack([random_q(model, rng, P) for _ in range(S)])
    for q, qb in ((shared, shared[None]), (own, own)):
        for pose in (False, True):
            J = error_jacobians(model, q, d, pose=pose)
            np.testing.assert_array_equal(J, chain_with_jacobians(model, q, d, pose=pose)[2])
            np.testing.assert_allclose(
                J, model.error_jacobian(qb, d[:, None], pose=pose, backend="numpy"),
                rtol=0, atol=ATOL)
            np.testing.assert_array_equal(
                J, model.error_jacobian(qb, d[:, None], pose=pose, backend="numba"))


def _forms(model, rng):
    """(q, δ) in the broadcasting forms the methods document."""
    q = random_q(model, rng, P)
    d = random_deltas(model, rng, S)
    own = np.stack([random_q(model, rng, P) for _ in range(S)])
    return {"robots x shared poses": (q[None], d[:, None]), "robots x own poses": (own, d[:, None]),
            "one robot, many poses": (q, d[0]), "nominal": (q, None),
            "one pose, many robots": (q[0], d), "extra leading axis": (q[None, None],
                                                                       d[:6].reshape(2, 3, 1, -1))}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_compiled_joint_jacobian_equals_numpy_and_the_identifications(name):
    """joint_jacobian on the compiled pass: the numpy reference to 1e-12 in
    every broadcasting form, and the identification chain's ∂p/∂q
    (chain_with_jacobians(joint=True), rows 0–2) bit for bit."""
    from tolerance.chain import chain_with_jacobians
    model = MODELS[name]()
    rng = np.random.default_rng(23)
    for case, (q, d) in _forms(model, rng).items():
        fast = model.joint_jacobian(q, d, backend="numba")
        ref = model.joint_jacobian(q, d, backend="numpy")
        assert fast.shape == ref.shape, case
        np.testing.assert_allclose(fast, ref, rtol=0, atol=ATOL, err_msg=case)
    q, d = random_q(model, rng, P), random_deltas(model, rng, S)
    np.testing.assert_array_equal(model.joint_jacobian(q[None], d[:, None], backend="numba"),
                                  chain_with_jacobians(model, q, d, pose=False,
                                                       joint=True)[3][..., :3, :])


@pytest.mark.parametrize("name", ["arm7", "prismatic-mdh", "mixed_chain", "gantry"])
def test_compiled_joint_jacobian_equals_finite_differences(name):
    """Central differences of the tool position in each joint variable
    (h = 1e-6 rad | m: truncation ~h²·|p'''| ≈ 1e-12, rounding ~ε|p|/h ≈ 2e-10),
    to 1e-7 of the largest entry."""
    model = MODELS[name]()
    rng = np.random.default_rng(24)
    q, d = random_q(model, rng, 6), random_deltas(model, rng, 3)
    J = model.joint_jacobian(q[None], d[:, None], backend="numba")      # (3, 6, 3, n)
    h = 1e-6
    for j in range(model.n_joints):
        e = np.zeros(model.n_joints)
        e[j] = h
        fd = (model.tool_position((q + e)[None], d[:, None], backend="numpy")
              - model.tool_position((q - e)[None], d[:, None], backend="numpy")) / (2 * h)
        scale = max(np.abs(fd).max(), 1.0)
        np.testing.assert_allclose(J[..., j], fd, rtol=0, atol=1e-7 * scale,
                                   err_msg=model.joint_names[j])


def test_joint_jacobian_backend_follows_the_problem_size():
    """Below COMPILED_MIN robot-poses the numpy reference (bit for bit), from
    it on the compiled pass; a robot's compiled result does not depend on
    the robots sharing the call; an unknown backend is refused."""
    from tolerance.kinematics import COMPILED_MIN
    model = MODELS["puma560-dh"]()
    rng = np.random.default_rng(25)
    q = random_q(model, rng, 64)
    big = random_deltas(model, rng, -(-COMPILED_MIN // 64) + 3)
    small = big[:2]
    np.testing.assert_array_equal(model.joint_jacobian(q[None], small[:, None]),
                                  model.joint_jacobian(q[None], small[:, None], backend="numpy"))
    whole = model.joint_jacobian(q[None], big[:, None])
    np.testing.assert_array_equal(whole, model.joint_jacobian(q[None], big[:, None],
                                                              backend="numba"))
    np.testing.assert_array_equal(whole[:2], model.joint_jacobian(q[None], small[:, None],
                                                                  backend="numba"))
    with pytest.raises(ValueError, match="backend"):
        model.joint_jacobian(q, backend="cuda")


@pytest.mark.parametrize("name", ["arm7", "prismatic-mdh", "shape"])
def test_poses_past_one_block_equal_numpy_and_the_tile_kernel(name):
    """More poses than one row's block (kernels.POSE_BLOCK): one robot at
    many shared poses, and robots at their own; the blocks' padding is not
    written (the shapes match) and the numbers are the numpy reference's to
    1e-12 and the tile kernel's (10 poses a call) bit for bit."""
    from tolerance.kernels import POSE_BLOCK
    model = MODELS[name]()
    rng = np.random.default_rng(26)
    n_poses = 2 * POSE_BLOCK + 37
    d = random_deltas(model, rng, 3)
    cases = ((random_q(model, rng, n_poses), d[0]),
             (np.stack([random_q(model, rng, n_poses) for _ in range(3)]), d[:, None]))
    for q, dd in cases:
        for method in ("tool_pose", "tool_position"):
            f = getattr(model, method)
            fast = f(q, dd, backend="numba")
            np.testing.assert_allclose(fast, f(q, dd, backend="numpy"), rtol=0, atol=ATOL)
            for a in (0, POSE_BLOCK - 5, n_poses - 10):
                np.testing.assert_array_equal(f(q[..., a:a + 10, :], dd, backend="numba"),
                                              fast[..., a:a + 10, :, :] if method == "tool_pose"
                                              else fast[..., a:a + 10, :])


def test_error_jacobian_past_one_block_equals_the_identifications_chain():
    """Shared poses past one block (chain.POSE_BLOCK): the pose-lane pass of
    the error Jacobian, block by block, gives chain_with_jacobians' bits."""
    from tolerance.chain import POSE_BLOCK, chain_with_jacobians, error_jacobians
    model = MODELS["arm7"]()
    rng = np.random.default_rng(27)
    q = random_q(model, rng, 2 * POSE_BLOCK + 37)
    d = random_deltas(model, rng, 2)
    for pose in (False, True):
        np.testing.assert_array_equal(error_jacobians(model, q, d, pose=pose),
                                      chain_with_jacobians(model, q, d, pose=pose)[2])
