"""Random streams, robot populations and workspace pose designs.

Robot i of a population depends only on (seed, stream, i): its inputs are
counter-based deviates (`deviates`), the same whatever the chunk size or the
worker that draws them. Other uses (poses, noise, …) draw from numpy
generators keyed by (block, stream, seed) (`block_rng`).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass
from enum import IntEnum

import numpy as np
from scipy.stats import qmc

from .deviates import FI, KI_S, WI, normals, stream_key, uniforms
from .jit import HAVE_NUMBA, njit

ROBOT_RNG = "counter-based: SplitMix64 word of (seed, stream, robot, input), 256-layer ziggurat"
SAMPLINGS = ("random", "sobol", "grid")


class Stream(IntEnum):
    """One id per use: no two uses share draws."""
    POSES = 0
    ROBOTS = 1
    NOISE = 2
    ENCODER = 3
    SENSITIVITY = 4
    MASSES = 5
    CALIBRATION_POSES = 6
    VALIDATION_POSES = 7
    CANDIDATE_POSES = 8
    INSTRUMENT = 9
    QUANTISATION = 10      # the forward kernel's per (robot, pose, joint) encoder errors
    TOOL_MOUNTS = 11       # the mount errors of the used tools (robot.tools)
    TCP_TEACH = 12         # the noise of a taught tool point (tcp_noise)


def block_rng(seed: int, stream: Stream, block: int) -> np.random.Generator:
    """Generator of one block of one stream, keyed by the seed sequence
    [block, stream, seed] (numpy: ids first). SFC64 rather than the default
    PCG64: a quarter faster at the normal deviates the population is made of."""
    return np.random.Generator(np.random.SFC64(np.random.SeedSequence(
        [int(block), int(stream), int(seed)])))


UNIFORM_STREAM = 0x80    # stream id | this: the uniform deviates of a stream


def draw_inputs(tolerances, *, seed: int, start: int, stop: int,
                stream: Stream = Stream.ROBOTS) -> np.ndarray:
    """Inputs x of robots start … stop−1, shape (stop − start, n_inputs).

    Counter-based deviates (`deviates`): robot i's inputs depend only on
    (seed, stream, i), whatever range they are drawn in, and the draw runs
    in parallel.
    """
    if not 0 <= start <= stop:
        raise ValueError(f"need 0 ≤ start ≤ stop, got {start}, {stop}")
    n = tolerances.n_inputs
    z = normals(stream_key(seed, int(stream)), start, stop, n)
    u = uniforms(stream_key(seed, int(stream) | UNIFORM_STREAM), start, stop, n) \
        if tolerances.has_uniform else None
    return tolerances.inputs_from_deviates(z, u)


@dataclass(frozen=True)
class RobotDraw:
    """`draw_inputs` followed by `ToleranceSet.to_deltas`, as the arrays of
    a compiled copy (`tile_deltas_nb`) that makes a few robots' δ where
    they are used: the same roundings in the same order, so the same bits."""
    args: tuple

    @classmethod
    def of(cls, tolerances, seed: int, stream: "Stream") -> "RobotDraw":
        inputs = tolerances.inputs
        uni = np.array([j for j, inp in enumerate(inputs) if inp.distribution == "uniform"],
                       dtype=np.int64)
        f = lambda v: np.array(v, dtype=float)      # noqa: E731
        identity, ucols, uparams, tj, tp, tc = tolerances.delta_terms
        return cls((np.uint64(stream_key(seed, int(stream))),
                    np.uint64(stream_key(seed, int(stream) | UNIFORM_STREAM)), uni,
                    tolerances.input_sigma, tolerances.input_mean,
                    f([inp.low for inp in inputs]), f([inp.high - inp.low for inp in inputs]),
                    bool(identity), ucols, uparams, tj, tp, tc, KI_S, WI, FI))


if HAVE_NUMBA:
    from .deviates import (_FF, _G, _MANT, _ONE, _S8, _S9, _S12, _TWO_M52, _mix_nb,
                            _rejected_nb)

    @njit(cache=True, nogil=True)
    def tile_deltas_nb(r0, rows, dT, kn, ku, uni, sigma, mean, low, width, identity,
                       ucols, uparams, tj, tp, tc, ki, wi, fi):
        """δ of robots r0 … r0+rows−1 by parameter into dT[:, :rows] (the
        layout of a tile; RobotDraw.args after dT). No fastmath: x = z·σ +
        mean in two roundings, as numpy.

        Input by input across the tile's robots, each deviate from its own
        word (`deviates`: element (r, j) is word r·n + j of its stream), so
        each column draws only its kind: the words and their mantissas for
        all the tile's robots in one loop that vectorises, then the
        ziggurat's table look-ups (no gathers on this CPU: scalar), the
        rare rejections on numpy's path. The same bits as `draw_inputs`
        (rows of all-normal and all-uniform deviates, then the input map),
        1.4× faster."""
        n = sigma.size
        T = dT.shape[1]
        step = np.uint64(n) * _G
        words = np.empty(T, dtype=np.uint64)
        mant = np.empty(T)
        is_uniform = np.zeros(n, dtype=np.bool_)
        for j in uni:
            is_uniform[j] = True
        x = dT if identity else np.empty((n, T))
        for j in range(n):
            if is_uniform[j]:
                c = ku + (np.uint64(r0) * np.uint64(n) + np.uint64(j + 1)) * _G
                lo, wd = low[j], width[j]
                for l in range(rows):
                    k = np.int64(_mix_nb(c + np.uint64(l) * step) >> _S12)
                    x[j, l] = lo + wd * ((np.float64(k) + 0.5) * _TWO_M52)
                continue
            c = kn + (np.uint64(r0) * np.uint64(n) + np.uint64(j + 1)) * _G
            for l in range(T):
                w = _mix_nb(c + np.uint64(l) * step)
                words[l] = w
                m = np.float64(np.int64((w >> _S9) & _MANT))
                mant[l] = -m if (w >> _S8) & _ONE else m     # (−m)·wᵢ = −(m·wᵢ) exactly
            s, mu = sigma[j], mean[j]
            for l in range(rows):
                w = words[l]
                idx = np.intp(w & _FF)
                if np.int64((w >> _S9) & _MANT) < ki[idx]:
                    z = mant[l] * wi[idx]
                else:
                    z = _rejected_nb(w, ki, wi, fi)
                z = z * s
                x[j, l] = z + mu
        if identity:
            return
        for k in range(dT.shape[0]):
            for l in range(rows):
                dT[k, l] = 0.0
        for k in range(ucols.size):
            for l in range(rows):
                dT[uparams[k], l] = x[ucols[k], l]
        for k in range(tj.size):
            for l in range(rows):
                dT[tp[k], l] = dT[tp[k], l] + x[tj[k], l] * tc[k]


def grid_levels(n_poses: int, n_joints: int) -> int:
    """Levels per joint of a full grid with at least n_poses points."""
    k = max(2, int(np.ceil(n_poses ** (1.0 / n_joints) - 1e-9)))
    return k


def workspace_poses(limits, n_poses: int, sampling: str = "sobol", *, seed: int,
                    stream: Stream = Stream.POSES) -> np.ndarray:
    """Joint configurations spread over the box of joint limits, (P, n) [rad, m].

    sobol: scrambled Sobol points (balanced when n_poses is a power of two);
    random: uniform; grid: a full grid of k levels per joint, k = ⌈P^(1/n)⌉,
    so that it holds k**n ≥ P poses.
    """
    limits = np.asarray(limits, dtype=float)
    if limits.ndim != 2 or limits.shape[1] != 2:
        raise ValueError(f"limits must have shape (n, 2), got {limits.shape}")
    if not np.all(np.isfinite(limits)):
        raise ValueError("workspace limits must be finite: give limits to every prismatic joint")
    if n_poses < 1:
        raise ValueError(f"n_poses must be at least 1, got {n_poses}")
    n = limits.shape[0]
    lo, hi = limits[:, 0], limits[:, 1]
    rng = block_rng(seed, stream, 0)
    if sampling == "sobol":
        with warnings.catch_warnings():   # non-powers of two are allowed, only less balanced
            warnings.simplefilter("ignore", UserWarning)
            u = qmc.Sobol(d=n, scramble=True, seed=rng).random(n_poses)
    elif sampling == "random":
        u = rng.random((n_poses, n))
    elif sampling == "grid":
        k = grid_levels(n_poses, n)
        axes = [np.linspace(0.0, 1.0, k)] * n
        u = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n)
    else:
        raise ValueError(f"sampling must be one of {SAMPLINGS}, got {sampling!r}")
    return lo + u * (hi - lo)
