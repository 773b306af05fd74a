"""What a robot's calibration exports: `identified.yaml` (every parameter as
identified, with its std, status, the combinations, covariance and
compliances, and the fingerprints of what it was identified with) and a
calibrated URDF.

The calibrated URDF, for a design of any convention: joint i's origin is
`As_{i-1}·E(δ_{i-1})`, with the joint's zero offset folded in as a rotation
about its axis (a translation along it for a prismatic joint); the tool
point is a fixed joint `tool_point_joint` with origin `As_n·E(δ_n)`; the
joint variable is the controller's reading. For a URDF design the original
file is kept with only the chain's joint origins changed (`origin·E(δ)`:
the errors act in the joint frames as the URDF writes them) and the tool
point added; its root is the URDF's, positions are in its base link's
frame, which the design's `base` block places in the mounting frame.
Otherwise the root link `base` is the mounting frame. When the instrument
pose was identified (known: false), the base errors carry it: the root is
then the mounting frame as the design's nominal instrument pose places it
in the instrument's frame, not the robot's physical mounting. Compliance
has no place in a URDF (it stays in the YAML), and orientations of the
intermediate frames are not identified from position measurements: only
the tool point's positions are reproduced. Floats are written with 17
significant digits (they round-trip exactly).
"""
from __future__ import annotations

import hashlib
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import yaml

from tolerance.transforms import axis_rotation, error_transform, rot_x, rot_y

FORMAT = "identified-parameters 1"


def matrix_rpy(R) -> np.ndarray:
    """URDF roll, pitch, yaw of a rotation matrix, R = Rz(yaw)·Ry(pitch)·Rx(roll).

    Robust at and near pitch = ±90°: yaw is taken from what is left after
    roll and pitch, so an ill-conditioned roll is absorbed, not lost.
    """
    R = np.asarray(R, dtype=float)
    roll = np.arctan2(R[2, 1], R[2, 2])
    pitch = np.arctan2(-R[2, 0], np.hypot(R[2, 1], R[2, 2]))
    M = R @ (rot_y(pitch) @ rot_x(roll)).T
    yaw = np.arctan2(M[1, 0], M[0, 0])
    return np.array([roll, pitch, yaw])


def _g(v) -> str:
    return f"{float(v):.17g}"


def _origin_attrs(T) -> dict:
    return {"xyz": " ".join(_g(v) for v in T[:3, 3]),
            "rpy": " ".join(_g(v) for v in matrix_rpy(T[:3, :3]))}


def _offset(model, i):
    T = np.eye(4)
    if model.prismatic[i]:
        T[:3, 3] = model.offsets[i] * model.axes[i]
    else:
        T[:3, :3] = axis_rotation(model.axes[i], model.offsets[i])
    return T


def calibrated_chain(model, delta):
    """(joint origins (n, 4, 4), tool origin (4, 4)) of the calibrated chain."""
    A = model.link_transforms(delta)                 # As_i·E(δ_i), (n+1, 4, 4)
    origins = np.array([A[i] @ _offset(model, i) for i in range(model.n_joints)])
    return origins, A[-1]


def calibrated_urdf(model, delta, *, name: str = "robot") -> str:
    """The calibrated robot as URDF text (module docstring)."""
    delta = np.asarray(delta, dtype=float)
    if model.convention == "urdf" and model.urdf is not None:
        return _edit_urdf(model, delta)
    origins, tool = calibrated_chain(model, delta)
    robot = ET.Element("robot", {"name": _safe(name)})
    robot.append(ET.Comment(" calibrated by robot-tolerance: joint origins As_{i-1}·E(δ_{i-1}), "
                            "zero offsets folded in; root `base` = the mounting frame "))
    links = ["base"] + [f"link{i + 1}" for i in range(model.n_joints)] + ["tool_point"]
    for link in links:
        ET.SubElement(robot, "link", {"name": link})
    for i, jn in enumerate(model.joint_names):
        kind = model.joint_types[i]
        j = ET.SubElement(robot, "joint", {"name": jn, "type": kind})
        ET.SubElement(j, "parent", {"link": links[i]})
        ET.SubElement(j, "child", {"link": links[i + 1]})
        ET.SubElement(j, "origin", _origin_attrs(origins[i]))
        ET.SubElement(j, "axis", {"xyz": " ".join(_g(v) for v in model.axes[i])})
        if kind != "continuous":
            lo, hi = model.limits[i]
            attrs = {"effort": "0", "velocity": "0"}
            if np.isfinite(lo) and np.isfinite(hi):
                attrs.update(lower=_g(lo), upper=_g(hi))
            ET.SubElement(j, "limit", attrs)
    _tool_joint(robot, links[-2], tool)
    ET.indent(robot)
    return ET.tostring(robot, encoding="unicode", xml_declaration=True) + "\n"


