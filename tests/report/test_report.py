"""The HTML report: filters, fragments, escaping, offline."""
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from report_cases import report_cases

from tolerance.cli import app
from tolerance.report import (build_view, fmt_factor, fmt_index, fmt_interval, fmt_mm,
                              fmt_mm_sig, fmt_pct, fmt_share, loosen_check_sentence,
                              render_html)

ROOT = Path(__file__).resolve().parents[2]
runner = CliRunner()


def test_filters():
    assert fmt_pct(0.99999) == "99.999 %" and fmt_pct(1.0) == "100 %"
    assert fmt_pct(0.0) == "0.00 %"
    assert fmt_mm(float("nan")) == "—" and fmt_mm(1.23456, 2) == "1.23"
    assert fmt_index(0.5, None) == "0.500"
    assert fmt_interval(None, 1.0) == "— … 1.000"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    case = report_cases(tmp_path_factory)["forward"]
    return case["html"].read_text(), case["data"]


def test_report_holds_the_figures_of_the_json(report):
    html, data = report
    acc = data["accuracy"]
    assert f"{acc['p99_73_mm']:.3f}" in html and f"{acc['mean_mm']:.3f}" in html
    assert data["design"]["name"].split(" ")[0] in html
    lo, hi = acc["yield_ci"]
    status = "met" if lo >= acc["yield_required"] else "not_met" if hi < acc["yield_required"] \
        else "not_shown"
    assert f'<div class="verdict {status}">' in html
    assert "<svg" in html and "Sensitivity" in html
    top = max(data["sensitivity"], key=lambda r: r["ST"])
    assert top["name"] in html


def test_report_is_offline_and_escaped(report, tmp_path):
    html, _ = report
    # no external resources: no http(s) links, scripts or stylesheets from elsewhere
    assert not re.search(r'(src|href)="https?://', html)
    bad = (ROOT / "examples/puma560.yaml").read_text().replace(
        "name: PUMA 560", "name: PUMA <script>alert(1)</script>", 1)
    p = tmp_path / "x.yaml"
    p.write_text(bad)
    out = tmp_path / "x.html"
    runner.invoke(app, ["analyse", str(p), "--samples", "100", "--html", str(out), "--quiet",
                         "--no-calibration"])
    text = out.read_text()
    assert "<script>alert(1)</script>" not in text and "&lt;script&gt;" in text


# -- the inverse-mode section, from a hand-made result ------------------------------------
def test_inverse_filters():
    assert fmt_mm_sig(0.18339) == "0.183" and fmt_mm_sig(6.5e-17) == "0"
    assert fmt_mm_sig(2.5e-6) == "0.00000250" and fmt_mm_sig(None) == "—"
    assert fmt_factor(2.0) == "×2" and fmt_factor(0.25) == "×0.25"
    assert fmt_share(0.455) == "45.5 %"


def _inverse(allocation):
    recs = [
        {"name": "base.dalpha", "tolerance": "±0.03 deg", "action": "loosen", "factor": 2.0,
         "effect_before_mm": 0.18339, "effect_after_mm": 6.47e-17, "share_before": 0.2389,
         "share_after": 2.3e-30, "reason": "calibration removes it (0.183 → 0 mm RMS)"},
        {"name": "link2.dbeta", "tolerance": "±0.01 deg", "action": "tighten", "factor": 0.5,
         "effect_before_mm": 0.0201, "effect_after_mm": 0.0293, "share_before": 0.006,
         "share_after": 0.334, "reason": "calibration cannot remove it <here>"},
        {"name": "tool.dc", "tolerance": "+0.2/-0.1 mm", "action": "keep", "factor": 1.0,
         "effect_before_mm": 0.1, "effect_after_mm": 0.0000638, "share_before": 0.07,
         "share_after": 0.004, "reason": "0.4 % of the after-calibration mean square"},
    ]
    return {
        "recommendations": recs, "allocation": allocation,
        "inverse": {
            "settings": {"robots": 40, "validation_poses": 200, "tighten_share": 0.1,
                         "loosen_share": 0.01, "loosen_factor": 2.0},
            "after": {}, "contributors_rms_mm": {"total": 0.507, "tolerances_first_order": 0.0369,
                                                 "instrument_noise": 0.0493, "drives": 0.504,
                                                 "non_linearity_and_rest": 0.0},
            "contributors_share": {"tolerances_first_order": 0.0053, "instrument_noise": 0.0094,
                                   "drives": 0.9876, "non_linearity_and_rest": 0.0},
            "loosen_check": {"inputs": ["base.dalpha"], "factor": 2.0, "robots": 40,
                             "figure": "max over the validation poses at the 0.9973 quantile "
                                       "of robots", "after_mm": 1.1285,
                             "after_loosened_mm": 1.1367, "promise_mm": 0.1, "passed": False,
                             "before_mm": 1.1616, "before_loosened_mm": 1.6319},
            "notes": ["after calibration the robots reach 1.13 mm, not the promised 0.1 mm"]}}


