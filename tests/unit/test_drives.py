"""Design → masses, drives, encoders for the calibration simulation."""
import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import tolerance
from tolerance.compliance import GravityModel
from tolerance.drives import (compliance_model, encoder_resolutions, gravity_model,
                                  link_inertials)
from tolerance.kinematics import KinematicModel
from tolerance.urdf import read_urdf_inertials

ROOT = Path(__file__).resolve().parents[2]


def _with_inertials(tmp_path):
    """mixed_chain.urdf (side branches, fixed links, prismatic, continuous)
    with a point mass on every link."""
    text = (ROOT / "tests/data/urdf/mixed_chain.urdf").read_text()
    rng = np.random.default_rng(1)

    def add(m):
        mass = rng.uniform(0.5, 3.0)
        x, y, z = rng.uniform(-0.1, 0.1, 3)
        return (f'<link name="{m.group(1)}"><inertial><origin xyz="{x} {y} {z}" rpy="0 0 0"/>'
                f'<mass value="{mass}"/><inertia ixx="1e-3" iyy="1e-3" izz="1e-3" ixy="0" '
                f'ixz="0" iyz="0"/></inertial></link>')
    path = tmp_path / "massive.urdf"
    path.write_text(re.sub(r'<link name="(\w+)"\s*/>', add, text))
    return path


def test_urdf_inertials_give_pinocchios_gravity_torques(tmp_path):
    path = _with_inertials(tmp_path)
    model = KinematicModel.from_urdf(path, base="world", tip="tcp")
    mass, com = read_urdf_inertials(path, "world", model.joint_names)
    gm = GravityModel(model, list(zip(mass, com)))
    ref = pin.buildModelFromUrdf(str(path))
    data = ref.createData()
    rng = np.random.default_rng(2)
    for _ in range(10):
        q = rng.uniform(model.limits[:, 0], model.limits[:, 1])
        qp = pin.neutral(ref)
        vidx = []
        for name, qi in zip(model.joint_names, q):
            jm = ref.joints[ref.getJointId(name)]
            if jm.nq == 2:
                qp[jm.idx_q:jm.idx_q + 2] = np.cos(qi), np.sin(qi)
            else:
                qp[jm.idx_q] = qi
            vidx.append(jm.idx_v)
        tau = pin.computeGeneralizedGravity(ref, data, qp)[vidx]
        np.testing.assert_allclose(gm.torques(q), tau, atol=1e-10)


def test_dh_masses_are_taken_from_dh_frames():
    d = tolerance.load_design(ROOT / "examples/puma560.yaml")
    links = link_inertials(d)
    # Corke's link-2 com (-0.3638, 0.006, 0.2275) in DH frame 2 = As_2 · com in joint-2's frame
    row2 = d.model.shapes[2]
    np.testing.assert_allclose(links[1][1], row2[:3, :3] @ [-0.3638, 0.006, 0.2275] + row2[:3, 3])
    # link 6: its own DH row, not As_6 (which holds the tool)
    np.testing.assert_allclose(links[5][1], [0, 0, 0.032], atol=1e-15)
    assert links[1][0] == 17.4 and links[0][0] == 0.0


def test_drives_and_encoders_of_the_puma_example():
    d = tolerance.load_design(ROOT / "examples/puma560.yaml")
    res = encoder_resolutions(d)
    np.testing.assert_allclose(res[:3], 2 * np.pi / 250000)
    assert np.all(res[3:] == 0)
    cm = compliance_model(d)
    assert set(cm.drives) == {1, 2} and cm.bearing_stiffness is not None
    # shoulder at q = 0 (about 46 N·m): the derivative of the potential energy of the
    # link masses and the payload by central differences, each com carried through
    # the chain here (joint frame i = As_0·J_1·…·As_{i-1}·J_i)
    g = gravity_model(d)
    links = link_inertials(d)
    gvec = d.gravity.vector

    def energy(q):
        J = d.model.joint_transforms(q)
        T, v = np.eye(4), 0.0
        for i in range(d.model.n_joints):
            T = T @ d.model.shapes[i] @ J[i]
            v -= links[i][0] * gvec @ (T[:3, :3] @ np.asarray(links[i][1]) + T[:3, 3])
        return v - d.payload.mass * gvec @ (T[:3, :3] @ d.payload.com + T[:3, 3])
    e1 = np.eye(6)[1] * 1e-6
    tau_fd = (energy(e1) - energy(-e1)) / 2e-6
    assert 40 < tau_fd < 50
    assert g.torques(np.zeros(6))[1] == pytest.approx(tau_fd, rel=1e-6)
