"""Forward kinematics and the error model against Pinocchio (DOMAIN.md §1–2).

Every reference here comes from a route independent of the project's shape
matrices:
- URDF models: ``pin.buildModelFromUrdf`` on the same file;
- DH, MDH and shape-notation models: a ``pin.Model`` assembled in this file
  from the DH (MDH, shape) formula itself, and a plain numpy product of the
  row formula, also written here;
- the error model: the same Pinocchio models with each joint placement (and
  the tip frame) replaced by ``nominal · E(δ_i)``, E built with ``pin.SE3``.

Tolerance: ATOL = 1e-12 m / rad. Double-precision FK of a ~1 m arm through
≤ 20 rigid products rounds at ~1e-15; 1e-12 is the accuracy DOMAIN.md §1
requires and still leaves the check 1000 times tighter than any real
modelling error (a wrong sign or a misplaced offset shows as ≥ 1e-3).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from tolerance.kinematics import KinematicModel

ROOT = Path(__file__).resolve().parents[2]
URDF_DIR = ROOT / "tests" / "data" / "urdf"
ARM6 = ROOT / "examples" / "arm6.urdf"
ATOL = 1e-12          # [m] and [rad], see the module docstring
N_Q = 200             # random configurations per case
PI = np.pi


# -- independent helpers (numpy and Pinocchio only) ------------------------
def _rot(axis, angle):
    return pin.utils.rotate(axis, float(angle))


def _se3(R=None, p=(0.0, 0.0, 0.0)):
    return pin.SE3(np.eye(3) if R is None else np.asarray(R, float), np.asarray(p, float))


def _xyz_rpy(xyz, rpy):
    """4×4 from URDF xyz and fixed-axis rpy, via Pinocchio's rpyToMatrix."""
    T = np.eye(4)
    T[:3, :3] = pin.rpy.rpyToMatrix(*map(float, rpy))
    T[:3, 3] = xyz
    return T


def _E(delta):
    """E(δ) = Trans(δa,δb,δc)·Rx(δα)·Ry(δβ)·Rz(δγ), δ = [δα,δβ,δγ,δa,δb,δc]."""
    da, db, dg, ta, tb, tc = map(float, delta)
    return _se3(_rot("x", da) @ _rot("y", db) @ _rot("z", dg), [ta, tb, tc])


def _h(R=None, p=(0.0, 0.0, 0.0)):
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    T[:3, 3] = p
    return T


def Rx4(t):
    c, s = np.cos(t), np.sin(t)
    return _h(np.array([[1, 0, 0], [0, c, -s], [0, s, c]]))


def Ry4(t):
    c, s = np.cos(t), np.sin(t)
    return _h(np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]))


def Rz4(t):
    c, s = np.cos(t), np.sin(t)
    return _h(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]))


def Tx4(x):
    return _h(p=(x, 0, 0))


def Tz4(z):
    return _h(p=(0, 0, z))


def random_q(model, rng, n=N_Q):
    lo, hi = model.limits.T
    return rng.uniform(lo, hi, size=(n, model.n_joints))


