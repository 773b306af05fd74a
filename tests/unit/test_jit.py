"""The compile notice: said once when numba really compiles, not when a
kernel is already compiled (nor loaded from the cache)."""
import os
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


def test_over_rows_keeps_every_call_within_max_rows():
    seen = np.zeros(1000, dtype=int)
    sizes = []

    def kernel(a, b, out):
        sizes.append(b - a)
        out[a:b] += 1

    for min_rows in (10, 5000):                  # spread over threads, and in this thread
        seen[:] = 0
        sizes.clear()
        over_rows(kernel, 1000, seen, min_rows=min_rows, max_rows=7)
        assert np.all(seen == 1) and max(sizes) <= 7 and len(sizes) == -(-1000 // 7)


def test_an_interrupt_cancels_the_ranges_not_yet_started():
    """Range 10 of 64 (20 ms each; by then all are queued) raises a signal
    whose handler raises in the waiting thread: the ranges not yet started
    are cancelled rather than run (at exit); only those already running (one
    per thread) and the few a thread takes before the waiting thread wakes go on."""
    import signal
    import threading

    from tolerance import jit

    class Stop(BaseException):
        pass
    started = []
    lock = threading.Lock()

    def kernel(a, b):
        with lock:
            started.append(a)
        if a == 10:
            os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.02)

    def stop(signum, frame):
        raise Stop
    old = signal.signal(signal.SIGINT, stop)
    try:
        with pytest.raises(Stop):
            over_rows(kernel, 64, min_rows=1, max_rows=1)
            time.sleep(5)                        # where the signal lands when the pool is serial
    finally:
        signal.signal(signal.SIGINT, old)
    if jit._POOL is not None:                    # whatever was still queued has run by now
        jit._POOL.submit(lambda: None).result()
    assert 11 <= len(started) < 24, sorted(started)
