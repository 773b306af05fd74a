"""Shared builders for tests: models from published DH tables, tolerance sets."""
import numpy as np

from tolerance.kinematics import KinematicModel
from tolerance.tolerances import ToleranceInput, ToleranceSet

DEG = np.pi / 180.0
# PUMA 560 standard DH (DOMAIN.md §6)
PUMA_D = [0.6718, 0.0, 0.15005, 0.4318, 0.0, 0.0]
PUMA_A = [0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0]
PUMA_ALPHA = np.array([90, 0, -90, 90, -90, 0]) * DEG


def puma(tool_xyz=(0.0, 0.0, 0.1)):
    tool = np.eye(4)
    tool[:3, 3] = tool_xyz
    return KinematicModel.from_dh(PUMA_D, PUMA_A, PUMA_ALPHA, tool=tool)


def uniform_tolerances(model, length=5e-5, angle=0.01 * DEG, distribution="normal",
                       k=3.0, features=()):
    """±length on every translation, ±angle on every rotation parameter."""
    inputs = []
    for p in model.param_names:
        kind = "length" if p.split(".")[1] in ("da", "db", "dc") else "angle"
        t = length if kind == "length" else angle
        if t > 0:
            inputs.append(ToleranceInput(p, kind, distribution, -t, t, k=k,
                                         coefficients={p: 1.0}))
    inputs.extend(features)
    return ToleranceSet(tuple(inputs), tuple(model.param_names))


# A geometry-only PUMA-class arm measured on J6 and used with a side tool 100 mm
# off it (its own mount tolerances): small enough for per-tool tests.
SIDE_DESIGN = """\
schema_version: 1
name: PUMA-class arm, geometry only, measured on J6, used with a side tool
robot:
  kinematics:
    convention: dh
    units: {length: mm, angle: deg}
    joints:
      - {name: J1, d: 671.8,  a: 0,     alpha: 90,  limits: [-160, 160]}
      - {name: J2, d: 0,      a: 431.8, alpha: 0,   limits: [-45, 225]}
      - {name: J3, d: 150.05, a: 20.3,  alpha: -90, limits: [-225, 45]}
      - {name: J4, d: 431.8,  a: 0,     alpha: 90,  limits: [-110, 170]}
      - {name: J5, d: 0,      a: 0,     alpha: -90, limits: [-100, 100]}
      - {name: J6, d: 0,      a: 0,     alpha: 0,   limits: [-266, 266]}
  tool: {xyz: [0, 0, 100], units: {length: mm}}
  tools:
    side:
      xyz: [100, 0, 100]
      units: {length: mm}
      mount: {da: ±0.03 mm, db: ±0.03 mm}
tolerances:
  default: {length: ±0.05 mm, angle: ±0.01 deg, distribution: normal, k: 3}
  transforms:
    link5: {dgamma: ±0.05 deg}
workspace:
  poses: 64
spec:
  accuracy: 50 mm
  metric: max
  yield: 0.95
analysis:
  samples: 100
  seed: 4
calibration:
  measurements: 30
  measure: position
  noise: {position: 0.03 mm}
  instrument: {known: true, xyz: [2000, 0, 0], rpy: [0, 0, 180], units: {length: mm, angle: deg}}
  poses: {select: random}
  validation_poses: 40
  robots: 48
"""


# -- the placement rule written out again, for tests of the used tools -------------------
# (an independent route: none of tolerance.transforms or tolerance.tools)
def rot(axis, a):
    """Rotation by a about the x (0), y (1) or z (2) axis."""
    c, s = np.cos(a), np.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


def error_T(d):
    """E(δ) = Trans(δa, δb, δc)·Rx(δα)·Ry(δβ)·Rz(δγ)."""
    T = np.eye(4)
    T[:3, :3] = rot(0, d[0]) @ rot(1, d[1]) @ rot(2, d[2])
    T[:3, 3] = d[3:]
    return T


def error_T_inverse(T):
    """δ of E(δ) = T: R = Rx(α)Ry(β)Rz(γ) read off its entries."""
    R = T[:3, :3]
    return np.r_[np.arctan2(-R[1, 2], R[2, 2]), np.arcsin(R[0, 2]),
                 np.arctan2(-R[0, 1], R[0, 0]), T[:3, 3]]


def placement(xyz_mm, rpy_deg=(0, 0, 0)):
    """A design's xyz [mm] / rpy [deg] (URDF rpy: R = Rz(yaw)·Ry(pitch)·Rx(roll))."""
    r, p, y = np.radians(rpy_deg)
    T = np.eye(4)
    T[:3, :3] = rot(2, y) @ rot(1, p) @ rot(0, r)
    T[:3, 3] = np.asarray(xyz_mm) * 1e-3
    return T
