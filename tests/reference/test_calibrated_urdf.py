"""The exported calibrated URDF against Pinocchio: loaded from the text, its
forward kinematics reproduces the identified geometric model (the exact
error model with δ) at random configurations, for every convention."""
import numpy as np
import pinocchio as pin
import pytest

from calibration.export import calibrated_urdf, matrix_rpy
from model_zoo import BASE, MODELS, TOOL, URDF_DIR, random_deltas, random_q
from tolerance.kinematics import KinematicModel
from tolerance.transforms import rpy_matrix
from tolerance.urdf import read_urdf_chain

ZOO = {**MODELS,
       "mixed_chain+mount": lambda: KinematicModel.from_urdf(
           URDF_DIR / "mixed_chain.urdf", base="mount", tip="tcp", mount=BASE, tool=TOOL)}


def _pin_q(pmodel, model, q):
    """Pinocchio's configuration for one angle per chain joint (continuous: cos, sin)."""
    x = pin.neutral(pmodel)
    for name, v in zip(model.joint_names, q):
        j = pmodel.joints[pmodel.getJointId(name)]
        if j.nq == 2:
            x[j.idx_q:j.idx_q + 2] = np.cos(v), np.sin(v)
        else:
            x[j.idx_q] = v
    return x


def _pin_positions(text, model, q, root_link):
    pmodel = pin.buildModelFromXML(text)
    data = pmodel.createData()
    tool = pmodel.getFrameId("tool_point")
    root = pmodel.getFrameId(root_link)
    out = []
    for qk in q:
        pin.framesForwardKinematics(pmodel, data, _pin_q(pmodel, model, qk))
        out.append((data.oMf[root].inverse() * data.oMf[tool]).translation.copy())
    return np.array(out)


@pytest.mark.parametrize("name", sorted(ZOO))
def test_pinocchio_reproduces_the_calibrated_model(name):
    model = ZOO[name]()
    rng = np.random.default_rng(12)
    delta = random_deltas(model, rng, 1)[0]
    q = random_q(model, rng, 25)
    text = calibrated_urdf(model, delta, name=name)
    if model.convention == "urdf":
        root = model.urdf[1]
        chain = read_urdf_chain(model.urdf[0], base=model.urdf[1], tip=model.urdf[2])
        mount = model.shapes[0] @ np.linalg.inv(chain.shapes[0])     # the design's base block
    else:
        root, mount = "base", np.eye(4)
    p_pin = _pin_positions(text, model, q, root) @ mount[:3, :3].T + mount[:3, 3]
    p_model = model.tool_position(q, delta)
    np.testing.assert_allclose(p_pin, p_model, atol=1e-9, rtol=0)
    # and the nominal export is not the calibrated one (the test could fail)
    assert np.abs(model.tool_position(q) - p_model).max() > 1e-4


def test_urdf_design_keeps_its_file_but_the_chain_origins():
    import xml.etree.ElementTree as ET
    model = MODELS["mixed_chain"]()
    delta = random_deltas(model, np.random.default_rng(3), 1)[0]
    before = ET.parse(model.urdf[0]).getroot()
    after = ET.fromstring(calibrated_urdf(model, delta))
    chain = set(model.joint_names)
    for el in before.findall("joint"):
        other = next(e for e in after.findall("joint") if e.get("name") == el.get("name"))
        o1, o2 = el.find("origin"), other.find("origin")
        if el.get("name") in chain:
            assert o2 is not None and (o1 is None or o1.attrib != o2.attrib)
        else:
            assert (o1 is None and o2 is None) or o1.attrib == o2.attrib
    assert {l.get("name") for l in after.findall("link")} == \
        {l.get("name") for l in before.findall("link")} | {"tool_point"}


@pytest.mark.parametrize("pitch", [np.pi / 2, -np.pi / 2, np.pi / 2 - 1e-9, 0.3])
def test_rpy_round_trip_at_and_near_gimbal_lock(pitch):
    for roll, yaw in ((0.4, -1.2), (3.0, 2.9), (0.0, 0.0)):
        R = rpy_matrix(np.array([roll, pitch, yaw]))
        np.testing.assert_allclose(rpy_matrix(matrix_rpy(R)), R, atol=2e-16 * 8)
