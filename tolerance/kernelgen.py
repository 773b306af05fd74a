"""Chain kernels specialised to a joint-type sequence, generated as source.

The generic kernel keeps the tool point in small arrays between factors. A
kernel written out for one sequence of joint types ("RRPRRR") carries it in
registers through the whole chain, vectorised across the robots of a tile,
which is what brings the exact model near the machine's limit. The source is
written once to a cache folder and imported from there, so numba's on-disk
cache works for it like for any module.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import threading
import sys
from pathlib import Path

import numpy as np

_VERSION = "7"


def _cache_dir() -> Path:
    from .cachedir import cache_root
    return cache_root() / "kernels"


POSES = 4            # poses carried side by side through the chain (the lanes are robots)


def kernel_source(types: str, tile: int, group: int, tilt: bool = False,
                  quant: tuple = ()) -> str:
    """Source of `chain_stats` for joint types like 'RRPRRR' (R revolute, P prismatic).

    tilt : apply a per-pose rotation RT (P, 9) about the mounting origin last
        (the base bearing's tilt).
    quant : joints with encoder quantisation (`_one_pose_source`).

    Every multiply-add is an explicit `fma` (one rounding) where the first
    generated kernel let LLVM contract one, and a plain product and sum
    where it did not, so the figures are those of that kernel bit for bit
    while the code takes any shape: POSES poses go through the chain
    together, each robot's coefficients loaded once for all of them (the
    loads, not the arithmetic, bounded the one-pose kernel: 1.5–1.7× faster).
    """
    if quant:
        return _one_pose_source(types, tile, group, tilt, tuple(quant))
    n = len(types)
    K = POSES
    sfx = [chr(97 + j) for j in range(K)]
    L = []
    w = L.append
    w("import numpy as np")
    w("from numba import njit")
    w("from tolerance.jit import fma")
    w("")
    # Serial over groups g0 … g1−1 and `nogil`: a thread pool spreads the
    # groups (a loaded core takes fewer), instead of a parallel region whose
    # barrier waits for the slowest thread at every call. No fastmath: the
    # roundings are the ones written.
    w("@njit(cache=True, nogil=True)")
    w("def chain_stats(g0, g1, C, cs, sn, lin, p0, code, S, store, metric, norms, s1, s2, s4,")
    w("                mx, RT, res, key, robot0):")
    w(f"    TILE = {tile}")
    w(f"    tpg = {group // tile}")
    w("    n_tiles = C.shape[0]")
    w("    P = cs.shape[0]")
    # One buffer for the results of a tile: with a single output array LLVM
    # needs one runtime alias check against C and vectorises the chain loop.
    # The per-pose sums are zeroed once here, then by the pass that reads
    # them at the end of each group (no memset of their 150 kB per group).
    w(f"    buf = np.empty(({4 * K}, TILE)); acc = np.empty(TILE); wl = np.empty(TILE)")
    w("    ps = np.zeros((P, 6, TILE))")
    w("    for g in range(g0, g1):")
    w("        for t in range(g * tpg, min(n_tiles, (g + 1) * tpg)):")
    w("            valid = min(TILE, S - t * TILE)")
    w("            acc[:] = 0.0")
    w("            for l in range(TILE):")
    w("                wl[l] = 1.0 if l < valid else 0.0")
    w("            Ct = C[t]")
    w(f"            for pk in range(0, P, {K}):")
    # the last block repeats the last pose; its copies are not counted
    for j, s in enumerate(sfx):
        w(f"                p{s} = min(pk + {j}, P - 1)")
        for i in range(n):
            if types[i] == "R":
                w(f"                cq{i}{s} = cs[p{s}, {i}]; sq{i}{s} = sn[p{s}, {i}]")
            else:
                w(f"                zq{i}{s} = lin[p{s}, {i}]")
        w(f"                px{s} = p0[p{s}, 0]; py{s} = p0[p{s}, 1]; pz{s} = p0[p{s}, 2]")
        if tilt:
            w("                " + "; ".join(f"rt{k}{s} = RT[p{s}, {k}]" for k in range(9)))
    w("                for l in range(TILE):")
    I = "                    "
    for s in sfx:
        w(f"{I}x{s} = Ct[{n}, 9, l]; y{s} = Ct[{n}, 10, l]; z{s} = Ct[{n}, 11, l]")
    for i in range(n - 1, -1, -1):
        for s in sfx:
            if types[i] == "R":
                w(f"{I}x{s}, y{s} = (fma(cq{i}{s}, x{s}, -(sq{i}{s} * y{s})), "
                  f"fma(sq{i}{s}, x{s}, cq{i}{s} * y{s}))")
            else:
                w(f"{I}z{s} = z{s} + zq{i}{s}")
        w(f"{I}" + "; ".join(f"c{k} = Ct[{i}, {k}, l]" for k in range(12)))
        for s in sfx:
            w(f"{I}x{s}, y{s}, z{s} = (fma(c2, z{s}, fma(c0, x{s}, c1 * y{s})) + c9,")
            w(f"{I}    fma(c5, z{s}, fma(c3, x{s}, c4 * y{s})) + c10,")
            w(f"{I}    fma(c8, z{s}, fma(c6, x{s}, c7 * y{s})) + c11)")
    for j, s in enumerate(sfx):
        if tilt:
            w(f"{I}x{s}, y{s}, z{s} = (fma(rt2{s}, z{s}, fma(rt0{s}, x{s}, rt1{s} * y{s})),")
            w(f"{I}    fma(rt5{s}, z{s}, fma(rt3{s}, x{s}, rt4{s} * y{s})),")
            w(f"{I}    fma(rt8{s}, z{s}, fma(rt6{s}, x{s}, rt7{s} * y{s})))")
        w(f"{I}x{s} -= px{s}; y{s} -= py{s}; z{s} -= pz{s}")
        w(f"{I}buf[{4 * j}, l] = x{s}; buf[{4 * j + 1}, l] = y{s}; buf[{4 * j + 2}, l] = z{s}")
        w(f"{I}buf[{4 * j + 3}, l] = fma(z{s}, z{s}, fma(x{s}, x{s}, y{s} * y{s}))")
    # the statistics of the block's poses in a loop (written out four times
    # they compiled for seconds longer and ran no faster)
    w(f"                for j in range(min({K}, P - pk)):")
    w("                    p = pk + j")
    w("                    b = 4 * j")
    # Per-pose sums over robots: one accumulator per (pose, lane), added
    # element-wise (vectorised, no dependency chain); the lanes are summed
    # in a fixed order once per group, so the result does not depend on chunks.
    # A full tile (all but a population's last) adds without the lanes'
    # weights, in the loop of the metric: fma(x, 1, s) is x + s, rounded
    # once, so the same bits for 5 % less time.
    plain = ["ps[p, 0, l] += buf[b, l]", "ps[p, 1, l] += buf[b + 1, l]",
             "ps[p, 2, l] += buf[b + 2, l]",
             "ps[p, 3, l] += w2; ps[p, 4, l] = fma(w2, w2, ps[p, 4, l])",
             "ps[p, 5, l] = max(ps[p, 5, l], w2)"]
    w("                    if valid == TILE:")
    for c, metric in (("if code == 0:", "acc[l] = max(acc[l], w2)"),
                      ("elif code == 1:", "acc[l] += w2"), ("else:", None)):
        w(f"                        {c}")
        w("                            for l in range(TILE):")
        w("                                w2 = buf[b + 3, l]")
        if metric:
            w(f"                                {metric}")
        for line in plain:
            w(f"                                {line}")
    w("                    else:")
    w("                        if code == 0:")
    w("                            for l in range(TILE):")
    w("                                acc[l] = max(acc[l], buf[b + 3, l])")
    w("                        elif code == 1:")
    w("                            for l in range(TILE):")
    w("                                acc[l] += buf[b + 3, l]")
    w("                        for l in range(TILE):")
    w("                            w2 = buf[b + 3, l] * wl[l]")
    w("                            ps[p, 0, l] = fma(buf[b, l], wl[l], ps[p, 0, l])")
    w("                            ps[p, 1, l] = fma(buf[b + 1, l], wl[l], ps[p, 1, l])")
    w("                            ps[p, 2, l] = fma(buf[b + 2, l], wl[l], ps[p, 2, l])")
    w("                            ps[p, 3, l] += w2; ps[p, 4, l] = fma(w2, w2, ps[p, 4, l])")
    w("                            ps[p, 5, l] = max(ps[p, 5, l], w2)")
    w("                    if store:")
    w("                        for l in range(valid):")
    w("                            norms[t * TILE + l, p] = np.sqrt(buf[b + 3, l])")
    w("            for l in range(valid):")
    w("                if code == 0:")
    w("                    metric[t * TILE + l] = np.sqrt(acc[l])")
    w("                elif code == 1:")
    w("                    metric[t * TILE + l] = np.sqrt(acc[l] / P)")
    w("        for p in range(P):")
    w("            a0 = 0.0; a1 = 0.0; a2 = 0.0; b2 = 0.0; b4 = 0.0; m = 0.0")
    w("            for l in range(TILE):")
    w("                a0 += ps[p, 0, l]; a1 += ps[p, 1, l]; a2 += ps[p, 2, l]")
    w("                b2 += ps[p, 3, l]; b4 += ps[p, 4, l]; m = max(m, ps[p, 5, l])")
    w("            ps[p] = 0.0")
    w("            s1[g, p, 0] = a0; s1[g, p, 1] = a1; s1[g, p, 2] = a2")
    w("            s2[g, p] = b2; s4[g, p] = b4; mx[g, p] = np.sqrt(m)")
    return "\n".join(L) + "\n"


def _one_pose_source(types: str, tile: int, group: int, tilt: bool = False,
                  quant: tuple = ()) -> str:
    """`kernel_source` one pose at a time, multiply-adds contracted by LLVM
    (fastmath 'contract'): the kernel of encoder quantisation. Its roundings
    are LLVM's choice per joint, which the explicit form cannot reproduce
    (written out, its figures moved by up to 2e-11 relative), so it stays
    as it was: the same source, the same bits as before."""
    n = len(types)
    L = []
    w = L.append
    w("import numpy as np")
    w("from numba import njit")
    w("")
    # Serial over groups g0 … g1−1 and `nogil`: a thread pool spreads the
    # groups (a loaded core takes fewer), instead of a parallel region whose
    # barrier waits for the slowest thread at every call.
    w("@njit(cache=True, nogil=True, fastmath={'contract'})")
    w("def chain_stats(g0, g1, C, cs, sn, lin, p0, code, S, store, metric, norms, s1, s2, s4,")
    w("                mx, RT, res, key, robot0):")
    w(f"    TILE = {tile}")
    w(f"    tpg = {group // tile}")
    w("    n_tiles = C.shape[0]")
    w("    P = cs.shape[0]")
    w("    for g in range(g0, g1):")
    # One buffer for the results of a tile: with a single output array LLVM
    # needs one runtime alias check against C and vectorises the chain loop
    # (with four it gives up and runs it scalar).
    w("        buf = np.empty((4, TILE)); acc = np.empty(TILE); wl = np.empty(TILE)")
    w("        ps = np.zeros((P, 6, TILE))")
    w("        for t in range(g * tpg, min(n_tiles, (g + 1) * tpg)):")
    w("            valid = min(TILE, S - t * TILE)")
    w("            acc[:] = 0.0")
    w("            for l in range(TILE):")
    w("                wl[l] = 1.0 if l < valid else 0.0")
    w("            Ct = C[t]")
    w("            for p in range(P):")
    for j in range(n):
        if types[j] == "R":
            w(f"                cq{j} = cs[p, {j}]; sq{j} = sn[p, {j}]")
        else:
            w(f"                zq{j} = lin[p, {j}]")
    w("                px = p0[p, 0]; py = p0[p, 1]; pz = p0[p, 2]")
    if tilt:
        w("                " + "; ".join(f"rt{k} = RT[p, {k}]" for k in range(9)))
    w("                for l in range(TILE):")
    w(f"                    x = Ct[{n}, 9, l]; y = Ct[{n}, 10, l]; z = Ct[{n}, 11, l]")
    for i in range(n - 1, -1, -1):
        if i in quant:
            w(f"                    zc = (np.uint64(robot0 + t * TILE + l) * np.uint64(P) + np.uint64(p)) "
              f"* np.uint64({n}) + np.uint64({i}) + key")
            w("                    zc = (zc ^ (zc >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)")
            w("                    zc = (zc ^ (zc >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)")
            w("                    zc = zc ^ (zc >> np.uint64(31))")
            w(f"                    e = (np.float64(zc >> np.uint64(11)) * 1.1102230246251565e-16 - 0.5) * res[{i}]")
            if types[i] == "R":
                # |e| ≤ 1e-3 rad: the series is exact to double precision
                w("                    e2 = e * e")
                w("                    ce = 1.0 - e2 * (0.5 - e2 * (1.0 / 24.0 - e2 / 720.0))")
                w("                    se = e * (1.0 - e2 * (1.0 / 6.0 - e2 * (1.0 / 120.0 - e2 / 5040.0)))")
                w("                    x, y = ce * x - se * y, se * x + ce * y")
            else:
                w("                    z = z + e")
        if types[i] == "R":
            w(f"                    x, y = cq{i} * x - sq{i} * y, sq{i} * x + cq{i} * y")
        else:
            w(f"                    z = z + zq{i}")
        w(f"                    x, y, z = (Ct[{i}, 0, l] * x + Ct[{i}, 1, l] * y + Ct[{i}, 2, l] * z + Ct[{i}, 9, l],")
        w(f"                               Ct[{i}, 3, l] * x + Ct[{i}, 4, l] * y + Ct[{i}, 5, l] * z + Ct[{i}, 10, l],")
        w(f"                               Ct[{i}, 6, l] * x + Ct[{i}, 7, l] * y + Ct[{i}, 8, l] * z + Ct[{i}, 11, l])")
    if tilt:
        w("                    x, y, z = (rt0 * x + rt1 * y + rt2 * z, rt3 * x + rt4 * y + rt5 * z,")
        w("                               rt6 * x + rt7 * y + rt8 * z)")
    w("                    x -= px; y -= py; z -= pz")
    w("                    buf[0, l] = x; buf[1, l] = y; buf[2, l] = z")
    w("                    buf[3, l] = x * x + y * y + z * z")
    # Branch-free inner loop above; the metric update in its own loop.
    w("                if code == 0:")
    w("                    for l in range(TILE):")
    w("                        acc[l] = max(acc[l], buf[3, l])")
    w("                elif code == 1:")
    w("                    for l in range(TILE):")
    w("                        acc[l] += buf[3, l]")
    # Per-pose sums over robots: one accumulator per (pose, lane), added
    # element-wise (vectorised, no dependency chain); the lanes are summed in
    # a fixed order once per group, so the result does not depend on chunks.
    w("                for l in range(TILE):")
    w("                    wx = buf[0, l] * wl[l]; wy = buf[1, l] * wl[l]; wz = buf[2, l] * wl[l]")
    w("                    w2 = buf[3, l] * wl[l]")
    w("                    ps[p, 0, l] += wx; ps[p, 1, l] += wy; ps[p, 2, l] += wz")
    w("                    ps[p, 3, l] += w2; ps[p, 4, l] += w2 * w2")
    w("                    ps[p, 5, l] = max(ps[p, 5, l], w2)")
    w("                if store:")
    w("                    for l in range(valid):")
    w("                        norms[t * TILE + l, p] = np.sqrt(buf[3, l])")
    w("            for l in range(valid):")
    w("                if code == 0:")
    w("                    metric[t * TILE + l] = np.sqrt(acc[l])")
    w("                elif code == 1:")
    w("                    metric[t * TILE + l] = np.sqrt(acc[l] / P)")
    w("        for p in range(P):")
    w("            a0 = 0.0; a1 = 0.0; a2 = 0.0; b2 = 0.0; b4 = 0.0; m = 0.0")
    w("            for l in range(TILE):")
    w("                a0 += ps[p, 0, l]; a1 += ps[p, 1, l]; a2 += ps[p, 2, l]")
    w("                b2 += ps[p, 3, l]; b4 += ps[p, 4, l]; m = max(m, ps[p, 5, l])")
    w("            s1[g, p, 0] = a0; s1[g, p, 1] = a1; s1[g, p, 2] = a2")
    w("            s2[g, p] = b2; s4[g, p] = b4; mx[g, p] = np.sqrt(m)")
    return "\n".join(L) + "\n"


_LOADED = {}


def specialised_kernel(types: str, tile: int, group: int, tilt: bool = False,
                       quant: tuple = ()):
    """The compiled `chain_stats` for this joint-type sequence and effects (or
    None if the cache folder cannot be written: the caller then falls back)."""
    key = (types, tile, group, bool(tilt), tuple(quant))
    if key in _LOADED:
        return _LOADED[key]
    # one thread writes and loads a kernel, the others wait for it: chunks
    # asking at once on a cold cache raced for one temporary file, and the
    # loser fell back to the generic kernel (another compile, other bits)
    with _GENERATING:
        if key not in _LOADED:
            _LOADED[key] = _load(types, tile, group, tilt, quant)
    return _LOADED[key]


_GENERATING = threading.Lock()


def _load(types, tile, group, tilt, quant):
    src = kernel_source(types, tile, group, tilt, tuple(quant))
    digest = hashlib.sha256((_VERSION + src).encode()).hexdigest()[:12]
    name = f"tolerance_chain_{types}_{digest}"
    try:
        folder = _cache_dir()
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / f"{name}.py"
        if not path.exists() or path.read_text() != src:
            tmp = path.with_suffix(f".{os.getpid()}.{threading.get_ident()}.tmp")
            tmp.write_text(src)
            os.replace(tmp, path)
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    except OSError:
        return None
    return mod.chain_stats


_M1, _M2 = np.uint64(0xBF58476D1CE4E5B9), np.uint64(0x94D049BB133111EB)


def splitmix64(z):
    """The splitmix64 finaliser on uint64 arrays (wrapping arithmetic)."""
    z = np.asarray(z, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = (z ^ (z >> np.uint64(30))) * _M1
        z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def quantisation_key(seed: int, stream: int) -> np.uint64:
    return splitmix64(np.uint64((int(seed) << 8) + int(stream)))[()]


def quantisation_errors(key, robots, n_poses, n_joints, res):
    """Encoder errors (len(robots), P, n) of the generated kernel, in numpy."""
    r = np.asarray(robots, dtype=np.uint64)[:, None, None]
    p = np.arange(n_poses, dtype=np.uint64)[None, :, None]
    j = np.arange(n_joints, dtype=np.uint64)[None, None, :]
    with np.errstate(over="ignore"):
        z = (r * np.uint64(n_poses) + p) * np.uint64(n_joints) + j + np.uint64(key)
    u = (splitmix64(z) >> np.uint64(11)).astype(np.float64) * 1.1102230246251565e-16
    return (u - 0.5) * np.asarray(res, dtype=float)
