"""Stiffness models of one drive and the resolution of its encoder (DOMAIN.md §5).

:class:`LinearStiffness` and the three-segment harmonic-drive curve
:class:`HarmonicDriveStiffness`, ``φ(T) = sign(T)·f(|T|)`` [rad] for a torque
T [N·m]; :func:`encoder_resolution`, the joint-side quantum of a motor
encoder. The torques come from :mod:`tolerance.gravity`, the equilibrium of
the compliant arm from :mod:`tolerance.compliance`.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LinearStiffness", "HarmonicDriveStiffness", "encoder_resolution"]


def _positive(value, name):
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def encoder_resolution(counts_per_rev, reduction=1.0):
    """Joint-side resolution of a motor encoder, 2π/(counts·reduction) [rad].

    counts_per_rev : float  counts per motor revolution
    reduction : float       motor revolutions per joint revolution (100 for 1:100)
    Returns the quantum q [rad]; the quantisation error is uniform in ±q/2
    (σ = q/√12).

    >>> float(encoder_resolution(2500, 100)) == 2 * np.pi / 250000
    True
    """
    c = _positive(counts_per_rev, "counts_per_rev")
    r = _positive(reduction, "reduction")
    return 2.0 * np.pi / (c * r)


@dataclass(frozen=True)
class LinearStiffness:
    """A drive of constant stiffness k [N·m/rad] (or [N/m] for a prismatic joint).

    >>> LinearStiffness(1e4).deflection([-20.0, 10.0])
    array([-0.002,  0.001])
    """
    k: float

    def __post_init__(self):
        object.__setattr__(self, "k", _positive(self.k, "k"))

    def deflection(self, T):
        """φ(T) = T/k [rad] for torques T (any shape) [N·m]."""
        return np.asarray(T, dtype=float) / self.k

    @property
    def linear_compliance(self) -> float:
        """1/k [rad/(N·m)], the compliance a linear identification reports."""
        return 1.0 / self.k


@dataclass(frozen=True)
class HarmonicDriveStiffness:
    """Three-segment torsional curve of a harmonic-drive catalogue.

    φ(T) = sign(T)·f(|T|) with
    f(T) = T/K1                                    for T ≤ T1,
    f(T) = T1/K1 + (T − T1)/K2                     for T1 < T ≤ T2,
    f(T) = T1/K1 + (T2 − T1)/K2 + (T − T2)/K3      beyond.

    T1, T2 : limit torques [N·m], 0 < T1 < T2
    K1, K2, K3 : segment stiffnesses [N·m/rad], positive

    >>> hd = HarmonicDriveStiffness(T1=14, T2=48, K1=3.1e4, K2=5.0e4, K3=5.7e4)  # size 25
    >>> bool(np.isclose(hd.deflection(14.0), 14 / 3.1e4))
    True
    """
    T1: float
    T2: float
    K1: float
    K2: float
    K3: float

    def __post_init__(self):
        for name in ("T1", "T2", "K1", "K2", "K3"):
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        if not self.T1 < self.T2:
            raise ValueError(f"the limit torques must satisfy T1 < T2, got T1={self.T1}, "
                             f"T2={self.T2}")

    def deflection(self, T):
        """φ(T) [rad] for torques T (any shape) [N·m]; odd in T."""
        T = np.asarray(T, dtype=float)
        a = np.abs(T)
        f1 = self.T1 / self.K1
        f2 = f1 + (self.T2 - self.T1) / self.K2
        f = np.where(a <= self.T1, a / self.K1,
                     np.where(a <= self.T2, f1 + (a - self.T1) / self.K2,
                              f2 + (a - self.T2) / self.K3))
        return np.sign(T) * f

    @property
    def linear_compliance(self) -> float:
        """1/K1 [rad/(N·m)], the small-torque compliance."""
        return 1.0 / self.K1



def _check_stiffness(s, where):
    if s is None:
        return None
    if not (callable(getattr(s, "deflection", None)) and hasattr(s, "linear_compliance")):
        raise ValueError(f"{where} must be a stiffness model (LinearStiffness, "
                         f"HarmonicDriveStiffness) or None, got {type(s).__name__}")
    return s
