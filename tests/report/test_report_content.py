"""What the report shows against what the JSON holds, and what the JSON holds
against independent routes: the robots' own values (--json-robots), numpy's
quantile and a direct count, the DH closed form of the PUMA's frames; the
rebuild from a saved JSON; deterministic figures; the sections of issues 9
and 12 from fragments shaped as those issues specify."""
import copy
import json
import re
from decimal import Decimal
from html.parser import HTMLParser

import numpy as np
import pytest
from report_cases import EX, report_cases
from typer.testing import CliRunner

from tolerance.cli import app
from tolerance.report import build_report, render_report

KINDS = ("forward", "calibration", "fleet", "measured-robot", "calibrated-robot", "check")
DATE = re.compile(r"\d{4}-\d\d-\d\d \d\d:\d\d UTC")


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    return report_cases(tmp_path_factory)


class Cells(HTMLParser):
    """Every <td>: its text and its data-value; every id; the figures."""

    def __init__(self):
        super().__init__()
        self.cells, self.ids, self.figures, self._td = [], [], [], None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if "id" in a:
            self.ids.append(a["id"])
        if tag == "figure":
            self.figures.append(a.get("id"))
        if tag == "td":
            self._td = [a.get("data-value"), ""]

    def handle_data(self, data):
        if self._td is not None:
            self._td[1] += data

    def handle_endtag(self, tag):
        if tag == "td" and self._td is not None:
            self.cells.append((self._td[1].strip(), self._td[0]))
            self._td = None


def parse(html) -> Cells:
    p = Cells()
    p.feed(html)
    return p


def _shown_matches(text: str, value: float) -> bool:
    """The number a cell shows equals `value` rounded as displayed (a % shows
    100 × the share); True when the cell shows no number (—, a word)."""
    m = re.match(r"[+×]?(-?\d[\d.]*(?:e[+-]?\d+)?)\s*(%|ppm)?", text.replace("−", "-"))
    if m is None:
        return True
    shown = Decimal(m.group(1))
    scale = 100.0 if m.group(2) == "%" else 1.0
    half = 0.5 * 10.0 ** shown.as_tuple().exponent
    if text.startswith("100 %") and value >= 1.0:
        return True
    return abs(float(shown) - value * scale) <= half * (1 + 1e-9) + 1e-12


@pytest.mark.parametrize("kind", KINDS)
def test_every_sortable_number_is_the_jsons_value_as_displayed(cases, kind):
    cells = [(t, json.loads(v)) for t, v in parse(cases[kind]["html"].read_text()).cells
             if v not in (None, "null")]
    assert len(cells) > 5
    bad = [(t, v) for t, v in cells if isinstance(v, (int, float)) and not _shown_matches(t, v)]
    assert bad == []


def test_forward_numbers_shown_are_the_jsons(cases):
    case = cases["forward"]
    data, html = case["data"], case["html"].read_text()
    acc = data["accuracy"]
    cells = parse(html).cells
    shown = {t for t, _ in cells}
    for key in ("mean_mm", "p95_mm", "p99_73_mm", "max_mm"):
        assert f"{acc[key]:.3f}" in shown
    cap = acc["capability"]
    for key in ("worst_case_mm", "rss_mm", "monte_carlo_mm", "margin_mm"):
        assert (f"{cap[key]:.3f}", json.dumps(cap[key])) in cells
    # the worst poses: found here by sorting the JSON's per-pose RMS independently
    pp = acc["per_pose"]
    worst = np.argsort(-np.asarray(pp["rms_mm"]), kind="stable")[:10]
    for i in worst:
        q = " ".join(f"{v:.1f}" for v in pp["q"][i])
        assert q in " ".join(t for t, _ in cells)
    # the contributors' table holds every input's share, the JSON's own value
    shares = {json.loads(v) for t, v in cells if t.endswith("%") and v not in (None, "null")}
    assert {c["linear_share"] for c in acc["analytic"]["contributions"]} <= shares


