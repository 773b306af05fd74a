"""numba where it imports; the pure-numpy paths where it does not, or when
TOLERANCE_NO_NUMBA is set (to test them, or on platforms without a compiler)."""
from __future__ import annotations

import contextlib
import os
import threading

import numpy as np

try:
    if os.environ.get("TOLERANCE_NO_NUMBA"):
        raise ImportError("disabled by TOLERANCE_NO_NUMBA")
    from numba import njit, prange
    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised where numba is missing
    njit = prange = None
    HAVE_NUMBA = False

BACKENDS = ("numba", "numpy")

if HAVE_NUMBA:
    from llvmlite import ir as _ir
    from numba import types as _types
    from numba.extending import intrinsic

    @intrinsic
    def fma(typingctx, a, b, c):
        """a·b + c with one rounding (LLVM's llvm.fma.f64) in compiled code:
        a kernel that writes its multiply-adds out gets the same bits
        whatever shape LLVM gives the code (contraction under fastmath is
        LLVM's choice, and changes with the code around it)."""
        sig = _types.float64(_types.float64, _types.float64, _types.float64)

        def codegen(context, builder, signature, args):
            d = _ir.DoubleType()
            f = builder.module.declare_intrinsic("llvm.fma", [d], _ir.FunctionType(d, [d, d, d]))
            return builder.call(f, [context.cast(builder, v, t, _types.float64)
                                    for v, t in zip(args, signature.args)])
        return sig, codegen


def resolve_backend(backend: str | None) -> str:
    """The backend asked for, or numba where it is importable."""
    backend = backend or ("numba" if HAVE_NUMBA else "numpy")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend == "numba" and not HAVE_NUMBA:
        raise ValueError("backend 'numba' requested but numba is not importable")
    return backend


_POOL = None


def threads() -> int:
    """Threads the compiled row loops are spread over (numba's setting where
    it imports: NUMBA_NUM_THREADS, else the cores)."""
    if HAVE_NUMBA:
        import numba
        return max(1, int(numba.get_num_threads()))
    return max(1, os.cpu_count() or 1)


# Robot-poses per compiled call of a row kernel (one range of `over_rows`):
# about 0.1 s on a loaded core (measured on 2 cores at load 7, PUMA: the
# drives' fixed point 21–25 µs, the tool-pose chain 3–3.7 µs, the chain with
# its Jacobians 1.2–2 µs per robot-pose),
# so that an interrupt is acted on within 0.5 s: the ranges running finish,
# the pending ones are cancelled.
DEFLECT_CALL_WORK = 4096
POSES_CALL_WORK = 32768


