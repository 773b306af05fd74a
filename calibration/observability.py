"""Observability indices of a scaled identification stack (DOMAIN.md §5).

For the stacked, column-scaled and row-whitened matrix A of m measurement
configurations (see :mod:`calibration.identify` for the scaling) with L
identifiable singular values σ_1 ≥ … ≥ σ_L:

* O1 = (σ_1 ⋯ σ_L)^(1/L) / √m   (Borm & Menq; product taken as exp of the
  mean log, so it neither overflows nor underflows);
* O2 = σ_L / σ_1                (inverse condition number, Driels & Pathre);
* O3 = σ_L                      (minimum singular value, Nahvi);
* O4 = σ_L² / σ_1               (noise amplification index, Nahvi & Hollerbach);
* O5 = 1 / Σ_i (1/σ_i)          (Sun & Hollerbach);
* condition_number = σ_1 / σ_L.

The singular values come from ``svd(A)``, never from the eigenvalues of AᵀA
(which would square the condition number and lose the small σ). Pure array
functions: no model, no scaling decisions here.
"""
from __future__ import annotations

import numpy as np

__all__ = ["observability_indices", "indices_from_singular_values", "INDEX_NAMES",
           "DEFAULT_RANK_RTOL"]

INDEX_NAMES = ("O1", "O2", "O3", "O4", "O5")
DEFAULT_RANK_RTOL = 1e-8


def indices_from_singular_values(s, m):
    """O1–O5 and the condition number from the L identifiable singular values.

    s : ndarray (L,), positive, in any order; m : number of configurations.
    Returns dict with keys "O1" … "O5", "condition_number", "rank", "m".

    >>> d = indices_from_singular_values(np.array([4.0, 1.0]), m=4)
    >>> d["O1"], d["O2"], d["O4"], d["O5"]
    (1.0, 0.25, 0.25, 0.8)
    """
    s = np.sort(np.asarray(s, dtype=float).ravel())[::-1]
    m = int(m)
    if m < 1:
        raise ValueError(f"m (number of configurations) must be at least 1, got {m}")
    if s.size == 0:
        raise ValueError("need at least one singular value")
    if np.any(~np.isfinite(s)) or np.any(s < 0):
        raise ValueError("singular values must be finite and ≥ 0")
    s1, sL = float(s[0]), float(s[-1])
    with np.errstate(divide="ignore"):
        o1 = float(np.exp(np.mean(np.log(s))) / np.sqrt(m)) if sL > 0 else 0.0
        o5 = float(1.0 / np.sum(1.0 / s)) if sL > 0 else 0.0
    return {"O1": o1,
            "O2": sL / s1 if s1 > 0 else 0.0,
            "O3": sL,
            "O4": sL * sL / s1 if s1 > 0 else 0.0,
            "O5": o5,
            "condition_number": s1 / sL if sL > 0 else np.inf,
            "rank": int(s.size),
            "m": m}


def observability_indices(A_scaled, rank=None, *, m=None, rows_per_configuration=3,
                          rank_rtol=DEFAULT_RANK_RTOL):
    """Observability indices O1–O5 of a scaled stack, from its SVD.

    Parameters
    ----------
    A_scaled : ndarray (m·rows, n)
        Scaled, whitened stack (calibration.identify.scaled_stack).
    rank : int, optional
        Number L of identifiable singular values to use (the L largest);
        default the numerical rank, σ > rank_rtol·σ_1. Give the identifiable
        count of the geometry when comparing pose sets, so that a set that
        loses rank shows a tiny σ_L instead of a shorter list.
    m : int, optional
        Number of configurations; default ``rows / rows_per_configuration``.
    rows_per_configuration : int
        3 for position, 6 for full-pose measurements (used only without m).

    Returns
    -------
    dict with "O1" … "O5", "condition_number", "rank", "m".

    >>> U, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(6, 3)))
    >>> A = U @ np.diag([3.0, 2.0, 1.0])
    >>> round(observability_indices(A)["O1"], 12) == round(6 ** (1 / 3) / 2 ** 0.5, 12)
    True
    """
    A = np.asarray(A_scaled, dtype=float)
    if A.ndim != 2 or A.size == 0:
        raise ValueError(f"A_scaled must be a non-empty 2-D array, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError("A_scaled must be finite")
    if m is None:
        if A.shape[0] % rows_per_configuration:
            raise ValueError(f"A_scaled has {A.shape[0]} rows, not a multiple of "
                             f"rows_per_configuration={rows_per_configuration}; pass m")
        m = A.shape[0] // rows_per_configuration
    s = np.linalg.svd(A, compute_uv=False)
    if rank is None:
        rank = int(np.sum(s > rank_rtol * s[0])) if s[0] > 0 else 0
    rank = int(rank)
    if not 1 <= rank <= s.size:
        raise ValueError(f"rank must be between 1 and {s.size} (min(rows, n)), got {rank}")
    return indices_from_singular_values(s[:rank], m)
