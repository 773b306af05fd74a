"""The report's sections of a simulated population: the verdicts, the
capability, the design, the distribution, the workspace and the contributors."""
from __future__ import annotations

import re
from typing import Optional

from . import figures
from .report_blocks import (Cell, Details, Facts, Figure, Para, Row, Section, Table, Verdict,
                            fmt_index, fmt_interval, fmt_mm, fmt_mm_sig, fmt_pct, fmt_ppm, fmt_share)

STATUS_WORDS = {"met": "met", "not_met": "not met", "not_shown": "not shown"}


# -- the verdict ----------------------------------------------------------------------------
def verdict_of(block: dict) -> str:
    """The block's `verdict`, or the one its yield interval gives: met when the
    interval's lower bound clears the required yield, not met when its upper
    bound does not reach it, else not shown."""
    if block.get("verdict"):
        return block["verdict"]
    lo, hi = block.get("yield_ci") or (None, None)
    req = block.get("yield_required")
    if req is None or lo is None:
        return "met" if block.get("spec_met") else "not_met"
    if lo >= req:
        return "met"
    if hi < req:
        return "not_met"
    return "not_shown"


def _spec(block: dict):
    return block.get("spec_accuracy_mm", block.get("spec_mm"))


def _verdict_line(label: str, block: dict) -> Optional[Verdict]:
    if block.get("yield") is None or _spec(block) is None:
        return None
    status = verdict_of(block)
    lo, hi = block["yield_ci"]
    text = (f"{block.get('metric', 'max')} position error ≤ {_spec(block):g} mm on "
            f"{fmt_pct(block['yield_required'])} of the robots — yield {fmt_pct(block['yield'])} "
            f"(95 % interval {fmt_pct(lo)} … {fmt_pct(hi)})")
    if status == "not_shown":
        n = block.get("robots_needed_for_confidence")
        text += (": the sample cannot show it either way"
                 + (f"; about {n} simulated robots would at this rate" if n else ""))
    return Verdict(label, status, text)


def verdicts(data: dict) -> list:
    out = []
    for label, key in (("Uncalibrated", "accuracy"), ("After calibration",
                                                      "accuracy_after_calibration")):
        block = data.get(key)
        if not block:
            continue
        v = _verdict_line(label, block)
        if v:
            out.append(v)
        for tool, b in sorted((block.get("per_tool") or {}).items()):
            v = _verdict_line(f"{label}, tool {tool}", b)
            if v:
                out.append(v)
    ab = data.get("as_built")
    if ab:
        off = ab.get("inputs_off") or []
        out.append(Verdict("As built", "holding" if ab["holding"] else "not_holding",
                           f"Production is {'holding' if ab['holding'] else 'not holding'} the design's "
                           f"tolerances ({ab['robots']} measured robots"
                           + (f"; off: {', '.join(off)})" if off else ")")))
    if "designs" in data and "summary" in data:
        s = data["summary"]
        ok = data.get("exit_code", 1) == 0
        out.append(Verdict("Batch", "pass" if ok else "fail",
                           ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in s.items() if v)
                           + f" — exit {data.get('exit_code')}"))
    cal = data.get("calibration", {})
    val = cal.get("validation")
    if val and "accuracy_after_calibration" not in data:
        spec, met = val.get("spec_mm"), val.get("spec_met")
        out.append(Verdict("Validated accuracy", {True: "met", False: "not_met"}.get(met, "not_shown"),
                           f"{val.get('metric', 'max')} error {fmt_mm(val.get('metric_mm'))} mm at "
                           f"configurations the identification did not use "
                           f"({val.get('method', 'validation')})"
                           + (f", against the after-calibration spec {spec:g} mm" if spec is not None
                              else "; the design gives no spec.after_calibration")))
    return out


def key_facts(data: dict) -> list:
    out = []
    s = data.get("settings", {})
    if "samples" in s:
        out.append(("simulated robots × workspace poses", f"{s['samples']} × {s['poses']}"))
    acc = data.get("accuracy")
    if acc:
        out.append((f"uncalibrated, robot {acc['metric']} error", f"mean {fmt_mm(acc['mean_mm'])} · "
                    f"P95 {fmt_mm(acc['p95_mm'])} · P99.73 {fmt_mm(acc['p99_73_mm'])} mm"))
        cap = acc.get("capability")
        if cap and cap.get("ppm_beyond_spec") is not None:
            lo, hi = cap["ppm_beyond_spec_ci"]
            out.append(("beyond the spec", f"{fmt_ppm(cap['ppm_beyond_spec'])} "
                                           f"({fmt_ppm(lo)} … {fmt_ppm(hi)})"))
    after = data.get("accuracy_after_calibration")
    if after:
        out.append(("after calibration (validation poses)",
                    f"mean {fmt_mm(after['mean_mm'])} · RMS {fmt_mm(after['rms_mm'])} · "
                    f"max {fmt_mm(after['max_mm'])} mm"))
    return out


