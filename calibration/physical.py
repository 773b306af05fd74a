"""Moved to the model layer: :mod:`tolerance.drives`; these names stay
importable from here."""
from tolerance.drives import (compliance_model, encoder_resolutions,  # noqa: F401
                              forward_effects, gravity_model, link_inertials, stiffness_of)

__all__ = ["link_inertials", "gravity_model", "stiffness_of", "compliance_model",
           "encoder_resolutions", "forward_effects"]
