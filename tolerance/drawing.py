"""What a design report draws and lists of the design itself: the nominal
frames at a stated reference configuration, the named transforms between
them, and every tolerance input as the design wrote it (JSON-ready, mm, deg)."""
from __future__ import annotations

import re

import numpy as np

_UNIT = re.compile(r"([^\d\s.+\-±/]+)\s*$")


def reference_configuration(model) -> tuple[np.ndarray, str]:
    """The controller's zero, each joint moved into its limits where zero is
    outside them: (q [rad, m], a sentence saying so)."""
    q = np.clip(np.zeros(model.n_joints), model.limits[:, 0], model.limits[:, 1])
    moved = [model.joint_names[i] for i in range(model.n_joints) if q[i] != 0.0]
    text = "every joint at its zero reading"
    if moved:
        text += f" (but {', '.join(moved)} at the nearest limit: zero is outside its range)"
    return q, text


def nominal_frames(model, tools=()) -> dict:
    """Joint frames and the tool point of the nominal robot at the reference
    configuration, in the mounting frame (mm); each joint's axis as a unit
    vector in that frame; the named transforms As_i between the frames; the
    used tools (`tools.UsedTool`), each carried rigidly on the tool frame."""
    q, text = reference_configuration(model)
    J = model.joint_transforms(q)
    T = np.eye(4)
    frames = [{"name": "mount", "origin_mm": [0.0, 0.0, 0.0], "axes": np.eye(3).tolist()}]
    transforms = []
    names = list(model.joint_names) + ["tool point"]
    for i in range(model.n_joints + 1):
        A = model.shapes[i]
        T = T @ A
        rpy = np.degrees(_rpy_of(A[:3, :3])) + 0.0     # no -0
        transforms.append({"name": model.transform_names[i], "from": frames[-1]["name"],
                           "to": names[i], "xyz_mm": np.round(A[:3, 3] * 1e3, 6).tolist(),
                           "rpy_deg": np.round(rpy, 6).tolist(),
                           "length_mm": round(float(np.linalg.norm(A[:3, 3]) * 1e3), 6)})
        frame = {"name": names[i], "origin_mm": np.round(T[:3, 3] * 1e3, 6).tolist(),
                 "axes": np.round(T[:3, :3], 9).tolist()}
        if i < model.n_joints:
            frame["joint_axis"] = np.round(T[:3, :3] @ model.axes[i], 9).tolist()
            frame["joint_type"] = model.joint_types[i]
            T = T @ J[i]
        frames.append(frame)
    used = [{"name": u.name, "origin_mm": np.round((T @ u.T_rel)[:3, 3] * 1e3, 6).tolist(),
             "offset_mm": np.round(u.T_rel[:3, 3] * 1e3, 6).tolist(),
             "tcp_calibration": u.tcp_calibration} for u in tools]
    scale = np.where(model.prismatic, 1e3, 180.0 / np.pi)
    return {"reference": text, "tools": used, "q": np.round(q * scale, 6).tolist(),
            "q_units": ["mm" if p else "deg" for p in model.prismatic],
            "frames": frames, "transforms": transforms,
            "convention": model.convention, "aliases": dict(model.aliases)}


def _rpy_of(R) -> np.ndarray:
    """Roll, pitch, yaw (R = Rz(yaw)·Ry(pitch)·Rx(roll)) [rad]."""
    pitch = np.arcsin(-np.clip(R[2, 0], -1.0, 1.0))
    if abs(np.cos(pitch)) < 1e-12:               # gimbal lock: all of it in yaw
        return np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def tolerances_as_written(tolerances) -> list:
    """Every tolerance input: its band as the design wrote it, the unit of that
    text, the distribution, and for a drawing feature the parameters it moves."""
    out = []
    for inp in tolerances.inputs:
        m = _UNIT.search(inp.text or "")
        row = {"name": inp.name, "band": inp.text, "unit": m.group(1) if m else "",
               "kind": inp.kind, "distribution": inp.distribution,
               "k": inp.k if inp.distribution == "normal" else None,
               "feature": bool(inp.feature),
               # the band's limits in the report's units (mm for lengths, deg for angles)
               "limits": [round(float(v) * (1e3 if inp.kind == "length" else 180.0 / np.pi), 9)
                          for v in (inp.low, inp.high)],
               "limits_unit": "mm" if inp.kind == "length" else "deg"}
        if inp.feature:
            row["moves"] = {k: float(v) for k, v in inp.coefficients.items()}
        out.append(row)
    return out