# -- capability ------------------------------------------------------------------------------
def _num(x, fmt=fmt_mm):
    return Cell(fmt(x), x)


def capability_section(data: dict) -> Optional[Section]:
    acc = data.get("accuracy")
    if not acc:
        return None
    rows = [Row((label, _num(acc[f"{key}_mm"]), fmt_interval(*acc[f"{key}_ci_mm"])))
            for label, key in (("mean", "mean"), ("P95", "p95"), ("P99.73", "p99_73"))]
    rows.append(Row(("max", _num(acc["max_mm"]), "")))
    rows.append(Row((f"yield (≤ {acc['spec_accuracy_mm']:g} mm)", Cell(fmt_pct(acc["yield"]), acc["yield"]),
                     f"{fmt_pct(acc['yield_ci'][0])} … {fmt_pct(acc['yield_ci'][1])}")))
    blocks = [Table(f"Position error of the tool point over the population (mm; robot metric: "
                    f"{acc['metric']} over the workspace poses)",
                    ("figure", "value", "95 % interval"), tuple(rows))]
    cap = acc.get("capability")
    if cap:
        mc_lo, mc_hi = cap["monte_carlo_ci_mm"]
        lo, hi = cap["ppm_beyond_spec_ci"]
        blocks.append(Table(
            "Worst case, RSS and Monte Carlo side by side (mm)", ("method", "figure", "95 % interval",
                                                                 "what it is"),
            (Row(("worst case (first order)", _num(cap["worst_case_mm"]), "", cap["worst_case_is"])),
             Row(("RSS (first order)", _num(cap["rss_mm"]), "", cap["rss_is"])),
             Row(("Monte Carlo", _num(cap["monte_carlo_mm"]), fmt_interval(mc_lo, mc_hi),
                  cap["monte_carlo_is"])),
             Row(("spec", _num(cap["spec_mm"]), "", "the design's spec.accuracy")),
             Row(("margin to the spec", _num(cap["margin_mm"]), "", cap["margin_is"])),
             Row(("beyond the spec", Cell(fmt_ppm(cap["ppm_beyond_spec"]), cap["ppm_beyond_spec"]),
                  f"{fmt_ppm(lo)} … {fmt_ppm(hi)}",
                  f"{cap['robots_beyond_spec']} of {cap['robots']} simulated robots; interval "
                  f"from the yield's Wilson interval"))),
            trailing=1))
    an = acc.get("analytic")
    if an:
        blocks.append(Para(f"First-order cross-check: RMS over the poses {fmt_mm_sig(an['rms_over_poses_mm'])} "
                           f"mm analytic against {fmt_mm_sig(an['monte_carlo_rms_over_poses_mm'])} mm "
                           f"Monte Carlo.", "note"))
    return Section("capability", "Capability", tuple(blocks), major=False)