def rows_per_call(work: int, row_cost: int) -> int:
    """Rows of `row_cost` robot-poses each that make one call of `work`."""
    return max(1, int(work) // max(1, int(row_cost)))


_WORKER = None


def _mark_worker():
    _WORKER.flag = True


class Stopped(Exception):
    """Raised in a pool worker between two ranges of an inline `over_rows`
    when the caller waiting for it is interrupted (`stopping`)."""


_STOP = threading.Event()


@contextlib.contextmanager
def stopping(futures):
    """On any BaseException in the block (an interrupt in the waiting
    thread): cancel the futures not started, make those running stop at
    their next range (`Stopped`), wait for them, re-raise. Work submitted
    to the pool whose compiled loops run inline in a worker otherwise goes
    on to its end after the signal."""
    try:
        yield
    except BaseException:
        for f in futures:
            f.cancel()
        _STOP.set()
        try:
            for f in futures:
                if not f.cancelled():
                    try:
                        f.exception()
                    except BaseException:
                        pass
        finally:
            _STOP.clear()
        raise


def pool():
    """The shared thread pool (`threads()` workers) of the serial kernels."""
    global _POOL, _WORKER
    k = threads()
    if _POOL is None or _POOL._max_workers < k:
        import threading
        from concurrent.futures import ThreadPoolExecutor
        _WORKER = _WORKER or threading.local()
        _POOL = ThreadPoolExecutor(max_workers=k, thread_name_prefix="tolerance-rows",
                                   initializer=_mark_worker)
    return _POOL


def in_pool() -> bool:
    """True in a worker of `pool()` (which then runs nested work inline:
    waiting there for queued tasks could block every worker)."""
    return _WORKER is not None and getattr(_WORKER, "flag", False)


def over_rows(kernel, n_rows: int, *args, min_rows: int = 256, max_rows: int | None = None) -> None:
    """Call ``kernel(a, b, *args)`` on consecutive row ranges covering
    0 … n_rows−1, spread over a thread pool (the kernels are serial and
    release the GIL). Each row is computed by the same code whatever the
    ranges, so results do not depend on the number of threads.

    max_rows : rows per call at most, so that one compiled call stays short
        (see DEFLECT_CALL_WORK). On an interrupt (KeyboardInterrupt or any
        BaseException raised in the waiting thread) the ranges not yet
        started are cancelled, so the process can stop without running them.
    """
    cap = max(1, n_rows) if max_rows is None else max(1, int(max_rows))
    if n_rows < 2 * min_rows and n_rows <= cap:
        # one range here (what the general path below does for it, without
        # asking numba for its threads: one robot's identification calls this
        # a few times per iteration)
        if n_rows > 0:
            kernel(0, int(n_rows), *args)
        return
    k = min(threads(), max(1, n_rows // min_rows))
    inline = k <= 1 or in_pool()
    # a few ranges per thread: a loaded core then does less of the work
    n_ranges = max(1 if inline else 4 * k, -(-n_rows // cap))
    bounds = np.linspace(0, n_rows, n_ranges + 1).astype(int)
    if inline:              # in this thread: a signal is handled between two ranges
        for a, b in zip(bounds[:-1], bounds[1:]):
            if b > a:
                if _STOP.is_set():
                    raise Stopped("stopped: the work this range belongs to was cancelled")
                kernel(int(a), int(b), *args)
        return
    futures = [pool().submit(kernel, int(a), int(b), *args)
               for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    try:
        for f in futures:
            f.result()
    except BaseException:
        for f in futures:
            f.cancel()
        raise


COMPILE_MESSAGE = ("compiling the numerical kernels for this machine and chain (once: later "
                   "runs load them from the cache) …")


@contextlib.contextmanager
def compile_notice(say, *, terminal: bool, after: float = 3.0):
    """Say ``COMPILE_MESSAGE`` once if numba compiles inside the block: at the
    first compile on a terminal, in a pipe only when compiling still goes on
    `after` seconds later (a log gets one line, and none for a short one).
    Loading a kernel from the cache is not compiling (numba's compile event
    fires on cache misses only). Timing decides what is said, never what is
    computed."""
    if not HAVE_NUMBA:
        yield
        return
    import threading
    import time
    from numba.core import event as ev
    lock = threading.Lock()
    state = {"said": False, "depth": 0, "last": 0.0, "timer": None}

    def announce(check):
        with lock:
            if state["said"] or (check and state["depth"] == 0
                                 and time.monotonic() - state["last"] > 0.5):
                return
            state["said"] = True
        say(COMPILE_MESSAGE)

    class _Listener(ev.Listener):
        def on_start(self, event):
            with lock:
                state["depth"] += 1
                first = state["timer"] is None
                if first and not terminal:
                    state["timer"] = threading.Timer(after, announce, args=(True,))
                    state["timer"].daemon = True
                    state["timer"].start()
                elif first:
                    state["timer"] = True
            if first and terminal:
                announce(False)

        def on_end(self, event):
            with lock:
                state["depth"] -= 1
                state["last"] = time.monotonic()

    try:
        with ev.install_listener("numba:compile", _Listener()):
            yield
    finally:
        t = state["timer"]
        if isinstance(t, threading.Timer):
            t.cancel()
