"""Serial chain out of a URDF file, read with the standard library's XML parser.

The chain runs from a base link to a tip link. Fixed joints fold into the
next shape transform; joints off the chain are held at their neutral value
(they are simply not part of it). Floating, planar and mimic joints in the
chain are rejected.

What a URDF says is checked as it is read, each error naming the file and
the joint: finite numbers, a tree (a link that is the child of two joints,
or a cycle, is refused rather than walked for ever), lower limit ≤ upper, and
a revolute or prismatic joint's <limit> with lower and upper. The URDF
specification makes a missing lower or upper 0, which would hold the joint
still; rather than take that, or guess ±π, the joint is refused (a joint
without limits is `continuous`). Files beyond `limits.URDF` are refused
before they are read.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import limits as _limits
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
    link_groups: tuple          # (n+1,) links rigid with each shape: base's, then each joint's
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
    if not all(np.isfinite(vals)):
        raise ValueError(f"{what}: expected finite numbers, got {text!r}")
    return np.array(vals)


def _float(text, what):
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: expected a number, got {text!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"{what}: expected a finite number, got {text!r}")
    return v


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
    root = _parse(path)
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
        if name in joints:
            raise ValueError(f"{path}: two joints are named {name!r}")
        joints[name] = el
        link = child.get("link")
        if link in parent_joint_of:
            raise ValueError(f"{path}: link {link!r} is the child of two joints, "
                             f"{parent_joint_of[link]!r} and {name!r}: a URDF is a tree")
        parent_joint_of[link] = name
    _refuse_loops(path, joints, parent_joint_of)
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
        leaves, seen = [], set()
        stack = [base]
        while stack:
            l = stack.pop()
            if l in seen:
                raise ValueError(f"{path}: the joints below {base!r} form a loop through "
                                 f"link {l!r}: a URDF is a tree")
            seen.add(l)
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
        if jn in path_joints:
            raise ValueError(f"{path}: the joints above {tip!r} form a loop through joint "
                             f"{jn!r}: a URDF is a tree")
        path_joints.append(jn)
        link = joints[jn].find("parent").get("link")
    path_joints.reverse()

    shapes, types, axes, limits, names, child_links = [], [], [], [], [], []
    groups, group = [], [base]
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
            group.append(el.find("child").get("link"))
            continue
        shapes.append(T)
        T = np.eye(4)
        groups.append(tuple(group))
        group = [el.find("child").get("link")]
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
            raise ValueError(f"{where}: a {jtype} joint needs <limit lower=… upper=…> (the URDF "
                             f"default 0 would hold it still; a joint without limits is "
                             f"type=\"continuous\")")
        else:
            lo = _float(lim.get("lower"), f"{where} limit lower")
            hi = _float(lim.get("upper"), f"{where} limit upper")
            if not lo < hi:
                raise ValueError(f"{where}: limit lower={lim.get('lower')} must be below "
                                 f"upper={lim.get('upper')}")
            limits.append((lo, hi))
        names.append(jn)
        child_links.append(el.find("child").get("link"))
    shapes.append(T)
    groups.append(tuple(group))
    if not types:
        raise ValueError(f"{path}: no movable joint between {base!r} and {tip!r}")
    return UrdfChain(np.array(shapes), tuple(types), np.array(axes), np.array(limits, float),
                     tuple(names), tuple(child_links), tuple(groups), base, tip,
                     root.get("name", ""))


def _refuse_loops(path, joints, parent_joint_of):
    """Each link has one parent joint (checked as they are read); following
    parents from any link must then reach a root, not come back."""
    done = set()
    for start in parent_joint_of:
        trail, link = set(), start
        while link in parent_joint_of and link not in done:
            if link in trail:
                raise ValueError(f"{path}: the joints form a loop through link {link!r} "
                                 f"(joint {parent_joint_of[link]!r}): a URDF is a tree")
            trail.add(link)
            link = joints[parent_joint_of[link]].find("parent").get("link")
        done |= trail


def _parse(path: Path):
    """The <robot> element of a URDF file, refusing one beyond `limits.URDF`."""
    try:
        data = _limits.read_limited(path, _limits.URDF, "a URDF file")
    except FileNotFoundError:
        raise ValueError(f"URDF file not found: {path}") from None
    except IsADirectoryError:
        raise ValueError(f"URDF file not found: {path} is a folder") from None
    except _limits.FileTooLarge as e:
        raise ValueError(f"{path}: {e}") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read the URDF file: {e.strerror or e}") from None
    try:
        root = ET.fromstring(data)
    except ET.ParseError as e:
        raise ValueError(f"{path}: not valid XML: {e}") from None
    return root


def read_urdf_inertials(path, base, chain_joints):
    """Mass and centre of mass of what each chain joint moves, (n,) and (n, 3).

    Every link below `base` is given to the nearest movable chain joint above
    it (links on fixed joints and on side branches held at their neutral
    value go with the chain link they hang from); its centre of mass is then
    expressed in that joint's frame. Links fixed to the base carry no joint
    torque and are left out.
    """
    root = _parse(Path(path))
    inertial = {}
    for el in root.findall("link"):
        ine = el.find("inertial")
        if ine is None or ine.find("mass") is None:
            continue
        m = _float(ine.find("mass").get("value", "0"), f"{path}: link {el.get('name')!r} mass")
        o = ine.find("origin")
        com = _floats(o.get("xyz", "0 0 0"), 3, f"{path}: link {el.get('name')!r} inertial "
                      f"origin") if o is not None else np.zeros(3)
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
