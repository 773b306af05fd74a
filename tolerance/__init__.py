"""Tolerance analysis of robot arms with simulated calibration."""
__version__ = "0.1.0"
