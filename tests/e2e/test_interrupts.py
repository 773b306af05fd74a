"""Interrupts are seen within a short compiled call: the row kernels of the
simulated calibration run in calls of a bounded number of robot-poses
(`tolerance.jit.DEFLECT_CALL_WORK`, `POSES_CALL_WORK`), the forward Monte
Carlo in chunks of about 2^19 robot-poses, and an interrupt cancels what has
not started. Checked by counting (rows per call against the budget of the
problem, calls not finished at the signal), not by timing."""
import dataclasses
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import tolerance
from tolerance.jit import DEFLECT_CALL_WORK, HAVE_NUMBA, threads

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
needs_numba = pytest.mark.skipif(not HAVE_NUMBA, reason="the row kernels are numba's")


@needs_numba
def test_calibration_kernels_run_in_calls_within_the_row_budget(monkeypatch):
    """The PUMA example's simulated calibration (its 80 measurement and 1,000
    validation poses) on 40 robots: every call of the drives' fixed point, of
    the tool-pose chain and of the chain with its Jacobians (the
    identification's at its shared configurations among them) covers at most
    budget // poses robots; and the
    figures are bit-identical to one call per dispatch (the budget unbounded)."""
    import tolerance.chain as ci
    import tolerance.deflect_near as dn
    from calibration.studies import Simulator
    from tolerance import jit

    d = tolerance.load_design(EXAMPLES / "puma560.yaml")
    calls = []

    def counted(name, kernel, poses=lambda q: q.shape[-2]):
        def k(a, b, q, *args):
            calls.append((name, a, b, poses(q)))
            kernel(a, b, q, *args)
        return k
    monkeypatch.setattr(dn, "_deflect_near_nb", counted("deflect", dn._deflect_near_nb))
    monkeypatch.setattr(ci, "_poses_rows_nb", counted("poses", ci._poses_rows_nb))
    monkeypatch.setattr(ci, "_chain_nb_rows", counted("jacobians", ci._chain_nb_rows))
    # the identification's chain at its shared configurations: a row is one
    # robot's block of JT.shape[-1] poses
    monkeypatch.setattr(ci, "_chain_lanes_nb", counted("lanes", ci._chain_lanes_nb,
                                                       lambda JT: JT.shape[-1]))

    sim = Simulator(d)
    case = dataclasses.replace(sim.base_case(), select="random")   # no pose optimisation
    q = sim.measurement_poses(case)
    val = sim.validation_poses(d.calibration.validation_poses)

    def simulate():
        # a fresh simulator: the drives' deflections it keeps are computed again
        return Simulator(d).run(case, 40, val, q_measured=q).error_after

    chunked = simulate()
    budget = {"deflect": jit.DEFLECT_CALL_WORK, "poses": jit.POSES_CALL_WORK,
              "jacobians": jit.POSES_CALL_WORK, "lanes": jit.POSES_CALL_WORK}
    for name, a, b, P in calls:
        assert b - a <= max(1, budget[name] // P), (name, a, b, P)
    # the drives' fixed point at the validation poses: 40 robots in calls of 4
    assert sum(1 for n, a, b, P in calls if n == "deflect" and P == 1000 and b - a < 40) > 1
    assert any(n == "lanes" for n, *_ in calls)
    n_chunked = len(calls)

    calls.clear()
    monkeypatch.setattr(jit, "DEFLECT_CALL_WORK", 1 << 40)
    monkeypatch.setattr(jit, "POSES_CALL_WORK", 1 << 40)
    whole = simulate()
    assert len(calls) < n_chunked
    np.testing.assert_array_equal(chunked, whole)


# A console-script run whose kernels log each call and that sends itself
# SIGINT at a chosen call: the interrupt then lands at a known phase.
_HOOK = """
import os, signal, sys, threading, time
log = open(sys.argv[1], "a", buffering=1)
when, args = sys.argv[2], sys.argv[3:]
sys.argv = ["tolerance"] + args
state = {"runs": 0, "calls": 0, "id": 0}
lock = threading.Lock()

def send():
    log.write(f"signal {time.monotonic()}\\n")
    os.kill(os.getpid(), signal.SIGINT)

def logged(kernel, armed, work):
    def k(*a, **kw):
        with lock:
            state["id"] += 1
            i = state["id"]
        log.write(f"start {i} {work(a)}\\n")
        if armed(a):
            state["calls"] += 1
            if state["calls"] == 2:             # from another thread, as a terminal's is
                threading.Timer(0.01, send).start()
        out = kernel(*a, **kw)
        log.write(f"end {i}\\n")
        return out
    return k

if when == "calibration":
    # the inverse mode's calibrated population, past the design's own robots
    import tolerance.deflect_near as dn, calibration.studies as st
    run = st.Simulator.run
    def counted_run(self, *a, **k):
        state["runs"] += 1
        return run(self, *a, **k)
    st.Simulator.run = counted_run
    dn._deflect_near_nb = logged(dn._deflect_near_nb,
                                 lambda a: state["runs"] >= 2 and a[2].shape[0] >= 1000,
                                 # robot-poses: rows a[0] … a[1]−1 of the robots at q (P, n)
                                 lambda a: (a[1] - a[0]) * a[2].shape[0])
else:
    import tolerance.propagate as tp
    tp.evaluate_chunk = logged(tp.evaluate_chunk, lambda a: True, lambda a: a[5] - a[4])
from tolerance.cli.common import main
main(args)
"""


def _interrupted_run(tmp_path, when, args):
    log = tmp_path / "calls.log"
    p = subprocess.run([sys.executable, "-c", _HOOK, str(log), when, *map(str, args)],
                       cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)
    t_exit = time.monotonic()
    events = [line.split() for line in log.read_text().splitlines()]
    kinds = [e[0] for e in events]
    assert "signal" in kinds, p.stderr
    at = kinds.index("signal")
    t_signal = float(events[at][1])
    # the calls not finished when the signal came: running then, or started after
    ended_before = {e[1] for e in events[:at] if e[0] == "end"}
    after = [int(e[2]) for e in events if e[0] == "start" and e[1] not in ended_before]
    left = sorted(x.name for x in tmp_path.iterdir() if x.name not in ("calls.log", "d.yaml"))
    return p, after, t_exit - t_signal, kinds.count("start"), left


@needs_numba
def test_sigint_in_the_inverse_modes_calibration_is_130_at_once(tmp_path):
    """SIGINT during the drives' fixed point of the inverse mode's calibrated
    population (256 robots × 1,000 validation poses a dispatch): exit 130,
    nothing written, and the work still done after the signal (the calls
    running then, and those a thread takes before the waiting thread wakes)
    is at most two calls of DEFLECT_CALL_WORK robot-poses per thread: the
    rest is cancelled."""
    d = tmp_path / "d.yaml"
    text = (EXAMPLES / "puma560.yaml").read_text()
    for old, new in {"candidates: 2000": "candidates: 200", "  robots: 200": "  robots: 16"}.items():
        assert old in text
        text = text.replace(old, new)
    d.write_text(text)
    p, after, latency, total, left = _interrupted_run(
        tmp_path, "calibration", ["analyse", d, "--samples", 256, "--json", tmp_path / "r.json",
                                  "--html", tmp_path / "r.html", "--quiet"])
    assert p.returncode == 130, p.stderr
    assert "interrupted" in p.stderr and "Traceback" not in p.stderr and "Aborted" not in p.stderr
    assert left == []
    assert sum(after) <= 2 * threads() * DEFLECT_CALL_WORK, (after, total)
    print(f"exit {latency:.2f} s after the signal, {len(after)} calls "
          f"({sum(after)} robot-poses) not finished at it")


def test_sigint_in_a_large_forward_run_stops_after_the_chunk_it_is_in(tmp_path):
    """--samples 1e6 (about 490 chunks of 2^19 robot-poses): SIGINT at the
    second chunk; the chunks queued are cancelled, exit 130, nothing written."""
    p, after, latency, total, left = _interrupted_run(
        tmp_path, "forward", ["analyse", EXAMPLES / "puma560.yaml", "--samples", 1_000_000,
                              "--no-calibration", "--json", tmp_path / "r.json",
                              "--html", tmp_path / "r.html", "--quiet"])
    assert p.returncode == 130, p.stderr
    assert "interrupted" in p.stderr and "Traceback" not in p.stderr and "Aborted" not in p.stderr
    assert left == []
    # chunks run on the pool a few ahead (propagate._local_chunks): those
    # running and those a thread takes before the waiting thread wakes, not
    # the ~490 of the run
    assert len(after) <= 2 * threads() + 1 and total < 4 * threads() + 4, (after, total)
    print(f"exit {latency:.2f} s after the signal")


def test_an_interrupt_on_a_dask_cluster_releases_its_tasks(monkeypatch, tmp_path):
    """Ctrl-C (KeyboardInterrupt, as in a library caller's process) after two
    chunks of a run on a cluster: exit 130, nothing written, and the client
    closed, so the scheduler forgets every task of the run."""
    distributed = pytest.importorskip("distributed")
    from typer.testing import CliRunner

    import tolerance.propagate as tp
    from tolerance.cli import app
    real = tp._distributed_chunks

    def interrupted(*a, **k):
        for i, st in enumerate(real(*a, **k)):
            if i == 2:
                raise KeyboardInterrupt
            yield st
    monkeypatch.setattr(tp, "_distributed_chunks", interrupted)
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        r = CliRunner().invoke(app, ["analyse", str(EXAMPLES / "puma560.yaml"), "--samples",
                                     200_000, "--no-calibration", "--scheduler",
                                     cluster.scheduler_address, "--json",
                                     str(tmp_path / "r.json"), "--quiet"])
        assert r.exit_code == 130, r.output
        assert "interrupted" in r.output and list(tmp_path.iterdir()) == []
        deadline = time.monotonic() + 30
        while cluster.scheduler.tasks and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not cluster.scheduler.tasks, list(cluster.scheduler.tasks)[:5]
        assert not cluster.scheduler.clients.keys() - {"fire-and-forget"}
