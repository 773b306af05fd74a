"""Every kind of report built once per test session from the shipped examples
(small populations): the forward mode with Sobol indices, the simulated
calibration with every study and the inverse mode (with a used probe), the as-built check of the
example fleet, one robot calibrated from its measurement file and that robot
over the workspace from its identified parameters (`analyse --identified`), and a batch
check against a baseline that one design regresses from."""
from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from tolerance.cli import app

ROOT = Path(__file__).resolve().parents[1]
EX = ROOT / "examples"
_CASES: dict = {}


def _run(args):
    r = CliRunner().invoke(app, [str(a) for a in args])
    assert r.exit_code in (0, 1), r.output
    return r.exit_code


def report_cases(tmp_path_factory) -> dict:
    """kind → {"json": Path, "html": Path, "data": dict, "args": [...]} (built once)."""
    if _CASES:
        return _CASES
    d = tmp_path_factory.mktemp("report-cases")
    small = d / "puma560_small.yaml"        # fewer validation poses and candidates: quicker
    small.write_text((EX / "puma560.yaml").read_text().replace("validation_poses: 1000",
                                                                 "validation_poses: 200")
                     .replace("candidates: 2000", "candidates: 300"))
    # the same with a probe used beside the measured tool point (the inverse mode per tool)
    tools = d / "puma560_probe.yaml"
    tools.write_text(small.read_text().replace(
        "  tool: {xyz: [0, 0, 100], units: {length: mm}}",
        "  tool: {xyz: [0, 0, 100], units: {length: mm}}\n  tools:\n"
        "    probe: {xyz: [100, 0, 50], units: {length: mm}, mount: {da: ±0.05 mm}}", 1))
    assert "probe" in tools.read_text()
    runs = {
        "forward": ["analyse", EX / "puma560.yaml", "--samples", "256", "--sobol-n", "64",
                    "--json-robots", "--no-calibration"],
        "calibration": ["calibrate", tools, "--robots", "20"],      # every study
        "fleet": ["asbuilt", EX / "puma560.yaml", EX / "puma560_end_of_line.csv"],
    }
    for kind, args in runs.items():
        out = {"json": d / f"{kind}.json", "html": d / f"{kind}.html"}
        out["args"] = [*args, "--json", out["json"], "--html", out["html"], "--quiet"]
        out["exit"] = _run(out["args"])
        out["data"] = json.loads(out["json"].read_text())
        _CASES[kind] = out
    # one robot calibrated from its measurement file: the first robot of the example's
    # end-of-line file, 60 configurations to calibrate on and 20 held out
    lines = (EX / "puma560_end_of_line.csv").read_text().splitlines()
    header = next(i for i, x in enumerate(lines) if x and not x.startswith("#"))
    rows = [x for x in lines[header + 1:] if x and not x.startswith("#")]
    rows = [x for x in rows if x.split(",")[0] == rows[0].split(",")[0]]
    mdir = d / "robot"
    mdir.mkdir()
    (mdir / "robot.csv").write_text("\n".join(lines[:header + 1] + rows[:60]) + "\n")
    (mdir / "held_out.csv").write_text("\n".join(lines[:header + 1] + rows[60:]) + "\n")
    out = {"json": d / "robot.json", "html": d / "robot.html"}
    out["args"] = ["calibrate", EX / "puma560.yaml", "--measurements",
                   mdir / "robot.csv", "--validate", mdir / "held_out.csv",
                   "--export-urdf", d / "robot.urdf", "--export-parameters", d / "identified.yaml",
                   "--json", out["json"], "--html", out["html"], "--quiet"]
    out["exit"] = _run(out["args"])
    out["data"] = json.loads(out["json"].read_text())
    _CASES["measured-robot"] = out
    # that robot over the design's workspace, from its identified parameters
    out = {"json": d / "calibrated.json", "html": d / "calibrated.html",
           "identified": d / "identified.yaml"}
    out["args"] = ["analyse", EX / "puma560.yaml", "--identified", out["identified"],
                   "--json", out["json"], "--html", out["html"], "--quiet"]
    out["exit"] = _run(out["args"])
    out["data"] = json.loads(out["json"].read_text())
    _CASES["calibrated-robot"] = out
    # a batch check whose baseline had ur5's P99.73 20 % lower: a regression to show
    # (4,000 robots: enough for both designs' yield of 1.0 to show 99.73 %, so
    # that they pass but for the regression; 200 could not show it)
    designs = [EX / "ur5.yaml", EX / "arm6_urdf.yaml"]
    base = d / "baseline.json"
    _run(["check", *designs, "--samples", "4000", "--json", base, "--quiet"])
    b = json.loads(base.read_text())
    for e in b["designs"]:
        if e["file"].endswith("ur5.yaml"):
            e["figures"]["p99_73_mm"] *= 0.8
    base.write_text(json.dumps(b))
    out = {"json": d / "check.json", "html": d / "check.html", "markdown": d / "check.md"}
    out["args"] = ["check", *designs, "--samples", "4000", "--baseline", base, "--json", out["json"],
                   "--html", out["html"], "--markdown", out["markdown"], "--quiet"]
    out["exit"] = _run(out["args"])
    out["data"] = json.loads(out["json"].read_text())
    _CASES["check"] = out
    return _CASES
