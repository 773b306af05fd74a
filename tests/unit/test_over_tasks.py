"""`tolerance.jit.over_tasks`: tasks (blocks of simulated robots) side by side
on the shared pool, their nested row loops inline; an interrupt of the
waiting thread cancels the tasks not started and stops the running ones at
their next row range. Checked by counting ranges, not by timing."""
import threading
import time

import numpy as np
import pytest

from tolerance import jit

needs_threads = pytest.mark.skipif(jit.threads() < 2, reason="one thread: tasks run in turn")


def test_over_tasks_gives_the_tasks_results_in_order():
    def task(k):
        out = np.zeros(50)

        def kernel(a, b, out):
            out[a:b] = k * 100 + np.arange(a, b)
            assert jit.in_pool() or jit.threads() < 2
        jit.over_rows(kernel, 50, out, min_rows=1, max_rows=7)
        return out
    got = jit.over_tasks(task, range(5))
    assert [g.tolist() for g in got] == [(k * 100 + np.arange(50)).tolist() for k in range(5)]
    assert jit.over_tasks(task, []) == []


@needs_threads
def test_an_interrupt_cancels_the_waiting_tasks_and_stops_the_running_ones():
    ranges = {k: 0 for k in range(6)}
    lock = threading.Lock()
    started = threading.Barrier(2, timeout=30)

    def task(k):
        if k == 0:
            started.wait()          # task 1 is running beside this one
            raise KeyboardInterrupt

        def kernel(a, b):
            with lock:
                ranges[k] += 1
            if k == 1 and ranges[1] == 1:
                started.wait()
            time.sleep(0.01)
        jit.over_rows(kernel, 1000, min_rows=1, max_rows=1)
        return k

    with pytest.raises(KeyboardInterrupt):
        jit.over_tasks(task, range(6))
    # let a still-running task reach its next range check
    for _ in range(200):
        before = dict(ranges)
        time.sleep(0.05)
        if ranges == before:
            break
    assert ranges == before                   # nothing runs any more
    assert 1 <= ranges[1] < 1000              # stopped between two of its ranges
    # queued behind the two workers: cancelled before they started (a worker
    # freed by task 0 may have taken one of them before the cancel)
    assert sum(ranges[k] > 0 for k in range(2, 6)) <= jit.threads() - 1
    assert all(ranges[k] < 1000 for k in range(2, 6))
    # the pool is usable afterwards
    assert jit.over_tasks(lambda k: k * k, range(4)) == [0, 1, 4, 9]
