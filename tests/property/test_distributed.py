"""A Dask cluster gives the same numbers as a local run."""
from pathlib import Path

import numpy as np
import pytest

from helpers import puma, uniform_tolerances
from tolerance.propagate import propagate
from tolerance.sampling import workspace_poses

distributed = pytest.importorskip("distributed")

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def cluster():
    """One LocalCluster of two worker processes for the module (a start costs
    3–5 s); the workers import this checkout's code."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("PYTHONPATH", str(ROOT))
        with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1,
                                      dashboard_address=None) as c:
            yield c


@pytest.fixture
def client(cluster):
    with distributed.Client(cluster) as c:
        yield c


def _worker_pids(client):
    pids = set(client.run(lambda: __import__("os").getpid()).values())
    assert len(pids) == 2 and __import__("os").getpid() not in pids
    return pids


def test_local_cluster_reproduces_the_local_run_bit_for_bit(client):
    m = puma()
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 20, "sobol", seed=1)
    kw = dict(samples=1800, seed=6, metric="max", accuracy=3e-4, chunk=512)
    local = propagate(m, tol, q, **kw)
    remote = propagate(m, tol, q, client=client, **kw)
    np.testing.assert_array_equal(local.metric_per_robot, remote.metric_per_robot)
    np.testing.assert_array_equal(local.pose_map.mean_square, remote.pose_map.mean_square)
    assert local.p99_73 == remote.p99_73 and local.yield_fraction == remote.yield_fraction


def test_cli_runs_on_a_scheduler_and_matches_the_local_run(tmp_path, cluster):
    import json
    from typer.testing import CliRunner
    from tolerance.cli import app
    ex = ROOT / "examples" / "ur5.yaml"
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
def test_worker_processes_reproduce_the_local_run_bit_for_bit(client):
    """Worker processes, not threads: each unpickles the model and tolerances,
    loads its own compiled kernels and draws its chunks' robots itself."""
    m = puma()
    tol = uniform_tolerances(m)
    q = workspace_poses(m.limits, 16, "sobol", seed=2)
    kw = dict(samples=1536, seed=9, metric="rms", accuracy=3e-4, chunk=256)
    local = propagate(m, tol, q, **kw)
    remote = propagate(m, tol, q, client=client, **kw)
    _worker_pids(client)
    np.testing.assert_array_equal(local.metric_per_robot, remote.metric_per_robot)
    np.testing.assert_array_equal(local.pose_map.mean_square, remote.pose_map.mean_square)
    assert local.p95 == remote.p95 and local.yield_fraction == remote.yield_fraction


