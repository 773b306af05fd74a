"""The HTML report: filters, fragments, escaping, offline."""
import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tolerance.cli import app
from tolerance.report import fmt_index, fmt_interval, fmt_mm, fmt_pct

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
    d = tmp_path_factory.mktemp("rep")
    r = runner.invoke(app, ["analyse", str(ROOT / "examples/puma560.yaml"), "--samples", "400",
                            "--sobol-n", "128", "--html", str(d / "r.html"), "--json",
                            str(d / "r.json"), "--quiet"])
    assert r.exit_code in (0, 1), r.output
    return (d / "r.html").read_text(), json.loads((d / "r.json").read_text())


def test_report_holds_the_figures_of_the_json(report):
    html, data = report
    acc = data["accuracy"]
    assert f"{acc['p99_73_mm']:.3f}" in html and f"{acc['mean_mm']:.3f}" in html
    assert data["design"]["name"].split(" ")[0] in html
    assert ("Spec met" if acc["spec_met"] else "Spec not met") in html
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
    runner.invoke(app, ["analyse", str(p), "--samples", "100", "--html", str(out), "--quiet"])
    text = out.read_text()
    assert "<script>alert(1)</script>" not in text and "&lt;script&gt;" in text
