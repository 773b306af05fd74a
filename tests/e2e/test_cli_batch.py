"""`tolerance check` and `tolerance asbuilt` from the command line."""
import json
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

from typer.testing import CliRunner

from tolerance.cli import app

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
runner = CliRunner()


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_check_exit_codes_json_junit_and_baseline(tmp_path):
    ur5 = (EXAMPLES / "ur5.yaml").read_text()
    good = tmp_path / "good.yaml"
    good.write_text(ur5)
    out, xml = tmp_path / "check.json", tmp_path / "check.xml"
    r = run("check", good, "--samples", 400, "--json", out, "--junit", xml, "--quiet")
    assert r.exit_code == 0, r.output
    data = json.loads(out.read_text())
    assert data["kind"] == "check" and data["designs"][0]["status"] == "met"
    assert ET.parse(xml).getroot().get("tests") == "1"
    # against itself: still 0; a worse design: 1, and the table names the figure
    assert run("check", good, "--samples", 400, "--baseline", out, "--quiet").exit_code == 0
    good.write_text(ur5.replace("angle: ±0.02 deg", "angle: ±0.04 deg"))
    r = run("check", good, "--samples", 400, "--baseline", out)
    assert r.exit_code == 1, r.output
    assert "regression" in r.output and "p99_73_mm" in r.output
    # an invalid design beside it: 2, and its error with file and line
    bad = tmp_path / "bad.yaml"
    bad.write_text(ur5.replace("accuracy: 2.0 mm", "accuracy: 2.0 kg"))
    r = run("check", good, bad, "--samples", 400)
    assert r.exit_code == 2 and "bad.yaml:" in r.output
    # --quiet drops the table, not the reason a design is invalid
    r = run("check", bad, "--quiet")
    assert r.exit_code == 2 and re.search(r"bad\.yaml:\d+: spec\.accuracy", r.output), r.output
    assert run("check", good, "--baseline", tmp_path / "nothing.json").exit_code == 2


def test_asbuilt_holding_and_not_holding(tmp_path):
    make = [sys.executable, str(EXAMPLES / "make_end_of_line.py"), "--robots", "40"]
    env_ok = tmp_path / "ok.csv"
    wide = tmp_path / "wide.csv"
    for extra, path in (([], env_ok), (["--widen", "link2.da", "3"], wide)):
        subprocess.run(make + extra + ["--out", str(path)], check=True, capture_output=True,
                       cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": ""})
    js = tmp_path / "a.json"
    r = run("asbuilt", EXAMPLES / "puma560.yaml", env_ok, "--json", js)
    assert r.exit_code == 0, r.output
    a = json.loads(js.read_text())["as_built"]
    assert a["holding"] and a["robots"] == 40
    html = tmp_path / "wide.html"
    r = run("asbuilt", EXAMPLES / "puma560.yaml", wide, "--html", html)
    assert r.exit_code == 1, r.output
    assert "not holding" in r.output and "link2.da" in r.output
    page = html.read_text()
    assert "Production is not holding the design&#39;s tolerances" in page
    row = re.search(r'<tr class="tighten"><td>link2\.da</td><td>±0.05 mm</td><td>off</td>'
                    r'<td class="num"[^>]*>×([0-9.]+)</td>', page)
    assert row and 2.0 < float(row.group(1)) < 4.0             # built ×3 in this file


def test_asbuilt_bad_file_is_exit_2_with_the_line(tmp_path):
    bad = tmp_path / "eol.csv"
    bad.write_text("robot,J1_deg,J2_deg,J3_deg,J4_deg,J5_deg,J6_deg,x_mm,y_mm,z_mm\n"
                   "A,0,0,0,0,0,0,1,2,3\nB,0,0,0,0,0,zero,1,2,3\n")
    r = run("asbuilt", EXAMPLES / "puma560.yaml", bad)
    assert r.exit_code == 2 and "eol.csv:3:7: J6_deg: expected a number" in r.output
    r = run("asbuilt", EXAMPLES / "ur5.yaml", bad)                # no calibration section
    assert r.exit_code == 2 and "calibration" in r.output