def test_the_distribution_summary_against_the_robots_themselves(cases):
    acc = cases["forward"]["data"]["accuracy"]
    robots = np.asarray(acc["robots_mm"])
    dist = acc["distribution"]
    assert robots.size == dist["n"] == cases["forward"]["data"]["settings"]["samples"]
    # the robots' values are the metric the yield counts
    assert np.mean(robots <= acc["spec_accuracy_mm"]) == pytest.approx(acc["yield"], abs=1e-12)
    q = np.asarray(dist["quantiles_mm"])
    assert q.size == 1001 and np.all(np.diff(q) >= 0)
    np.testing.assert_allclose(q, np.quantile(robots, np.linspace(0, 1, 1001)), atol=1.01e-6)
    assert q[950] == pytest.approx(acc["p95_mm"], abs=1.01e-6)     # propagate's own P95
    edges = np.asarray(dist["histogram"]["edges_mm"])
    counts = np.asarray(dist["histogram"]["counts"])
    assert edges.size == 101 and counts.size == 100 and counts.sum() == robots.size
    direct = [np.count_nonzero((robots >= lo) & ((robots < hi) if k < 99 else (robots <= hi + 1e-6)))
              for k, (lo, hi) in enumerate(zip(edges[:-1], edges[1:]))]
    assert np.abs(np.asarray(direct) - counts).sum() <= 2     # edges rounded to 1e-6 mm
    cap = acc["capability"]
    beyond = int(np.count_nonzero(robots > acc["spec_accuracy_mm"] + 1e-6))
    assert cap["robots_beyond_spec"] == beyond
    assert cap["ppm_beyond_spec"] == pytest.approx(1e6 * beyond / robots.size)
    lo, hi = acc["yield_ci"]
    assert cap["ppm_beyond_spec_ci"] == pytest.approx([1e6 * (1 - hi), 1e6 * (1 - lo)])
    # RSS from the per-pose first-order mean and per-axis 3σ in the JSON
    an = acc["analytic"]["per_pose"]
    rss = np.linalg.norm(an["mean_mm"], axis=1) + np.sqrt(np.sum(np.square(an["rss_3sigma_mm"]),
                                                                 axis=1))
    assert cap["rss_mm"] == pytest.approx(rss.max(), abs=1e-5)
    assert cap["worst_case_mm"] == pytest.approx(acc["analytic"]["worst_case_max_mm"])


def test_the_json_is_bounded_without_json_robots(cases):
    data = cases["calibration"]["data"]
    for label in ("before", "after"):
        dist = data["calibration"][label]["distribution"]
        assert len(dist["quantiles_mm"]) == 1001 and len(dist["histogram"]["counts"]) == 100
        assert dist["n"] == 20
    fwd = copy.deepcopy(cases["forward"]["data"])
    assert "robots_mm" not in data.get("accuracy", {})
    fwd["accuracy"].pop("robots_mm")
    assert len(json.dumps(fwd["accuracy"]["distribution"])) < 25_000


def _dh(theta, d, a, alpha):
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    return np.array([[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st],
                     [0, sa, ca, d], [0, 0, 0, 1.0]])


PUMA_DH = [(671.8, 0, 90), (0, 431.8, 0), (150.05, 20.3, -90), (431.8, 0, 90), (0, 0, -90),
           (0, 0, 0)]      # d [mm], a [mm], alpha [deg] as examples/puma560.yaml writes them


def _puma_chain(q_deg):
    T, frames = np.eye(4), [np.eye(4)]
    for (d, a, al), q in zip(PUMA_DH, q_deg):
        T = T @ _dh(np.radians(q), d, a, np.radians(al))
        frames.append(T)
    return frames, frames[-1] @ np.array([0, 0, 100.0, 1])      # the tool 100 mm out on z6


