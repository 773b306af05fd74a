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
