import numpy as np
import pytest

from tolerance.kinematics import KinematicModel
from tolerance.transforms import pose_from_xyz_rpy

from pathlib import Path

ARM6 = Path(__file__).resolve().parents[2] / "examples" / "arm6.urdf"


def test_urdf_mount_composes_on_the_left():
    T = pose_from_xyz_rpy([0.1, -0.2, 0.3], [0.1, 0.2, -0.3])
    a = KinematicModel.from_urdf(ARM6, tip="tool0")
    b = KinematicModel.from_urdf(ARM6, tip="tool0", mount=T)
    q = np.random.default_rng(0).uniform(-1, 1, (5, a.n_joints))
    np.testing.assert_allclose(b.tool_pose(q), T @ a.tool_pose(q), atol=1e-14)


def test_bad_inputs_raise_value_errors():
    m = KinematicModel.from_dh([0.3, 0.0], [0.0, 0.2], [np.pi / 2, 0.0])
    with pytest.raises(ValueError, match=r"q must have shape \(\.\.\., 2\)"):
        m.tool_position(np.zeros(3))
    with pytest.raises(ValueError, match=r"deltas must have shape \(\.\.\., 18\)"):
        m.tool_position(np.zeros(2), np.zeros(5))
    with pytest.raises(ValueError, match="unknown transform"):
        m.transform_index("link7")
    with pytest.raises(ValueError, match="joint type"):
        KinematicModel(np.array([np.eye(4)] * 2), ["spherical"])


def test_names_and_counts():
    m = KinematicModel.from_dh([0.3, 0.0, 0.1], [0.0, 0.2, 0.1], [np.pi / 2, 0.0, 0.0],
                               joint_types=["revolute", "prismatic", "continuous"],
                               limits=[(-1, 1), (0, 0.2), (-np.pi, np.pi)])
    assert m.transform_names == ("base", "link1", "link2", "tool")
    assert m.param_names[:6] == ["base.dalpha", "base.dbeta", "base.dgamma", "base.da", "base.db", "base.dc"]
    assert m.n_params == 24 and m.n_revolute == 2 and m.n_prismatic == 1
