"""`tolerance analyse --sensitivity` on a design with a calibration section:
Sobol after calibration lands beside the forward entries, with their keys."""
import json
from pathlib import Path

from typer.testing import CliRunner

from tolerance.cli import app
from tolerance.sensitivity_calibrated import NON_TOLERANCE

ROOT = Path(__file__).resolve().parents[2]


def test_analyse_sensitivity_runs_sobol_after_calibration(tmp_path):
    src = (ROOT / "examples/puma560.yaml").read_text()
    for old, new in (("robots: 200", "robots: 40"), ("validation_poses: 1000", "validation_poses: 100"),
                     ("candidates: 2000", "candidates: 300")):
        assert old in src
        src = src.replace(old, new)
    path = tmp_path / "puma.yaml"
    path.write_text(src)
    out, html = tmp_path / "r.json", tmp_path / "r.html"
    r = CliRunner().invoke(app, ["analyse", str(path), "--samples", "300", "--sensitivity",
                                 "--sobol-n", "64", "--json", str(out), "--html", str(html)])
    assert r.exit_code in (0, 1), r.output
    data = json.loads(out.read_text())
    fwd, after = data["sensitivity"], data["sensitivity_after_calibration"]
    assert set(after[0]) == set(fwd[0])
    names = [e["name"] for e in after]
    assert names == [e["name"] for e in fwd] + [NON_TOLERANCE]
    det = data["sensitivity_after_calibration_details"]
    assert det["n"] == 64 and det["output"].startswith("after calibration")
    # the PUMA's calibration removes its tolerances at the measured point:
    # what is left is noise and drives
    top = max(after, key=lambda e: e["ST"])
    assert top["name"] == NON_TOLERANCE and top["linear_share"] > 0.999
    assert "Sensitivity after calibration" in r.output
    assert "What to buy" in r.output
    # the report ranks the changes of the JSON
    best = next(f for f in data["inverse"]["factors"] if not f["saving"])
    page = html.read_text()
    assert "What to buy, ranked" in page and best["change"] in page


def test_analyse_with_a_used_tool_reports_it_in_every_inverse_block(tmp_path):
    src = (ROOT / "examples/puma560.yaml").read_text()
    for old, new in (("robots: 200", "robots: 40\n  max_robots: 40"),
                     ("validation_poses: 1000", "validation_poses: 100"),
                     ("candidates: 2000", "candidates: 300"),
                     ("  tool: {xyz: [0, 0, 100], units: {length: mm}}   # tool point 100 mm out "
                      "on the flange axis\n",
                      "  tool: {xyz: [0, 0, 100], units: {length: mm}}\n  tools:\n    side:\n"
                      "      xyz: [100, 0, 100]\n      units: {length: mm}\n"
                      "      mount: {da: ±0.02 mm}\n")):
        assert old in src
        src = src.replace(old, new)
    path = tmp_path / "puma_side.yaml"
    path.write_text(src)
    out, html = tmp_path / "r.json", tmp_path / "r.html"
    r = CliRunner().invoke(app, ["analyse", str(path), "--samples", "300", "--sensitivity",
                                 "--sobol-n", "64", "--json", str(out), "--html", str(html)])
    assert r.exit_code in (0, 1), r.output
    data = json.loads(out.read_text())
    inv = data["inverse"]
    for row in inv["factors"]:
        assert set(row["per_tool"]["side"]) >= {"after_rms_mm", "figure_mm", "figure_ci_mm",
                                                "verdict", "change_rms_pct"}
        # one used tool: the row is judged on it
        assert row["figure_mm"] == row["per_tool"]["side"]["figure_mm"]
    assert set(inv["after_split"]["per_tool"]["side"]["rms_mm"]) >= {"tolerances", "total"}
    alt = [a["factor"] for a in inv["measurement_alternatives"]]
    assert alt == ["as_designed", "instrument_6dof", "flange_targets", "flange_targets"]
    per = data["sensitivity_after_calibration_per_tool"]["side"]
    assert [e["name"] for e in per][-2:] == ["tools.side.da", NON_TOLERANCE]
    assert "Measuring the orientation too" in r.output and "at tool side" in r.output
    assert html.read_text().count("side") > 0
