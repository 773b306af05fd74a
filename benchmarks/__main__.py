"""Benchmarks (issues #5, #10): `python -m benchmarks [--quick] [--targets-only] [--cold]`.

First issue #10's targets, each measured on today's main (BEFORE, unpacked by
`git archive` into a temporary folder) and on this checkout, in the same run,
in child processes; then the kernels' detail rows. Speeds are sample-poses
per second (robots × poses / wall time), min and median of repeats, and
ratios to the plain Pinocchio loop measured in the same run (this machine is
shared and noisy: compare ratios, not seconds). Nothing is written into the
tracked tree: numba's cache of each checkout goes to a folder of its own
under the user's cache, the CLI writes no files here.
"""
import argparse
import os
import platform
import subprocess
import sys
import time

import numpy as np

from tolerance.kernels import HAVE_NUMBA, ChainKernel
from tolerance.propagate import propagate
from tolerance.sampling import draw_inputs, workspace_poses

from .pinocchio_loop import pinocchio_loop

BEFORE = "f2c45d3"    # main when the chain-engine work of issue #10 began (--before main,f2c45d3: both)

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from helpers import puma, uniform_tolerances  # noqa: E402


def timed(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return np.array(ts)


def peak_mib(fn):
    """Peak of memory allocated through Python and numpy during one call [MiB]
    (tracemalloc; scratch arrays inside compiled kernels are not counted)."""
    import tracemalloc
    tracemalloc.start()
    try:
        fn()
        return tracemalloc.get_traced_memory()[1] / 2**20
    finally:
        tracemalloc.stop()


def row(name, work, fn, repeats, ref_rate=None):
    ts = timed(fn, repeats)
    mem = peak_mib(fn)
    best, med = work / ts.min(), work / np.median(ts)
    ratio = f"{best / ref_rate:8.0f}×" if ref_rate else "        "
    print(f"{name:<44} {best:12.3e} {med:12.3e} {ratio} {mem:9.1f}")
    return best, ts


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
    ap.add_argument("--targets-only", action="store_true", help="only issue #10's before/after table")
    ap.add_argument("--cold", action="store_true", help="also the first runs after install (minutes)")
    ap.add_argument("--no-cli", action="store_true", help="leave out the command-line runs (minutes each)")
    ap.add_argument("--before", default=BEFORE, help="commits measured as 'before', comma-separated (default: main when #10 began)")
    ap.add_argument("--rows", default="", help="only these targets.py rows, comma-separated (e.g. api,mc; implies --targets-only --no-cli)")
    args = ap.parse_args(argv)
    rep = 3 if args.quick else 5
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}, numba {'yes' if HAVE_NUMBA else 'no'}")
    from .compare import targets_table
    only = tuple(r for r in args.rows.split(",") if r) or None
    targets_table(args.before, quick=args.quick, cold=args.cold and not only,
                  cli=not (args.no_cli or only), only=only)
    if args.targets_only or only:
        return
    m = puma()
    tol = uniform_tolerances(m)
    P = 100
    q = workspace_poses(m.limits, P, "sobol", seed=1)

    print(f"{'method (PUMA, 42 parameters, 100 poses)':<44} {'best /s':>12} {'median /s':>12} "
          f"{'ratio':>9} {'peak MiB':>9}")
    d_pin = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=20))
    ref, _ = row("pinocchio loop (20 robots)", 20 * P, lambda: pinocchio_loop(m, q, d_pin), rep)
    S = 2000
    d = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=S))
    row("numpy stacked (model.positions)", S * P, lambda: m.positions(q, d), rep, ref)
    SA = 20_000
    da = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=SA))
    for name in ("tool_position", "tool_pose"):
        f = getattr(m, name)
        f(q[None], da[:64, None])
        row(f"public {name} ({SA:,} × {P})", SA * P, lambda: f(q[None], da[:, None]), rep, ref)
    row(f"public error_jacobian (2,000 × {P})", 2000 * P,
        lambda: m.error_jacobian(q[None], da[:2000, None]), rep, ref)
    for backend in (["numpy"] + (["numba"] if HAVE_NUMBA else [])):
        k = ChainKernel(m, backend=backend)
        k.evaluate(q, d[:300], "max")     # compile / warm up
        SS = 100_000 if backend == "numba" else 5000
        dd = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=SS))
        row(f"exact kernel + reductions ({backend})", SS * P,
            lambda: k.evaluate(q, dd, "max"), rep, ref)
    J = m.error_jacobian(q).reshape(3 * P, -1)
    dd = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=100_000))
    row("linearised GEMM (S×n)@(n×3P), no reduction", 100_000 * P, lambda: dd @ J.T, rep, ref)
    run = lambda: propagate(m, tol, q, samples=100_000, seed=1, accuracy=1e-3)
    _, ts = row("end to end: propagate 100,000 × 100", 100_000 * P, run, rep, ref)
    print(f"  end-to-end wall: best {ts.min():.3f} s, median {np.median(ts):.3f} s")
    # -- Sobol, calibration, the CLI ------------------------------------------
    from tolerance.sensitivity import sobol_indices
    sobol_indices(m, tol, q, n=64, seed=1)                 # warm up
    ts, parts = [], None
    for _ in range(rep):
        t0 = time.perf_counter()
        r = sobol_indices(m, tol, q, n=1024, seed=1)
        ts.append(time.perf_counter() - t0)
        parts = r.timing
    print(f"Sobol D=42, N=1024 ({r.n_evaluations} model runs), 100 poses: best {min(ts):.3f} s, "
          f"median {np.median(ts):.3f} s (last: sampling {parts.sampling:.3f}, evaluation "
          f"{parts.evaluation:.3f}, analysis {parts.analysis:.3f} s)")
    calibration_timings(rep)
    inverse_timings()
    cli_timings()
    if not args.quick:
        scaling()
        code = ("import sys; sys.path.insert(0,'tests'); from helpers import puma, uniform_tolerances;"
                "from tolerance.propagate import propagate; from tolerance.sampling import workspace_poses;"
                "m=puma(); t=uniform_tolerances(m); q=workspace_poses(m.limits,100,'sobol',seed=1);"
                "propagate(m,t,q,samples=1_000_000,seed=1,accuracy=1e-3)")
        t0 = time.perf_counter()
        mib = peak_rss_run(code)
        print(f"1,000,000 robots × 100 poses: peak RSS {mib:.0f} MiB, wall {time.perf_counter() - t0:.1f} s "
              f"(process start and imports included)")


