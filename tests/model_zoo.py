"""Models shared by the property tests: URDF arms (fixed joints, side
branches, prismatic and continuous joints, unaligned axes), DH, MDH with a
prismatic joint, and the shape notation, with non-trivial base and tool."""
from pathlib import Path

import numpy as np

from tolerance.kinematics import KinematicModel
from tolerance.transforms import pose_from_xyz_rpy

ROOT = Path(__file__).resolve().parents[1]
URDF_DIR = ROOT / "tests" / "data" / "urdf"
PI = np.pi
BASE = pose_from_xyz_rpy([0.3, -0.2, 0.15], [0.02, -0.03, 0.7])
TOOL = pose_from_xyz_rpy([0.01, -0.02, 0.18], [0.1, 0.2, -0.3])

MODELS = {
    "arm6": lambda: KinematicModel.from_urdf(ROOT / "examples" / "arm6.urdf", tip="tool0"),
    "mixed_chain": lambda: KinematicModel.from_urdf(URDF_DIR / "mixed_chain.urdf",
                                                    base="mount", tip="tcp"),
    "gantry": lambda: KinematicModel.from_urdf(URDF_DIR / "gantry.urdf"),
    "arm7": lambda: KinematicModel.from_urdf(URDF_DIR / "arm7.urdf", tip="arm7_hand_tcp"),
    "puma560-dh": lambda: KinematicModel.from_dh(
        [0.6718, 0, 0.15005, 0.4318, 0, 0], [0, 0.4318, 0.0203, 0, 0, 0],
        [PI / 2, 0, -PI / 2, PI / 2, -PI / 2, 0], base=BASE, tool=TOOL),
    "ur5-dh": lambda: KinematicModel.from_dh(
        [0.089159, 0, 0, 0.10915, 0.09465, 0.0823], [0, -0.425, -0.39225, 0, 0, 0],
        [PI / 2, 0, 0, PI / 2, -PI / 2, 0], offset=[0.1, -0.2, 0, 0.3, 0, 0],
        base=BASE, tool=TOOL),
    "prismatic-mdh": lambda: KinematicModel.from_mdh(
        [0.3, 0.02, 0.1, 0.25, 0, 0.08], [0.01, 0.15, 0.3, 0.02, 0, 0.01],
        [0.1, -PI / 2, 0, -PI / 2, PI / 2, -PI / 2], offset=[0.2, -PI / 2, 0.4, 0.1, 0, 0.3],
        joint_types=["revolute", "revolute", "prismatic", "revolute", "revolute", "revolute"],
        limits=[[-PI, PI]] * 2 + [[-0.1, 0.4]] + [[-PI, PI]] * 3, base=BASE, tool=TOOL),
    "shape": lambda: KinematicModel.from_shape(
        [[0.1, 0.2, 0.3, 0.1, -0.2, 0.3], [0.4, 0, 0.05, PI / 2, 0, 0],
         [0, -0.3, 0, -PI / 2, 0.3, -0.1], [0.2, 0.1, 0, 0.2, 0, PI]],
        joint_types=["revolute", "prismatic", "revolute"],
        limits=[[-PI, PI], [-0.2, 0.5], [-PI, PI]], base=BASE, tool=TOOL),
}


def random_q(model, rng, n):
    lo, hi = model.limits.T
    return rng.uniform(lo, hi, size=(n, model.n_joints))


def random_deltas(model, rng, n, rot=0.02, lin=5e-3):
    d = rng.normal(size=(n, model.n_joints + 1, 6)) * np.array([rot] * 3 + [lin] * 3)
    return d.reshape(n, model.n_params)
