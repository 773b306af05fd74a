"""numba where it imports; the pure-numpy paths where it does not, or when
TOLERANCE_NO_NUMBA is set (to test them, or on platforms without a compiler)."""
from __future__ import annotations

import os

import numpy as np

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


_POOL = None


def threads() -> int:
    """Threads the compiled row loops are spread over (numba's setting where
    it imports: NUMBA_NUM_THREADS, else the cores)."""
    if HAVE_NUMBA:
        import numba
        return max(1, int(numba.get_num_threads()))
    return max(1, os.cpu_count() or 1)


def over_rows(kernel, n_rows: int, *args, min_rows: int = 256) -> None:
    """Call ``kernel(a, b, *args)`` on consecutive row ranges covering
    0 … n_rows−1, spread over a thread pool (the kernels are serial and
    release the GIL). Each row is computed by the same code whatever the
    ranges, so results do not depend on the number of threads."""
    global _POOL
    k = min(threads(), max(1, n_rows // min_rows))
    if k <= 1:
        kernel(0, n_rows, *args)
        return
    if _POOL is None or _POOL._max_workers < k:
        from concurrent.futures import ThreadPoolExecutor
        _POOL = ThreadPoolExecutor(max_workers=k, thread_name_prefix="tolerance-rows")
    # a few ranges per thread: a loaded core then does less of the work
    bounds = np.linspace(0, n_rows, 4 * k + 1).astype(int)
    futures = [_POOL.submit(kernel, int(a), int(b), *args)
               for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    for f in futures:
        f.result()
