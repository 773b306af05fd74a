"""Optimised measurement poses kept between runs.

Selecting 80 of 2,000 candidates for O1 costs about a second, and a design
engineer re-runs the same calibration plan after every change of a
tolerance, which the selection does not depend on. The selected indices are
kept in the cache folder (`tolerance.cachedir`) under a digest of
everything the selection reads: the candidates, the nominal chain, the
drives' torques at the candidates, the settings, the seed — and the source
of both packages and the versions of numpy and numba, so that a change of
the code or of the numerics computes it afresh. A missing, unreadable or
inconsistent entry only costs the selection; entries are written atomically.
"""
from __future__ import annotations

import hashlib
import os
import platform
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Optional

import numpy as np

__all__ = ["selection_key", "load", "store", "selected"]


@lru_cache(maxsize=1)
def _code_digest() -> str:
    from tolerance.jit import HAVE_NUMBA
    h = hashlib.sha256()
    nb = "none"
    if HAVE_NUMBA:
        import numba
        nb = numba.__version__
    h.update(f"{np.__version__}|{nb}|{platform.machine()}".encode())
    for pkg in ("tolerance", "calibration"):
        root = Path(__file__).resolve().parents[1] / pkg
        for f in sorted(root.rglob("*.py")):
            h.update(f.relative_to(root.parent).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def selection_key(model, candidates, settings: dict, arrays: dict) -> str:
    """Digest of a selection's inputs: the chain, the candidates, the named
    settings (scalars, reprs) and arrays (compliance torques …)."""
    h = hashlib.sha256(_code_digest().encode())
    for a in (model.shapes, model.axes, model.prismatic, model.offsets, candidates):
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    for k in sorted(settings):
        h.update(f"{k}={settings[k]!r};".encode())
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}:{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _path(key: str) -> Path:
    from tolerance.cachedir import cache_root
    return cache_root() / "selections" / f"{key}.npy"


def load(key: str, m: int, n_candidates: int) -> Optional[np.ndarray]:
    """The kept indices (m distinct, ascending, within the candidates) or None."""
    try:
        idx = np.load(_path(key), allow_pickle=False)
    except (OSError, ValueError):
        return None
    if idx.shape != (m,) or idx.dtype.kind != "i" or idx.size == 0 or \
            np.any(np.diff(idx) <= 0) or idx[0] < 0 or idx[-1] >= n_candidates:
        return None
    return idx.astype(int)


def store(key: str, idx) -> None:
    """Keep the indices (atomically; a folder that cannot be written is skipped)."""
    path = _path(key)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.save(f, np.asarray(idx, dtype=np.int64), allow_pickle=False)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass


def selected(model, candidates, m: int, settings: dict, arrays: dict, select) -> np.ndarray:
    """The indices select() (a PoseSelection's, m of the candidates) returns
    for these inputs: kept from an earlier run, or computed and kept."""
    key = selection_key(model, candidates, settings, arrays)
    idx = load(key, m, len(candidates))
    if idx is None:
        idx = np.asarray(select().indices, dtype=int)
        store(key, idx)
    return idx
