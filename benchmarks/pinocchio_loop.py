"""The reference: a plain Pinocchio loop over robots and poses (issue #5).

Build the Pinocchio model once; for each robot set every chain joint
placement to nominal·E(δ_i) and the tool frame likewise; for each pose call
forwardKinematics and updateFramePlacement and read the tool position.
"""
import numpy as np
import pinocchio as pin

from tolerance.transforms import error_transform


def pinocchio_chain(model):
    """A pin.Model of the nominal chain: joint i+1 placed at As_i after joint i."""
    pm = pin.Model()
    parent = 0
    placement = model.shapes[0]
    for j in range(model.n_joints):
        axis = model.axes[j]
        jm = (pin.JointModelPrismaticUnaligned(axis) if model.prismatic[j]
              else pin.JointModelRevoluteUnaligned(axis))
        parent = pm.addJoint(parent, jm, pin.SE3(placement[:3, :3], placement[:3, 3]), f"j{j}")
        placement = model.shapes[j + 1]
    fid = pm.addFrame(pin.Frame("tool", parent, 0, pin.SE3(placement[:3, :3], placement[:3, 3]),
                                pin.FrameType.OP_FRAME))
    return pm, fid


def pinocchio_loop(model, q, deltas):
    """Tool positions (S, P, 3) by the plain loop."""
    pm, fid = pinocchio_chain(model)
    data = pm.createData()
    nominal = [pm.jointPlacements[j + 1].copy() for j in range(model.n_joints)]
    tool_nominal = pm.frames[fid].placement.copy()
    n = model.n_joints
    out = np.empty((deltas.shape[0], q.shape[0], 3))
    qq = q + model.offsets
    for s, d in enumerate(deltas):
        E = error_transform(d.reshape(n + 1, 6))
        for j in range(n):
            pm.jointPlacements[j + 1] = nominal[j] * pin.SE3(E[j][:3, :3], E[j][:3, 3])
        pm.frames[fid].placement = tool_nominal * pin.SE3(E[n][:3, :3], E[n][:3, 3])
        for p in range(q.shape[0]):
            pin.forwardKinematics(pm, data, qq[p])
            pin.updateFramePlacement(pm, data, fid)
            out[s, p] = data.oMf[fid].translation
    return out


def pinocchio_jacobian_loop(model, q, deltas):
    """Pinocchio's frame Jacobian (6 × n, LOCAL_WORLD_ALIGNED) of the tool at
    every robot and pose, by the same plain loop: the nearest Pinocchio
    counterpart of the error Jacobian (which has 6·(n+1) columns)."""
    pm, fid = pinocchio_chain(model)
    data = pm.createData()
    nominal = [pm.jointPlacements[j + 1].copy() for j in range(model.n_joints)]
    tool_nominal = pm.frames[fid].placement.copy()
    n = model.n_joints
    out = np.empty((deltas.shape[0], q.shape[0], 6, n))
    qq = q + model.offsets
    for s, d in enumerate(deltas):
        E = error_transform(d.reshape(n + 1, 6))
        for j in range(n):
            pm.jointPlacements[j + 1] = nominal[j] * pin.SE3(E[j][:3, :3], E[j][:3, 3])
        pm.frames[fid].placement = tool_nominal * pin.SE3(E[n][:3, :3], E[n][:3, 3])
        for p in range(q.shape[0]):
            out[s, p] = pin.computeFrameJacobian(pm, data, qq[p], fid,
                                                 pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    return out
