"""Simulated calibration: measurements, identification, observability."""
