"""The CLI on the shipped examples, in tmp_path: exit codes, JSON, errors."""
import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tolerance.cli import app

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.mark.parametrize("name", ["puma560.yaml", "ur5.yaml", "arm6_urdf.yaml"])
def test_examples_validate(name):
    r = run("validate", EXAMPLES / name)
    assert r.exit_code == 0, r.output
    assert "valid" in r.output


@pytest.mark.parametrize("name", ["puma560.yaml", "ur5.yaml", "arm6_urdf.yaml"])
def test_analyse_writes_json_with_stable_keys(tmp_path, name):
    out = tmp_path / "r.json"
    r = run("analyse", EXAMPLES / name, "--samples", 600, "--json", out)
    assert r.exit_code in (0, 1), r.output
    data = json.loads(out.read_text())
    acc = data["accuracy"]
    for key in ("mean_mm", "p95_mm", "p99_73_mm", "max_mm", "yield", "spec_met"):
        assert key in acc
    assert data["schema_version"] == 1 and data["design"]["name"]
    assert (r.exit_code == 0) == acc["spec_met"]
    assert acc["mean_mm"] <= acc["p95_mm"] <= acc["p99_73_mm"] <= acc["max_mm"]
    assert len(acc["per_pose"]["rms_mm"]) == data["settings"]["poses"]
    an = acc["analytic"]
    assert an["contributions"]
    # tolerances of these examples are small: first order within a few per cent
    assert an["rms_over_poses_mm"] == pytest.approx(an["monte_carlo_rms_over_poses_mm"], rel=0.1)
    assert 0.2 * acc["mean_mm"] < an["rms_over_poses_mm"] < 5 * acc["max_mm"]


def test_exit_code_follows_the_spec(tmp_path):
    src = (EXAMPLES / "puma560.yaml").read_text()
    loose = tmp_path / "loose.yaml"
    loose.write_text(src.replace("accuracy: 1.2 mm", "accuracy: 50 mm"))
    tight = tmp_path / "tight.yaml"
    tight.write_text(src.replace("accuracy: 1.2 mm", "accuracy: 0.01 mm"))
    assert run("analyse", loose, "--samples", 300, "--quiet").exit_code == 0
    r = run("analyse", tight, "--samples", 300)
    assert r.exit_code == 1 and "SPEC NOT MET" in r.output


