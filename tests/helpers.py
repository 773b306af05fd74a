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
