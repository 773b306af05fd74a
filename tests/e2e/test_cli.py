"""The CLI on the shipped examples, in tmp_path: exit codes, JSON, errors."""
import json
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

import tolerance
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
    r = run("analyse", EXAMPLES / name, "--samples", 600, "--json", out, "--no-calibration")
    assert r.exit_code in (0, 1), r.output
    data = json.loads(out.read_text())
    acc = data["accuracy"]
    for key in ("mean_mm", "p95_mm", "p99_73_mm", "max_mm", "yield", "spec_met"):
        assert key in acc
    assert data["schema_version"] == 1 and data["design"]["name"]
    assert acc["verdict"] in ("met", "not_met", "not_shown")
    assert (r.exit_code == 0) == (acc["verdict"] == "met")
    assert acc["mean_mm"] <= acc["p95_mm"] <= acc["p99_73_mm"] <= acc["max_mm"]
    assert len(acc["per_pose"]["rms_mm"]) == data["settings"]["poses"]
    an = acc["analytic"]
    assert an["contributions"]
    # tolerances of these examples are small: first order within ~1 %; the Monte-Carlo
    # RMS of n = 600 robots has a relative standard error of at most 1/sqrt(2n)
    # (one dominant axis; 1/sqrt(6n) if isotropic): 3 of them, plus the 1 %
    assert an["rms_over_poses_mm"] == pytest.approx(an["monte_carlo_rms_over_poses_mm"],
                                                    rel=3 / np.sqrt(2 * 600) + 0.01)
    assert 0.2 * acc["mean_mm"] < an["rms_over_poses_mm"] < 5 * acc["max_mm"]


def test_exit_code_follows_the_spec(tmp_path):
    src = (EXAMPLES / "puma560.yaml").read_text()
    loose = tmp_path / "loose.yaml"
    loose.write_text(src.replace("accuracy: 1.2 mm", "accuracy: 50 mm"))
    tight = tmp_path / "tight.yaml"
    tight.write_text(src.replace("accuracy: 1.2 mm", "accuracy: 0.01 mm"))
    # every one of 2,000 robots within the spec shows 99.73 % (the interval
    # clears it); 300 cannot, so the verdict is not shown and the exit code 1
    assert run("analyse", loose, "--samples", 2000, "--quiet", "--no-calibration").exit_code == 0
    r = run("analyse", loose, "--samples", 300, "--no-calibration")
    assert r.exit_code == 1 and "SPEC NOT SHOWN" in r.output
    r = run("analyse", tight, "--samples", 300, "--no-calibration")
    assert r.exit_code == 1 and "SPEC NOT MET" in r.output