def _safe(name):
    return "".join(c if c.isalnum() or c in "_-" else "_" for c in name)[:60] or "robot"


def _tool_joint(robot, parent, T):
    j = ET.SubElement(robot, "joint", {"name": "tool_point_joint", "type": "fixed"})
    ET.SubElement(j, "parent", {"link": parent})
    ET.SubElement(j, "child", {"link": "tool_point"})
    ET.SubElement(j, "origin", _origin_attrs(T))


def _edit_urdf(model, delta):
    from tolerance.transforms import pose_from_xyz_rpy
    from tolerance.urdf import read_urdf_chain
    path, base, tip = model.urdf
    chain = read_urdf_chain(path, base=base, tip=tip)
    tree = ET.parse(path, parser=ET.XMLParser(target=ET.TreeBuilder(insert_comments=True)))
    root = tree.getroot()
    joints = {el.get("name"): el for el in root.findall("joint")}
    d = delta.reshape(model.n_joints + 1, 6)
    for i, jn in enumerate(model.joint_names):
        el = joints[jn]
        o = el.find("origin")
        if o is None:
            o = ET.SubElement(el, "origin")
        T = pose_from_xyz_rpy([float(v) for v in o.get("xyz", "0 0 0").split()],
                              [float(v) for v in o.get("rpy", "0 0 0").split()])
        o.attrib.update(_origin_attrs(T @ error_transform(d[i])))
    # the tool point: what the design's tool block adds to the chain's last transform
    tool = np.linalg.solve(chain.shapes[-1], model.shapes[-1])
    if any(el.get("name") == "tool_point" for el in root.findall("link")):
        raise ValueError(f"{path}: already has a link named tool_point")
    ET.SubElement(root, "link", {"name": "tool_point"})
    _tool_joint(root, chain.tip, tool @ error_transform(d[-1]))
    ET.indent(root)
    return ET.tostring(root, encoding="unicode", xml_declaration=True) + "\n"


# -- identified.yaml ---------------------------------------------------------------------
def _sha(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, ensure_ascii=False).encode()).hexdigest()


def design_fingerprint(design) -> dict:
    """sha256 of the design's kinematics (the chain, base and tool, and the
    URDF file's bytes for a URDF design) and of its tolerances, as written."""
    robot = design.raw.robot
    kin = {"kinematics": robot.kinematics.model_dump(mode="json"),
           "base": None if robot.base is None else robot.base.model_dump(mode="json"),
           "tool": None if robot.tool is None else robot.tool.model_dump(mode="json")}
    if design.model.urdf is not None:
        kin["urdf_sha256"] = hashlib.sha256(Path(design.model.urdf[0]).read_bytes()).hexdigest()
    tol = design.raw.tolerances
    return {"kinematics_sha256": _sha(kin),
            "tolerances_sha256": _sha(None if tol is None else tol.model_dump(mode="json"))}


def identified_yaml(design, robot, *, measurement_sha256: str, measurement_file: str) -> str:
    """identified.yaml of a RobotCalibration (`calibration.single`)."""
    d = robot.to_dict(design.spec)
    cal = design.calibration
    doc = {
        "format": FORMAT,
        "design": {"name": design.name, "file": str(design.path), "sha256": design.sha256,
                   **design_fingerprint(design)},
        "measurements": {"file": measurement_file, "sha256": measurement_sha256},
        "instrument": {"known": bool(cal.instrument_known),
                       "root": "the mounting frame" if cal.instrument_known else
                       "the mounting frame as the design's nominal instrument pose places it "
                       "(the base errors carry the identified instrument pose)"},
        "units": {"length": "mm", "angle": "deg", "compliance": "rad/(N*m)"},
        "parameters": {p["name"]: {k: p[k] for k in ("value", "unit", "std", "status")}
                       for p in d["identified"] if "." in p["name"]
                       and not p["name"].startswith("compliance.")},
        "combinations": d["combinations"],
        "compliance": {x["joint"]: {"value": x["value"], "std": x["std"], "unit": x["unit"]}
                       for x in d["identified_compliance"]},
        "covariance": d["covariance"],
        "residual_rms_mm": d["residual_rms_mm"],
        "validation": d["validation"],
        # exact SI values (m, rad), for `tolerance analyse --identified`
        "si": {"delta": [float(v) for v in robot.delta],
               "compliance": [] if robot.compliance is None else
               [float(v) for v in robot.compliance],
               "compliance_joints": list(robot.compliance_joints),
               "names": list(robot.names),
               "covariance": robot.covariance.tolist()},
    }
    return yaml.safe_dump(doc, sort_keys=False, allow_unicode=True, width=100)
