"""Tolerance analysis of robot arms with simulated calibration.

>>> import tolerance
>>> tolerance.KinematicModel.__name__
'KinematicModel'
"""
__version__ = "0.2.0"

from .kinematics import KinematicModel  # noqa: E402


def load_design(path):
    """Load and validate a design.yaml (see `tolerance.schema.load_design`)."""
    from .schema import load_design as _load
    return _load(path)


def analyse(design, samples=None, seed=None, **kwargs):
    """Forward mode of a design (see `tolerance.analysis.analyse`)."""
    from .analysis import analyse as _analyse
    if not hasattr(design, "model"):
        design = load_design(design)
    return _analyse(design, samples=samples, seed=seed, **kwargs)


__all__ = ["KinematicModel", "load_design", "analyse", "__version__"]