def random_deltas(rng, n_params, n=N_Q, rot=0.02, lin=5e-3):
    """Errors of assembly size (0.02 rad, 5 mm) and, for every fourth row,
    ten times larger, so that a first-order shortcut could not pass."""
    d = rng.normal(size=(n, n_params // 6, 6)) * np.array([rot] * 3 + [lin] * 3)
    d[::4] *= 10.0
    return d.reshape(n, n_params)


def pose_deviation(T, T_ref):
    """Max position deviation [m] and max rotation angle of R·R_refᵀ [rad]."""
    T, T_ref = np.reshape(T, (-1, 4, 4)), np.reshape(T_ref, (-1, 4, 4))
    dp = np.max(np.abs(T[:, :3, 3] - T_ref[:, :3, 3]))
    dr = max(np.linalg.norm(pin.log3(R @ Rr.T)) for R, Rr in zip(T[:, :3, :3], T_ref[:, :3, :3]))
    return dp, dr


def assert_pose_close(T, T_ref, atol=ATOL):
    dp, dr = pose_deviation(T, T_ref)
    assert dp <= atol and dr <= atol, f"position {dp:.3g} m, rotation {dr:.3g} rad"
    # The angle from log3 loses precision below ~1e-8 (acos near 1): the
    # matrix entries themselves are checked too.
    np.testing.assert_allclose(np.reshape(T, (-1, 4, 4))[:, :3, :3],
                               np.reshape(T_ref, (-1, 4, 4))[:, :3, :3], rtol=0, atol=atol)


# -- Pinocchio FK ------------------------------------------------------------
class PinChain:
    """A Pinocchio model plus the chain of our API: joint ids in chain order,
    the base and tip frames, and how one angle per joint maps to Pinocchio q."""

    def __init__(self, model, joint_ids, tip_frame, base_frame=None, q_shift=None):
        self.model = model
        self.joint_ids = list(joint_ids)
        self.tip_frame = tip_frame
        self.base_frame = base_frame
        self.q_shift = np.zeros(len(joint_ids)) if q_shift is None else np.asarray(q_shift)

    @classmethod
    def from_urdf(cls, path, base, tip, joint_names):
        model = pin.buildModelFromUrdf(str(path))
        base_frame = None if base is None else model.getFrameId(base, pin.FrameType.BODY)
        tip_frame = model.getFrameId(tip, pin.FrameType.BODY)
        assert tip_frame < len(model.frames), tip
        ids = [model.getJointId(name) for name in joint_names]
        assert all(j < model.njoints for j in ids)
        return cls(model, ids, tip_frame, base_frame)

    def pin_q(self, q, q_off_chain=None):
        """One value per chain joint → Pinocchio's q; other joints at neutral."""
        qp = pin.neutral(self.model) if q_off_chain is None else q_off_chain.copy()
        for j, qi in zip(self.joint_ids, np.asarray(q, float) + self.q_shift):
            jm = self.model.joints[j]
            if jm.nq == 2:                    # continuous joint: (cos θ, sin θ)
                qp[jm.idx_q:jm.idx_q + 2] = np.cos(qi), np.sin(qi)
            else:
                assert jm.nq == 1
                qp[jm.idx_q] = qi
        return qp

    def pose(self, q, model=None, q_off_chain=None):
        model = self.model if model is None else model
        data = model.createData()
        out = []
        for qi in np.reshape(q, (-1, len(self.joint_ids))):
            pin.forwardKinematics(model, data, self.pin_q(qi, q_off_chain))
            pin.updateFramePlacements(model, data)
            M = data.oMf[self.tip_frame]
            if self.base_frame is not None:
                M = data.oMf[self.base_frame].inverse() * M
            out.append(M.homogeneous)
        return np.array(out)

    def perturbed(self, deltas):
        """Copy of the model with placement_i → placement_i · E(δ_i) for the
        chain's joints (δ_0 … δ_{n-1}) and the tip frame (δ_n)."""
        model = self.model.copy()
        d = np.reshape(deltas, (-1, 6))
        assert d.shape[0] == len(self.joint_ids) + 1
        for j, dj in zip(self.joint_ids, d[:-1]):
            model.jointPlacements[j] = model.jointPlacements[j] * _E(dj)
        model.frames[self.tip_frame].placement = model.frames[self.tip_frame].placement * _E(d[-1])
        return model


def _frame_on(model, parent, placement, name="tool"):
    return model.addFrame(pin.Frame(name, parent, placement, pin.FrameType.OP_FRAME))


def pin_from_dh(d, a, alpha, offset, types, base, tool):
    """Standard DH, row = Rz(θ)·Tz(d)·Tx(a)·Rx(α): joint RZ (PZ for prismatic),
    then the fixed SE3(Rx(α), [a, 0, d]) into the next joint's placement. A
    prismatic row Rz(θc)·Tz(q+d)·… = Tz(q)·Rz(θc)·Tz(d)·…: PZ, then
    SE3(Rz(θc)) · SE3(Rx(α), [a, 0, d])."""
    model = pin.Model()
    parent, placement = 0, _se3(base[:3, :3], base[:3, 3])
    ids, shift = [], []
    for i, t in enumerate(types):
        jm = pin.JointModelPZ() if t == "prismatic" else pin.JointModelRZ()
        parent = model.addJoint(parent, jm, placement, f"j{i + 1}")
        ids.append(parent)
        row = _se3(_rot("x", alpha[i]), [a[i], 0.0, d[i]])
        if t == "prismatic":
            row = _se3(_rot("z", offset[i])) * row
        shift.append(0.0 if t == "prismatic" else offset[i])
        placement = row
    tip = _frame_on(model, parent, placement * _se3(tool[:3, :3], tool[:3, 3]))
    return PinChain(model, ids, tip, q_shift=shift)


def dh_product(d, a, alpha, offset, types, base, tool, q):
    """base · Π_i Rz(θ_i)·Tz(d_i)·Tx(a_i)·Rx(α_i) · tool, written out."""
    out = []
    for qk in np.reshape(q, (-1, len(d))):
        T = base.copy()
        for i, t in enumerate(types):
            if t == "prismatic":
                T = T @ Rz4(offset[i]) @ Tz4(qk[i] + d[i]) @ Tx4(a[i]) @ Rx4(alpha[i])
            else:
                T = T @ Rz4(qk[i] + offset[i]) @ Tz4(d[i]) @ Tx4(a[i]) @ Rx4(alpha[i])
        out.append(T @ tool)
    return np.array(out)


def pin_from_mdh(d, a, alpha, offset, types, base, tool):
    """Modified DH (Craig), row i = Rx(α_{i-1})·Tx(a_{i-1})·Rz(θ_i)·Tz(d_i):
    joint i's placement Rx(α_{i-1})Tx(a_{i-1}) (preceded by Tz(d_{i-1}) of
    the row before, or by the base), the joint Rz, then Tz(d_i) carried into
    the next placement; a prismatic row's Rz(θc)·Tz(q + d) = PZ then Rz(θc)Tz(d)."""
    model = pin.Model()
    parent, carry = 0, _se3(base[:3, :3], base[:3, 3])
    ids, shift = [], []
    for i, t in enumerate(types):
        placement = carry * _se3(_rot("x", alpha[i])) * _se3(p=[a[i], 0.0, 0.0])
        jm = pin.JointModelPZ() if t == "prismatic" else pin.JointModelRZ()
        parent = model.addJoint(parent, jm, placement, f"j{i + 1}")
        ids.append(parent)
        carry = _se3(p=[0.0, 0.0, d[i]])
        if t == "prismatic":
            carry = _se3(_rot("z", offset[i])) * carry
        shift.append(0.0 if t == "prismatic" else offset[i])
    tip = _frame_on(model, parent, carry * _se3(tool[:3, :3], tool[:3, 3]))
    return PinChain(model, ids, tip, q_shift=shift)


def mdh_product(d, a, alpha, offset, types, base, tool, q):
    out = []
    for qk in np.reshape(q, (-1, len(d))):
        T = base.copy()
        for i, t in enumerate(types):
            if t == "prismatic":
                T = T @ Rx4(alpha[i]) @ Tx4(a[i]) @ Rz4(offset[i]) @ Tz4(qk[i] + d[i])
            else:
                T = T @ Rx4(alpha[i]) @ Tx4(a[i]) @ Rz4(qk[i] + offset[i]) @ Tz4(d[i])
        out.append(T @ tool)
    return np.array(out)


def _shape4(link):
    a, b, c, al, be, ga = link
    return _h(p=(a, b, c)) @ Rx4(al) @ Ry4(be) @ Rz4(ga)


def pin_from_shape(links, types, base, tool):
    """Seed notation: As = Trans(a,b,c)·Rx(α)·Ry(β)·Rz(γ), joints Rz (Tz)."""
    model = pin.Model()
    parent = 0
    placement = _se3(base[:3, :3], base[:3, 3])
    ids = []
    for i, t in enumerate(types):
        a, b, c, al, be, ga = links[i]
        As = _se3(_rot("x", al) @ _rot("y", be) @ _rot("z", ga), [a, b, c])
        jm = pin.JointModelPZ() if t == "prismatic" else pin.JointModelRZ()
        parent = model.addJoint(parent, jm, placement * As, f"j{i + 1}")
        ids.append(parent)
        placement = _se3()
    a, b, c, al, be, ga = links[-1]
    As = _se3(_rot("x", al) @ _rot("y", be) @ _rot("z", ga), [a, b, c])
    tip = _frame_on(model, parent, As * _se3(tool[:3, :3], tool[:3, 3]))
    return PinChain(model, ids, tip)


def shape_product(links, types, base, tool, q):
    out = []
    for qk in np.reshape(q, (-1, len(types))):
        T = base @ _shape4(links[0])
        for i, t in enumerate(types):
            T = T @ (Tz4(qk[i]) if t == "prismatic" else Rz4(qk[i])) @ _shape4(links[i + 1])
        out.append(T @ tool)
    return np.array(out)


# -- URDF cases ---------------------------------------------------------------
URDF_CASES = {
    # base not the root; continuous j1, prismatic j4, axes z, y, −y, x and
    # (0, 0.6, 0.8); a fixed joint inside the chain; two fixed joints at the
    # tip; the finger, cable guide, sensor and turntable are off the chain.
    "mixed-mount-tcp": ("mixed_chain.urdf", "mount", "tcp"),
    # from the root: the fixed world→stand and the turntable join the chain.
    "mixed-root-tcp": ("mixed_chain.urdf", None, "tcp"),
    # base right after a fixed joint inside the chain.
    "mixed-l2b-flange": ("mixed_chain.urdf", "l2b", "flange"),
    # tip directly after a movable joint (As_n = I).
    "mixed-mount-l6": ("mixed_chain.urdf", "mount", "l6"),
    # tip on the gripper finger: the finger joint is now on the chain.
    "mixed-stand-finger": ("mixed_chain.urdf", "stand", "finger"),
    # prismatic x, −y, (0, 0.6, 0.8); continuous; revolute about (0.48, 0.6, 0.64).
    "gantry": ("gantry.urdf", None, None),
    # 7 joints, rpy-rotated origins, fixed flange and hand, mimic finger off chain.
    "arm7-tcp": ("arm7.urdf", None, "arm7_hand_tcp"),
    "arm7-link5": ("arm7.urdf", "arm7_link2", "arm7_link5"),
    # the shipped example.
    "arm6-tool0": (ARM6, None, "tool0"),
    "arm6-default-tip": (ARM6, None, None),
}


def _urdf_pair(case):
    file, base, tip = URDF_CASES[case]
    path = file if isinstance(file, Path) else URDF_DIR / file
    model = KinematicModel.from_urdf(path, base=base, tip=tip)
    _, base_used, tip_used = model.urdf
    ref = PinChain.from_urdf(path, base, tip_used, model.joint_names)
    return model, ref


@pytest.mark.parametrize("case", sorted(URDF_CASES))
def test_urdf_fk_matches_pinocchio(case):
    model, ref = _urdf_pair(case)
    rng = np.random.default_rng([0, len(case), sum(map(ord, case))])
    q = random_q(model, rng)
    assert_pose_close(model.tool_pose(q), ref.pose(q))
    assert_pose_close(model.tool_pose(np.zeros(model.n_joints)), ref.pose(np.zeros(model.n_joints)))


def test_urdf_cases_cover_the_joint_kinds():
    """The fixtures really contain what the cases above claim."""
    m, ref = _urdf_pair("mixed-mount-tcp")
    assert m.joint_types == ("continuous", "revolute", "revolute", "prismatic", "revolute",
                             "revolute")
    np.testing.assert_allclose(m.axes, [[0, 0, 1], [0, 1, 0], [0, -1, 0], [1, 0, 0],
                                        [0, 0.6, 0.8], [1, 0, 0]])
    pm = ref.model
    assert pm.joints[pm.getJointId("j1")].nq == 2            # (cos, sin)
    assert pm.nq > m.n_joints + 1                             # off-chain joints exist
    # Pinocchio orders q its own way: the off-chain cable joint sits between j3 and j4.
    idx = [pm.joints[j].idx_q for j in ref.joint_ids]
    assert idx != list(range(idx[0], idx[0] + len(idx)))
    g, _ = _urdf_pair("gantry")
    assert g.joint_types == ("prismatic",) * 3 + ("continuous", "revolute")
    a7, _ = _urdf_pair("arm7-tcp")
    assert a7.n_joints == 7
    a6, _ = _urdf_pair("arm6-tool0")
    assert a6.n_joints == 6 and a6.urdf[2] == "tool0"


def test_urdf_axes_are_normalised_like_pinocchio(tmp_path):
    """URDF asks for unit axes; a file with axes of length 2 must give the
    same robot in both readers (rotation about, translation along the unit axis)."""
    text = (URDF_DIR / "gantry.urdf").read_text()
    for unit, long in [("0 0.6 0.8", "0 1.2 1.6"), ("0.48 0.6 0.64", "0.96 1.2 1.28"),
                       ('"1 0 0"', '"2 0 0"')]:
        assert unit in text
        text = text.replace(unit, long)
    path = tmp_path / "gantry_long_axes.urdf"
    path.write_text(text)
    model = KinematicModel.from_urdf(path)
    ref = PinChain.from_urdf(path, None, model.urdf[2], model.joint_names)
    q = random_q(model, np.random.default_rng(3), 50)
    assert_pose_close(model.tool_pose(q), ref.pose(q))
    same = KinematicModel.from_urdf(URDF_DIR / "gantry.urdf")
    assert_pose_close(model.tool_pose(q), same.tool_pose(q))


def test_urdf_fk_does_not_depend_on_off_chain_joints():
    """Joints off the chain (above the base or on side branches) cannot move
    the chain: random values for them in Pinocchio leave base⁻¹·tip alone."""
    model, ref = _urdf_pair("mixed-mount-tcp")
    rng = np.random.default_rng(1)
    q = random_q(model, rng, 20)
    pm = ref.model
    q_other = pin.randomConfiguration(pm, np.maximum(pm.lowerPositionLimit, -3),
                                      np.minimum(pm.upperPositionLimit, 3))
    assert_pose_close(model.tool_pose(q), ref.pose(q, q_off_chain=q_other))


def test_urdf_mdh_and_pinocchio_agree_for_the_7_joint_arm():
    """arm7.urdf is written from Franka's published MDH table: from_mdh of
    that table, the URDF reader and Pinocchio give the same flange (link8)."""
    path = URDF_DIR / "arm7.urdf"
    a = [0, 0, 0, 0.0825, -0.0825, 0, 0.088]
    d = [0.333, 0, 0.316, 0, 0.384, 0, 0]
    alpha = [0, -PI / 2, PI / 2, PI / 2, -PI / 2, PI / 2, PI / 2]
    mdh = KinematicModel.from_mdh(d, a, alpha, tool=Tz4(0.107))
    urdf = KinematicModel.from_urdf(path, tip="arm7_link8")
    ref = PinChain.from_urdf(path, None, "arm7_link8", urdf.joint_names)
    q = random_q(urdf, np.random.default_rng(7))
    T_ref = ref.pose(q)
    assert_pose_close(urdf.tool_pose(q), T_ref)
    assert_pose_close(mdh.tool_pose(q), T_ref)


# -- DH, MDH and shape-notation designs --------------------------------------
BASE = _xyz_rpy([0.3, -0.2, 0.15], [0.02, -0.03, 0.7])
TOOL = _xyz_rpy([0.01, -0.02, 0.18], [0.1, 0.2, -0.3])
DEG = PI / 180

DH_DESIGNS = {
    # PUMA 560, DOMAIN.md §6; limits of Corke's mdl_puma560 (qlim, degrees).
    "puma560": dict(d=[0.6718, 0, 0.15005, 0.4318, 0, 0], a=[0, 0.4318, 0.0203, 0, 0, 0],
                    alpha=[PI / 2, 0, -PI / 2, PI / 2, -PI / 2, 0],
                    limits=np.array([[-160, 160], [-225, 45], [-45, 225], [-110, 170],
                                     [-100, 100], [-266, 266]]) * DEG),
    "puma560-offsets-base-tool": dict(
        d=[0.6718, 0, 0.15005, 0.4318, 0, 0], a=[0, 0.4318, 0.0203, 0, 0, 0],
        alpha=[PI / 2, 0, -PI / 2, PI / 2, -PI / 2, 0],
        offset=[0.1, -PI / 2, 0.3, -0.2, PI, 0.05], base=BASE, tool=TOOL),
    # UR5 as published by Universal Robots, DOMAIN.md §6; joints ±2π.
    "ur5": dict(d=[0.089159, 0, 0, 0.10915, 0.09465, 0.0823], a=[0, -0.425, -0.39225, 0, 0, 0],
                alpha=[PI / 2, 0, 0, PI / 2, -PI / 2, 0], limits=[[-2 * PI, 2 * PI]] * 6,
                base=BASE, tool=TOOL),
    # A Stanford-style arm: prismatic joint 3 with a constant θ and a d offset,
    # Rz(θc)·Tz(q + d)·Tx(a)·Rx(α).
    "prismatic": dict(d=[0.412, 0.154, 0.05, 0, 0, 0.263], a=[0, 0, 0.0203, 0, 0, 0],
                      alpha=[-PI / 2, PI / 2, 0, -PI / 2, PI / 2, 0],
                      offset=[0.2, -0.1, 0.3, 0, 0.4, -0.2],
                      joint_types=["revolute", "revolute", "prismatic", "revolute",
                                   "revolute", "revolute"],
                      limits=[[-PI, PI]] * 2 + [[0.3, 1.27]] + [[-PI, PI]] * 3,
                      base=BASE, tool=TOOL),
    # 7 joints (KUKA LBR iiwa 14 layout, d in m) with small a and offsets added.
    "7-joint": dict(d=[0.36, 0, 0.42, 0, 0.4, 0, 0.126], a=[0, 0.01, 0, -0.02, 0, 0.005, 0],
                    alpha=[-PI / 2, PI / 2, PI / 2, -PI / 2, -PI / 2, PI / 2, 0],
                    offset=[0, 0.1, 0, -0.1, 0, 0.2, 0], base=BASE, tool=TOOL),
}

MDH_DESIGNS = {
    # PUMA 560 in Craig's modified DH, with the DOMAIN.md §6 lengths.
    "puma560": dict(d=[0, 0, 0.15005, 0.4318, 0, 0], a=[0, 0, 0.4318, 0.0203, 0, 0],
                    alpha=[0, -PI / 2, 0, -PI / 2, PI / 2, -PI / 2]),
    "prismatic-offsets-base-tool": dict(
        d=[0.3, 0.02, 0.1, 0.25, 0, 0.08], a=[0.01, 0.15, 0.3, 0.02, 0, 0.01],
        alpha=[0.1, -PI / 2, 0, -PI / 2, PI / 2, -PI / 2],
        offset=[0.2, -PI / 2, 0.4, 0.1, 0, 0.3],
        joint_types=["revolute", "revolute", "prismatic", "revolute", "revolute", "revolute"],
        limits=[[-PI, PI]] * 2 + [[-0.1, 0.4]] + [[-PI, PI]] * 3, base=BASE, tool=TOOL),
    # Franka Panda, MDH from Franka's documentation; flange d = 0.107 as tool.
    "7-joint": dict(d=[0.333, 0, 0.316, 0, 0.384, 0, 0], a=[0, 0, 0, 0.0825, -0.0825, 0, 0.088],
                    alpha=[0, -PI / 2, PI / 2, PI / 2, -PI / 2, PI / 2, PI / 2],
                    base=BASE, tool=Tz4(0.107) @ TOOL),
}

SHAPE_DESIGNS = {
    # A 6R arm written in the seed's notation (rows [a, b, c, α, β, γ]).
    "6R": dict(links=[[0, 0, 0.35, 0, 0, 0], [0.05, 0, 0.1, PI / 2, 0, 0],
                      [0.45, 0, 0, 0, 0, PI / 2], [0.03, -0.42, 0, PI / 2, 0.01, 0],
                      [0, 0, 0, -PI / 2, 0, 0], [0, 0, 0, PI / 2, -0.02, 0.1],
                      [0.01, 0.02, 0.09, 0.1, 0.2, 0.3]]),
    "prismatic-base-tool": dict(
        links=[[0.1, 0.2, 0.3, 0.1, -0.2, 0.3], [0.4, 0, 0.05, PI / 2, 0, 0],
               [0, -0.3, 0, -PI / 2, 0.3, -0.1], [0.2, 0.1, 0, 0.2, 0, PI]],
        joint_types=["revolute", "prismatic", "revolute"],
        limits=[[-PI, PI], [-0.2, 0.5], [-PI, PI]], base=BASE, tool=TOOL),
}


def _dh_args(spec):
    n = len(spec["d"])
    return (np.asarray(spec["d"], float), np.asarray(spec["a"], float),
            np.asarray(spec["alpha"], float), np.asarray(spec.get("offset", np.zeros(n)), float),
            spec.get("joint_types", ["revolute"] * n), spec.get("base", np.eye(4)),
            spec.get("tool", np.eye(4)))


def _build(kind, name):
    if kind == "shape":
        spec = SHAPE_DESIGNS[name]
        links = np.asarray(spec["links"], float)
        types = spec.get("joint_types", ["revolute"] * (len(links) - 1))
        base, tool = spec.get("base", np.eye(4)), spec.get("tool", np.eye(4))
        model = KinematicModel.from_shape(links, joint_types=spec.get("joint_types"),
                                          limits=spec.get("limits"),
                                          base=spec.get("base"), tool=spec.get("tool"))
        return (model, pin_from_shape(links, types, base, tool),
                lambda q: shape_product(links, types, base, tool, q))
    spec = (DH_DESIGNS if kind == "dh" else MDH_DESIGNS)[name]
    args = _dh_args(spec)
    ctor = KinematicModel.from_dh if kind == "dh" else KinematicModel.from_mdh
    model = ctor(spec["d"], spec["a"], spec["alpha"], offset=spec.get("offset"),
                 joint_types=spec.get("joint_types"), limits=spec.get("limits"),
                 base=spec.get("base"), tool=spec.get("tool"))
    if kind == "dh":
        return model, pin_from_dh(*args), lambda q: dh_product(*args, q)
    return model, pin_from_mdh(*args), lambda q: mdh_product(*args, q)


TABLE_CASES = ([("dh", k) for k in DH_DESIGNS] + [("mdh", k) for k in MDH_DESIGNS]
               + [("shape", k) for k in SHAPE_DESIGNS])


@pytest.mark.parametrize("kind,name", TABLE_CASES, ids=[f"{k}-{n}" for k, n in TABLE_CASES])
def test_table_fk_matches_pinocchio_and_the_formula(kind, name):
    model, ref, product = _build(kind, name)
    q = random_q(model, np.random.default_rng([1, len(name), sum(map(ord, kind + name))]))
    T = model.tool_pose(q)
    T_pin = ref.pose(q)
    assert_pose_close(T_pin, product(q))       # the two references agree
    assert_pose_close(T, T_pin)
    assert_pose_close(T, product(q))


def test_puma560_zero_pose_pinned():
    """Source: Corke, Robotics Toolbox, mdl_puma560: fkine(qz) has
    t = (0.4521, −0.15005, 0.4318) with d1 = 0; here d1 = 0.6718 (DOMAIN.md §6),
    so z = 0.4318 + 0.6718. By hand: x = a2 + a3, y = −d3, z = d1 + d4; R = I."""
    spec = DH_DESIGNS["puma560"]
    model = KinematicModel.from_dh(spec["d"], spec["a"], spec["alpha"])
    T = model.tool_pose(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [0.4318 + 0.0203, -0.15005, 0.6718 + 0.4318],
                               rtol=0, atol=ATOL)
    np.testing.assert_allclose(T[:3, :3], np.eye(3), rtol=0, atol=ATOL)


def test_ur5_zero_pose_pinned():
    """UR5 zero pose by hand from the maker's DH table (DOMAIN.md §6):
    x = a2 + a3 = −0.81725, y = −(d4 + d6) = −0.19145, z = d1 − d5 = −0.005491,
    tool z axis along −y of the base."""
    spec = DH_DESIGNS["ur5"]
    model = KinematicModel.from_dh(spec["d"], spec["a"], spec["alpha"])
    T = model.tool_pose(np.zeros(6))
    np.testing.assert_allclose(T[:3, 3], [-0.81725, -0.19145, -0.005491], rtol=0, atol=ATOL)
    np.testing.assert_allclose(T[:3, 2], [0, -1, 0], rtol=0, atol=ATOL)


# -- the error model: the plain Pinocchio loop --------------------------------
ERROR_CASES = ([("urdf", k) for k in sorted(URDF_CASES)] + TABLE_CASES)


@pytest.mark.parametrize("kind,name", ERROR_CASES, ids=[f"{k}-{n}" for k, n in ERROR_CASES])
def test_perturbed_fk_matches_pinocchio_with_perturbed_placements(kind, name):
    """As_i → As_i·E(δ_i): in Pinocchio, each chain joint's placement (δ_0 …
    δ_{n-1}) and the tip frame's placement (δ_n) are multiplied on the right
    by E(δ_i), one Pinocchio model per robot."""
    if kind == "urdf":
        model, ref = _urdf_pair(name)
    else:
        model, ref, _ = _build(kind, name)
    rng = np.random.default_rng([2, len(name), sum(map(ord, kind + name))])
    n_robots, n_poses = 8, 12
    deltas = random_deltas(rng, model.n_params, n_robots)
    q = random_q(model, rng, n_poses)
    for delta in deltas:
        T = model.tool_pose(q, delta)
        T_ref = ref.pose(q, model=ref.perturbed(delta))
        assert_pose_close(T, T_ref)
    # and all robots at once, broadcast (robots, poses)
    T_all = model.tool_pose(q[None], deltas[:, None])
    for k, delta in enumerate(deltas[:3]):
        assert_pose_close(T_all[k], ref.pose(q, model=ref.perturbed(delta)))


def test_error_parameter_order_and_frame():
    """One parameter at a time on arm6: the name order is [dα, dβ, dγ, da, db, dc]
    per transform, base first, and each acts in the frame of the next joint
    (for arm6 those frames are aligned with the base at q = 0, so a
    translation δa of the base or a link moves tool0 by δa along the base x;
    tool0 is pitched by π/2, so the tool's δa moves it along the base −z)."""
    model, ref = _urdf_pair("arm6-tool0")
    assert model.param_names[:6] == ["base.dalpha", "base.dbeta", "base.dgamma",
                                     "base.da", "base.db", "base.dc"]
    assert model.param_names[-1] == "tool.dc" and model.n_params == 42
    q0 = np.zeros(6)
    p0 = model.tool_position(q0)
    for i in range(7):
        delta = np.zeros(42)
        delta[6 * i + 3] = 1e-3
        expected = [0, 0, -1e-3] if i == 6 else [1e-3, 0, 0]
        np.testing.assert_allclose(model.tool_position(q0, delta) - p0, expected,
                                   rtol=0, atol=ATOL)
        T_ref = ref.pose(q0, model=ref.perturbed(delta))
        assert_pose_close(model.tool_pose(q0, delta), T_ref)
