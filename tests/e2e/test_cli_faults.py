"""Internal errors of every command are exit 3 with nothing written; a
failing report render leaves no JSON; check's error status; a changed seed
changes the numbers; check --calibration judges the after-calibration promise."""
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tolerance.cli import app

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def _boom(*a, **k):
    raise RuntimeError("kaboom")


@pytest.mark.parametrize("module, name, args", [
    ("tolerance.decisions", "calibration_and_decisions",
     ["calibrate", EXAMPLES / "puma560.yaml", "--studies", "none"]),
    ("calibration.asbuilt", "production_check",
     ["asbuilt", EXAMPLES / "puma560.yaml", EXAMPLES / "puma560_end_of_line.csv"]),
    ("tolerance.schema", "load_design", ["validate", EXAMPLES / "puma560.yaml"]),
])
def test_internal_error_is_exit_3_and_writes_nothing(tmp_path, monkeypatch, module, name, args):
    import importlib
    monkeypatch.setattr(importlib.import_module(module), name, _boom)
    out = tmp_path / "r.json"
    r = run(*args, *(["--json", out] if args[0] != "validate" else []))
    assert r.exit_code == 3, r.output
    assert "internal error" in r.output and "kaboom" in r.output and "Traceback" not in r.output
    assert list(tmp_path.iterdir()) == []


def test_a_failing_report_render_leaves_no_json(tmp_path, monkeypatch):
    import tolerance.report
    monkeypatch.setattr(tolerance.report, "render_report", _boom)
    r = run("analyse", EXAMPLES / "puma560.yaml", "--samples", 200, "--no-calibration",
            "--json", tmp_path / "r.json", "--html", tmp_path / "r.html", "--quiet")
    assert r.exit_code == 3 and "kaboom" in r.output
    assert list(tmp_path.iterdir()) == []


def test_check_error_status_is_exit_3_and_recorded(tmp_path, monkeypatch):
    import tolerance.analysis
    monkeypatch.setattr(tolerance.analysis, "analyse", _boom)
    d = tmp_path / "d.yaml"
    d.write_text((EXAMPLES / "ur5.yaml").read_text())
    r = run("check", d, "--json", tmp_path / "c.json", "--junit", tmp_path / "c.xml")
    assert r.exit_code == 3, r.output
    entry = json.loads((tmp_path / "c.json").read_text())["designs"][0]
    assert entry["status"] == "error" and "kaboom" in entry["message"]
    case = ET.parse(tmp_path / "c.xml").getroot().find("testcase")
    assert case.find("error") is not None and "kaboom" in case.find("error").text


def test_a_changed_seed_changes_the_numbers_within_their_intervals(tmp_path):
    acc = {}
    for seed in (4, 5):
        out = tmp_path / f"s{seed}.json"
        r = run("analyse", EXAMPLES / "puma560.yaml", "--samples", 800, "--seed", seed,
                "--no-calibration", "--json", out, "--quiet")
        assert r.exit_code in (0, 1), r.output
        acc[seed] = json.loads(out.read_text())["accuracy"]
    a, b = acc[4], acc[5]
    assert a["mean_mm"] != b["mean_mm"] and a["max_mm"] != b["max_mm"]
    assert a["per_pose"]["rms_mm"] != b["per_pose"]["rms_mm"]
    # two independent samples of one population: their 95 % intervals of the mean overlap
    assert a["mean_ci_mm"][0] <= b["mean_ci_mm"][1] and b["mean_ci_mm"][0] <= a["mean_ci_mm"][1]


def test_check_with_calibration_judges_the_promise(tmp_path):
    """The after-calibration figure is there, below the uncalibrated one, and
    its verdict enters the status, the exit code and the JUnit message."""
    d = tmp_path / "d.yaml"
    text = (EXAMPLES / "puma560.yaml").read_text()
    small = {"  robots: 200": "  robots: 20", "  validation_poses: 1000": "  validation_poses: 100",
             "candidates: 2000": "candidates: 150", "  measurements: 80": "  measurements: 30"}
    for old, new in small.items():
        assert old in text
        text = text.replace(old, new)
    d.write_text(text)
    r = run("check", d, "--samples", 300, "--calibration", "--json", tmp_path / "c.json",
            "--junit", tmp_path / "c.xml")
    assert r.exit_code in (0, 1), r.output
    entry = json.loads((tmp_path / "c.json").read_text())["designs"][0]
    assert entry["spec"]["after_calibration_mm"] == pytest.approx(0.2)
    assert isinstance(entry["spec"]["after_calibration_met"], bool)
    assert 0 < entry["figures"]["after_calibration_p95_mm"] < entry["figures"]["p95_mm"]
    met = entry["spec"]["spec_met"] and entry["spec"]["after_calibration_met"]
    assert entry["status"] == ("met" if met else "not_met")
    assert r.exit_code == (0 if met else 1)
    if entry["status"] == "not_met":
        failure = ET.parse(tmp_path / "c.xml").getroot().find("testcase/failure")
        assert failure.get("message").startswith("spec not met: ")
        assert "{" not in failure.get("message")           # words, not a JSON dict