@pytest.mark.slow
def test_calibrated_robots_on_worker_processes_are_the_local_ones_bit_for_bit(client):
    """The inverse mode's population (Simulator.run, block by block, and the
    loosening check's rerun) on worker processes: each task unpickles the
    simulator, draws only its own robots and identifies them alone — the
    same numbers as the local run, and a robot's figures do not depend on
    the block it was computed in."""
    import dataclasses
    import tolerance
    from calibration.studies import Simulator
    design = tolerance.load_design(ROOT / "examples" / "puma560.yaml")
    local = Simulator(design)
    case = dataclasses.replace(local.base_case(), select="random")
    q = local.measurement_poses(case)
    val = local.validation_poses(24)
    scale = np.ones(design.tolerances.n_inputs)
    scale[::2] = 2.0
    a = local.run(case, 40, val, q_measured=q, block=16)
    a_more = local.run(case, 40, val, q_measured=q, block=40)
    ra = local.rerun(a, val, scale=scale, block=16)
    remote = Simulator(design)
    remote.client = client
    b = remote.run(case, 40, val, q_measured=q, block=16)
    rb = remote.rerun(b, val, scale=scale, block=16)
    _worker_pids(client)
    for k in ("error_before", "error_after", "deltas_true", "deltas_hat", "compliance_hat",
              "residual_after", "converged"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
        np.testing.assert_array_equal(getattr(a, k), getattr(a_more, k), err_msg=k)
    np.testing.assert_array_equal(ra.residual_after, rb.residual_after)
    np.testing.assert_array_equal(ra.deltas_hat, rb.deltas_hat)
    assert np.median(a.error_after) < 0.2 * np.median(a.error_before)


@pytest.mark.slow
def test_calibrate_on_a_scheduler_matches_the_local_run(tmp_path, cluster):
    """`tolerance calibrate --scheduler`: the simulated robots, a study, the
    inverse mode's checks and its recommendations as a local run's."""
    import json
    from typer.testing import CliRunner
    from tolerance.cli import app
    ex = ROOT / "examples" / "puma560.yaml"
    args = ["calibrate", str(ex), "--robots", "24", "--studies", "noise", "--quiet"]
    r = CliRunner().invoke(app, args + ["--scheduler", cluster.scheduler_address,
                                        "--json", str(tmp_path / "a.json")])
    assert r.exit_code in (0, 1), r.output
    r = CliRunner().invoke(app, args + ["--json", str(tmp_path / "b.json")])
    assert r.exit_code in (0, 1), r.output
    a, b = (json.loads((tmp_path / f).read_text()) for f in ("a.json", "b.json"))
    assert a["calibration"]["after"] == b["calibration"]["after"]
    assert a["calibration"]["before"] == b["calibration"]["before"]
    assert a["calibration"]["studies"] == b["calibration"]["studies"]
    assert len(a["calibration"]["studies"]["noise"]) == 6
    assert a["recommendations"] == b["recommendations"]
    assert a["inverse"]["loosen_check"] == b["inverse"]["loosen_check"]


class _Recording:
    """A client that notes each task submitted and each result waited for."""

    def __init__(self, client):
        self.client, self.log = client, []

    def __getattr__(self, name):
        return getattr(self.client, name)

    def submit(self, *args, **kwargs):
        self.log.append("submit")
        return _Noted(self.client.submit(*args, **kwargs), self.log)


class _Noted:
    def __init__(self, future, log):
        self.future, self.log = future, log

    def result(self):
        self.log.append("wait")
        return self.future.result()


def _small_puma():
    """The PUMA example with a quicker pose selection (30 of 300 candidates)."""
    import dataclasses
    import tolerance
    d = tolerance.load_design(ROOT / "examples" / "puma560.yaml")
    return dataclasses.replace(d, calibration=dataclasses.replace(
        d.calibration, measurements=30, candidates=300))


def test_studies_on_worker_processes_are_the_local_ones_bit_for_bit(client):
    """Every calibration study on worker processes — its points in one task
    per worker, the region and selection studies' pose selections one task
    each — gives the local run's rows, and a study submits all its points
    before it waits for the first."""
    from calibration.studies import STUDIES, Simulator
    design = _small_puma()
    local, remote = Simulator(design), Simulator(design)
    remote.client = rec = _Recording(client)
    val = local.validation_poses(24)
    rows = {}
    for name, study in STUDIES.items():
        kw = dict(sets=4, robots=4) if name == "observability" else dict(robots=6)
        rec.log.clear()
        rows[name], there = study(local, val, **kw), study(remote, val, **kw)
        assert there == rows[name], name
        tasks = 2                       # the points split between the two workers
        assert rec.log[-2 * tasks:] == ["submit"] * tasks + ["wait"] * tasks, (name, rec.log)
    assert all(r["after_rms_mm"] < r["before_rms_mm"] for r in rows["compliance"])
    _worker_pids(client)


def test_sobol_after_calibration_on_worker_processes_is_the_local_one(client, tmp_path,
                                                                     monkeypatch):
    """`analyse --sensitivity` after calibration with --scheduler: the
    robots calibrated on the cluster and the Saltelli rows evaluated there
    (in several tasks) give the local run's indices, bit for bit — at the
    measured point and, for a design with a used tool, at that tool."""
    import tolerance
    import tolerance.sensitivity_calibrated as sc
    from calibration.studies import prepare_calibration
    from helpers import SIDE_DESIGN
    (tmp_path / "side.yaml").write_text(SIDE_DESIGN)
    for design, robots, n, per_task in ((_small_puma(), 24, 64, 8),
                                        (tolerance.load_design(tmp_path / "side.yaml"), 48, 256, 1)):
        monkeypatch.setattr(sc, "PIECES_PER_TASK", per_task)
        rec = _Recording(client)
        local = prepare_calibration(design, robots=robots)
        remote = prepare_calibration(design, robots=robots, client=rec)
        rec.log.clear()
        a = sc.sensitivity_after_calibration_json(design, local, n=n)
        b = sc.sensitivity_after_calibration_json(design, remote, n=n)
        assert rec.log.count("submit") >= 2
        for d in (a, b):
            det = d["sensitivity_after_calibration_details"]
            for x in [det] + list(det.get("per_tool", {}).values()):
                x.pop("timing_s")
        assert a == b
        ranked = sorted(a["sensitivity_after_calibration"], key=lambda r: -r["ST"])
        assert ranked[0]["ST"] > 0.05
    assert set(a["sensitivity_after_calibration_per_tool"]) == {"side"}
