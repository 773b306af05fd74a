"""The physical robot of a design: masses, drives, bearing and encoders, as
the forward Monte Carlo and the calibration simulation need them (SI
throughout).

Masses come from `robot.masses` (each centre of mass in its link's own frame:
the DH frame at the end of row i for dh, the joint frame otherwise) or, for a
URDF robot that gives none, from the URDF's inertial elements. The payload
sits in joint n's frame.
"""
from __future__ import annotations

from typing import Optional

import numpy as np

from .compliance import ComplianceModel
from .gravity import GravityModel
from .stiffness import HarmonicDriveStiffness, LinearStiffness
from .urdf import read_urdf_inertials


def link_inertials(design):
    """(mass [kg], com [m] in joint i's frame) for joints 1 … n."""
    model = design.model
    n = model.n_joints
    links = [(0.0, np.zeros(3)) for _ in range(n)]
    if design.masses:
        for pm in design.masses:
            i = pm.index - 1
            F = model.link_frames[i]
            links[i] = (pm.mass, F[:3, :3] @ pm.com + F[:3, 3])
    elif model.urdf is not None:
        path, base, _tip = model.urdf
        mass, com = read_urdf_inertials(path, base, model.joint_names)
        links = [(float(m), c) for m, c in zip(mass, com)]
    return links


def gravity_model(design, *, deltas=None) -> Optional[GravityModel]:
    """Pinocchio gravity model of the design's arm (None if it has no mass)."""
    links = link_inertials(design)
    payload = None
    if design.payload is not None:
        payload = (design.payload.mass, design.payload.com)
    if sum(m for m, _ in links) == 0.0 and payload is None:
        return None
    return GravityModel(design.model, links, payload=payload,
                        gravity=tuple(design.gravity.vector), deltas=deltas)


def stiffness_of(drive):
    if drive.stiffness_model == "linear":
        return LinearStiffness(drive.params["k"])
    if drive.stiffness_model == "harmonic_drive":
        p = drive.params
        return HarmonicDriveStiffness(p["T1"], p["T2"], p["K1"], p["K2"], p["K3"])
    return None


def compliance_model(design, gravity=None) -> Optional[ComplianceModel]:
    """Compliant drives and base bearing (None when the design has neither,
    or no masses to load them)."""
    drives = {d.joint_index: stiffness_of(d) for d in design.drives
              if d.stiffness_model is not None}
    bearing = design.base_bearing.moment_stiffness if design.base_bearing is not None else None
    if not drives and bearing is None:
        return None
    gravity = gravity if gravity is not None else gravity_model(design)
    if gravity is None:
        return None
    return ComplianceModel(gravity, drives, bearing)


def encoder_resolutions(design) -> Optional[np.ndarray]:
    """Joint resolution per joint [rad or m]; 0 where a joint has no encoder
    (None when no joint has one)."""
    res = np.zeros(design.model.n_joints)
    for d in design.drives:
        if d.resolution is not None:
            res[d.joint_index] = d.resolution
    return res if np.any(res > 0) else None


def forward_effects(design, q, *, seed: int):
    """Deflection, bearing tilt and encoder quantisation of the design's robot
    at the workspace poses q, for the forward Monte Carlo (None if it has none).

    The drives deflect under the torques of the nominal masses at the
    commanded pose; the quantisation error (±quantum/2 per joint, drawn per
    robot and pose in the kernel) is added on top. Evaluating the deflection
    at the commanded rather than the quantised pose differs by
    (∂τ/∂q)·e/K ≈ 1e-3 × 2.5e-5 rad: nanometres at the tool.
    """
    from .kernelgen import quantisation_key
    from .kernels import JointEffects
    from .sampling import Stream
    from .transforms import rot_x, rot_y
    cm = compliance_model(design)
    res = encoder_resolutions(design)
    if cm is None and res is None:
        return None
    q = np.atleast_2d(np.asarray(q, dtype=float))
    q_act, tilt = q, None
    if cm is not None:
        d = cm.deflect(q)
        q_act = d.q_link
        if cm.bearing_stiffness is not None:
            tilt = rot_x(d.tilt[:, 0]) @ rot_y(d.tilt[:, 1])
    return JointEffects(np.ascontiguousarray(q_act), tilt, res,
                        int(quantisation_key(seed, Stream.QUANTISATION)))
