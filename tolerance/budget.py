"""What a run will cost before it starts: memory and time of a design's
Monte Carlo (with its sensitivity analysis and calibration), against the
memory the machine (or a Dask worker) has.

A request far beyond the machine (``samples: 1e12``, ``poses: 1e9``) is
refused up front with the estimate and the limit instead of failing with a
MemoryError an hour later; `allow_large` goes on anyway. The time estimate
is said, never enforced.

The memory model was measured with `resource.getrusage` on the PUMA-560
example (6 joints): ~70 bytes per simulated robot (its metric, a sorted copy,
the drawn block), and per workspace pose its joint values, per-chunk partial
sums (4 per chunk) and the chunk's working rows (3 per robot of a chunk):
1.6 M robots × 256 poses peaked at 395 MB, 10 k robots × 16 384 poses at
408 MB, against 434 MB and 428 MB estimated (with the loaded numerics).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

BYTES_PER_ROBOT = 72
BASE_BYTES = 300 * 2 ** 20          # the interpreter with numpy, numba and Pinocchio loaded
ROBOT_POSES_PER_SECOND = 5e6        # one core of a loaded 2-core machine, exact kernel

__all__ = ["Estimate", "estimate", "machine_memory", "memory_limit", "too_large",
           "BYTES_PER_ROBOT", "ROBOT_POSES_PER_SECOND"]


@dataclass(frozen=True)
class Estimate:
    bytes: float
    seconds: float
    robots: int                      # simulated robots in all (Monte Carlo + sensitivity)
    poses: int

    def text(self) -> str:
        return (f"about {human_bytes(self.bytes)} of memory and {human_seconds(self.seconds)} "
                f"({self.robots:,} robots × {self.poses:,} poses)")


def human_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} PiB"


def human_seconds(s: float) -> str:
    if s < 120:
        return f"{s:.0f} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    if s < 2 * 86400:
        return f"{s / 3600:.0f} h"
    return f"{s / 86400:,.0f} days"


def estimate(design, *, samples: Optional[int] = None, sensitivity: Optional[bool] = None,
             sobol_n: Optional[int] = None, calibration: bool = False) -> Estimate:
    """Memory [bytes] and time [s] of `analysis.analyse` (and the calibration)
    of a loaded design, with the CLI's overrides."""
    from .propagate import default_chunk
    S = design.analysis.samples if samples is None else int(samples)
    P = design.workspace.n_poses
    n = design.model.n_joints
    robots = S
    sens = design.analysis.sensitivity
    if sensitivity or (sensitivity is None and sens is not None):
        N = sobol_n or (sens.n if sens is not None and sens.n else None) \
            or (sens.converge.max_n if sens is not None and sens.converge else 1024)
        D = max(1, design.tolerances.n_inputs)
        robots += N * (D + 2)
    chunk = default_chunk(P)
    chunks = math.ceil(robots / chunk)
    per_pose = 8 * (2 * n + 32 + 4 * chunks + 3 * chunk)
    memory = BASE_BYTES + BYTES_PER_ROBOT * robots + per_pose * P
    work = robots * P
    cal = design.calibration
    if calibration and cal is not None:
        # the population grows up to max_robots; each keeps its residual
        # vectors (3), errors before and after (2) at the validation poses, and
        # the loosening check holds a second set of residuals (3)
        R = max(cal.robots, getattr(cal, "max_robots", None) or cal.robots)
        memory += 8 * 8 * R * cal.validation_poses + 8 * 4 * R * cal.measurements
        memory += 8 * cal.candidates * n * 6 * (n + 1)
        work += R * (cal.validation_poses + 200 * cal.measurements)
    return Estimate(float(memory), work / ROBOT_POSES_PER_SECOND, robots, P)


def _cgroup_limit() -> Optional[int]:
    for f in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            text = Path(f).read_text().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < 1 << 60:
            return int(text)
    return None


def machine_memory() -> Optional[int]:
    """Physical memory [bytes], or the container's limit when smaller."""
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        total = None
    limit = _cgroup_limit()
    if total is None:
        return limit
    return total if limit is None else min(total, limit)


def worker_memory(client) -> Optional[int]:
    """The smallest memory limit of a Dask cluster's workers [bytes]."""
    try:
        workers = client.scheduler_info().get("workers", {}).values()
        limits = [w.get("memory_limit") for w in workers if w.get("memory_limit")]
    except Exception:   # noqa: BLE001 — a cluster that cannot say: no limit from it
        return None
    return min(limits) if limits else None


def memory_limit(client=None) -> tuple[Optional[float], str]:
    """(half the memory, what it is half of)."""
    if client is not None:
        w = worker_memory(client)
        if w is not None:
            return w / 2, f"half a worker's {human_bytes(w)}"
    m = machine_memory()
    return (None, "") if m is None else (m / 2, f"half this machine's {human_bytes(m)}")


def too_large(est: Estimate, client=None) -> Optional[str]:
    """Why a run is refused (memory beyond the limit), or None."""
    limit, what = memory_limit(client)
    if limit is None or est.bytes <= limit:
        return None
    return (f"this run needs {est.text()}, more than {what} (limit "
            f"{human_bytes(limit)}): lower samples or poses, or pass --allow-large to go on")