FEASIBLE = {"feasible": True, "verified": True, "target_mm": 0.2, "predicted_after_mm": 0.12174,
            "simulated_after_mm": 0.12183, "tries": [{"max_factor": 4.0, "after_mm": 0.12183,
                                                      "passed": True}],
            "cost_design": 77.55, "cost_allocated": 51.6375, "bounds": [0.25, 4.0],
            "tolerances": [{"name": "base.da", "design": "±0.2 mm", "allocated": "±0.8 mm",
                            "factor": 4.0},
                           {"name": "tool.dc", "design": "+0.2/-0.1 mm",
                            "allocated": "+0.2/-0.1 mm", "factor": 1.0}],
            "before_design_mm": 1.98114, "before_allocated_mm": 5.6282}


def _render(forward, allocation):
    # the forward result's frame only: its figures are tested elsewhere
    data = {**{k: forward[k] for k in ("schema_version", "tool_version", "design", "kind")},
            **_inverse(allocation)}
    return render_html(build_view(data, "2024-01-01 00:00 UTC"))


def _cells(html, kind):
    """The cells of the full recommendation table's rows of one action, in page order."""
    html = html[html.index("Every recommendation with its reason"):]
    return [re.findall(r"<td[^>]*>(.*?)</td>", row)
            for row in re.findall(rf'<tr class="{kind}">(.*?)</tr>', html)]


def test_report_inverse_section_with_an_allocation(report):
    html = _render(report[1], FEASIBLE)
    assert "Inverse mode: which tolerances to tighten, keep or loosen" in html
    assert _cells(html, "loosen") == [["base.dalpha", "±0.03 deg", "loosen", "×2", "0.183", "0",
                                       "23.9 %", "0.0 %",
                                       "calibration removes it (0.183 → 0 mm RMS)"]]
    assert _cells(html, "tighten")[0][:8] == ["link2.dbeta", "±0.01 deg", "tighten", "×0.5",
                                              "0.0201", "0.0293", "0.6 %", "33.4 %"]
    assert _cells(html, "keep")[0][5] == "0.0000638"
    assert "cannot remove it &lt;here&gt;" in html                      # reasons are escaped
    # tighten, then keep, then loosen
    assert html.index('<tr class="tighten">') < html.index('<tr class="keep">') \
        < html.index('<tr class="loosen">')
    for header in ("RMS (mm)", "effect before (mm RMS)", "effect after (mm RMS)"):
        assert f"<th scope=\"col\">{header}</th>" in html
    assert re.search(r"<td>drives \(compliance, encoder quantisation\)</td>"
                     r"<td class=\"num\"[^>]*>0\.504</td><td class=\"num\"[^>]*>98\.8 %</td>", html)
    assert "1.13 → 1.14 mm after calibration, against the promise 0.1 mm: not passed" in html
    assert "note: after calibration the robots reach 1.13 mm, not the promised 0.1 mm" in html
    assert "cost 77.55 → 51.64" in html and "target 0.200 mm: verified" in html
    assert "1.98 mm with the design&#39;s bands, 5.63 mm with the allocated ones" in html
    assert re.search(r"<td>base\.da</td><td>±0\.2 mm</td><td>±0\.8 mm</td>"
                     r"<td class=\"num\" data-value=\"4\.0\">×4</td>", html)
    assert "<td>tool.dc</td><td>+0.2/-0.1 mm</td><td>+0.2/-0.1 mm</td>" not in html  # unchanged


def test_report_inverse_section_without_a_feasible_allocation(report):
    note = "the after-calibration floor (noise, drives, non-linearity: 0.506 mm RMS) leaves no room"
    html = _render(report[1], {"feasible": False, "note": note})
    assert f"Allocation not feasible: {note}." in html
    assert "Allocated tolerances" not in html
    unverified = {**FEASIBLE, "verified": False,
                  "tries": [{"max_factor": 4.0, "after_mm": 0.25, "passed": False},
                            {"max_factor": 2.0, "after_mm": 0.21, "passed": False}]}
    html = _render(report[1], unverified)
    assert "NOT verified" in html and "×4 → 0.250 mm (missed); ×2 → 0.210 mm (missed)" in html
    html = _render(report[1], None)
    assert "Allocation: not run — the design gives no tolerances.costs." in html
    assert "Inverse mode" not in report[0]                                  # forward only


def test_loosen_check_sentence_says_why_it_did_not_run():
    assert "miss the after-calibration promise" in loosen_check_sentence(
        None, {"loosen_share": 0.01}, {"spec_met": False})
    assert "no input leaves less than 1.0 %" in loosen_check_sentence(
        None, {"loosen_share": 0.01}, {"spec_met": True})
    check = {"inputs": ["a", "b"], "factor": 2.0, "robots": 40, "figure": "max", "after_mm": 0.15,
             "after_loosened_mm": 0.17, "promise_mm": None, "passed": True}
    text = loosen_check_sentence(check)
    assert "the 2 inputs" in text and "0.150 → 0.170 mm" in text and "no after-calibration" in text
