"""Norms of recombined after-calibration errors in one pass over the robots.

What to buy (`tolerance.factors`) judges every variant on the same robots:
at each validation pose a robot's error after calibration is, to first
order, e = Σ_s a_s·S_s − c − P·θ̂ + n (its sources S_s scaled by the
variant, the calibrated prediction P·θ̂ and its constant c, the part n the
linearisation misses), and the spec needs |e|. numpy builds e from a dozen
passes over (R, V, 3) arrays; the compiled loop reads each source once and
writes only the norms (the prediction P·θ̂ is one matrix product). Each
robot's row is computed alone, so the result does not depend on how the rows
are split over threads.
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
    def _after_norms_nb(a, b, S, coef, const, pred, rest, out):
        V, n_s = S.shape[1], S.shape[3]
        for r in range(a, b):
            for v in range(V):
                # the three components' sums side by side (independent adds)
                s0 = s1 = s2 = 0.0
                for s in range(n_s):
                    c = coef[s]
                    s0 += c * S[r, v, 0, s]
                    s1 += c * S[r, v, 1, s]
                    s2 += c * S[r, v, 2, s]
                x0 = (s0 - const[v, 0]) - pred[r, v, 0] + rest[r, v, 0]
                x1 = (s1 - const[v, 1]) - pred[r, v, 1] + rest[r, v, 1]
                x2 = (s2 - const[v, 2]) - pred[r, v, 2] + rest[r, v, 2]
                out[r, v] = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)


def after_norms(S, coef, const, theta, P, rest) -> np.ndarray:
    """`after_norms_numpy`, compiled when numba is there (equal to rounding):
    the prediction P·θ as numpy's product, the rest in one pass."""
    if not HAVE_NUMBA:
        return after_norms_numpy(S, coef, const, theta, P, rest)
    R, V = S.shape[:2]
    c = np.zeros((V, 3)) if const is None else np.ascontiguousarray(const, dtype=float)
    pred = np.ascontiguousarray((theta @ P.reshape(V * 3, -1).T).reshape(R, V, 3))
    out = np.empty((R, V))
    over_rows(_after_norms_nb, R, np.ascontiguousarray(S, dtype=float),
              np.ascontiguousarray(coef, dtype=float), c, pred,
              np.ascontiguousarray(rest, dtype=float), out, min_rows=32)
    return out
