"""A Dask cluster gives the same numbers as a local run."""
import numpy as np
import pytest

from helpers import puma, uniform_tolerances
from tolerance.propagate import propagate
from tolerance.sampling import workspace_poses

distributed = pytest.importorskip("distributed")


def test_local_cluster_reproduces_the_local_run_bit_for_bit():
    m = puma()
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 20, "sobol", seed=1)
    kw = dict(samples=1800, seed=6, metric="max", accuracy=3e-4, chunk=512)
    local = propagate(m, tol, q, **kw)
    with distributed.Client(processes=False, n_workers=2, threads_per_worker=1,
                            dashboard_address=None) as client:
        remote = propagate(m, tol, q, client=client, **kw)
    np.testing.assert_array_equal(local.metric_per_robot, remote.metric_per_robot)
    np.testing.assert_array_equal(local.pose_map.mean_square, remote.pose_map.mean_square)
    assert local.p99_73 == remote.p99_73 and local.yield_fraction == remote.yield_fraction


def test_cli_runs_on_a_scheduler_and_matches_the_local_run(tmp_path):
    import json
    from pathlib import Path
    from typer.testing import CliRunner
    from tolerance.cli import app
    ex = Path(__file__).resolve().parents[2] / "examples" / "ur5.yaml"
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=2,
                                  dashboard_address=None) as cluster:
        r = CliRunner().invoke(app, ["analyse", str(ex), "--samples", "700", "--quiet",
                                     "--scheduler", cluster.scheduler_address,
                                     "--json", str(tmp_path / "a.json")])
    assert r.exit_code in (0, 1), r.output
    CliRunner().invoke(app, ["analyse", str(ex), "--samples", "700", "--quiet",
                             "--json", str(tmp_path / "b.json")])
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert a["accuracy"] == b["accuracy"]
    bad = CliRunner().invoke(app, ["analyse", str(ex), "--scheduler", "tcp://127.0.0.1:9"])
    assert bad.exit_code == 2


@pytest.mark.slow
def test_worker_processes_reproduce_the_local_run_bit_for_bit(monkeypatch):
    """Worker processes, not threads: each unpickles the model and tolerances,
    loads its own compiled kernels and draws its chunks' robots itself."""
    from pathlib import Path
    root = Path(__file__).resolve().parents[2]
    monkeypatch.setenv("PYTHONPATH", str(root))      # the workers import this checkout's code
    m = puma()
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 16, "sobol", seed=2)
    kw = dict(samples=1536, seed=9, metric="rms", accuracy=3e-4, chunk=256)
    local = propagate(m, tol, q, **kw)
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = propagate(m, tol, q, client=client, **kw)
        pids = set(client.run(lambda: __import__("os").getpid()).values())
    assert len(pids) == 2 and __import__("os").getpid() not in pids
    np.testing.assert_array_equal(local.metric_per_robot, remote.metric_per_robot)
    np.testing.assert_array_equal(local.pose_map.mean_square, remote.pose_map.mean_square)
    assert local.p95 == remote.p95 and local.yield_fraction == remote.yield_fraction


@pytest.mark.slow
def test_calibrated_robots_on_worker_processes_are_the_local_ones_bit_for_bit(monkeypatch):
    """The inverse mode's population (Simulator.run, block by block, and the
    loosening check's rerun) on worker processes: each task unpickles the
    simulator, draws only its own robots and identifies them alone — the
    same numbers as the local run, and a robot's figures do not depend on
    the block it was computed in."""
    import dataclasses
    from pathlib import Path
    import tolerance
    from calibration.studies import Simulator
    root = Path(__file__).resolve().parents[2]
    monkeypatch.setenv("PYTHONPATH", str(root))
    design = tolerance.load_design(root / "examples" / "puma560.yaml")
    local = Simulator(design)
    case = dataclasses.replace(local.base_case(), select="random")
    q = local.measurement_poses(case)
    val = local.validation_poses(24)
    scale = np.ones(design.tolerances.n_inputs)
    scale[::2] = 2.0
    a = local.run(case, 40, val, q_measured=q, block=16)
    a_more = local.run(case, 40, val, q_measured=q, block=40)
    ra = local.rerun(a, val, scale=scale, block=16)
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = Simulator(design)
        remote.client = client
        b = remote.run(case, 40, val, q_measured=q, block=16)
        rb = remote.rerun(b, val, scale=scale, block=16)
        pids = set(client.run(lambda: __import__("os").getpid()).values())
    assert len(pids) == 2 and __import__("os").getpid() not in pids
    for k in ("error_before", "error_after", "deltas_true", "deltas_hat", "compliance_hat",
              "residual_after", "converged"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
        np.testing.assert_array_equal(getattr(a, k), getattr(a_more, k), err_msg=k)
    np.testing.assert_array_equal(ra.residual_after, rb.residual_after)
    np.testing.assert_array_equal(ra.deltas_hat, rb.deltas_hat)
    assert np.median(a.error_after) < 0.2 * np.median(a.error_before)


@pytest.mark.slow
def test_calibrate_on_a_scheduler_matches_the_local_run(tmp_path):
    """`tolerance calibrate --scheduler`: the simulated robots, the inverse
    mode's checks and its recommendations as a local run's."""
    import json
    from pathlib import Path
    from typer.testing import CliRunner
    from tolerance.cli import app
    ex = Path(__file__).resolve().parents[2] / "examples" / "puma560.yaml"
    args = ["calibrate", str(ex), "--robots", "24", "--studies", "none", "--quiet"]
    with distributed.LocalCluster(processes=False, n_workers=2, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        r = CliRunner().invoke(app, args + ["--scheduler", cluster.scheduler_address,
                                            "--json", str(tmp_path / "a.json")])
    assert r.exit_code in (0, 1), r.output
    r = CliRunner().invoke(app, args + ["--json", str(tmp_path / "b.json")])
    assert r.exit_code in (0, 1), r.output
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert a["calibration"]["after"] == b["calibration"]["after"]
    assert a["calibration"]["before"] == b["calibration"]["before"]
    assert a["recommendations"] == b["recommendations"]
    assert a["inverse"]["loosen_check"] == b["inverse"]["loosen_check"]
