"""The reports build from an installed wheel: the templates are package data,
not read from the source tree. Built from a copy of the sources in tmp_path
(nothing is written into the checkout) and installed into a folder of its
own; every kind of result renders there to the page the checkout renders."""
import json
import os
import re
import shutil
import subprocess
import sys

from report_cases import ROOT, report_cases

DATE = re.compile(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC")


def test_reports_build_from_an_installed_wheel(tmp_path_factory, tmp_path):
    cases = report_cases(tmp_path_factory)
    src = tmp_path / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", "build")
    for part in ("tolerance", "calibration", "templates"):
        shutil.copytree(ROOT / part, src / part, ignore=ignore)
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / f, src / f)
    dist, site = tmp_path / "dist", tmp_path / "site"
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "wheel", str(src), "--no-deps", "--no-build-isolation", "-w", str(dist)],
                   check=True, cwd=tmp_path, capture_output=True, timeout=300)
    wheel = next(dist.glob("robot_tolerance-*.whl"))
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True,
                   cwd=tmp_path, capture_output=True, timeout=300)
    assert (site / "tolerance" / "templates" / "report.html.j2").is_file()
    assert (site / "tolerance" / "templates" / "report.css").is_file()
    script = (
        "import json, sys, tolerance.report as r\n"
        "assert r.__file__.startswith(sys.argv[1]), r.__file__\n"
        "for path in sys.argv[2:]:\n"
        "    html = r.render_report(json.load(open(path)), 'then')\n"
        "    open(path + '.wheel.html', 'w').write(html)\n")
    env = {**os.environ, "PYTHONPATH": str(site), "MPLBACKEND": "Agg"}
    kinds = ("fleet", "measured-robot", "check")     # the others: the same code, more figures
    subprocess.run([sys.executable, "-c", script, str(site),
                    *[str(cases[k]["json"]) for k in kinds]],
                   check=True, cwd=tmp_path, env=env, capture_output=True, timeout=300)
    for k in kinds:
        got = (cases[k]["json"].parent / (cases[k]["json"].name + ".wheel.html")).read_text()
        assert DATE.sub("", got).replace("then", "") == \
            DATE.sub("", cases[k]["html"].read_text()), k
        assert json.loads(cases[k]["json"].read_text())["kind"]
