"""Moved to the model layer: :mod:`tolerance.compliance` (with
:mod:`tolerance.gravity` and :mod:`tolerance.stiffness`); these names stay
importable from here."""
from tolerance.compliance import (MAX_PASSES, PASS_TOL, ComplianceModel,  # noqa: F401
                                  Deflection)
from tolerance.gravity import STANDARD_GRAVITY, GravityModel, perturb_masses  # noqa: F401
from tolerance.stiffness import (HarmonicDriveStiffness, LinearStiffness,  # noqa: F401
                                 encoder_resolution)

__all__ = ["LinearStiffness", "HarmonicDriveStiffness", "GravityModel", "ComplianceModel",
           "Deflection", "perturb_masses", "encoder_resolution", "MAX_PASSES", "PASS_TOL",
           "STANDARD_GRAVITY"]