def test_same_seed_same_json_numbers(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    run("analyse", EXAMPLES / "puma560.yaml", "--samples", 500, "--seed", 4, "--json", a, "--quiet")
    run("analyse", EXAMPLES / "puma560.yaml", "--samples", 500, "--seed", 4, "--json", b, "--quiet")
    ja, jb = json.loads(a.read_text()), json.loads(b.read_text())
    ja.pop("timing"), jb.pop("timing")
    assert ja == jb


def test_invalid_design_exit_2_names_file_field_and_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    text = (EXAMPLES / "puma560.yaml").read_text().replace(
        "link1: {dgamma: ±0.03 deg}", "link1: {dgamma: ±0.03 mm}")
    bad.write_text(text)
    line = next(i for i, l in enumerate(text.splitlines(), 1) if "±0.03 mm}" in l)
    out = tmp_path / "r.json"
    r = run("analyse", bad, "--json", out)
    assert r.exit_code == 2
    assert f"bad.yaml:{line}: tolerances.transforms.link1.dgamma" in r.output
    assert "Traceback" not in r.output
    assert not out.exists()          # nothing half-written


def test_missing_file_and_bad_usage_exit_2(tmp_path):
    assert run("analyse", tmp_path / "nope.yaml").exit_code == 2
    assert run("analyse", EXAMPLES / "puma560.yaml", "--samples", "-3").exit_code == 2
    assert run("frobnicate").exit_code == 2


def test_internal_error_exit_3_without_traceback(monkeypatch, tmp_path):
    import tolerance.analysis as analysis

    def boom(*a, **k):
        raise RuntimeError("kaboom")
    monkeypatch.setattr(analysis, "analyse", boom)
    r = run("analyse", EXAMPLES / "puma560.yaml", "--samples", 10)
    assert r.exit_code == 3
    assert "internal error" in r.output and "kaboom" in r.output and "Traceback" not in r.output
    r = run("analyse", EXAMPLES / "puma560.yaml", "--samples", 10, "--debug")
    assert r.exit_code == 3 and "Traceback" in r.output


def test_init_writes_a_valid_design(tmp_path):
    p = tmp_path / "d.yaml"
    assert run("init", p).exit_code == 0
    assert run("validate", p).exit_code == 0
    assert run("init", p).exit_code == 2          # exists: refuse without --force
    assert run("init", p, "--force").exit_code == 0


def test_urdf_design_copied_elsewhere_resolves_relative_path(tmp_path):
    shutil.copy(EXAMPLES / "arm6_urdf.yaml", tmp_path / "d.yaml")
    assert run("validate", tmp_path / "d.yaml").exit_code == 2      # arm6.urdf not beside it
    shutil.copy(EXAMPLES / "arm6.urdf", tmp_path / "arm6.urdf")
    assert run("validate", tmp_path / "d.yaml").exit_code == 0


def test_sensitivity_in_json_and_terminal(tmp_path):
    out = tmp_path / "s.json"
    r = run("analyse", EXAMPLES / "puma560.yaml", "--samples", 300, "--sobol-n", 256, "--json", out)
    assert r.exit_code in (0, 1), r.output
    assert "Top contributors" in r.output and "not a Sobol index" in r.output
    data = json.loads(out.read_text())
    rows = data["sensitivity"]
    names = [i["name"] for i in data["accuracy"]["analytic"]["contributions"]]
    assert sorted(r["name"] for r in rows) == sorted(names)
    for rec in rows:
        assert set(rec) >= {"name", "S1", "S1_conf", "ST", "ST_conf", "linear_share", "method"}
    assert data["sensitivity_details"]["n"] == 256
    assert abs(sum(r["linear_share"] for r in rows) - 1) < 1e-9


def test_fast_sensitivity_and_bad_sobol_n(tmp_path):
    r = run("analyse", EXAMPLES / "ur5.yaml", "--samples", 512, "--fast-sensitivity", "--quiet",
            "--json", tmp_path / "f.json")
    assert r.exit_code in (0, 1), r.output
    rows = json.loads((tmp_path / "f.json").read_text())["sensitivity"]
    assert all(rec["method"].startswith("rbd") for rec in rows) and all(rec["ST"] is None for rec in rows)
    assert run("analyse", EXAMPLES / "ur5.yaml", "--sobol-n", 1000).exit_code == 2


def test_calibrate_json_and_exit_code(tmp_path):
    out = tmp_path / "c.json"
    r = run("calibrate", EXAMPLES / "puma560.yaml", "--robots", 6, "--studies", "compliance",
            "--json", out)
    assert r.exit_code in (0, 1), r.output
    data = json.loads(out.read_text())
    c = data["calibration"]
    for key in ("parameters_total", "parameters_identifiable", "condition_number",
                "observability", "before", "after", "studies", "unidentifiable"):
        assert key in c
    n_c = len(c.get("identified_compliance_rad_per_Nm", {}))     # compliances join the unknowns
    assert n_c == 2 and c["parameters_total"] == 42 + n_c
    assert 0 < c["parameters_identifiable"] < c["parameters_total"]
    assert set(c["observability"]) == {"O1", "O2", "O3", "O4", "O5"}
    assert c["after"]["rms_mm"] < c["before"]["rms_mm"]
    assert (r.exit_code == 0) == c["after"]["spec_met"]
    assert data["accuracy_after_calibration"] == c["after"]


def test_calibrate_without_section_or_bad_study_is_exit_2(tmp_path):
    assert run("calibrate", EXAMPLES / "ur5.yaml").exit_code == 2
    assert run("calibrate", EXAMPLES / "puma560.yaml", "--studies", "bogus").exit_code == 2


def test_analyse_with_calibration_in_one_json_and_report(tmp_path):
    out, html = tmp_path / "r.json", tmp_path / "r.html"
    src = (EXAMPLES / "puma560.yaml").read_text().replace("robots: 200", "robots: 8")
    p = tmp_path / "d.yaml"
    p.write_text(src)
    r = run("analyse", p, "--samples", 300, "--calibration", "--json", out, "--html", html,
            "--quiet")
    assert r.exit_code in (0, 1), r.output
    data = json.loads(out.read_text())
    assert data["accuracy_after_calibration"] == data["calibration"]["after"]
    assert data["calibration"]["studies"] == {}
    assert "Simulated calibration" in html.read_text()
    assert run("analyse", EXAMPLES / "ur5.yaml", "--calibration").exit_code == 2


def test_no_progress_bar_when_not_a_terminal(tmp_path):
    r = run("analyse", EXAMPLES / "ur5.yaml", "--samples", 5000)
    assert r.exit_code in (0, 1)
    assert "Monte Carlo" not in r.output and "\x1b[?25l" not in r.output