def test_nominal_frames_and_tool_points_against_the_dh_closed_form(cases):
    data = cases["forward"]["data"]
    nominal = data["design"]["nominal"]
    assert nominal["q"] == [0.0] * 6 and "zero" in nominal["reference"]
    dh, tool = _puma_chain(nominal["q"])
    joints = nominal["frames"][1:-1]
    assert [f["name"] for f in joints] == ["J1", "J2", "J3", "J4", "J5", "J6"]
    for i, f in enumerate(joints):          # joint i+1 sits at DH frame i, turning about its z
        np.testing.assert_allclose(f["origin_mm"], dh[i][:3, 3], atol=1e-6)
        np.testing.assert_allclose(f["joint_axis"], dh[i][:3, 2], atol=1e-9)
    np.testing.assert_allclose(nominal["frames"][-1]["origin_mm"], tool[:3], atol=1e-6)
    assert [t["name"] for t in nominal["transforms"]] == ["base", "link1", "link2", "link3",
                                                          "link4", "link5", "tool"]
    pp = data["accuracy"]["per_pose"]
    for i in (0, 17, len(pp["q"]) - 1):
        np.testing.assert_allclose(pp["tool_mm"][i], _puma_chain(pp["q"][i])[1][:3], atol=1e-4)
    tol = {t["name"]: t for t in data["design"]["tolerances"]}
    assert tol["tool.dc"]["band"] == "+0.2/-0.1 mm" and tol["tool.dc"]["distribution"] == "uniform"
    assert tol["shoulder_bore"]["moves"] == {"link1.dalpha": 1.0, "link2.dalpha": -1.0}
    assert tol["shoulder_bore"]["unit"] == "arcsec" and len(tol) == 43


