"""Monte-Carlo propagation: a population of robots drawn from the tolerances,
evaluated exactly over the workspace poses, reduced chunk by chunk.

Reproducibility: robot i's inputs depend only on (seed, ROBOTS, i); its
errors are computed element by element; sums over robots are taken per
aligned group of SUM_BLOCK robots and the group sums added in one fixed
order at the end, so every figure is identical whatever the chunk size.
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from .jit import in_pool, pool, threads
from .kernels import GROUP, ChainKernel, LinearisedKernel
from .linear import LinearResult, linear_propagation
from .sampling import ROBOT_RNG, RobotDraw, Stream, draw_inputs
from .stats import (Estimate, mean_estimate, quantile_estimate, quantile_ranks, robots_needed,
                    wilson_interval)

METRICS = ("max", "rms", "p95")
SUM_BLOCK = GROUP        # robots per partial sum (chunks are whole groups)
_CHUNK_SAMPLE_POSES = 1 << 19   # robots × poses per chunk (a task of the pool)


def robot_metric(norms: np.ndarray, metric: str) -> np.ndarray:
    """Robot-level metric over poses of |dp|, norms (S, P) → (S,) [m]."""
    if metric == "max":
        return norms.max(axis=1)
    if metric == "rms":
        return np.sqrt(np.mean(norms * norms, axis=1))
    if metric == "p95":
        return np.percentile(norms, 95, axis=1)
    raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")


@dataclass(frozen=True)
class PoseMap:
    """Per-pose figures over the population (robots), SI.

    mean_error : (P, 3) mean of dp [m];  mean_square : (P,) mean of |dp|² [m²]
    mean_square_se : (P,) its standard error;  max : (P,) largest |dp| [m]
    """
    q: np.ndarray
    mean_error: np.ndarray
    mean_square: np.ndarray
    mean_square_se: np.ndarray
    max: np.ndarray

    @property
    def rms(self):
        return np.sqrt(self.mean_square)


@dataclass(frozen=True)
class PropagationResult:
    """Accuracy of a simulated population. Lengths in m."""
    metric: str
    metric_per_robot: np.ndarray      # (S,) [m]
    mean: Estimate
    p95: Estimate
    p99_73: Estimate
    max: float
    accuracy_spec: float
    yield_required: float
    yield_fraction: Estimate
    pose_map: PoseMap
    analytic: LinearResult
    seed: int
    n_samples: int
    chunk: int = 0
    rng: str = ROBOT_RNG
    extras: dict = field(default_factory=dict)

    @property
    def spec_met(self) -> bool:
        return bool(self.yield_fraction.value >= self.yield_required)

    @property
    def yield_lower_clears(self) -> bool:
        return bool(self.yield_fraction.low >= self.yield_required)

    @property
    def robots_needed(self) -> Optional[int]:
        """Population at which the interval would clear the requirement at
        the observed rate (None if the observed rate does not exceed it)."""
        if self.yield_lower_clears:
            return None
        return robots_needed(self.yield_fraction.value, self.yield_required)

    def to_frame(self):
        """Population figures [mm] with their 95 % intervals, as a DataFrame."""
        import pandas as pd
        rows = {"mean_mm": self.mean, "p95_mm": self.p95, "p99_73_mm": self.p99_73}
        df = pd.DataFrame({k: np.multiply(v, 1e3) for k, v in rows.items()},
                          index=Estimate._fields).T
        df.loc["max_mm"] = [self.max * 1e3, np.nan, np.nan]
        df.loc["yield"] = list(self.yield_fraction)
        return df


def default_chunk(n_poses: int) -> int:
    """Robots per chunk: whole groups of SUM_BLOCK, about 2^19 robot-poses
    (a few milliseconds of a worker; `ChainKernel.evaluate_drawn` goes
    through a chunk in slices whose coefficients stay in L2)."""
    return max(1, (_CHUNK_SAMPLE_POSES // max(1, n_poses)) // SUM_BLOCK) * SUM_BLOCK


def propagate(model, tolerances, poses, *, samples: int, seed: int, metric: str = "max",
              accuracy: float, yield_required: float = 0.9973, chunk: Optional[int] = None,
              progress: Optional[Callable[[int, int], None]] = None,
              backend: Optional[str] = None, method: str = "exact",
              linear_rtol: float = 0.01, effects=None, client=None) -> PropagationResult:
    """Monte-Carlo accuracy of `samples` robots over `poses` (P, n).

    chunk : robots per evaluation at most (rounded up to whole groups of
        SUM_BLOCK; `chunk_bounds`); it bounds memory and does not change any result.
    backend : "numba" (default where importable) or "numpy"; both exact float64.
    effects : `kernels.JointEffects` — drive deflection, bearing tilt and
        encoder quantisation of the real robot at each pose (None: geometry only).
    method : "exact" (default) or "linear" — the first-order model J·δ, used
        only if on a check sample of LINEAR_CHECK_ROBOTS robots its mean, P95,
        P99.73 and max of the metric are within `linear_rtol` (relative) of the
        exact model's; otherwise the exact model runs. `extras["method"]` says
        which ran and what the check measured.
    client : a `dask.distributed.Client`: chunks run on its workers (each draws
        its own robots from their blocks), results gathered in chunk order —
        the same numbers as a local run.
    """
    if samples < 1:
        raise ValueError(f"samples must be at least 1, got {samples}")
    if metric not in METRICS:
        raise ValueError(f"metric must be one of {METRICS}, got {metric!r}")
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    P = poses.shape[0]
    chunk = default_chunk(P) if chunk is None else max(SUM_BLOCK, -(-int(chunk) // SUM_BLOCK) * SUM_BLOCK)
    kernel = ChainKernel(model, backend=backend)
    checked = {}
    if method == "linear" and effects is not None:
        checked = {"method": "exact", "linear_check": None,
                   "note": "the linearised model covers geometry only: exact model used"}
    elif method == "linear":
        kernel, checked = _checked_linear_kernel(model, tolerances, poses, kernel, seed, metric,
                                                 linear_rtol)
    elif method != "exact":
        raise ValueError(f"method must be 'exact' or 'linear', got {method!r}")
    metric_all = np.empty(samples)
    s1, s2, s4, mx = [], [], [], np.zeros(P)
    pooled = client is None and isinstance(kernel, ChainKernel) and kernel.backend == "numba"
    bounds = chunk_bounds(samples, chunk, threads() if pooled else 1)
    if client is not None:
        if method == "linear":
            raise ValueError("method 'linear' runs locally only; drop the client or use 'exact'")
        chunks = _distributed_chunks(client, model, tolerances, poses, seed, chunk, metric,
                                     effects, backend, bounds)
    else:
        draw = RobotDraw.of(tolerances, seed, Stream.ROBOTS)
        chunks = _local_chunks(lambda b: evaluate_chunk(
            model, tolerances, poses, seed, b[0], b[1], metric, effects,
            kernel=kernel, draw=draw), bounds, pooled=pooled)
    analytic = None
    for (start, stop), st in zip(bounds, chunks):
        if analytic is None:
            # the first-order model and the quantiles' ranks in this thread
            # while the pool runs the chunks queued after the first (they
            # were a serial 5 % at the end)
            analytic = linear_propagation(model, tolerances, poses, effects=effects)
            ranks = {f: quantile_ranks(samples, f) for f in (0.95, 0.9973)}
        metric_all[start:stop] = st.metric
        s1.append(st.s1)
        s2.append(st.s2)
        s4.append(st.s4)
        np.maximum(mx, st.mx.max(axis=0), out=mx)
        if progress is not None:
            progress(stop, samples)
    # the robots sorted on a thread of the pool (numpy's sort lets go of the
    # GIL) while this one forms the sums: the serial tail after the last chunk
    sort = pool().submit(np.sort, metric_all) if pooled and threads() > 1 and not in_pool() \
        else None
    mean_err = np.concatenate(s1).sum(axis=0) / samples
    ms = np.concatenate(s2).sum(axis=0) / samples
    m4 = np.concatenate(s4).sum(axis=0) / samples
    se = np.sqrt(np.maximum(m4 - ms**2, 0.0) / max(samples - 1, 1))
    k = int(np.count_nonzero(metric_all <= accuracy))
    mean = mean_estimate(metric_all)
    ranked = sort.result() if sort is not None else np.sort(metric_all)
    return PropagationResult(
        metric=metric, metric_per_robot=metric_all,
        mean=mean,
        p95=quantile_estimate(ranked, 0.95, assume_sorted=True, ranks=ranks[0.95]),
        p99_73=quantile_estimate(ranked, 0.9973, assume_sorted=True, ranks=ranks[0.9973]),
        max=float(ranked[-1]),
        accuracy_spec=float(accuracy), yield_required=float(yield_required),
        yield_fraction=wilson_interval(k, samples),
        pose_map=PoseMap(poses, mean_err, ms, se, mx),
        analytic=analytic,
        seed=int(seed), n_samples=int(samples), chunk=chunk, extras=checked)


def chunk_bounds(samples: int, chunk: int, workers: int = 1) -> list:
    """(start, stop) of the chunks: `chunk` robots each; with several
    workers the last ones, about a chunk per worker, in quarters (whole
    groups), so that the workers finish together rather than one running
    the last chunk alone."""
    tail = samples if workers < 2 else max(0, samples - workers * chunk)
    cuts = list(range(0, tail, chunk))
    small = max(SUM_BLOCK, chunk // 4 // SUM_BLOCK * SUM_BLOCK)
    cuts += range(cuts[-1] + chunk if cuts else 0, samples, small)
    return [(a, min(samples, b)) for a, b in zip(cuts, cuts[1:] + [samples])]


def _local_chunks(run, bounds, *, pooled):
    """run(bounds) for every chunk, in order. Pooled: whole chunks (draw,
    coefficients, kernel) on the threads of `jit.pool`, a few ahead of the
    one gathered, so that one join per chunk remains instead of one per
    stage, and a loaded core takes fewer chunks; each chunk's figures are
    those of a serial run, so nothing depends on which thread ran it."""
    if not pooled or threads() < 2 or in_pool() or len(bounds) < 2:
        yield from (run(b) for b in bounds)
        return
    ex, ahead, futures = pool(), 2 * threads(), deque()
    try:
        for b in bounds:
            futures.append(ex.submit(run, b))
            if len(futures) > ahead:
                yield futures.popleft().result()
        while futures:
            yield futures.popleft().result()
    finally:
        for f in futures:
            f.cancel()


def evaluate_chunk(model, tolerances, poses, seed, start, stop, metric, effects=None,
                   backend=None, kernel=None, draw=None):
    """Robots start … stop−1: draw, evaluate exactly, reduce (`kernels.ChunkStats`).

    A pure function of its arguments — what a worker of a cluster runs.
    draw : `sampling.RobotDraw` of (tolerances, seed), made here if None.
    """
    kernel = kernel if kernel is not None else ChainKernel(model, backend=backend)
    if isinstance(kernel, ChainKernel) and kernel.backend == "numba":
        # each tile's robots drawn where their coefficients are made: the
        # same δ as robot_deltas, without three chunk-sized passes
        draw = draw if draw is not None else RobotDraw.of(tolerances, seed, Stream.ROBOTS)
        return kernel.evaluate_drawn(poses, draw, start, stop, metric, effects=effects)
    return kernel.evaluate(poses, robot_deltas(tolerances, seed, start, stop), metric,
                           effects=effects, robot0=start)


def robot_deltas(tolerances, seed, start, stop):
    """Error vectors δ of robots start … stop−1 (stream ROBOTS)."""
    x = draw_inputs(tolerances, seed=seed, start=start, stop=stop, stream=Stream.ROBOTS)
    return tolerances.to_deltas(x)


def _distributed_chunks(client, model, tolerances, poses, seed, chunk, metric,
                        effects, backend, bounds):
    """Chunks on a Dask cluster, yielded in order as they are gathered."""
    # keys of their own (hash=False): a second call scattering equal data would
    # share content-derived keys, and the first call's release could take them
    # from under the second's tasks ("lost dependencies")
    shared = client.scatter([model, tolerances, poses, effects], broadcast=True, hash=False)
    futures = [client.submit(evaluate_chunk, *shared[:3], seed, a, b,
                             metric, shared[3], backend, pure=False) for a, b in bounds]
    for f in futures:
        yield f.result()


LINEAR_CHECK_ROBOTS = 1024


def _checked_linear_kernel(model, tolerances, poses, exact, seed, metric, rtol):
    """The linearised kernel if it reproduces the exact figures on a sample."""
    n = LINEAR_CHECK_ROBOTS
    x = draw_inputs(tolerances, seed=seed, start=0, stop=n, stream=Stream.ROBOTS)
    d = tolerances.to_deltas(x)
    lin = LinearisedKernel(model)
    a = exact.evaluate(poses, d, metric).metric
    b = lin.evaluate(poses, d, metric).metric
    figs = lambda m: np.array([m.mean(), np.quantile(m, 0.95), np.quantile(m, 0.9973), m.max()])
    fa, fb = figs(a), figs(b)
    err = float(np.max(np.abs(fb - fa) / np.where(fa > 0, fa, 1.0)))
    use = err <= rtol
    info = {"method": "linear" if use else "exact",
            "linear_check": {"robots": n, "max_relative_error": err, "threshold": rtol,
                             "max_relative_error_per_robot":
                                 float(np.max(np.abs(b - a) / np.where(a > 0, a, 1.0))),
                             "fell_back_to_exact": not use}}
    return (lin if use else exact), info
