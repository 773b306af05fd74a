"""numba where it imports; the pure-numpy paths where it does not, or when
TOLERANCE_NO_NUMBA is set (to test them, or on platforms without a compiler)."""
from __future__ import annotations

import os

try:
    if os.environ.get("TOLERANCE_NO_NUMBA"):
        raise ImportError("disabled by TOLERANCE_NO_NUMBA")
    from numba import njit, prange
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised where numba is missing
    njit = prange = None
    HAVE_NUMBA = False

BACKENDS = ("numba", "numpy")


def resolve_backend(backend: str | None) -> str:
    """The backend asked for, or numba where it is importable."""
    backend = backend or ("numba" if HAVE_NUMBA else "numpy")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "numba" and not HAVE_NUMBA:
        raise ValueError("backend 'numba' requested but numba is not importable")
    return backend
