"""Norms of recombined after-calibration errors in one pass over the robots.

What to buy (`tolerance.factors`) judges every variant on the same robots:
at each validation pose a robot's error after calibration is, to first
order, e = Σ_s a_s·S_s − c − P·θ̂ + n (its sources S_s scaled by the
variant, the calibrated prediction P·θ̂ and its constant c, the part n the
linearisation misses), and the spec needs |e|. numpy builds e from a dozen
passes over (R, V, 3) arrays; the compiled loop reads each source once and
writes only the norms. Each robot's row is computed alone, so the result
does not depend on how the rows are split over threads.
"""
from __future__ import annotations

import numpy as np

from .jit import HAVE_NUMBA, njit, over_rows

__all__ = ["after_norms", "after_norms_numpy"]


def after_norms_numpy(S, coef, const, theta, P, rest) -> np.ndarray:
    """The reference: |S·coef − const − P·θ + rest| (R, V).

    S (R, V, 3, n_s) the sources, coef (n_s,), const (V, 3) or None,
    theta (R, k), P (V, 3, k), rest (R, V, 3)."""
    R, V = S.shape[:2]
    e = S @ coef
    if const is not None:
        e = e - const
    e = e - (theta @ P.reshape(V * 3, -1).T).reshape(R, V, 3) + rest
    return np.linalg.norm(e, axis=-1)


if HAVE_NUMBA:
    @njit(cache=True, nogil=True)
    def _after_norms_nb(a, b, S, coef, const, theta, P, rest, out):
        V, n_s, k = S.shape[1], S.shape[3], theta.shape[1]
        for r in range(a, b):
            for v in range(V):
                s2 = 0.0
                for i in range(3):
                    acc = 0.0
                    for s in range(n_s):
                        acc += coef[s] * S[r, v, i, s]
                    dot = 0.0
                    for p in range(k):
                        dot += theta[r, p] * P[v, i, p]
                    x = (acc - const[v, i]) - dot + rest[r, v, i]
                    s2 += x * x
                out[r, v] = np.sqrt(s2)


def after_norms(S, coef, const, theta, P, rest) -> np.ndarray:
    """`after_norms_numpy`, compiled when numba is there (equal to rounding)."""
    if not HAVE_NUMBA:
        return after_norms_numpy(S, coef, const, theta, P, rest)
    R, V = S.shape[:2]
    c = np.zeros((V, 3)) if const is None else np.ascontiguousarray(const, dtype=float)
    out = np.empty((R, V))
    over_rows(_after_norms_nb, R, np.ascontiguousarray(S, dtype=float),
              np.ascontiguousarray(coef, dtype=float), c,
              np.ascontiguousarray(theta, dtype=float),
              np.ascontiguousarray(P, dtype=float).reshape(V, 3, -1),
              np.ascontiguousarray(rest, dtype=float), out, min_rows=32)
    return out
