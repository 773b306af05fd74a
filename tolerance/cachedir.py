"""Where the program keeps what it can rebuild: generated kernels, pint's
parsed unit definitions, optimised measurement poses
(`calibration.selection_cache`). `TOLERANCE_CACHE_DIR`, else the user's cache folder
(`$XDG_CACHE_HOME/tolerance`, `~/.cache/tolerance`). Nothing kept there
changes a result: a missing or unusable folder only costs time."""
from __future__ import annotations

import os
from pathlib import Path


def cache_root() -> Path:
    base = os.environ.get("TOLERANCE_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache"), "tolerance")
    return Path(base)
