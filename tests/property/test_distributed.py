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
