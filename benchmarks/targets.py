"""One measurement of issue #10's targets, run in a child process against a
checkout: ``python benchmarks/targets.py NAME`` with the checkout as the
working directory and on PYTHONPATH (so the same script times today's main
and this branch). Prints one JSON line; writes nothing.
"""
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.getcwd(), "tests"))


def best(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(min(ts)), float(np.median(ts))


def _puma():
    from helpers import puma, uniform_tolerances
    from tolerance.sampling import workspace_poses
    m = puma()
    return m, uniform_tolerances(m), workspace_poses(m.limits, 100, "sobol", seed=1)


def pinocchio_rate(m, tol, q, robots=20):
    from pinocchio_loop import pinocchio_loop
    from tolerance.sampling import draw_inputs
    d = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=robots))
    b, _ = best(lambda: pinocchio_loop(m, q, d), 3)
    return robots * q.shape[0] / b


def target_sobol(rep):
    """Sobol D = 42, N = 1024 against a forward Monte Carlo of as many model runs."""
    from tolerance.propagate import propagate
    from tolerance.sensitivity import sobol_indices
    m, tol, q = _puma()
    sobol_indices(m, tol, q, n=64, seed=1)
    runs = 1024 * (2 * tol.n_inputs + 2)
    propagate(m, tol, q, samples=2000, seed=1, accuracy=1e-3)
    s = best(lambda: sobol_indices(m, tol, q, n=1024, seed=1), rep)
    f = best(lambda: propagate(m, tol, q, samples=runs, seed=1, accuracy=1e-3), rep)
    return {"sobol_s": s[0], "forward_same_runs_s": f[0], "ratio": s[0] / f[0], "runs": runs}


def target_api(rep):
    """Batched public API (tool_position, tool_pose, error_jacobian) against
    the Pinocchio loop: sample-poses per second and the ratios."""
    from pinocchio_loop import pinocchio_jacobian_loop
    from tolerance.sampling import draw_inputs
    m, tol, q = _puma()
    ref = pinocchio_rate(m, tol, q)
    S = 20_000
    d = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=S))
    out = {"pinocchio_per_s": ref}
    for name in ("tool_position", "tool_pose"):
        f = getattr(m, name)
        f(q[None], d[:64, None])
        rate = S * q.shape[0] / best(lambda: f(q[None], d[:, None]), rep)[0]
        out[f"{name}_per_s"], out[f"{name}_x_pinocchio"] = rate, rate / ref
    dj = d[:2000]
    m.error_jacobian(q[None], dj[:64, None])
    ej = best(lambda: m.error_jacobian(q[None], dj[:, None]), rep)[0]
    out["error_jacobian_per_s"] = dj.shape[0] * q.shape[0] / ej
    out["error_jacobian_x_pinocchio"] = out["error_jacobian_per_s"] / ref
    out["error_jacobian_per_pose_us"] = ej / (dj.shape[0] * q.shape[0]) * 1e6
    # the bound: only writing an output of that size once (first touch of new
    # pages, as the method's own output), no arithmetic
    shape = (dj.shape[0], q.shape[0], 3, m.n_params)
    w = best(lambda: np.ones(shape), rep)[0]
    out["error_jacobian_output_mb"] = np.prod(shape) * 8 / 1e6
    out["error_jacobian_write_bound_x_pinocchio"] = dj.shape[0] * q.shape[0] / w / ref
    jref = 10 * q.shape[0] / best(lambda: pinocchio_jacobian_loop(m, q, dj[:10]), 3)[0]
    out["error_jacobian_x_pinocchio_jacobian"] = out["error_jacobian_per_s"] / jref
    return out


def target_identify(rep):
    """One identification and 1,000 (PUMA, 80 positions, σ 0.05 mm)."""
    from threadpoolctl import threadpool_limits
    from calibration.identify import identify, identify_population
    from helpers import puma, uniform_tolerances
    from tolerance.sampling import draw_inputs, workspace_poses
    m = puma((0.05, 0.03, 0.1))
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 80, "random", seed=1)
    d = tol.to_deltas(draw_inputs(tol, seed=1, start=0, stop=1000))
    meas = m.tool_position(q[None], d[:, None]) + \
        np.random.default_rng(0).normal(0, 5e-5, (1000, 80, 3))
    with threadpool_limits(limits=1, user_api="blas"):
        identify(m, q, meas[0])
        identify_population(m, q, meas[:8])
        one = best(lambda: identify(m, q, meas[1]), 3 * rep)[0]
        pop = best(lambda: identify_population(m, q, meas), rep)[0]
    return {"one_ms": one * 1e3, "thousand_s": pop}


def target_mc(rep):
    """End to end 1e5 robots × 100 poses with the statistics, against the Pinocchio loop."""
    from tolerance.propagate import propagate
    m, tol, q = _puma()
    ref = pinocchio_rate(m, tol, q)
    propagate(m, tol, q, samples=5000, seed=1, accuracy=1e-3)
    b = best(lambda: propagate(m, tol, q, samples=100_000, seed=1, accuracy=1e-3), rep)[0]
    return {"seconds": b, "per_s": 1e7 / b, "x_pinocchio": 1e7 / b / ref, "pinocchio_per_s": ref}


def target_calibrated_robot(rep):
    """Simulator.run on the PUMA example: cost of one calibrated robot
    (measurements, drives, identification, 1,000 validation poses)."""
    from threadpoolctl import threadpool_limits
    import tolerance
    from calibration.studies import Simulator
    d = tolerance.load_design(os.path.join(os.getcwd(), "examples/puma560.yaml"))
    sim = Simulator(d)
    base = sim.base_case()
    import dataclasses
    case = dataclasses.replace(base, select="random")
    with threadpool_limits(limits=1, user_api="blas"):
        q = sim.measurement_poses(case)
        val = sim.validation_poses(sim.cal.validation_poses)
        sim.run(base, 4, val, q_measured=q)
        R = 256
        first = best(lambda: sim.run(base, R, val, q_measured=q), 1)[0]
        again = best(lambda: sim.run(base, R, val, q_measured=q,
                                     scale=np.full(d.tolerances.n_inputs, 1.5)), 1)[0]
        Simulator(d).measurement_poses(base)          # compiled, warm
        import tempfile
        old = os.environ.get("TOLERANCE_CACHE_DIR")
        with tempfile.TemporaryDirectory() as empty:
            # the selection itself: no entry kept from an earlier run
            os.environ["TOLERANCE_CACHE_DIR"] = empty
            t0 = time.perf_counter()
            Simulator(d).measurement_poses(base)
            select = time.perf_counter() - t0
            t0 = time.perf_counter()
            Simulator(d).measurement_poses(base)       # kept (where the checkout keeps them)
            kept = time.perf_counter() - t0
        if old is None:
            os.environ.pop("TOLERANCE_CACHE_DIR")
        else:
            os.environ["TOLERANCE_CACHE_DIR"] = old
    return {"first_ms_per_robot": first / R * 1e3, "again_ms_per_robot": again / R * 1e3,
            "pose_selection_s": select, "pose_selection_kept_s": kept}


TARGETS = {"sobol": target_sobol, "api": target_api, "identify": target_identify,
           "mc": target_mc, "calibrated_robot": target_calibrated_robot}

if __name__ == "__main__":
    name, rep = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 3
    print(json.dumps(TARGETS[name](rep)))
