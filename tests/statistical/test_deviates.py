"""Counter-based deviates (`tolerance.deviates`) against independent references.

References: the other backend (numba against numpy, bit for bit); closed-form
moments, tail probabilities and CDFs of N(0, 1) and U(0, 1) from scipy;
the ziggurat identities of Marsaglia & Tsang; and numpy's own
`standard_normal`, reproduced from its raw words with these tables.
Keys are fixed, so the statistical bands (5 standard errors, p > 1e-4) are
deterministic: a failure is a defect, not bad luck.
"""
import math

import numpy as np
import pytest
from scipy import stats
from scipy.special import erfc

from tolerance import deviates as dv

pytestmark = pytest.mark.slow      # statistical tests; ~10 s in all

KEY = dv.stream_key(20240611, 1)
N_DIST = 4_000_000
MANT = (1 << 52) - 1
GAMMA_INV = pow(dv.GAMMA, -1, 1 << 64)


def _need_numba():
    pytest.importorskip("numba")
    if not dv.HAVE_NUMBA:
        pytest.skip("numba disabled by TOLERANCE_NO_NUMBA")


@pytest.fixture(scope="module")
def z():
    return dv.normals(KEY, 0, N_DIST // 40, 40)


def _within(count, n, p, k=5.0):
    """|count − n·p| within k binomial standard errors."""
    return abs(count - n * p) <= k * math.sqrt(n * p * (1 - p))


# -- backends and layout ---------------------------------------------------------

def test_backends_bit_identical_normals():
    """numba and numpy paths agree bit for bit on 2.1 million normals, rejection
    paths included: the tail values go through log1p, so a one-ulp difference
    of the two libms' results would show here."""
    _need_numba()
    a = dv.normals(KEY, 0, 50_000, 42, backend="numba")
    b = dv.normals(KEY, 0, 50_000, 42, backend="numpy")
    assert np.array_equal(a.view(np.uint64), b.view(np.uint64))
    assert np.count_nonzero(np.abs(a) > dv.R) > 300          # the tail path was taken


def test_backends_bit_identical_uniforms():
    _need_numba()
    a = dv.uniforms(KEY, 7, 50_007, 42, backend="numba")
    b = dv.uniforms(KEY, 7, 50_007, 42, backend="numpy")
    assert np.array_equal(a, b)


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("fun", [dv.normals, dv.uniforms])
def test_rows_do_not_depend_on_the_range_drawn(backend, fun):
    """Rows [a, b) drawn alone are rows a … b−1 of [0, N)."""
    if backend == "numba":
        _need_numba()
    full = fun(KEY, 0, 3000, 7, backend=backend)
    for a, b in [(0, 1), (3, 17), (1499, 2701), (2999, 3000), (500, 500), (0, 3000)]:
        assert np.array_equal(fun(KEY, a, b, 7, backend=backend), full[a:b]), (a, b)


def test_out_is_filled_and_returned():
    buf = np.full((10, 5), np.nan)
    assert dv.normals(KEY, 3, 13, 5, out=buf) is buf
    assert np.array_equal(buf, dv.normals(KEY, 3, 13, 5))
    with pytest.raises(ValueError):
        dv.normals(KEY, 3, 13, 5, out=np.empty((10, 6)))
    with pytest.raises(ValueError):
        dv.uniforms(KEY, 3, 13, 5, out=np.empty((5, 10)).T)


def test_arguments_are_checked_and_empty_ranges_are_empty():
    for bad in [(5, 4, 3), (-1, 4, 3), (0, 4, -1)]:
        with pytest.raises(ValueError):
            dv.normals(KEY, *bad)
        with pytest.raises(ValueError):
            dv.uniforms(KEY, *bad)
    with pytest.raises(ValueError):
        dv.normals(1 << 64, 0, 1, 1)
    with pytest.raises(ValueError):
        dv.normals(KEY, 0, 1, 1, backend="torch")
    with pytest.raises(ValueError):
        dv.stream_key(-1, 0)
    with pytest.raises(ValueError):
        dv.stream_key(0, 256)
    for backend in ["numpy"] + (["numba"] if dv.HAVE_NUMBA else []):
        assert dv.normals(KEY, 4, 4, 3, backend=backend).shape == (0, 3)
        assert dv.normals(KEY, 0, 5, 0, backend=backend).shape == (5, 0)
        assert dv.uniforms(KEY, 2, 9, 0, backend=backend).shape == (7, 0)


# -- the normal distribution -----------------------------------------------------

def test_normal_moments(z):
    """Mean, variance, skewness, excess kurtosis within 5 standard errors of
    0, 1, 0, 0 (standard errors √(1/N), √(2/N), √(6/N), √(24/N))."""
    x = z.ravel()
    n = x.size
    m = x.mean()
    c = x - m
    var = np.mean(c * c)
    skew = np.mean(c ** 3) / var ** 1.5
    kurt = np.mean(c ** 4) / var ** 2 - 3.0
    for est, ref, se in [(m, 0.0, 1.0), (var, 1.0, 2.0), (skew, 0.0, 6.0), (kurt, 0.0, 24.0)]:
        assert abs(est - ref) < 5.0 * math.sqrt(se / n), (est, ref)


def test_normal_ks(z):
    assert stats.kstest(z.ravel(), "norm").pvalue > 1e-4


def test_normal_tail_probabilities(z):
    """P(|z| > t) for t = 3, 4 and R (beyond R every draw comes from the tail
    loop) against 2·Φ(−t), and each side of R alone against Φ(−R)."""
    x = z.ravel()
    for t in (3.0, 4.0, dv.R):
        assert _within(np.count_nonzero(np.abs(x) > t), x.size, 2 * stats.norm.sf(t)), t
    assert _within(np.count_nonzero(x > dv.R), x.size, stats.norm.sf(dv.R))
    assert _within(np.count_nonzero(x < -dv.R), x.size, stats.norm.sf(dv.R))


def test_normal_tail_shape(z):
    """The ~1000 draws beyond R follow the normal conditioned on |z| > R."""
    t = np.abs(z[np.abs(z) > dv.R])
    cdf = lambda v: 1.0 - stats.norm.sf(v) / stats.norm.sf(dv.R)  # noqa: E731
    assert stats.kstest(t, cdf).pvalue > 1e-4


def test_normal_chi_square_200_bins(z):
    edges = stats.norm.ppf(np.linspace(0.0, 1.0, 201))
    counts = np.bincount(np.searchsorted(edges, z.ravel()) - 1, minlength=200)
    assert counts.size == 200
    assert stats.chisquare(counts).pvalue > 1e-4


def test_same_shape_as_numpy_standard_normal():
    """numpy's `random_standard_normal` (distributions.c), transcribed and fed
    PCG64's raw words with these tables, reproduces numpy's own draws to 1e-13:
    the tables agree with numpy's independently computed ones, and every
    accept/reject decision of 500 000 draws agrees with numpy's."""
    count = 500_000
    ref = np.random.Generator(np.random.PCG64(5)).standard_normal(count)
    words = iter(np.random.PCG64(5).random_raw(int(count * 1.1)).tolist())
    ki, wi, fi = dv.KI.tolist(), dv.WI.tolist(), dv.FI.tolist()
    u = lambda: (next(words) >> 11) * 2.0 ** -53  # noqa: E731
    out = []
    while len(out) < count:
        r = next(words)
        idx, rabs = r & 0xFF, (r >> 9) & MANT
        x = -rabs * wi[idx] if (r >> 8) & 1 else rabs * wi[idx]
        if rabs < ki[idx]:
            out.append(x)
        elif idx == 0:
            while True:
                xx = -math.log1p(-u()) / dv.R
                yy = -math.log1p(-u())
                if yy + yy > xx * xx:
                    out.append(-(dv.R + xx) if (rabs >> 8) & 1 else dv.R + xx)
                    break
        elif (fi[idx - 1] - fi[idx]) * u() + fi[idx] < math.exp(-0.5 * x * x):
            out.append(x)
    assert np.allclose(out, ref, rtol=1e-13, atol=0)


def test_ziggurat_tables_are_consistent():
    """Every layer i ≥ 1 is a rectangle [0, x_i] × [f(x_i), f(x_{i−1})] of
    area V (x_0 = 0, f(x_0) = 1: layer 1 closes the ziggurat, the test of
    R); the base strip, R·f(R) plus the tail, has area V too."""
    m = 2.0 ** 52
    ki, wi, fi, v = dv.ziggurat_tables()
    assert np.array_equal(ki, dv.KI) and np.array_equal(wi, dv.WI) and np.array_equal(fi, dv.FI)
    assert v == dv.V
    x = wi * m
    tail = math.sqrt(2 * math.pi) * stats.norm.sf(dv.R)
    assert dv.R * math.exp(-dv.R ** 2 / 2) + tail == pytest.approx(v, rel=1e-14)
    assert x[0] * fi[-1] == pytest.approx(v, rel=1e-14)        # base stretched to a rectangle
    assert v == pytest.approx(dv.V_PUBLISHED, rel=1e-11)
    areas = x[1:] * (fi[:-1] - fi[1:])
    assert np.allclose(areas, v, rtol=1e-12, atol=0), np.abs(areas / v - 1).max()
    assert fi[0] == 1.0 and fi[-1] == math.exp(-dv.R ** 2 / 2) and x[-1] == dv.R
    assert np.all(np.diff(x[1:]) > 0) and np.all(np.diff(fi) < 0)
    assert np.allclose(fi[1:], np.exp(-x[1:] ** 2 / 2), rtol=1e-15, atol=0)
    # outright acceptance: u < ki[i] ⇔ x < x_{i−1} (base: x < R; top: never)
    expect = np.concatenate([[dv.R / x[0], 0.0], x[1:-1] / x[2:]]) * m
    assert np.all(np.abs(ki.astype(float) - expect) <= 1.0)
    assert v == pytest.approx(dv.R * math.exp(-dv.R ** 2 / 2)
                              + math.sqrt(math.pi / 2) * erfc(dv.R / math.sqrt(2)), rel=1e-15)


# -- uniforms ----------------------------------------------------------------------

def test_uniform_range_moments_and_ks():
    """Strictly inside (0, 1) and on the 2^-52 grid of cell midpoints; mean,
    variance within 5 standard errors of 1/2, 1/12 (se √(1/12N), √(1/180N));
    KS against U(0, 1)."""
    u = dv.uniforms(KEY, 0, 50_000, 40).ravel()
    n = u.size
    assert u.min() > 0.0 and u.max() < 1.0
    k = u * 2.0 ** 52 - 0.5
    assert np.array_equal(k, np.floor(k))
    assert abs(u.mean() - 0.5) < 5 * math.sqrt(1 / 12 / n)
    assert abs(np.mean((u - 0.5) ** 2) - 1 / 12) < 5 * math.sqrt(1 / 180 / n)
    assert stats.kstest(u, "uniform").pvalue > 1e-4


# -- independence ----------------------------------------------------------------

def _corr(a, b):
    return np.corrcoef(a.ravel(), b.ravel())[0, 1]


def test_neighbours_are_uncorrelated(z):
    """Adjacent columns, adjacent rows and consecutive counters (the row
    wrap included), in the values and in their squares: |ρ| < 5/√N."""
    flat = z.ravel()
    pairs = [(z[:, :-1], z[:, 1:]), (z[:-1], z[1:]), (flat[:-1], flat[1:])]
    for a, b in pairs:
        assert abs(_corr(a, b)) < 5 / math.sqrt(a.size)
        assert abs(_corr(a * a, b * b)) < 5 / math.sqrt(a.size)


def test_streams_are_uncorrelated():
    """Other streams of the seed, the same stream of neighbouring seeds."""
    base = dv.normals(dv.stream_key(7, 3), 0, 20_000, 50)
    lim = 5 / math.sqrt(base.size)
    for seed, stream in [(7, 4), (7, 2), (8, 3), (6, 3), (7 + (1 << 56), 3)]:
        other = dv.normals(dv.stream_key(seed, stream), 0, 20_000, 50)
        assert abs(_corr(base, other)) < lim, (seed, stream)
    u0 = dv.uniforms(dv.stream_key(7, 3), 0, 20_000, 50)
    u1 = dv.uniforms(dv.stream_key(7, 4), 0, 20_000, 50)
    assert abs(_corr(u0, u1)) < lim


def test_stream_keys_are_distinct_and_far_apart():
    """Keys over 200 seeds (small, near 2^32, 2^56 and 2^63) × 256 streams are
    distinct 64-bit values; and within a seed the 256 streams start at least
    2^32 draws apart on the SplitMix64 sequence (position = key·γ⁻¹ mod 2^64),
    so no stream runs into another's draws."""
    seeds = (list(range(50)) + [(1 << 32) + s for s in range(-25, 25)]
             + [(1 << 56) + s for s in range(-25, 25)] + [(1 << 63) - 1 - s for s in range(50)])
    keys = [[dv.stream_key(s, t) for t in range(256)] for s in seeds]
    flat = [k for row in keys for k in row]
    assert len(set(flat)) == len(flat)
    assert all(0 <= k < 1 << 64 for k in flat)
    for row in keys:
        pos = sorted(k * GAMMA_INV % (1 << 64) for k in row)
        gaps = [b - a for a, b in zip(pos, pos[1:])] + [pos[0] + (1 << 64) - pos[-1]]
        assert min(gaps) > 1 << 32