@pytest.mark.parametrize("kind", KINDS)
def test_tolerance_report_rebuilds_the_same_page(cases, kind, tmp_path):
    case = cases[kind]
    out = tmp_path / "again.html"
    r = CliRunner().invoke(app, ["report", str(case["json"]), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert DATE.sub("", out.read_text()) == DATE.sub("", case["html"].read_text())
    assert case["data"]["kind"] == {"forward": "simulated-population",
                                    "calibration": "simulated-population"}.get(kind, kind)
    run = case["data"]["run"]
    assert run["command"].startswith(f"tolerance {case['args'][0]} ") and run["wall_s"] > 0
    assert "--json" in run["command"]


def test_figures_are_deterministic_with_ids_of_their_own(cases):
    from tolerance import figures
    a = figures.pareto(["a", "b", "c"], [0.5, 0.3, 0.2], "fig-x")
    assert a == figures.pareto(["a", "b", "c"], [0.5, 0.3, 0.2], "fig-x")
    assert "<dc:date>" not in a and 'id="fig-x-' in a and not re.search(r'id="(?!fig-x-)', a)
    for kind in KINDS:        # ids unique in every page (the rebuild test shows them stable)
        p = parse(cases[kind]["html"].read_text())
        assert len(p.ids) == len(set(p.ids)), kind
    html = cases["forward"]["html"].read_text()
    assert parse(html).figures == ["fig-arm", "fig-dist", "fig-workspace", "fig-per-pose",
                                   "fig-pareto", "fig-sobol"]
    assert html.count('role="img" aria-label="') == html.count("<figcaption>") == 6


def _section_ids(html):
    return re.findall(r'<section id="([\w-]+)"', html)


def test_each_kind_has_its_sections(cases):
    ids = {k: _section_ids(cases[k]["html"].read_text()) for k in KINDS}
    assert ids["forward"] == ["verdict", "capability", "design", "distribution", "workspace",
                              "contributors"]
    assert ids["calibration"] == ["verdict", "calibration", "inverse"]
    assert ids["fleet"] == ["verdict", "design", "as-built"] and ids["check"] == ["verdict", "check"]
    assert ids["measured-robot"] == ["verdict", "one-robot"]
    html = cases["check"]["html"].read_text()
    assert 'id="fig-check"' in html and '<tr class="regression">' in html
    assert 'id="fig-residuals"' in cases["measured-robot"]["html"].read_text()
    cal = cases["calibration"]["html"].read_text()
    for fid in ("fig-cal-dist", "fig-study-noise", "fig-left", "fig-factors"):
        assert f'id="{fid}"' in cal
    assert 'id="fig-asbuilt"' in cases["fleet"]["html"].read_text()


def test_markdown_summary_of_a_check(cases):
    case = cases["check"]
    md = case["markdown"].read_text()
    data = case["data"]
    assert md.startswith(f"### Tolerance check: {'pass' if data['exit_code'] == 0 else 'FAIL'}")
    for e in data["designs"]:
        name = e["file"].rsplit("/", 1)[-1]
        line = next(x for x in md.splitlines() if f"`{name}`" in x)
        assert f"| {e['status']} |" in line and f"{e['figures']['p99_73_mm']:.3f}" in line
        for r in e["regressions"]:
            assert f"{r['figure']} {r['baseline']:.4g} → {r['now']:.4g}" in line
    assert any(e["regressions"] for e in data["designs"])


def test_report_of_a_bad_file_is_exit_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    out = tmp_path / "r.html"
    r = CliRunner().invoke(app, ["report", str(bad), "-o", str(out)])
    assert r.exit_code == 2 and "x.json" in r.output and "line 1" in r.output
    bad.write_text(json.dumps({"hello": 1}))
    r = CliRunner().invoke(app, ["report", str(bad), "-o", str(out)])
    assert r.exit_code == 2 and "not a tolerance result" in r.output and not out.exists()


# -- sections from fragments shaped as issues 9 and 12 specify ---------------------------------
def _block(yield_, lo, hi, verdict=None, spec=0.2):
    b = {"metric": "max", "spec_mm": spec, "yield": yield_, "yield_ci": [lo, hi],
         "yield_required": 0.9973, "spec_met": yield_ >= 0.9973, "mean_mm": 0.05, "rms_mm": 0.06,
         "max_mm": 0.15}
    if verdict:
        b["verdict"] = verdict
    return b


def _scalars(block):
    return {k: v for k, v in block.items() if not isinstance(v, dict) or k == "capability"}


def test_verdicts_per_tool_and_their_own_verdict_key(cases):
    fwd = cases["forward"]["data"]
    acc = _scalars(fwd["accuracy"])
    acc["verdict"] = "not_shown"                               # the engine's word wins
    acc["per_tool"] = {"probe": {**_scalars(fwd["accuracy"]), "verdict": "met"}}
    data = {k: fwd[k] for k in ("schema_version", "tool_version", "kind", "seed")}
    data["design"] = {k: fwd["design"][k] for k in ("name", "file", "sha256")}
    data["accuracy"] = acc
    data["accuracy_after_calibration"] = {**_block(1.0, 0.981, 1.0),
                                          "per_tool": {"gripper": _block(0.9, 0.85, 0.94)}}
    rep = build_report(data, "x")
    got = [(v.label, v.status) for v in rep.verdicts]
    assert got == [("Uncalibrated", "not_shown"), ("Uncalibrated, tool probe", "met"),
                   ("After calibration", "not_shown"),          # 0.981 < 0.9973 < 1.0
                   ("After calibration, tool gripper", "not_met")]  # 0.94 < 0.9973
    html = render_report(data, "x")
    assert html.count('class="verdict not_shown"') == 2 and html.count('class="verdict met"') == 1


def test_sobol_after_calibration_and_tools_left(cases):
    cal = cases["calibration"]["data"]
    data = {k: cal[k] for k in ("schema_version", "tool_version", "kind", "design")}
    data["sensitivity_after_calibration"] = [
        {"name": "link5.dgamma", "S1": 0.41, "S1_conf": 0.05, "ST": 0.52, "ST_conf": 0.04,
         "linear_share": 0.38},
        {"name": "tools.probe.da", "S1": 0.2, "S1_conf": 0.03, "ST": 0.25, "ST_conf": 0.02,
         "linear_share": None}]
    data["sensitivity_after_calibration_details"] = {"output": "max after calibration",
                                                     "method": "sobol", "n": 1024}
    data["recommendations"] = []
    data["inverse"] = {"settings": {}, "contributors_rms_mm": {"total": 0.05, "drives": 0.05},
                       "contributors_share": {"drives": 1.0},
                       "per_tool": {"probe": {"contributors_rms_mm": {
                           "total": 0.039, "tolerances_first_order": 0.0175,
                           "instrument_noise": 0.028, "drives": 0.02}}}}
    html = render_report(data, "x")
    p = parse(html)
    assert "fig-sobol-after" in p.figures and "fig-sobol" not in p.figures
    assert len([f for f in p.figures if f.startswith("fig-left")]) == 2
    assert ("0.410 ± 0.050", "0.41") in p.cells and ("0.520 ± 0.040", "0.52") in p.cells
    assert "Tool probe: the RMS each source leaves after calibration (total 0.0390 mm)." in html


def test_allocation_alone_and_fleet_identified_parameters(cases):
    alloc = {"feasible": True, "verified": True, "target_mm": 0.2, "predicted_after_mm": 0.12174,
             "simulated_after_mm": 0.12183, "tries": [{"max_factor": 4.0, "after_mm": 0.12183,
                                                       "passed": True}],
             "cost_design": 77.55, "cost_allocated": 51.6375, "bounds": [0.25, 4.0],
             "tolerances": [{"name": "base.da", "design": "±0.2 mm", "allocated": "±0.8 mm",
                             "factor": 4.0}],
             "edge_checks": [{"constraint": "after calibration", "limit_mm": 0.2,
                              "simulated_mm": 0.1983, "ratio": 0.9915}]}
    data = {"kind": "simulated-population", "tool_version": "x", "schema_version": 1,
            "design": {"name": "d", "file": "d.yaml", "sha256": "0" * 64}, "allocation": alloc}
    rep = build_report(data, "x")
    assert [s.id for s in rep.sections] == ["allocation"]
    html = render_report(data, "x")
    assert "cost 77.55 → 51.64" in html and ("0.9915", "0.9915") in parse(html).cells
    fleet = copy.deepcopy(cases["fleet"]["data"])
    robots = fleet["as_built"]["robots_identified"]
    p = parse(cases["fleet"]["html"].read_text())
    assert "fig-robots" in p.figures and len(robots) == fleet["as_built"]["robots"]
    first = robots[0]["identified"][0]
    assert (f"{first['value']:+.4g}", json.dumps(first["value"])) in p.cells
    for r in fleet["as_built"]["inputs"]:
        if r["band_factor"] is not None:
            r["band_factor_ci"] = [0.8 * r["band_factor"], 1.25 * r["band_factor"]]
    fleet["as_built"]["robots_identified"] = robots[:2]
    html = render_report(fleet, "x")
    assert "The 2 robots&#39; identified parameters, one by one" in html
    assert "bars: 95 % interval" in html


def test_used_tools_in_the_drawing_data(tmp_path):
    """A used tool is carried rigidly on the flange: at the reference
    configuration its point is the DH chain's last frame times its offset."""
    from tolerance.drawing import nominal_frames, tolerances_as_written
    from tolerance.schema import load_design
    src = (EX / "puma560.yaml").read_text().replace(
        "  tool: {xyz: [0, 0, 100], units: {length: mm}}",
        "  tool: {xyz: [0, 0, 100], units: {length: mm}}\n  tools:\n"
        "    probe: {xyz: [100, 0, 50], units: {length: mm}, mount: {da: ±0.05 mm}}", 1)
    p = tmp_path / "tools.yaml"
    p.write_text(src)
    d = load_design(p)
    n = nominal_frames(d.model, d.tools)
    flange = _puma_chain([0.0] * 6)[0][-1]
    np.testing.assert_allclose(n["tools"][0]["origin_mm"], (flange @ [100, 0, 50, 1.0])[:3],
                               atol=1e-6)
    assert tolerances_as_written(d.tool_mounts)[0]["band"] == "±0.05 mm"


def test_inverse_mode_per_tool(cases):
    """Issue 9's per-tool keys: the after-calibration figures at each used tool
    beside the measured point, and each recommendation's effect at each tool."""
    cal = cases["calibration"]["data"]
    data = {k: copy.deepcopy(cal[k]) for k in ("schema_version", "tool_version", "kind", "design",
                                               "recommendations", "inverse",
                                               "accuracy_after_calibration")}
    after = data["accuracy_after_calibration"]
    after["per_tool"] = {"probe": {**_block(1.0, 0.9, 1.0), "rms_mm": 0.0501}}
    data["recommendations"][0]["per_tool"] = {"probe": {"effect_before_mm": 0.2,
                                                        "effect_after_mm": 0.0175}}
    html = render_report(data, "x")
    p = parse(html)
    assert "fig-tools" in p.figures and "fig-left" in p.figures
    assert "after, at probe (mm RMS)" in html and ("0.0175", "0.0175") in p.cells
    assert [v.label for v in build_report(data, "x").verdicts] == ["After calibration",
                                                                   "After calibration, tool probe"]


def test_check_chart_is_each_designs_change_against_its_baseline(cases):
    from tolerance.report_fleet import baseline_changes
    changes = {name: (pct, reg) for name, pct, reg in baseline_changes(cases["check"]["data"])}
    # the baseline had ur5's P99.73 lowered to 0.8 of the run's: the same run is 1/0.8 − 1 above it
    assert changes["ur5.yaml"][0] == pytest.approx(25.0, abs=1e-9) and changes["ur5.yaml"][1]
    assert changes["arm6_urdf.yaml"] == (pytest.approx(0.0, abs=1e-9), False)


# -- one calibrated robot over the workspace (analyse --identified) -------------------------------
def test_calibrated_robot_section_shows_the_jsons_numbers(cases):
    import hashlib
    case = cases["calibrated-robot"]
    data, html = case["data"], case["html"].read_text()
    assert _section_ids(html) == ["verdict", "calibrated-robot"]
    p = parse(html)
    assert p.figures == ["fig-cr-map", "fig-cr-std", "fig-cr-band"]
    cr = data["calibrated_robot"]
    dev = np.asarray(cr["deviation_from_nominal"]["per_pose_mm"])
    std = np.asarray(cr["prediction_std"]["per_pose_mm"])
    assert dev.size == std.size == cr["poses"] == len(cr["per_pose"]["q"])
    # the identification it came from: the file's own sha256, computed here
    assert hashlib.sha256(case["identified"].read_bytes()).hexdigest() in html
    assert data["identified"]["measurements_file"].endswith("robot.csv")
    assert data["identified"]["measurements_file"] in html
    # the worst poses, found here by sorting the JSON's deviations independently
    worst = np.argsort(-dev, kind="stable")[:10]
    text = " ".join(t for t, _ in p.cells)
    for i in worst:
        assert " ".join(f"{v:.1f}" for v in cr["per_pose"]["q"][i]) in text
        assert (f"{dev[i]:.3f}", json.dumps(float(dev[i]))) in p.cells
        assert (f"{std[i]:.4f}", json.dumps(float(std[i]))) in p.cells
    # the summary table: the JSON's figures against numpy's of the per-pose arrays
    assert cr["deviation_from_nominal"]["max_mm"] == pytest.approx(dev.max())
    assert cr["prediction_std"]["mean_mm"] == pytest.approx(std.mean())
    for key in ("mean_mm", "max_mm", "metric_mm"):
        v = cr["deviation_from_nominal"][key]
        assert (f"{v:.3f}", json.dumps(v)) in p.cells
    # the verdict's interval: ± 1.96 × the std at the pose of the largest deviation (max metric)
    assert cr["metric"] == "max"
    k = int(np.argmax(dev))
    lo, hi = dev[k] - 1.96 * std[k], dev[k] + 1.96 * std[k]
    spec = cr["deviation_from_nominal"]["spec_mm"]
    status = "met" if hi <= spec else "not_met" if lo > spec else "not_shown"
    assert f'<div class="verdict {status}">' in html
    assert f"95 % interval {lo:.3f} … {hi:.3f} mm" in html
    val = data["identified"]["validation"]
    assert f'{val["metric_mm"]:.3f} mm at configurations the identification did not use' in html


def test_calibrated_robot_tool_points_against_the_dh_closed_form(cases):
    pp = cases["calibrated-robot"]["data"]["calibrated_robot"]["per_pose"]
    assert pp["q_units"] == ["deg"] * 6
    for i in (0, 31, len(pp["q"]) - 1):
        np.testing.assert_allclose(pp["tool_mm"][i], _puma_chain(pp["q"][i])[1][:3], atol=1e-4)


# -- the calibration studies as curves -----------------------------------------------------------
def _svg_texts(html, fid):
    start = html.index(f'<figure class="fig" id="{fid}"')
    svg = html[start:html.index("</figure>", start)]
    return [" ".join(t.split()) for t in re.findall(r"<text[^>]*>([^<]*)</text>", svg)]


def test_every_calibration_study_is_a_curve_with_its_axis_units(cases):
    case = cases["calibration"]
    html, studies = case["html"].read_text(), case["data"]["calibration"]["studies"]
    assert set(studies) == {"selection", "measurements", "noise", "compliance", "region",
                            "observability"}
    figs = parse(html).figures
    units = {"measurements": "measurements per robot [count]", "noise": "instrument noise σ [mm]",
             "region": "share of each joint's range (mean over the joints) [%]",
             "observability": "O1 [–]"}
    for name, rows in studies.items():
        fid = f"fig-study-{name}"
        assert fid in figs, name
        texts = " | ".join(_svg_texts(html, fid))
        assert "position error [mm]" in texts or "RMS after calibration [mm]" in texts
        if name in units:
            assert units[name] in texts, (name, texts)
        if isinstance(rows, list):
            # a categorical study is labelled by its cases, in the JSON's order
            first = next(iter(rows[0]))
            if isinstance(rows[0][first], str) and name != "region":
                labels = [t for t in _svg_texts(html, fid) if t in {str(r[first]) for r in rows}]
                assert labels == [str(r[first]) for r in rows]
    # the region study: boxes of a quarter, a half (the middle half: the design names no
    # region), three quarters and all of every joint range
    region = studies["region"]
    assert [r["range_share"] for r in region] == pytest.approx([0.25, 0.5, 0.75, 1.0])
    assert region[-1]["calibrated_in"] == "whole workspace"
    assert region[1]["calibrated_in"] == "limited region"
    # validated over the whole workspace, the smallest box extrapolates worst
    assert region[0]["after_rms_mm"] == max(r["after_rms_mm"] for r in region)
    # the observability panels' titles carry the JSON's Spearman correlations
    corr = studies["observability"]["spearman_vs_after_rms"]
    texts = _svg_texts(html, "fig-study-observability")
    for k, v in corr.items():
        assert (f"{k}: ρ = {v:+.2f}" if v is not None else f"{k}: ρ —") in texts


# -- the as-built band factors with their intervals --------------------------------------------
def test_as_built_band_factor_intervals_shown_are_the_jsons(cases):
    from scipy.stats import chi2
    case = cases["fleet"]
    a, html = case["data"]["as_built"], case["html"].read_text()
    R = a["robots"]
    start = html.index("Each tolerance input along its own footprint")
    table = html[start:html.index("</table>", start)]
    rows = {m.group(1): m.group(0) for m in re.finditer(r"<tr[^>]*><td>([^<]+)</td>.*?</tr>", table)}
    shown = 0
    for r in a["inputs"]:
        if r["band_factor"] is None:
            assert r["band_factor_ci"] is None
            continue
        # the chi-square interval of the variance along the footprint, written out here
        var, na = r["variance_ratio"], r["footprint"] ** 2
        s2 = [var * (R - 1) / chi2.ppf(p, R - 1) for p in (0.975, 0.025)]
        ref = [np.sqrt(max(1 + (v - 1) / na, 0.0)) for v in s2]
        assert r["band_factor_ci"] == pytest.approx(ref, rel=1e-9, abs=1e-12)
        assert ref[0] <= r["band_factor"] <= ref[1]
        lo, hi = r["band_factor_ci"]
        assert re.search(rf"<td[^>]*>×{lo:.3f} … ×{hi:.3f}</td>", rows[r["input"]])
        # the centre's interval: Student's t on the robots' mean along the footprint, from
        # the offset and the variance there (the offset is that mean ÷ |a_j|, in σ)
        from scipy.stats import t as t_dist
        half = t_dist.ppf(0.975, R - 1) * np.sqrt(var / R) / np.sqrt(na)
        assert r["offset_sigma_ci"] == pytest.approx([r["offset_sigma"] - half,
                                                      r["offset_sigma"] + half], rel=1e-9)
        olo, ohi = r["offset_ci"]
        assert f"{olo:+.3g} … {ohi:+.3g} {r['offset_unit']}" in rows[r["input"]]
        shown += 1
    assert shown >= 10
    assert "bars: 95 % interval of each on its own" in html
    assert a["settings"]["band_factor_interval"]["method"] in html.replace("&#39;", "'")
    assert {"fig-asbuilt", "fig-asbuilt-centre"} <= set(parse(html).figures)


# -- the inverse mode per used tool --------------------------------------------------------------
def test_what_to_buy_and_what_is_left_per_tool(cases):
    case = cases["calibration"]
    data, html = case["data"], case["html"].read_text()
    inv = data["inverse"]
    p = parse(html)
    assert "fig-left-probe" in p.figures
    assert "figure at probe (mm)" in html and "95 % interval at probe" in html
    start = html.index("What to buy, ranked")
    table = html[start:html.index("</table>", start)]
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", table)[1:]
    assert len(rows) == len(inv["factors"])
    for row, f in zip(rows, inv["factors"]):
        cells = re.findall(r"<td[^>]*?(?: data-value=\"([^\"]*)\")?>([^<]*)</td>", row)
        b = f["per_tool"]["probe"]
        assert cells[6][0] == json.dumps(b["figure_mm"]) and _shown_matches(cells[6][1],
                                                                           b["figure_mm"])
        lo, hi = b["figure_ci_mm"]
        ends = cells[7][1].removeprefix("≥ ").split(" … ")
        assert len(ends) == (1 if hi is None else 2)
        assert all(_shown_matches(t, v) for t, v in zip(ends, (lo, hi)))
    split = inv["after_split"]["per_tool"]["probe"]
    shares = {json.loads(v) for t, v in p.cells if v not in (None, "null")}
    assert {v for k, v in split["share"].items() if k != "total"} <= shares


def test_measurement_alternatives_and_sobol_per_tool(cases):
    """Keys the inverse mode writes with used tools, shaped as tolerance/factors.py and
    tolerance/sensitivity_calibrated.py write them."""
    cal = cases["calibration"]["data"]
    data = {k: copy.deepcopy(cal[k]) for k in ("schema_version", "tool_version", "kind", "design",
                                               "recommendations", "inverse")}
    six = next(f for f in data["inverse"]["factors"] if "6-DoF" in f["change"])
    alt = {k: six[k] for k in ("factor", "change", "after_rms_mm", "figure_mm", "figure_ci_mm",
                               "verdict", "change_rms_pct", "per_tool") if k in six}
    alt["not_simulated"] = "the simulated identification measures one point"
    data["inverse"]["measurement_alternatives"] = [alt]
    data["sensitivity_after_calibration"] = [{"name": "tool.dc", "S1": 0.1, "S1_conf": 0.02,
                                              "ST": 0.12, "ST_conf": 0.02, "linear_share": 0.1}]
    data["sensitivity_after_calibration_details"] = {
        "output": "max after calibration", "method": "sobol", "n": 256,
        "per_tool": {"probe": {"output": "max after calibration at probe", "method": "sobol",
                               "n": 256}}}
    data["sensitivity_after_calibration_per_tool"] = {"probe": [
        {"name": "probe.mount.da", "S1": 0.61, "S1_conf": 0.05, "ST": 0.66, "ST_conf": 0.04,
         "linear_share": 0.6}]}
    html = render_report(data, "x")
    p = parse(html)
    assert {"fig-sobol-after", "fig-sobol-after-probe"} <= set(p.figures)
    assert ("0.610 ± 0.050", "0.61") in p.cells and "max after calibration at probe" in html
    start = html.index("Measuring more")
    table = html[start:html.index("</table>", start)]
    b = alt["per_tool"]["probe"]
    assert f'data-value="{json.dumps(b["figure_mm"])}"' in table
    assert "first order (the simulated identification measures one point)" in table
    assert "figure at probe (mm)" in table