# -- the design ------------------------------------------------------------------------------
def design_section(data: dict) -> Optional[Section]:
    d = data.get("design", {})
    nominal, tol = d.get("nominal"), d.get("tolerances")
    if not nominal and not tol:
        return None
    blocks = []
    if nominal:
        q = ", ".join(f"{n} {v:g} {u}" for n, v, u in zip(
            [f["name"] for f in nominal["frames"][1:-1]], nominal["q"], nominal["q_units"]))
        tools = data.get("accuracy", {}).get("per_pose", {}).get("tool_mm")
        blocks.append(Figure("fig-arm", figures.arm_drawing(nominal, "fig-arm", tools),
                             alt="Drawing of the nominal arm: the chain of joint origins, each "
                                 "joint's axis, the tool point and the mounting frame, in 3-D and "
                                 "seen from above.",
                             caption=f"The nominal arm at the reference configuration "
                                     f"({nominal['reference']}: {q}). Blue: joint origins and axes; "
                                     f"star: the tool point"
                                     + ("; triangles: the used tools" if nominal.get("tools") else "")
                                     + "; red, green, blue: the mounting frame's x, y, z. Grey dots "
                                       "(from above): the tool point at the workspace poses."))
        rows = tuple(Row((t["name"], t["from"], t["to"],
                          ", ".join(f"{v:g}" for v in t["xyz_mm"]),
                          ", ".join(f"{v:g}" for v in t["rpy_deg"]),
                          Cell(f"{t['length_mm']:g}", t["length_mm"])))
                     for t in nominal["transforms"])
        blocks.append(Table(f"Named transforms of the chain (nominal; convention "
                            f"{nominal['convention']})",
                            ("transform", "from", "to", "xyz (mm)", "rpy (deg)", "length (mm)"),
                            rows, left=5))
    if nominal and nominal.get("tools"):
        blocks.append(Table("Used tools (carried rigidly on the measured tool frame)",
                            ("tool", "offset from the tool point (mm)", "point at the reference (mm)",
                             "TCP calibration"),
                            tuple(Row((u["name"], ", ".join(f"{v:g}" for v in u["offset_mm"]),
                                       ", ".join(f"{v:g}" for v in u["origin_mm"]),
                                       u["tcp_calibration"])) for u in nominal["tools"]),
                            left=4))
    if tol:
        rows = tuple(Row((t["name"], t["band"], t["unit"], t["distribution"]
                          + (f" (±{t['k']:g}σ)" if t.get("k") else ""),
                          "feature: " + ", ".join(f"{k} ×{v:+g}" for k, v in t["moves"].items())
                          if t.get("feature") else "parameter"))
                     for t in tol)
        table = Table(f"Every tolerance input as the design writes it ({len(tol)} inputs)",
                      ("input", "band", "unit", "distribution", "what it moves"), rows,
                      left=5, sortable=True)
        blocks.append(table if len(rows) <= 15 else
                      Details(f"Every tolerance input as the design writes it ({len(tol)} inputs: "
                              f"band, unit, distribution, what it moves)", (table,)))
    s = data.get("settings", {})
    if s:
        eff = s.get("effects", {})
        effects = ", ".join(n for k, n in (("compliance", "drive compliance"),
                                           ("bearing_tilt", "bearing tilt"),
                                           ("encoder_quantisation", "encoder quantisation"))
                            if eff.get(k)) or "none"
        blocks.append(Facts((("model", s.get("model", "")), ("effects beside the tolerances", effects),
                             ("not modelled", s.get("not_modelled", "")),
                             ("workspace poses", f"{s.get('poses')} ({s.get('sampling')})"))))
    return Section("design", "The design", tuple(blocks))


# -- distribution -------------------------------------------------------------------------------
def distribution_section(data: dict) -> Optional[Section]:
    acc = data.get("accuracy", {})
    dist = acc.get("distribution")
    if not dist or not dist.get("n"):
        return None
    spec = acc["spec_accuracy_mm"]
    svg = figures.distribution([("uncalibrated", dist, figures.BLUE)], "fig-dist", spec,
                               xlabel=f"robot {acc['metric']} position error [mm]")
    return Section("distribution", "Distribution", (Figure(
        "fig-dist", svg,
        alt=f"Histogram and cumulative distribution of the robots' {acc['metric']} position "
            f"error, with the spec line at {spec:g} mm.",
        caption=f"The {dist['n']} simulated robots' {acc['metric']} position error over the "
                f"workspace poses: histogram (left) and empirical CDF (right); dashed: the spec "
                f"{spec:g} mm. Yield {fmt_pct(acc['yield'])} (95 % interval "
                f"{fmt_pct(acc['yield_ci'][0])} … {fmt_pct(acc['yield_ci'][1])})."),), major=False)


# -- workspace ------------------------------------------------------------------------------------
def workspace_section(data: dict, worst: int = 10) -> Optional[Section]:
    pp = data.get("accuracy", {}).get("per_pose")
    if not pp or not pp.get("rms_mm"):
        return None
    blocks = []
    if pp.get("tool_mm"):
        blocks.append(Figure("fig-workspace", figures.workspace_map(pp["tool_mm"], pp["rms_mm"],
                                                                    "fig-workspace"),
                             alt="Map of the RMS position error over the robots at each workspace "
                                 "pose, by the pose's reach and height.",
                             caption="Where the error is large: each workspace pose at its nominal "
                                     "tool point's reach and height, coloured by the RMS position "
                                     "error over the simulated robots."))
    an = data["accuracy"].get("analytic", {}).get("per_pose", {})
    if an.get("rms_mm"):
        blocks.append(Figure("fig-per-pose", figures.per_pose(pp["rms_mm"], an["rms_mm"],
                                                              pp["max_mm"], "fig-per-pose"),
                             alt="Per-pose RMS position error, Monte Carlo and first order, with "
                                 "the largest error at each pose.",
                             caption="Per-pose position error: the Monte-Carlo RMS over the robots "
                                     "against the first-order RMS √(tr JΣJᵀ + |Jμ|²), and the "
                                     "largest error seen at each pose."))
    rms = pp["rms_mm"]
    order = sorted(range(len(rms)), key=lambda i: -rms[i])[:worst]
    units = pp.get("q_units", [])
    names = [f["name"] for f in data.get("design", {}).get("nominal", {}).get("frames", [])[1:-1]] \
        or [f"q{i + 1}" for i in range(len(units))]
    header = (("pose",) + tuple(f"{n} ({u})" for n, u in zip(names, units))
              + ("RMS (mm)", "largest (mm)"))
    rows = tuple(Row((str(i),) + tuple(Cell(f"{v:.1f}", v) for v in pp["q"][i])
                     + (Cell(fmt_mm(rms[i]), rms[i]), Cell(fmt_mm(pp["max_mm"][i]), pp["max_mm"][i])))
                 for i in order)
    blocks.append(Table(f"The {len(order)} worst workspace poses (by RMS over the robots)", header,
                        rows, sortable=True))
    return Section("workspace", "Workspace", tuple(blocks))