def calibration_timings(rep):
    from threadpoolctl import threadpool_limits
    from calibration.identify import identify, identify_population
    m = puma((0.05, 0.03, 0.1))
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 80, "random", seed=1)
    d = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=1000))
    meas = m.tool_position(q[None], d[:, None]) + np.random.default_rng(0).normal(0, 5e-5, (1000, 80, 3))
    with threadpool_limits(limits=1, user_api="blas"):
        identify(m, q, meas[0])
        one = timed(lambda: identify(m, q, meas[1]), 3 * rep)
        pop = timed(lambda: identify_population(m, q, meas), rep)
    print(f"identification, PUMA, 80 positions, σ 0.05 mm: one robot best {one.min() * 1e3:.2f} ms, "
          f"median {np.median(one) * 1e3:.2f} ms; 1,000 robots best {pop.min():.3f} s, "
          f"median {np.median(pop):.3f} s (BLAS on one thread)")


def inverse_timings():
    """The inverse mode on the PUMA example: calibration of its 200 robots,
    the rigid run, the loosening check, each step's share (one run)."""
    import tolerance
    from tolerance.decisions import calibration_and_decisions
    d = tolerance.load_design(os.path.join(os.getcwd(), "examples/puma560.yaml"))
    marks = []
    t0 = time.perf_counter()
    calibration_and_decisions(d, progress=lambda step: marks.append((step, time.perf_counter())))
    total = time.perf_counter() - t0
    steps = [(a[0], b[1] - a[1]) for a, b in zip(marks, marks[1:] + [("end", t0 + total)])]
    print(f"inverse mode, PUMA example (200 robots, 1,000 validation poses, with the "
          f"calibration block): {total:.1f} s — " +
          ", ".join(f"{name} {dt:.1f} s" for name, dt in steps))


def cli_timings():
    cmd = [sys.executable, "-m", "tolerance.cli", "analyse", "examples/puma560.yaml", "--quiet"]
    env = {**os.environ, "PYTHONPATH": os.getcwd()}
    ts = []
    for _ in range(3):
        t0 = time.perf_counter()
        subprocess.run(cmd, env=env, capture_output=True)
        ts.append(time.perf_counter() - t0)
    print(f"`tolerance analyse examples/puma560.yaml` (10,000 robots × 256 poses, start-up "
          f"included, caches warm): best {min(ts):.2f} s, median {np.median(ts):.2f} s")


def scaling(path=None):
    """Time per robot-pose against robots × poses and against the number of joints."""
    from tolerance.kinematics import KinematicModel
    rows = []
    for n in (2, 4, 6, 8, 10):
        mk = KinematicModel.from_dh(np.full(n, 0.1), np.full(n, 0.3), np.full(n, np.pi / 2))
        tk = uniform_tolerances(mk)
        qk = workspace_poses(mk.limits, 100, "sobol", seed=1)
        k = ChainKernel(mk)
        for S in (5_000, 20_000, 80_000):
            dk = tk.to_deltas(draw_inputs(tk, seed=1, start=0, stop=S))
            k.evaluate(qk, dk[:64])
            t = timed(lambda: k.evaluate(qk, dk, "max"), 7).min()
            rows.append((n, S * 100, t))
    rows = np.array(rows)
    six = rows[rows[:, 0] == 6]
    slope_sp = np.polyfit(six[:, 1], six[:, 2], 1)[0]
    big = rows[rows[:, 1] == 8_000_000]
    slope_n = np.polyfit(big[:, 0], big[:, 2] / big[:, 1], 1)[0]
    print(f"scaling: 6 joints {slope_sp * 1e9:.2f} ns per robot-pose (linear fit over 0.5–8 M); "
          f"{slope_n * 1e9:.3f} ns per robot-pose per joint (fit over 2–10 joints)")
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
        for n in np.unique(rows[:, 0]):
            r = rows[rows[:, 0] == n]
            ax[0].plot(r[:, 1] / 1e6, r[:, 2], "o-", label=f"{int(n)} joints")
        ax[0].set_xlabel("robots × poses [millions]")
        ax[0].set_ylabel("wall time [s]")
        ax[0].legend(fontsize=7)
        ax[1].plot(big[:, 0], big[:, 2] / big[:, 1] * 1e9, "o-")
        ax[1].set_xlabel("joints")
        ax[1].set_ylabel("ns per robot-pose (8 M robot-poses)")
        fig.tight_layout()
        if path is None:       # never into the tracked tree
            import tempfile
            path = os.path.join(tempfile.gettempdir(), "tolerance-scaling.png")
        fig.savefig(path, dpi=100)
        print(f"  plot: {path}")
    except Exception as e:  # noqa: BLE001 - the plot is a by-product
        print(f"  (no plot: {e})")


if __name__ == "__main__":
    main()