def test_same_seed_same_json_numbers(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    run("analyse", EXAMPLES / "puma560.yaml", "--samples", 500, "--seed", 4, "--json", a, "--quiet",
        "--no-calibration")
    run("analyse", EXAMPLES / "puma560.yaml", "--samples", 500, "--seed", 4, "--json", b, "--quiet",
        "--no-calibration")
    ja, jb = json.loads(a.read_text()), json.loads(b.read_text())
    for k in ("timing", "run"):                 # wall time and the command line (file names)
        ja.pop(k), jb.pop(k)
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
    r = run("analyse", EXAMPLES / "puma560.yaml", "--samples", 10, "--no-calibration")
    assert r.exit_code == 3
    assert "internal error" in r.output and "kaboom" in r.output and "Traceback" not in r.output
    r = run("analyse", EXAMPLES / "puma560.yaml", "--samples", 10, "--debug", "--no-calibration")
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
    r = run("analyse", EXAMPLES / "puma560.yaml", "--samples", 300, "--sobol-n", 256, "--json", out,
            "--no-calibration")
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
    assert (r.exit_code == 0) == (c["after"].get("verdict") in (None, "met"))
    _after_calibration_against_scipy_and_before(data)
    # the inverse mode runs on the same robots and lands under the same keys as in `analyse`
    assert data["inverse"]["settings"]["robots"] == c["settings"]["robots"] == 6
    assert data["recommendations"] and all(rec["action"] in ("tighten", "keep", "loosen")
                                           for rec in data["recommendations"])
    assert "allocation" in data and "Recommendations" in r.output


def test_calibrate_without_section_or_bad_study_is_exit_2(tmp_path):
    assert run("calibrate", EXAMPLES / "ur5.yaml").exit_code == 2
    assert run("calibrate", EXAMPLES / "puma560.yaml", "--studies", "bogus").exit_code == 2


def test_analyse_with_calibration_in_one_json_and_report(tmp_path):
    out, html = tmp_path / "r.json", tmp_path / "r.html"
    src = (EXAMPLES / "puma560.yaml").read_text().replace(
        "robots: 200", "robots: 8\n  max_robots: 8")
    p = tmp_path / "d.yaml"
    p.write_text(src)
    r = run("analyse", p, "--samples", 300, "--calibration", "--json", out, "--html", html,
            "--quiet")
    assert r.exit_code in (0, 1), r.output
    data = json.loads(out.read_text())
    _after_calibration_against_scipy_and_before(data)
    assert data["calibration"]["studies"] == {}
    assert "Simulated calibration" in html.read_text()
    assert run("analyse", EXAMPLES / "ur5.yaml", "--calibration").exit_code == 2


def _after_calibration_against_scipy_and_before(data):
    """The after-calibration figures of the calibrated robots: the yield's
    interval is scipy's Wilson interval of their count (not a copy of another
    block of the same JSON), calibration lowers every figure, the quantiles
    of the robots' metric end at the largest error."""
    from scipy.stats import binomtest
    after, before = data["accuracy_after_calibration"], data["calibration"]["before"]
    n = data["calibration"]["settings"]["robots"]
    k = round(after["yield"] * n)
    assert after["yield"] == pytest.approx(k / n, abs=1e-12)
    ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
    assert after["yield_ci"] == pytest.approx([ci.low, ci.high], abs=1e-9)
    for key in ("mean_mm", "rms_mm", "max_mm"):
        assert 0 < after[key] < before[key], key
    dist = after["distribution"]
    assert dist["n"] == n and after["metric"] == "max"    # the PUMA example's metric
    assert dist["quantiles_mm"][-1] == pytest.approx(after["max_mm"], abs=1e-6)


def test_no_progress_bar_when_not_a_terminal(tmp_path):
    r = run("analyse", EXAMPLES / "ur5.yaml", "--samples", 5000)
    assert r.exit_code in (0, 1)
    assert "Monte Carlo" not in r.output and "\x1b[?25l" not in r.output


# -- the inverse mode -------------------------------------------------------------------
def small_calibration_design(tmp_path, robots=40):
    """The PUMA example with a calibration cheap enough for a test (the CLI
    has no option for the robots of `analyse --calibration`)."""
    src = (EXAMPLES / "puma560.yaml").read_text()
    for old, new in (("robots: 200", f"robots: {robots}\n  max_robots: {robots}"),
                     ("validation_poses: 1000", "validation_poses: 200"),
                     ("candidates: 2000", "candidates: 300")):
        assert old in src, old            # the example changed: keep this test cheap by hand
        src = src.replace(old, new)
    p = tmp_path / "puma_small.yaml"
    p.write_text(src)
    return p


@pytest.fixture(scope="module")
def inverse_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("inverse")
    out, html = d / "out.json", d / "out.html"
    # no flag: a design with a calibration section runs the inverse mode by default
    r = run("analyse", small_calibration_design(d), "--samples", 300,
            "--json", out, "--html", html, "--quiet")
    return r, json.loads(out.read_text()), html.read_text()


def test_no_calibration_leaves_the_inverse_mode_out(tmp_path):
    out = tmp_path / "f.json"
    r = run("analyse", small_calibration_design(tmp_path, robots=4), "--samples", 300,
            "--json", out, "--no-calibration")
    assert r.exit_code in (0, 1), r.output
    data = json.loads(out.read_text())
    assert "calibration" not in data and "recommendations" not in data
    assert "--no-calibration" in r.output


def test_analyse_calibration_runs_the_inverse_mode(inverse_run):
    r, data, _ = inverse_run
    assert r.exit_code in (0, 1), r.output
    met = data["accuracy"]["verdict"] == "met" and \
        data["accuracy_after_calibration"].get("verdict") in (None, "met")
    assert (r.exit_code == 0) == met
    for key in ("calibration", "accuracy_after_calibration", "recommendations", "allocation",
                "inverse"):
        assert key in data
    assert set(data["inverse"]) == {"settings", "after", "contributors_rms_mm",
                                    "contributors_share", "loosen_check", "notes", "factors",
                                    "after_split", "measurement_alternatives"}
    assert data["inverse"]["factors"][0]["verdict"] in ("met", "not_met", "not_shown")
    _after_calibration_against_scipy_and_before(data)
    assert data["allocation"] is None                     # the example gives no costs
    recs = data["recommendations"]
    names = [i["name"] for i in data["accuracy"]["analytic"]["contributions"]]
    assert sorted(rec["name"] for rec in recs) == sorted(names)     # one per tolerance input
    for rec in recs:
        assert rec["action"] in ("tighten", "keep", "loosen"), rec
        # calibration cannot add error to first order at the poses it is validated on
        assert rec["effect_after_mm"] <= rec["effect_before_mm"] + 1e-9, rec
        assert rec["reason"]


def test_inverse_contributors_noise_part_against_the_real_identification(inverse_run, tmp_path):
    """The instrument's part of what calibration leaves (first order, the
    transfer's trace formula) against the real, iterated identification of
    rigid robots with exact encoders measured with the design's noise and
    with none: the difference of their mean squares, robot by robot. (The
    parts' sum is 1 by construction, the total a copy of calibration.after:
    neither is checked here.)"""
    import dataclasses

    from calibration.studies import Simulator
    _, data, _ = inverse_run
    inv = data["inverse"]
    shares = inv["contributors_share"]
    assert set(shares) == {"tolerances_first_order", "instrument_noise", "drives",
                           "non_linearity_and_rest"}
    assert all(v >= 0 for v in shares.values())
    noise_mm = inv["contributors_rms_mm"]["instrument_noise"]
    d = tolerance.load_design(small_calibration_design(tmp_path))
    sim = Simulator(d, seed=99)                          # other robots
    case = dataclasses.replace(sim.base_case(), compliance=False, encoder=False)
    q = sim.measurement_poses(case)
    val = sim.validation_poses(d.calibration.validation_poses)
    R = 40
    noisy = sim.run(case, R, val, q_measured=q)
    exact = sim.run(dataclasses.replace(case, noise_position=1e-9), R, val, q_measured=q)
    diff = np.mean(noisy.error_after ** 2, axis=1) - np.mean(exact.error_after ** 2, axis=1)
    z = (diff.mean() - (noise_mm * 1e-3) ** 2) / (diff.std(ddof=1) / np.sqrt(R))
    assert abs(z) < 4, (np.sqrt(diff.mean()) * 1e3, noise_mm, z)
    assert noise_mm > 0.2 * inv["contributors_rms_mm"]["total"]     # a part that matters


def test_inverse_section_in_the_report(inverse_run):
    _, data, html = inverse_run
    assert "Inverse mode: which tolerances to tighten, keep or loosen" in html
    rows = re.findall(r'<tr class="(tighten|keep|loosen)">', html)
    assert len(rows) == len(data["recommendations"])
    for rec in data["recommendations"]:
        assert f"<td>{rec['name']}</td>" in html
    assert "Loosening check" in html and 'id="loosen-check"' in html


def inverse_data(n_loosen=14):
    """A hand-made result with every action, more rows than the terminal shows, and an
    allocation."""
    recs = [{"name": "link2.dbeta", "tolerance": "±0.01 deg", "action": "tighten", "factor": 0.5,
             "effect_before_mm": 0.02, "effect_after_mm": 0.015, "share_before": 0.01,
             "share_after": 0.12, "reason": "r"},
            {"name": "shoulder_bore", "tolerance": "±20 arcsec", "action": "tighten",
             "factor": 0.5, "effect_before_mm": 0.03, "effect_after_mm": 0.025,
             "share_before": 0.02, "share_after": 0.35, "reason": "r"},
            {"name": "link1.dalpha", "tolerance": "±30 arcsec", "action": "keep", "factor": 1.0,
             "effect_before_mm": 0.025, "effect_after_mm": 0.004, "share_before": 0.02,
             "share_after": 0.05, "reason": "r"}]
    recs += [{"name": f"link{i}.da", "tolerance": "±0.05 mm", "action": "loosen", "factor": 2.0,
              "effect_before_mm": 0.01 * (i + 1), "effect_after_mm": 6.5e-17,
              "share_before": 0.01, "share_after": 1e-30, "reason": "r"} for i in range(n_loosen)]
    alloc = {"feasible": True, "verified": True, "target_mm": 0.2, "predicted_after_mm": 0.1217,
             "simulated_after_mm": 0.1218, "tries": [{"max_factor": 4.0, "after_mm": 0.1218,
                                                      "passed": True}],
             "cost_design": 77.55, "cost_allocated": 51.6375, "bounds": [0.25, 4.0],
             "tolerances": [{"name": "base.da", "design": "±0.2 mm", "allocated": "±0.8 mm",
                             "factor": 4.0},
                            {"name": "link1.dalpha", "design": "±30 arcsec",
                             "allocated": "±30 arcsec", "factor": 1.0}]}
    inverse = {"settings": {"robots": 40, "validation_poses": 200, "tighten_share": 0.1,
                            "loosen_share": 0.01, "loosen_factor": 2.0},
               "contributors_rms_mm": {"total": 0.0416, "tolerances_first_order": 0.0,
                                       "instrument_noise": 0.0287, "drives": 0.0291,
                                       "non_linearity_and_rest": 0.00754},
               "contributors_share": {"tolerances_first_order": 0.0, "instrument_noise": 0.478,
                                      "drives": 0.489, "non_linearity_and_rest": 0.033},
               "loosen_check": {"inputs": [r["name"] for r in recs[3:]], "factor": 2.0,
                                "robots": 40, "figure": "max over the validation poses",
                                "after_mm": 0.1217, "after_loosened_mm": 0.1218,
                                "promise_mm": 0.2, "passed": True},
               "notes": ["2 of 27 identifiable directions are left out of the fit"]}
    return {"recommendations": recs, "allocation": alloc, "inverse": inverse}


def test_terminal_summary_of_the_inverse_mode(monkeypatch):
    import io
    from rich.console import Console
    import tolerance.cli.summary as cli
    buf = io.StringIO()
    # a colour terminal wide enough for one line per row
    monkeypatch.setattr(cli, "out", Console(file=buf, width=200, force_terminal=True,
                                            color_system="standard", highlight=False))
    cli.print_inverse(inverse_data(n_loosen=14))
    text = re.sub(r"\x1b\[[0-9;]*m", "", buf.getvalue())
    assert "After calibration: what is left" in text and "instrument noise" in text
    assert re.search(r"drives \(compliance, encoder quantisation\)\s*│\s*0\.0291\s*│\s*48\.9 %", text)
    lines = [l for l in text.splitlines() if "±" in l]
    order = [l.split("│")[1].strip() for l in lines]
    # tighten by share after, keep, then loosen by effect before; 17 rows cut to 15
    assert order[:4] == ["shoulder_bore", "link2.dbeta", "link1.dalpha", "link13.da"]
    assert len(order) == 15 + 1 and order[-1] == "base.da"       # + the allocation table
    assert "… 2 more in the JSON/report" in text
    row = next(l for l in lines if "link13.da" in l)
    assert re.search(r"loosen\s*│\s*×2\s*│\s*0\.140\s*│\s*0\s*│\s*0\.0 %", row), row
    assert "\x1b[31mtighten" in buf.getvalue() and "\x1b[32mloosen" in buf.getvalue()
    assert "note: 2 of 27 identifiable directions are left out of the fit" in text
    assert "Loosening check: the 14 inputs" in text and "0.122 → 0.122 mm" in text
    assert "cost 77.55 → 51.64" in text and "verified" in text
    assert "link1.dalpha │ ±30 arcsec │ ±30" not in text      # unchanged bands are not listed
