"""Serial chain out of a URDF file, read with the standard library's XML parser.

The chain runs from a base link to a tip link. Fixed joints fold into the
next shape transform; joints off the chain are held at their neutral value
(they are simply not part of it). Floating, planar and mimic joints in the
chain are rejected.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .transforms import pose_from_xyz_rpy

MOVABLE = ("revolute", "continuous", "prismatic")


@dataclass(frozen=True)
class UrdfChain:
    shapes: np.ndarray          # (n+1, 4, 4)  As_0 … As_n
    joint_types: tuple          # 'revolute' | 'continuous' | 'prismatic'
    axes: np.ndarray            # (n, 3) unit axes in the joint frames
    limits: np.ndarray          # (n, 2)  [rad or m]
    joint_names: tuple
    child_links: tuple          # child link of each movable joint
    base: str
    tip: str
    robot_name: str


def _floats(text, n, what):
    try:
        vals = [float(v) for v in text.split()]
    except ValueError:
        vals = []
    if len(vals) != n:
        raise ValueError(f"{what}: expected {n} numbers, got {text!r}")
    return np.array(vals)


def _origin(joint_el, where):
    o = joint_el.find("origin")
    if o is None:
        return np.eye(4)
    xyz = _floats(o.get("xyz", "0 0 0"), 3, f"{where} origin xyz")
    rpy = _floats(o.get("rpy", "0 0 0"), 3, f"{where} origin rpy")
    return pose_from_xyz_rpy(xyz, rpy)


def read_urdf_chain(path, base=None, tip=None) -> UrdfChain:
    """Chain from link `base` (default: the root) to link `tip` (default: the
    single leaf reached by following movable joints; ambiguous trees need it).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"URDF file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"{path}: not valid XML: {e}") from None
    if root.tag != "robot":
        raise ValueError(f"{path}: the root element must be <robot>, got <{root.tag}>")
    links = [el.get("name") for el in root.findall("link")]
    joints = {}
    parent_joint_of = {}
    for el in root.findall("joint"):
        name = el.get("name")
        parent = el.find("parent")
        child = el.find("child")
        if parent is None or child is None:
            raise ValueError(f"{path}: joint {name!r} needs <parent link=…> and <child link=…>")
        joints[name] = el
        parent_joint_of[child.get("link")] = name
    children = {}
    for name, el in joints.items():
        children.setdefault(el.find("parent").get("link"), []).append(el.find("child").get("link"))

    roots = [l for l in links if l not in parent_joint_of]
    if base is None:
        if len(roots) != 1:
            raise ValueError(f"{path}: expected one root link, found {roots}")
        base = roots[0]
    if base not in links:
        raise ValueError(f"{path}: base link {base!r} is not a link of this URDF "
                         f"(links: {', '.join(links)})")
    if tip is None:
        leaves = []
        stack = [base]
        while stack:
            l = stack.pop()
            kids = children.get(l, [])
            if not kids:
                leaves.append(l)
            stack.extend(kids)
        if len(leaves) != 1:
            raise ValueError(f"{path}: the tree below {base!r} has several tips "
                             f"({', '.join(leaves)}): name one with `tip`")
        tip = leaves[0]
    if tip not in links:
        raise ValueError(f"{path}: tip link {tip!r} is not a link of this URDF "
                         f"(links: {', '.join(links)})")

    # Walk up from the tip to the base.
    path_joints = []
    link = tip
    while link != base:
        if link not in parent_joint_of:
            raise ValueError(f"{path}: tip link {tip!r} is not below base link {base!r}")
        jn = parent_joint_of[link]
        path_joints.append(jn)
        link = joints[jn].find("parent").get("link")
    path_joints.reverse()

    shapes, types, axes, limits, names, child_links = [], [], [], [], [], []
    T = np.eye(4)
    for jn in path_joints:
        el = joints[jn]
        jtype = el.get("type")
        where = f"{path}: joint {jn!r}"
        if el.find("mimic") is not None:
            raise ValueError(f"{where}: mimic joints are not supported in the chain")
        if jtype not in MOVABLE + ("fixed",):
            raise ValueError(f"{where}: joint type {jtype!r} is not supported in the chain "
                             f"(revolute, continuous, prismatic, fixed)")
        T = T @ _origin(el, where)
        if jtype == "fixed":
            continue
        shapes.append(T)
        T = np.eye(4)
        ax_el = el.find("axis")
        axis = _floats(ax_el.get("xyz", "1 0 0"), 3, f"{where} axis") if ax_el is not None \
            else np.array([1.0, 0.0, 0.0])
        norm = np.linalg.norm(axis)
        if norm < 1e-12:
            raise ValueError(f"{where}: axis must not be zero")
        axes.append(axis / norm)
        types.append(jtype)
        lim = el.find("limit")
        if jtype == "continuous":
            limits.append((-np.pi, np.pi))
        elif lim is None or lim.get("lower") is None or lim.get("upper") is None:
            if jtype == "prismatic":
                raise ValueError(f"{where}: prismatic joint needs <limit lower=… upper=…>")
            limits.append((-np.pi, np.pi))
        else:
            limits.append((float(lim.get("lower")), float(lim.get("upper"))))
        names.append(jn)
        child_links.append(el.find("child").get("link"))
    shapes.append(T)
    if not types:
        raise ValueError(f"{path}: no movable joint between {base!r} and {tip!r}")
    return UrdfChain(np.array(shapes), tuple(types), np.array(axes), np.array(limits, float),
                     tuple(names), tuple(child_links), base, tip, root.get("name", ""))


def read_urdf_inertials(path, base, chain_joints):
    """Mass and centre of mass of what each chain joint moves, (n,) and (n, 3).

    Every link below `base` is given to the nearest movable chain joint above
    it (links on fixed joints and on side branches held at their neutral
    value go with the chain link they hang from); its centre of mass is then
    expressed in that joint's frame. Links fixed to the base carry no joint
    torque and are left out.
    """
    root = ET.parse(path).getroot()
    inertial = {}
    for el in root.findall("link"):
        ine = el.find("inertial")
        if ine is None or ine.find("mass") is None:
            continue
        m = float(ine.find("mass").get("value", "0"))
        o = ine.find("origin")
        com = _floats(o.get("xyz", "0 0 0"), 3, "inertial origin") if o is not None else np.zeros(3)
        inertial[el.get("name")] = (m, com)
    kids = {}
    for el in root.findall("joint"):
        kids.setdefault(el.find("parent").get("link"), []).append(el)
    index = {name: i for i, name in enumerate(chain_joints)}
    n = len(chain_joints)
    mass, moment = np.zeros(n), np.zeros((n, 3))
    # (link, owning chain joint or -1 for the base, pose of the link in that joint's frame)
    stack = [(base, -1, np.eye(4))]
    while stack:
        link, owner, T = stack.pop()
        if owner >= 0 and link in inertial:
            m, com = inertial[link]
            mass[owner] += m
            moment[owner] += m * (T[:3, :3] @ com + T[:3, 3])
        for el in kids.get(link, []):
            child = el.find("child").get("link")
            origin = _origin(el, f"{path}: joint {el.get('name')!r}")
            if el.get("name") in index:
                stack.append((child, index[el.get("name")], np.eye(4)))
            else:
                stack.append((child, owner, T @ origin))
    com = np.divide(moment, mass[:, None], out=np.zeros_like(moment), where=mass[:, None] > 0)
    return mass, com
