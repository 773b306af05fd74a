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
