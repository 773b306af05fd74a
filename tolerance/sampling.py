"""Random streams, robot populations and workspace pose designs.

Sample i of a stream depends only on (seed, stream, i): draws come in whole
blocks of RNG_BLOCK from a generator keyed by (block, stream, seed), so a
population is the same whatever the chunk size or the worker that draws it.
"""
from __future__ import annotations

import warnings
from enum import IntEnum

import numpy as np
from scipy.stats import qmc

RNG_BLOCK = 4096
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


def block_rng(seed: int, stream: Stream, block: int) -> np.random.Generator:
    """Generator of one block of one stream, keyed by the seed sequence
    [block, stream, seed] (numpy: ids first). SFC64 rather than the default
    PCG64: a quarter faster at the normal deviates the population is made of."""
    return np.random.Generator(np.random.SFC64(np.random.SeedSequence(
        [int(block), int(stream), int(seed)])))


def draw_inputs(tolerances, *, seed: int, start: int, stop: int,
                stream: Stream = Stream.ROBOTS) -> np.ndarray:
    """Inputs x of robots start … stop-1, shape (stop − start, n_inputs).

    Each block is drawn whole and then cut, so robot i is the same whatever
    range it is drawn in.
    """
    if not 0 <= start <= stop:
        raise ValueError(f"need 0 ≤ start ≤ stop, got {start}, {stop}")
    first, last = start // RNG_BLOCK, (stop - 1) // RNG_BLOCK if stop > start else start // RNG_BLOCK - 1
    parts = [tolerances.sample_inputs(block_rng(seed, stream, b), RNG_BLOCK)
             for b in range(first, last + 1)]
    if not parts:
        return np.zeros((0, tolerances.n_inputs))
    x = np.concatenate(parts)
    off = start - first * RNG_BLOCK
    return x[off:off + (stop - start)]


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
