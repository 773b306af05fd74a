"""Counter-based standard normal and uniform deviates.

Deviate (i, j) of a stream is a pure function of (key, i, j): its 64-bit
word is the SplitMix64 output mix(key + (i·n + j + 1)·γ), i.e. term i·n + j
of the SplitMix64 sequence started at `key` (which passes BigCrush). A
population is therefore identical whatever the chunk, thread or worker that
draws it, and the rows can be drawn in parallel — numpy's generators are
serial, and their normal draw was the largest single cost of the hot path.

Normals come from a 256-layer ziggurat in the shape of numpy's
`random_standard_normal`; the words that fail the outright test (≈1.5 %)
draw their extra words from the SplitMix64 sub-sequence started at the
rejected word, so they too depend on (key, i, j) only. Two small departures
from numpy: a tail draw takes its sign from the word's sign bit (numpy
reuses bit 17; either is independent of the tail's uniforms) and divides by
R where numpy multiplies by a rounded 1/R.

Two backends give bit-identical arrays: numba (parallel over rows) and
numpy. The rejection path needs exp and log1p: both backends call the C
library's (numba's scalar np.exp/np.log1p, and `math` in the numpy path),
because numpy's own SIMD exp/log1p differ from it in the last bit for a few
per cent of arguments.
"""
from __future__ import annotations

import math
import operator

import numpy as np

from .jit import HAVE_NUMBA, njit, over_rows, resolve_backend

R = 3.6541528853610088          # start of the normal tail (256 layers)
V_PUBLISHED = 4.92867323399e-3  # area per layer as usually quoted for R
MASK64 = (1 << 64) - 1
GAMMA = 0x9E3779B97F4A7C15      # SplitMix64 increment (odd: a full period)
MIX1, MIX2 = 0xBF58476D1CE4E5B9, 0x94D049BB133111EB
BLOCK = 4096                    # elements per parallel task: 32 kB of output
_CHUNK = 1 << 13                # elements per numpy pass: 64 kB temporaries, in cache
                                # and under malloc's mmap threshold (no page faults)
_TWO_M52 = 2.0 ** -52
_TWO_M53 = 2.0 ** -53


def ziggurat_tables(r: float = R, layers: int = 256, bits: int = 52):
    """(ki, wi, fi, v) of the normal ziggurat, from Marsaglia & Tsang (2000),
    "The Ziggurat Method for Generating Random Variables", J. Stat. Softw.
    5(8), in numpy's indexing.

    f(x) = exp(−x²/2); x_{L−1} = r and x_{i−1} solves
    x_i·(f(x_{i−1}) − f(x_i)) = v, so every layer has area v; x_0 = 0 closes
    the top (the test of r). v is the base strip's area r·f(r) + ∫_r^∞ f:
    the quoted 4.92867323399e-3 is that to 11 digits, which would leave the
    top layer's area off by 1e-9. Layer 0 is the base strip stretched to a
    rectangle of width v/f(r). For a word's 52-bit mantissa u·2^bits:
    x = u·wi[i], accepted outright if u < ki[i] (x below x_{i−1}, or below r
    in the base), and fi[i] = f(x_i) with fi[0] = 1 bounds the wedge.
    """
    m = 2.0 ** bits
    f = lambda x: math.exp(-0.5 * x * x)  # noqa: E731
    v = r * f(r) + math.sqrt(0.5 * math.pi) * math.erfc(r / math.sqrt(2.0))
    x = np.empty(layers)                  # x[i] = x_i; x[0] = 0 is never solved for
    x[0], x[-1] = 0.0, r
    for i in range(layers - 1, 1, -1):
        x[i - 1] = math.sqrt(-2.0 * math.log(v / x[i] + f(x[i])))
    ki = np.empty(layers, dtype=np.uint64)
    ki[0] = int(r * f(r) / v * m)
    ki[1:] = [int(x[i - 1] / x[i] * m) for i in range(1, layers)]
    wi = x / m
    wi[0] = v / f(r) / m
    fi = np.array([1.0] + [f(t) for t in x[1:]])
    return ki, wi, fi, v


KI, WI, FI, V = ziggurat_tables()
KI_S = KI.astype(np.int64)     # values < 2^52: signed compares vectorise better


def _mix(z: int) -> int:
    """The splitmix64 finaliser on a python int (wrapping to 64 bits)."""
    z &= MASK64
    z = ((z ^ (z >> 30)) * MIX1) & MASK64
    z = ((z ^ (z >> 27)) * MIX2) & MASK64
    return z ^ (z >> 31)


def stream_key(seed: int, stream: int) -> int:
    """The 64-bit key of one stream of one seed. Both mixes are bijections,
    so keys of one seed differ between streams and keys of one stream
    differ between seeds; other collisions have odds ~2^-64 a pair."""
    seed, stream = operator.index(seed), operator.index(stream)
    if not 0 <= seed < 1 << 63:
        raise ValueError(f"seed must be in [0, 2^63), got {seed}")
    if not 0 <= stream < 256:
        raise ValueError(f"stream must be in [0, 256), got {stream}")
    return _mix(_mix(seed) + stream * GAMMA)