# -- contributors ----------------------------------------------------------------------------------
def _sobol_table(rows, det, title) -> Table:
    rows = sorted(rows, key=lambda r: -(r["ST"] if r.get("ST") is not None else (r.get("S1") or 0.0)))
    desc = (det or {}).get("descriptions", {})
    return Table(title, ("input", "on the drawing", "S1 ± CI", "ST ± CI", "linear share"),
                 tuple(Row((r["name"], desc.get(r["name"], ""),
                            Cell(fmt_index(r.get("S1"), r.get("S1_conf")), r.get("S1")),
                            Cell(fmt_index(r.get("ST"), r.get("ST_conf")), r.get("ST")),
                            Cell(fmt_pct(r.get("linear_share")), r.get("linear_share"))))
                       for r in rows), left=2, sortable=True,
                 note="S1, ST: Sobol first-order and total indices with 95 % intervals; "
                      "S1 < ST is expected for the max and RMS metrics.")


def contributors_section(data: dict) -> Optional[Section]:
    an = data.get("accuracy", {}).get("analytic", {})
    contrib = an.get("contributions")
    blocks = []
    if contrib:
        blocks.append(Figure("fig-pareto", figures.pareto([c["name"] for c in contrib],
                                                          [c["linear_share"] for c in contrib],
                                                          "fig-pareto"),
                             alt="Pareto chart of the tolerance inputs' first-order shares of the "
                                 "mean-square position error.",
                             caption="Pareto of the first-order shares ‖J_k‖²σ_k² / Σ‖J_j‖²σ_j², "
                                     "pooled over the workspace poses (bars), and their cumulative "
                                     "share (line)."))
        top = Table("Largest first-order contributors", ("input", "tolerance", "distribution",
                                                         "share of the mean-square error",
                                                         "mean offset (mm)"),
                    tuple(Row((c["name"], c["tolerance"], c["distribution"],
                               Cell(fmt_pct(c["linear_share"]), c["linear_share"]),
                               Cell(fmt_mm(c["mean_offset_mm"], 4), c["mean_offset_mm"])))
                          for c in contrib), left=3, sortable=True,
                    note="First-order (RSS) shares pooled over the workspace poses; not a Sobol "
                         "index of the metric.")
        if len(contrib) > 15:
            blocks.append(Table(top.title + " (the first 15)", top.header, top.rows[:15], left=3))
            blocks.append(Details(f"All {len(contrib)} inputs (sortable)", (top,)))
        else:
            blocks.append(top)
    det = data.get("sensitivity_details", {})
    after_det = data.get("sensitivity_after_calibration_details", det)
    runs = [("uncalibrated", "fig-sobol", data.get("sensitivity"), det),
            ("after calibration", "fig-sobol-after", data.get("sensitivity_after_calibration"),
             after_det)]
    for tool, rows in sorted((data.get("sensitivity_after_calibration_per_tool") or {}).items()):
        runs.append((f"after calibration, at tool {tool}",
                     "fig-sobol-after-" + re.sub(r"[^\w-]", "-", str(tool)), rows,
                     ((after_det or {}).get("per_tool") or {}).get(tool, after_det)))
    for label, fid, rows, d in runs:
        if not rows:
            continue
        d = d or {}
        head = (f"Sensitivity, {label}: {d.get('output', '')} — {d.get('method', '')}, "
                f"N = {d.get('n', '')}")
        blocks.append(Figure(fid, figures.sobol(rows, fid),
                             alt=f"Bar chart of Sobol first-order and total indices ({label}) with "
                                 f"their 95 % intervals.",
                             caption=head + ". Bars: S1 and ST of the 15 largest, with 95 % "
                                            "intervals."))
        blocks.append(Details(f"Sobol indices, {label}: every input", (_sobol_table(rows, d, head),)))
    return Section("contributors", "Contributors", tuple(blocks)) if blocks else None


__all__ = ["verdicts", "key_facts", "capability_section", "design_section",
           "distribution_section", "workspace_section", "contributors_section", "fmt_share"]
