"""Batch checks: statuses, exit codes, baselines and regressions, JUnit XML,
a Dask cluster giving the same numbers."""
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from tolerance.checks import check_designs, compare, junit_xml, load_baseline

ROOT = Path(__file__).resolve().parents[2]
UR5 = (ROOT / "examples/ur5.yaml").read_text()


@pytest.fixture()
def designs(tmp_path):
    good = tmp_path / "good.yaml"
    good.write_text(UR5.replace("accuracy: 2.0 mm", "accuracy: 5.0 mm"))
    tight = tmp_path / "tight.yaml"
    tight.write_text(UR5.replace("accuracy: 2.0 mm", "accuracy: 0.2 mm")
                     .replace("name: UR5-class arm", "name: UR5 tight"))
    bad = tmp_path / "bad.yaml"
    bad.write_text(UR5.replace("  metric: max", "  metrik: max").replace("name: UR5-class arm", "name: bad"))
    return good, tight, bad


def test_statuses_and_the_exit_code(designs):
    good, tight, bad = designs
    res = check_designs([good, tight], samples=500)
    assert [d["status"] for d in res["designs"]] == ["met", "not_met"]
    assert res["exit_code"] == 1
    res = check_designs([good, tight, bad], samples=500)
    assert res["designs"][2]["status"] == "invalid"
    assert "bad.yaml:" in res["designs"][2]["message"] and "metrik" in res["designs"][2]["message"]
    assert res["exit_code"] == 2 and res["summary"]["invalid"] == 1
    assert check_designs([good], samples=500)["exit_code"] == 0


def test_a_baseline_catches_a_worse_design_and_only_that(designs, tmp_path):
    good, tight, _ = designs
    first = check_designs([good, tight], samples=500)
    base = tmp_path / "baseline.json"
    base.write_text(json.dumps(first))
    # the same designs again: identical figures, no regression
    again = check_designs([good, tight], baseline=load_baseline(base), samples=500)
    assert [d["regressions"] for d in again["designs"]] == [[], []]
    assert again["designs"][0]["figures"] == first["designs"][0]["figures"]
    # a looser machining tolerance: the figures grow past the 5 % margin
    good.write_text(good.read_text().replace("length: ±0.1 mm", "length: ±0.2 mm"))
    worse = check_designs([good], baseline=load_baseline(base), samples=500)
    e = worse["designs"][0]
    assert e["status"] == "regression" and worse["exit_code"] == 1
    assert {r["figure"] for r in e["regressions"]} >= {"mean_mm", "p99_73_mm"}
    assert [n[:9] for n in worse["baseline_designs_not_checked"]] == ["UR5 tight"]


def test_compare_honours_the_margin():
    base = {"mean_mm": 1.0, "yield": 0.99}
    assert compare({"mean_mm": 1.049, "yield": 0.99}, base, 0.05) == []
    r = compare({"mean_mm": 1.051, "yield": 0.93}, base, 0.05)
    assert [x["figure"] for x in r] == ["mean_mm", "yield"]
    assert r[0]["change"] == pytest.approx(0.051)


def test_junit_xml(designs):
    good, tight, bad = designs
    res = check_designs([good, tight, bad], samples=500)
    suite = ET.fromstring(junit_xml(res))
    assert suite.get("tests") == "3" and suite.get("failures") == "1" and suite.get("errors") == "1"
    cases = suite.findall("testcase")
    assert cases[1].find("failure") is not None and cases[2].find("error") is not None
    assert cases[0].find("failure") is None and cases[0].find("error") is None


def test_a_dask_cluster_gives_the_same_numbers(designs):
    distributed = pytest.importorskip("distributed")
    good, tight, _ = designs
    local = check_designs([good, tight], samples=500)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = check_designs([good, tight], samples=500, client=client)
    assert [d["figures"] for d in remote["designs"]] == [d["figures"] for d in local["designs"]]
    assert remote["exit_code"] == local["exit_code"]


def test_designs_with_one_name_are_pointed_out(designs, tmp_path):
    good, _, _ = designs
    twin = tmp_path / "twin.yaml"
    twin.write_text(good.read_text())
    res = check_designs([good, twin], samples=300)
    assert any("several designs are named" in n for n in res["notes"])


def test_the_after_calibration_figure_is_named_for_what_it_is():
    from tolerance.checks import figures_of
    acc = {"mean_mm": 1.0, "p95_mm": 1.5, "p99_73_mm": 2.0, "max_mm": 2.5, "yield": 0.9}
    f = figures_of({"accuracy": acc, "accuracy_after_calibration": {"robot_metric_p95_mm": 0.12}})
    assert f["after_calibration_p95_mm"] == 0.12 and "after_calibration_p99_73_mm" not in f
