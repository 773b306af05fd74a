"""The compiled recombination of what to buy against its numpy reference."""
import numpy as np
import pytest

from tolerance import jit
from tolerance.recombine import after_norms, after_norms_numpy


def _arrays(R=37, V=23, n_s=5, k=11, seed=0):
    g = np.random.default_rng(seed)
    return (g.normal(size=(R, V, 3, n_s)) * 1e-4, g.normal(size=n_s), g.normal(size=(V, 3)) * 1e-5,
            g.normal(size=(R, k)) * 1e-3, g.normal(size=(V, 3, k)) * 1e-2,
            g.normal(size=(R, V, 3)) * 1e-6)


@pytest.mark.parametrize("with_const", [True, False])
def test_compiled_equals_numpy_reference(with_const):
    S, coef, const, theta, P, rest = _arrays()
    c = const if with_const else None
    ref = after_norms_numpy(S, coef, c, theta, P, rest)
    # and the formula written out for one robot and pose
    r, v = 5, 7
    e = S[r, v] @ coef - (const[v] if with_const else 0) - P[v] @ theta[r] + rest[r, v]
    assert ref[r, v] == pytest.approx(np.linalg.norm(e), rel=1e-14)
    np.testing.assert_allclose(after_norms(S, coef, c, theta, P, rest), ref, rtol=1e-13, atol=0)


def test_rows_do_not_depend_on_the_split(monkeypatch):
    S, coef, const, theta, P, rest = _arrays(R=300)
    whole = after_norms(S, coef, const, theta, P, rest)
    monkeypatch.setattr(jit, "threads", lambda: 1)
    one = after_norms(S, coef, const, theta, P, rest)
    part = after_norms(S[100:], coef, const, theta[100:], P, rest[100:])
    assert np.array_equal(whole, one) and np.array_equal(whole[100:], part)
