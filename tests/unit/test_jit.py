"""The compile notice: said once when numba really compiles, not when a
kernel is already compiled (nor loaded from the cache)."""
import time

import numpy as np
import pytest

from tolerance.jit import COMPILE_MESSAGE, HAVE_NUMBA, compile_notice, njit, over_rows

needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="numba not importable")


@needs_numba
def test_said_once_on_a_terminal_when_compiling():
    said = []

    @njit
    def total(x):
        s = 0.0
        for v in x:
            s += v
        return s

    @njit
    def twice(x):
        return 2.0 * x

    with compile_notice(said.append, terminal=True):
        total(np.ones(3))
        twice(np.ones(3))
    assert said == [COMPILE_MESSAGE]
    with compile_notice(said.append, terminal=True):
        total(np.ones(4))                        # compiled: nothing to say
    assert said == [COMPILE_MESSAGE]


@needs_numba
def test_a_pipe_hears_only_of_a_long_compile():
    said = []

    @njit
    def square(x):
        return x * x

    with compile_notice(said.append, terminal=False, after=60.0):
        square(np.ones(3))                       # far shorter than a minute
    assert said == []

    @njit
    def cube(x):
        return x * x * x

    with compile_notice(said.append, terminal=False, after=1e-4):
        cube(np.ones(3))
        time.sleep(0.05)
    assert said == [COMPILE_MESSAGE]


def test_over_rows_covers_every_row_once():
    seen = np.zeros(1000, dtype=int)

    def kernel(a, b, out):
        out[a:b] += 1

    over_rows(kernel, 1000, seen, min_rows=10)
    assert np.all(seen == 1)
