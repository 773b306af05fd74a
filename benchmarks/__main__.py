"""Benchmarks (issue #5): `python -m benchmarks [--quick]`.

Speeds are sample-poses per second (robots × poses / wall time), min and
median of repeats, and ratios to the plain Pinocchio loop measured in the
same run (this machine is shared and noisy: compare ratios, not seconds).
"""
import argparse
import os
import platform
import resource
import subprocess
import sys
import time

import numpy as np

from tolerance.kernels import HAVE_NUMBA, ChainKernel
from tolerance.propagate import propagate
from tolerance.sampling import draw_inputs, workspace_poses

from .pinocchio_loop import pinocchio_loop

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from helpers import puma, uniform_tolerances  # noqa: E402


def timed(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return np.array(ts)


def row(name, work, ts, ref_rate=None, mem=""):
    best, med = work / ts.min(), work / np.median(ts)
    ratio = f"{best / ref_rate:8.0f}×" if ref_rate else "        "
    print(f"{name:<44} {best:12.3e} {med:12.3e} {ratio}  {mem}")
    return best


def peak_rss_run(code):
    """Peak resident memory [MiB] of a child Python process running code."""
    out = subprocess.run([sys.executable, "-c", code + "\nimport resource;"
                          "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"],
                         capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONPATH": os.getcwd()})
    return int(out.stdout.split()[-1]) / 1024.0


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m benchmarks")
    ap.add_argument("--quick", action="store_true", help="fewer repeats, no memory run")
    args = ap.parse_args(argv)
    rep = 3 if args.quick else 5
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}, numba {'yes' if HAVE_NUMBA else 'no'}")
    m = puma()
    tol = uniform_tolerances(m)
    P = 100
    q = workspace_poses(m.limits, P, "sobol", seed=1)

    print(f"{'method (PUMA, 42 parameters, 100 poses)':<44} {'best /s':>12} {'median /s':>12} {'ratio':>9}")
    d_pin = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=20))
    ref = row("pinocchio loop (20 robots)", 20 * P, timed(lambda: pinocchio_loop(m, q, d_pin), rep))
    S = 2000
    d = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=S))
    row("numpy stacked (model.positions)", S * P, timed(lambda: m.positions(q, d), rep), ref)
    for backend in (["numpy"] + (["numba"] if HAVE_NUMBA else [])):
        k = ChainKernel(m, backend=backend)
        k.evaluate(q, d[:300], "max")     # compile / warm up
        SS = 100_000 if backend == "numba" else 5000
        dd = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=SS))
        row(f"exact kernel + reductions ({backend})", SS * P,
            timed(lambda: k.evaluate(q, dd, "max"), rep), ref)
    J = m.error_jacobian(q).reshape(3 * P, -1)
    dd = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=100_000))
    row("linearised GEMM (S×n)@(n×3P), no reduction", 100_000 * P, timed(lambda: dd @ J.T, rep), ref)
    ts = timed(lambda: propagate(m, tol, q, samples=100_000, seed=1, accuracy=1e-3), rep)
    row("end to end: propagate 100,000 × 100", 100_000 * P, ts, ref)
    print(f"  end-to-end wall: best {ts.min():.3f} s, median {np.median(ts):.3f} s")
    if not args.quick:
        code = ("import sys; sys.path.insert(0,'tests'); from helpers import puma, uniform_tolerances;"
                "from tolerance.propagate import propagate; from tolerance.sampling import workspace_poses;"
                "m=puma(); t=uniform_tolerances(m); q=workspace_poses(m.limits,100,'sobol',seed=1);"
                "propagate(m,t,q,samples=1_000_000,seed=1,accuracy=1e-3)")
        t0 = time.perf_counter()
        mib = peak_rss_run(code)
        print(f"1,000,000 robots × 100 poses: peak RSS {mib:.0f} MiB, wall {time.perf_counter() - t0:.1f} s "
              f"(process start and imports included)")


if __name__ == "__main__":
    main()