def _setup(key, start, stop, n, backend, out):
    """Checked arguments, the output and the counter base: element f of the
    flattened output has word mix(base + (f + 1)·γ)."""
    key, start, stop, n = (operator.index(a) for a in (key, start, stop, n))
    if not 0 <= key <= MASK64:
        raise ValueError(f"key must be in [0, 2^64), got {key}")
    if not 0 <= start <= stop:
        raise ValueError(f"need 0 ≤ start ≤ stop, got {start}, {stop}")
    if n < 0:
        raise ValueError(f"need n ≥ 0, got {n}")
    if out is None:
        out = np.empty((stop - start, n))
    elif (not isinstance(out, np.ndarray) or out.shape != (stop - start, n)
          or out.dtype != np.float64 or not out.flags.c_contiguous or not out.flags.writeable):
        raise ValueError(f"out must be a writeable C-contiguous float64 array of shape "
                         f"{(stop - start, n)}")
    base = (key + start * n * GAMMA) & MASK64
    return out, np.uint64(base), resolve_backend(backend)


def normals(key: int, start: int, stop: int, n: int, *, backend: str | None = None,
            out: np.ndarray | None = None) -> np.ndarray:
    """Standard normal deviates of rows start … stop−1 of the stream `key`,
    shape (stop − start, n): element (r, j) belongs to row start + r.
    `out` (optional) is filled and returned: reusing a buffer saves the
    first-touch page faults of a fresh one, about as much as the draw."""
    out, base, backend = _setup(key, start, stop, n, backend, out)
    if out.size:
        flat = out.reshape(-1)
        if backend == "numba":
            over_rows(_normals_nb, -(-flat.size // BLOCK), base, flat, KI_S, WI, FI, min_rows=8)
        else:
            _normals_np(base, flat)
    return out


def uniforms(key: int, start: int, stop: int, n: int, *, backend: str | None = None,
             out: np.ndarray | None = None) -> np.ndarray:
    """Uniform deviates on (0, 1), laid out as `normals`. u = (k + ½)·2^-52
    for the word's top 52 bits k: the cell midpoints, all exact, so neither
    0 nor 1 can occur (with 53 bits, k + ½ is not a double above ½ and the
    top word would round to 1)."""
    out, base, backend = _setup(key, start, stop, n, backend, out)
    if out.size:
        flat = out.reshape(-1)
        if backend == "numba":
            over_rows(_uniforms_nb, -(-flat.size // BLOCK), base, flat, min_rows=8)
        else:
            _uniforms_np(base, flat)
    return out


# -- numpy backend ----------------------------------------------------------------
_G = np.uint64(GAMMA)
_M1, _M2 = np.uint64(MIX1), np.uint64(MIX2)
_S8, _S9, _S11, _S12 = (np.uint64(s) for s in (8, 9, 11, 12))
_S27, _S30, _S31 = np.uint64(27), np.uint64(30), np.uint64(31)
_S63, _FF, _ONE = np.uint64(63), np.uint64(0xFF), np.uint64(1)
_MANT = np.uint64((1 << 52) - 1)


def _mix_np(z):
    with np.errstate(over="ignore"):
        z = (z ^ (z >> _S30)) * _M1
        z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def _words_np(base, lo, hi):
    with np.errstate(over="ignore"):
        return _mix_np(base + np.arange(lo + 1, hi + 1, dtype=np.uint64) * _G)


def _layer_np(w):
    """Layer, candidate x and outright acceptance of words w. int64 views
    rather than conversions: numpy converts uint64 to float without SIMD."""
    idx = (w & _FF).view(np.int64)
    rabs = ((w >> _S9) & _MANT).view(np.int64)
    x = rabs.astype(np.float64)
    x *= WI.take(idx)
    sign = (w >> _S8) & _ONE       # into the sign bit of x ≥ 0: as x = −x
    sign <<= _S63
    xbits = x.view(np.uint64)
    xbits |= sign
    return idx, x, rabs < KI_S.take(idx)


def _next_np(s):
    """Advance SplitMix64 states s in place; their next words."""
    with np.errstate(over="ignore"):
        s += _G
    return _mix_np(s)


def _libm(fun, t):
    # numpy's own SIMD exp/log1p differ from libm's (which numba calls) in the
    # last bit for a few per cent of arguments: go through the C library.
    return np.fromiter((fun(a) for a in t.tolist()), dtype=np.float64, count=t.size)


def _tail_np(s, neg):
    """The tail beyond R for the states s of words that chose the base strip;
    a short python loop, as only ~2.6e-4 of draws come here."""
    out = np.empty(s.size)
    for k, (z, minus) in enumerate(zip(s.tolist(), neg.tolist())):
        while True:
            z = (z + GAMMA) & MASK64
            u1 = (_mix(z) >> 11) * _TWO_M53
            z = (z + GAMMA) & MASK64
            u2 = (_mix(z) >> 11) * _TWO_M53
            xx = -math.log1p(-u1) / R
            yy = -math.log1p(-u2)
            if yy + yy > xx * xx:
                out[k] = -(R + xx) if minus else R + xx
                break
    return out


def _rejected_np(w):
    """Normals of words w that failed the outright test: numpy's loop
    (tail, wedge, fresh word), run on all of them at once; each word's
    extra words come from the SplitMix64 sequence started at it."""
    out = np.empty(w.size)
    todo = np.arange(w.size)
    s, r = w.copy(), w.copy()
    while todo.size:
        idx, x, ok = _layer_np(r)
        out[todo[ok]] = x[ok]
        tail = ~ok & (idx == 0)
        if tail.any():
            out[todo[tail]] = _tail_np(s[tail], ((r[tail] >> _S8) & _ONE).astype(bool))
        wedge = ~ok & (idx != 0)
        todo, s, idx, x = todo[wedge], s[wedge], idx[wedge], x[wedge]
        u = (_next_np(s) >> _S11).astype(np.float64) * _TWO_M53
        under = (FI[idx - 1] - FI[idx]) * u + FI[idx] < _libm(math.exp, -0.5 * x * x)
        out[todo[under]] = x[under]
        todo, s = todo[~under], s[~under]
        r = _next_np(s)
    return out


def _normals_np(base, flat):
    # Small chunks keep the temporaries in cache and below malloc's mmap
    # threshold; the rejections of all chunks go through one python loop.
    where, words = [], []
    for lo in range(0, flat.size, _CHUNK):
        hi = min(lo + _CHUNK, flat.size)
        w = _words_np(base, lo, hi)
        _, x, ok = _layer_np(w)
        flat[lo:hi] = x
        bad = np.flatnonzero(~ok)
        where.append(bad + lo)
        words.append(w[bad])
    where = np.concatenate(where)
    flat[where] = _rejected_np(np.concatenate(words))


def _uniforms_np(base, flat):
    for lo in range(0, flat.size, _CHUNK):
        hi = min(lo + _CHUNK, flat.size)
        k = (_words_np(base, lo, hi) >> _S12).astype(np.float64)
        flat[lo:hi] = (k + 0.5) * _TWO_M52


# -- numba backend ----------------------------------------------------------------
if HAVE_NUMBA:
    @njit(cache=True, nogil=True)
    def _mix_nb(z):
        z = (z ^ (z >> _S30)) * _M1
        z = (z ^ (z >> _S27)) * _M2
        return z ^ (z >> _S31)

    @njit(cache=True, nogil=True)
    def _rejected_nb(w, ki, wi, fi):
        """Normal of a word w that failed the outright test: numpy's loop,
        extra words from the SplitMix64 sequence started at w."""
        s = w
        r = w
        while True:
            idx = np.intp(r & _FF)
            rabs = np.int64((r >> _S9) & _MANT)
            x = np.float64(rabs) * wi[idx]
            neg = np.int64((r >> _S8) & _ONE) == 1
            if neg:
                x = -x
            if rabs < ki[idx]:
                return x
            if idx == 0:
                while True:
                    s += _G
                    u1 = np.float64(np.int64(_mix_nb(s) >> _S11)) * _TWO_M53
                    s += _G
                    u2 = np.float64(np.int64(_mix_nb(s) >> _S11)) * _TWO_M53
                    xx = -np.log1p(-u1) / R
                    yy = -np.log1p(-u2)
                    if yy + yy > xx * xx:
                        return -(R + xx) if neg else R + xx
            s += _G
            u = np.float64(np.int64(_mix_nb(s) >> _S11)) * _TWO_M53
            if (fi[idx - 1] - fi[idx]) * u + fi[idx] < np.exp(-0.5 * x * x):
                return x
            s += _G
            r = _mix_nb(s)

    @njit(cache=True, nogil=True)
    def _normals_nb(b0, b1, base, flat, ki, wi, fi):
        """Fill flat[f] with the normal of word mix(base + (f + 1)·γ): rows
        are contiguous, so blocks b0 … b1−1 of BLOCK elements of the flattened
        output (spread over a thread pool by `over_rows`) are runs of rows. One scalar pass
        with a branch to the rejection path: a vectorised pass that marks
        rejections and a second pass for them measured slower (the gathers
        and the re-scan cost more than the well-predicted branch)."""
        size = flat.size
        for b in range(b0, b1):
            lo = b * BLOCK
            c = base + np.uint64(lo) * _G
            for f in range(lo, min(lo + BLOCK, size)):
                c += _G
                w = _mix_nb(c)
                idx = np.intp(w & _FF)
                rabs = np.int64((w >> _S9) & _MANT)
                x = np.float64(rabs) * wi[idx]
                if (w >> _S8) & _ONE:
                    x = -x
                if rabs < ki[idx]:
                    flat[f] = x
                else:
                    flat[f] = _rejected_nb(w, ki, wi, fi)

    @njit(cache=True, nogil=True)
    def _uniforms_nb(b0, b1, base, flat):
        size = flat.size
        for b in range(b0, b1):
            lo = b * BLOCK
            hi = min(lo + BLOCK, size)
            for f in range(lo, hi):
                k = np.int64(_mix_nb(base + np.uint64(f + 1) * _G) >> _S12)
                flat[f] = (np.float64(k) + 0.5) * _TWO_M52
