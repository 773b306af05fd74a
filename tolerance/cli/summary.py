"""The terminal summaries of the commands (rich tables on stdout, errors on
stderr): part of the command line, the only place besides it that prints."""
from __future__ import annotations

from pathlib import Path

from rich.console import Console
from rich.table import Table
from rich.text import Text

from ..report import fmt_pct as format_yield
from ..report import (allocation_sentences, changed_tolerances, contributor_label, fmt_factor,
                      fmt_mm, fmt_mm_sig, fmt_share, loosen_check_sentence,
                      ordered_recommendations)

out = Console(highlight=False)
err = Console(stderr=True, highlight=False)



def yield_interval(lo, hi) -> str:
    """A yield interval with both ends to the digits the lower one needs: an
    upper end of 0.9999999999 reads '100.00 %', not '100.00000000 %'.

    >>> yield_interval(0.998107, 0.9999999999), yield_interval(0.9, 1.0)
    ('99.81 % … 100.00 %', '90.00 % … 100 %')
    """
    low = format_yield(lo)
    if lo is None or hi is None or lo >= 1.0:
        return f"{low} … {format_yield(hi)}"
    digits = len(low.split()[0].partition(".")[2])
    high = "100 %" if hi >= 1.0 else f"{100.0 * hi:.{digits}f} %"
    return f"{low} … {high}"


def print_summary(result: dict) -> None:
    acc = result["accuracy"]
    s = result["settings"]
    out.print(f"[bold]{result['design']['name']}[/bold] — {s['samples']} simulated robots × "
              f"{s['poses']} workspace poses, seed {result['seed']}, metric: {acc['metric']} "
              f"position error over the poses")
    eff = s["effects"]
    parts = [name for key, name in (("compliance", "drive compliance under gravity and payload"),
                                    ("bearing_tilt", "base-bearing tilt"),
                                    ("encoder_quantisation", "encoder quantisation"))
             if eff.get(key)]
    out.print("Geometric errors from the tolerances" + (", " + ", ".join(parts) if parts else "")
              + "; random repeatability (backlash, friction) is not modelled.", markup=False)
    t = Table(title="Position error of the tool point (mm), over the population", title_justify="left")
    for c in ("figure", "value", "95 % interval"):
        t.add_column(c, justify="right" if c != "figure" else "left")
    for label, key in (("mean", "mean"), ("P95", "p95"), ("P99.73", "p99_73")):
        lo, hi = acc[f"{key}_ci_mm"]
        t.add_row(label, fmt_mm(acc[f"{key}_mm"]), f"{fmt_mm(lo)} … {fmt_mm(hi)}")
    t.add_row("max", fmt_mm(acc["max_mm"]), "")
    lo, hi = acc["yield_ci"]
    t.add_row(f"yield (≤ {acc['spec_accuracy_mm']:g} mm)", format_yield(acc["yield"]),
              yield_interval(lo, hi))
    out.print(t)
    an = acc["analytic"]
    out.print(f"First-order cross-check: RMS over poses {an['rms_over_poses_mm']:.4f} mm analytic vs "
              f"{an['monte_carlo_rms_over_poses_mm']:.4f} mm Monte Carlo; worst case over the "
              f"tolerance limits {an['worst_case_max_mm']:.3f} mm.")
    top = Table(title="Largest first-order contributors (share of the mean-square error)",
                title_justify="left")
    for c in ("tolerance input", "tolerance", "linear share", "mean offset (mm)"):
        top.add_column(c, justify="left" if c == "tolerance input" else "right")
    for c in an["contributions"][:8]:
        top.add_row(c["name"], c["tolerance"], f"{100 * c['linear_share']:.1f} %",
                    fmt_mm(c["mean_offset_mm"], 4))
    out.print(top)
    if "sensitivity" in result:
        print_sensitivity(result)
    for note in result.get("notes", []):
        out.print(f"note: {note}", markup=False)
    _print_tools(acc, "uncalibrated")
    out.print(verdict_line(acc, "SPEC"))


def _print_tools(block: dict, when: str) -> None:
    """One line per used tool (robot.tools): its figures and verdict."""
    for u, b in (block.get("per_tool") or {}).items():
        p = b.get("p99_73_mm", b.get("robot_metric_p95_mm"))
        label = "P99.73" if "p99_73_mm" in b else "robot P95"
        text = (f"tool {u} ({when}): RMS {fmt_mm(b['rms_mm'])} mm, " if "rms_mm" in b
                else f"tool {u} ({when}): mean {fmt_mm(b['mean_mm'])} mm, ")
        text += f"{label} {fmt_mm(p)} mm"
        if "verdict" in b:
            lo, hi = b["yield_ci"]
            text += (f", yield {format_yield(b['yield'])} ({format_yield(lo)} … "
                     f"{format_yield(hi)}): {b['verdict'].replace('_', ' ')}")
        out.print(Text(text))
    if block.get("judged_on"):
        out.print(Text(f"The verdict is judged on {block['judged_on']} (a robot passes only if "
                       f"every used tool passes)."))


VERDICT_WORDS = {"met": "[green]{} MET[/green]", "not_met": "[red]{} NOT MET[/red]",
                 "not_shown": "[yellow]{} NOT SHOWN[/yellow]"}


def verdict_line(block: dict, what: str) -> str:
    """One line on an accuracy block's verdict, with the interval it rests on."""
    req = block["yield_required"]
    spec = block.get("spec_accuracy_mm", block.get("spec_mm"))
    lo, hi = block["verdict_yield_ci"]
    looks = block.get("verdict_looks", 1)
    line = (f"{VERDICT_WORDS[block['verdict']].format(what)}: yield "
            f"{format_yield(block['yield'])} (interval {yield_interval(lo, hi)}"
            + (f", Bonferroni over {looks} looks" if looks > 1 else "")
            + f") against the required {format_yield(req)} for {block['metric']} error ≤ "
            f"{spec:g} mm.")
    if block.get("binding") is False:
        line += " It does not bind (spec.applies_to)."
    elif block["verdict"] == "not_shown":
        n = block["robots_needed_for_confidence"]
        line += (" The sample cannot tell"
                 + (f": about {n} simulated robots would show it at this rate." if n else "."))
    return line


def _pm(v, conf):
    if v is None:
        return "—"
    return f"{v:.3f}" + ("" if conf is None else f" ± {conf:.3f}")


def print_sensitivity(result: dict, top: int = 10) -> None:
    det = result["sensitivity_details"]
    rows = sorted(result["sensitivity"], key=lambda r: -(r["ST"] if r["ST"] is not None
                                                         else (r["S1"] or 0.0)))
    t = Table(title=f"Top contributors — {det['output']}; {det['method']}, N = {det['n']}"
                    f" ({det['n_evaluations']} model runs)", title_justify="left")
    for c in ("input", "on the drawing", "S1 ± CI", "ST ± CI", "linear share"):
        t.add_column(c, justify="left" if c in ("input", "on the drawing") else "right")
    for r in rows[:top]:
        share = r["linear_share"]
        t.add_row(r["name"], det["short_descriptions"].get(r["name"], ""), _pm(r["S1"], r["S1_conf"]),
                  _pm(r["ST"], r["ST_conf"]), "—" if share is None else f"{100 * share:.1f} %")
    out.print(t)
    out.print("S1, ST: Sobol indices of the output named above; linear share: "
              + det["linear_share_is"] + ".", markup=False)
    for g, recs in det.get("groups", {}).items():
        parts = ", ".join(f"{r['name']} {_pm(r['ST'], r['ST_conf'])}"
                          for r in sorted(recs, key=lambda r: -(r["ST"] or 0))[:6])
        out.print(f"by {g} (ST): {parts}", markup=False)


def print_sensitivity_after_calibration(result: dict, top: int = 10) -> None:
    """Sobol after calibration, in the forward table's form."""
    out.print("Sensitivity after calibration (which tolerances still matter once the robots "
              "are calibrated):", markup=False)
    details = result["sensitivity_after_calibration_details"]
    print_sensitivity({"sensitivity": result["sensitivity_after_calibration"],
                       "sensitivity_details": details}, top)
    for u, recs in (result.get("sensitivity_after_calibration_per_tool") or {}).items():
        out.print(f"… at tool {u} (its own mount among the inputs):", markup=False)
        print_sensitivity({"sensitivity": recs, "sensitivity_details": details["per_tool"][u]},
                          top)


def print_calibration(result: dict) -> None:
    c = result["calibration"]
    s = c["settings"]
    out.print(f"[bold]{result['design']['name']}[/bold] — simulated calibration: {s['robots']} robots, "
              f"{s['measurements']} {s['measure']} measurements ({s['pose_selection']}, {s['index']}), "
              f"noise σ {s['noise_position_mm']:g} mm, measured at "
              f"{s.get('measured_point', 'robot.tool')}, validated on {s['validation_poses']} "
              f"configurations over the workspace")
    out.print(f"identifiable parameters: {c['parameters_identifiable']} of {c['parameters_total']} "
              f"(literature count {c['literature_count']}); condition number "
              f"{c['condition_number']:.3g}; O1 {c['observability']['O1']:.4g}", markup=False)
    for note in c["notes"]:
        out.print(f"  note: {note}", markup=False, soft_wrap=True)
    for w in c["weak_directions"]:
        out.print(f"  weak: {w}", markup=False, soft_wrap=True)
    t = Table(title="Position error at the validation configurations (mm)", title_justify="left")
    for col in ("", "mean", "RMS", "max", f"robot {c['before']['metric']} (mean)", "yield"):
        t.add_column(col, justify="left" if col == "" else "right")
    for label in ("before", "after"):
        b = c[label]
        t.add_row(label, f"{b['mean_mm']:.3f}", f"{b['rms_mm']:.3f}",
                  f"{b['max_mm']:.3f}", f"{b['robot_metric_mean_mm']:.3f}",
                  format_yield(b["yield"]) + f" (≤ {b['spec_mm']:g})" if "yield" in b else "—")
    out.print(t)
    for name, rows in c["studies"].items():
        if isinstance(rows, dict):          # observability study
            corr = ", ".join(f"{k} {v:+.2f}" if v is not None else f"{k} —"
                             for k, v in rows["spearman_vs_after_rms"].items())
            out.print(f"study observability: Spearman correlation of index and RMS after "
                      f"calibration over {len(rows['sets'])} random sets: {corr}", markup=False)
            continue
        st = Table(title=f"study: {name} (mm; the JSON has every column)", title_justify="left")
        keys = [k for k in rows[0] if not k.startswith("before_")]
        for k in keys:
            st.add_column(k.replace("_mm", "").replace("_", " "),
                          justify="left" if isinstance(rows[0][k], str) else "right")
        for r in rows:
            st.add_row(*[f"{r[k]:.4g}" if isinstance(r[k], float) else str(r[k]) for k in keys])
        out.print(st)


TERMINAL_ROWS = 15      # longer tables are cut here: the JSON and the report have every row
ACTION_STYLE = {"tighten": "red", "loosen": "green"}


def _more(n_shown: int, n_all: int) -> None:
    if n_all > n_shown:
        out.print(f"… {n_all - n_shown} more in the JSON/report", markup=False)


def print_inverse(result: dict) -> None:
    """The inverse mode: what is left after calibration, the recommendations,
    the loosening check and the allocation."""
    inv = result["inverse"]
    _print_contributors(inv)
    _print_recommendations(result["recommendations"])
    for note in inv.get("notes", ()):
        out.print(f"note: {note}", markup=False, soft_wrap=True)
    out.print(loosen_check_sentence(inv["loosen_check"], inv["settings"], inv.get("after")),
              markup=False, soft_wrap=True)
    if result.get("allocation") is not None:
        _print_allocation(result["allocation"], inv["settings"].get("robots"))
    growth = inv["settings"].get("growth")
    if growth and len(growth["looks"]) > 1:
        out.print("The calibrated population grew until its verdict was decided: "
                  + " → ".join(f"{x['robots']} robots ({x['verdict'].replace('_', ' ')})"
                               for x in growth["looks"])
                  + f" (planned looks {', '.join(map(str, growth['planned_looks']))}).",
                  markup=False, soft_wrap=True)
    if inv.get("factors"):
        print_factors(inv)
        print_measurement_alternatives(inv)
    after = result.get("accuracy_after_calibration") or {}
    _print_tools(after, "after calibration")
    if after.get("verdict") is not None:
        out.print(verdict_line(after, "PROMISE AFTER CALIBRATION"), soft_wrap=True)


FACTOR_ROWS = 5     # upgrades shown, and as many savings


def factor_sentence(row: dict) -> str:
    """One variant in words: "J2 drive stiffness ×2: −21 % RMS after calibration …"."""
    pct = lambda x: f"{'−' if x < 0 else '+'}{abs(x):.0f} %"
    text = (f"{row['change']}: {pct(row['change_rms_pct'])} RMS after calibration "
            f"({fmt_mm_sig(row['after_rms_mm'])} mm), figure {fmt_mm_sig(row['figure_mm'])} mm")
    tools = row.get("per_tool") or {}
    if tools:
        text += " judged on every used tool (" + ", ".join(
            f"tool {u} {fmt_mm_sig(b['figure_mm'])} mm" for u, b in tools.items()) + ")"
    sim = row.get("simulated")
    if sim is not None:
        on = f" on {sim['robots']} robots" if sim.get("robots") else ""
        text += (f"; simulated{on} {fmt_mm_sig(sim['after_rms_mm'])} mm RMS, "
                 f"{pct(sim['change_rms_pct'])}")
        same = sim.get("first_order_same_robots")
        if same is not None:
            text += f" (first order {pct(same['change_rms_pct'])})"
        if sim.get("per_tool"):
            text += ", " + ", ".join(f"tool {u} {fmt_mm_sig(b['figure_mm'])} mm"
                                     for u, b in sim["per_tool"].items())
    return text


def print_measurement_alternatives(inv: dict) -> None:
    """What measuring the flange's orientation would change, per used tool."""
    rows = inv.get("measurement_alternatives") or []
    if not rows:
        return
    tools = list(rows[0].get("per_tool") or {})
    where = ("at " + ", ".join(f"tool {u}" for u in tools)) if tools else "at the measured point"
    out.print(f"Measuring the orientation too (figure after calibration {where}, at the "
              f"required yield, with its interval):", markup=False)
    for r in rows:
        blocks = [(f"tool {u}", b) for u, b in r["per_tool"].items()] if tools else \
            [("", r)]
        parts = []
        for label, b in blocks:
            lo, hi = b["figure_ci_mm"]
            ci = "" if lo is None else (f" (≥ {fmt_mm_sig(lo)})" if hi is None else
                                        f" ({fmt_mm_sig(lo)} … {fmt_mm_sig(hi)})")
            parts.append(f"{label + ' ' if label else ''}{fmt_mm_sig(b['figure_mm'])} mm{ci}")
        how = " (first order)" if r.get("not_simulated") else \
            (" (simulated)" if r.get("simulated") else "")
        out.print(f"  {r['change']}: " + "; ".join(parts) + how, markup=False, soft_wrap=True)


def print_factors(inv: dict) -> None:
    """What to buy: the best upgrades and what the savings would cost, in words."""
    rows = inv["factors"]
    ups = [r for r in rows if not r.get("saving")][:FACTOR_ROWS]
    downs = [r for r in rows if r.get("saving")][:FACTOR_ROWS]
    out.print("What to buy (same robots, first order; the top ones simulated):", markup=False)
    for r in ups:
        out.print(f"  {factor_sentence(r)}", markup=False, soft_wrap=True)
    if downs:
        out.print("What the savings would cost:", markup=False)
        for r in downs:
            out.print(f"  {factor_sentence(r)}", markup=False, soft_wrap=True)


def print_allocation_at_edge(alloc: dict) -> None:
    """`tolerance allocate`: each allocation's constraints at their edge and its bands."""
    for key, res in alloc.items():
        what = key.replace("_", " ")
        if not res.get("feasible"):
            out.print(f"Allocation {what}: not feasible — {res.get('note', '')}", markup=False,
                      soft_wrap=True)
            continue
        out.print(f"Allocation {what}: cost {res['cost_design']:.4g} → {res['cost_allocated']:.4g}"
                  f"; at its edge: {'yes' if res['at_edge'] else 'NO'}; exchange test "
                  f"{'passed' if res['exchange_passed'] else 'NOT passed'}", markup=False)
        for c in res["constraints"]:
            out.print(f"  {c['name'].replace('_', ' ')}: simulated {fmt_mm_sig(c['simulated_mm'])} "
                      f"mm = {c['ratio']:.3f} × limit {fmt_mm_sig(c['limit_mm'])} mm (first order "
                      f"{fmt_mm_sig(c['first_order_mm'])})" + ("" if c["active"] else ", not active")
                      + (f"; yield at the limit: {c['verdict']}" if c.get("verdict") else ""),
                      markup=False)
        t = Table(title=f"Bands {what}", title_justify="left")
        for c in ("input", "design", "allocated", "factor", "held at"):
            t.add_column(c, no_wrap=True, justify="right" if c == "factor" else "left")
        for b in res["tolerances"]:
            t.add_row(Text(b["name"]), Text(b["design"]), Text(b["allocated"]),
                      fmt_factor(b["factor"]), b["at_bound"] or "")
        out.print(t)


def _print_contributors(inv: dict) -> None:
    rms, share = inv["contributors_rms_mm"], inv["contributors_share"]
    t = Table(title="After calibration: what is left — RMS over the robots and validation "
                    "poses, share of the mean square", title_justify="left")
    for c in ("origin", "RMS (mm)", "share"):
        t.add_column(c, justify="left" if c == "origin" else "right")
    for k in share:
        t.add_row(contributor_label(k), fmt_mm_sig(rms[k]), fmt_share(share[k]))
    t.add_row("total (the simulated robots)", fmt_mm_sig(rms["total"]), "")
    out.print(t)


def _print_recommendations(recs: list) -> None:
    rows = ordered_recommendations(recs)
    t = Table(title="Recommendations — effect: RMS error each input alone brings at the "
                    "validation poses (first order), before and after calibration",
              title_justify="left")
    for c in ("input", "tolerance", "action", "factor"):     # never cut a name or a band
        t.add_column(c, no_wrap=c != "action", justify="right" if c == "factor" else "left")
    for c in ("before (mm)", "after (mm)", "share after"):
        t.add_column(c, justify="right", overflow="fold")     # a narrow log folds, never cuts
    for r in rows[:TERMINAL_ROWS]:
        # Text, not markup: names and bands come from the design file
        t.add_row(Text(r["name"]), Text(r["tolerance"]),
                  Text(r["action"], style=ACTION_STYLE.get(r["action"], "")),
                  fmt_factor(r["factor"]), fmt_mm_sig(r["effect_before_mm"]),
                  fmt_mm_sig(r["effect_after_mm"]), fmt_share(r["share_after"]))
    out.print(t)
    _more(TERMINAL_ROWS, len(rows))


def _print_allocation(alloc: dict, robots) -> None:
    for line in allocation_sentences(alloc, robots):
        out.print(line, markup=False, soft_wrap=True)
    changed = changed_tolerances(alloc)
    if not changed:
        return
    t = Table(title="Allocated tolerances (the bands that change)", title_justify="left")
    for c in ("input", "design", "allocated", "factor"):
        t.add_column(c, justify="right" if c == "factor" else "left")
    for row in changed[:TERMINAL_ROWS]:
        t.add_row(Text(row["name"]), Text(row["design"]), Text(row["allocated"]),
                  fmt_factor(row["factor"]))
    out.print(t)
    _more(TERMINAL_ROWS, len(changed))


CHECK_STYLE = {"met": "green", "not_met": "red", "regression": "red", "invalid": "yellow",
               "error": "magenta"}


def print_check(res: dict) -> None:
    t = Table(title="Design check", title_justify="left")
    for c in ("file", "status", "mean (mm)", "P99.73 (mm)", "yield", "regressions"):
        t.add_column(c, justify="left" if c in ("file", "status", "regressions") else "right")
    for e in res["designs"]:
        f = e["figures"]
        regs = ", ".join(f"{r['figure']} {r['baseline']:.4g} → {r['now']:.4g}"
                         for r in e["regressions"])
        # the file, not the design's (often long) name: what a pipeline log points at
        t.add_row(Text(Path(e["file"]).name), Text(e["status"], style=CHECK_STYLE[e["status"]]),
                  fmt_mm(f.get("mean_mm")), fmt_mm(f.get("p99_73_mm")),
                  format_yield(f["yield"]) if "yield" in f else "", Text(regs))
    out.print(t)
    for e in res["designs"]:
        if e["status"] in ("invalid", "error"):
            out.print(e["message"].rstrip(), markup=False, soft_wrap=True)
    s = res["summary"]
    out.print(", ".join(f"{v} {k.replace('_', ' ')}" for k, v in s.items() if v)
              + f" — exit {res['exit_code']}", markup=False)
    for n in res.get("notes", ()):
        out.print(f"note: {n}", markup=False, soft_wrap=True)
    if res["baseline_designs_not_checked"]:
        out.print("in the baseline but not checked: " + ", ".join(res["baseline_designs_not_checked"]),
                  markup=False, soft_wrap=True)


def print_asbuilt(data: dict) -> None:
    a = data["as_built"]
    verdict = "[green]holding[/green]" if a["holding"] else "[red]not holding[/red]"
    out.print(f"[bold]{data['design']['name']}[/bold] — {a['robots']} measured robots, "
              f"{a['directions_judged']} identified directions: production is {verdict} the "
              f"design's tolerances", soft_wrap=True)
    m, sp = a["mean_test"], a["spread_test"]
    out.print(f"  centre: χ² {m['chi2']:.1f} on {m['dof']} (p = {m['p']:.3g}); spread: ratio "
              f"{sp['ratio']:.3f} of the assumed (p = {sp['p']:.3g})", markup=False,
              soft_wrap=True)
    ms = a["mean_shift"]
    if ms.get("most_like") and m["p"] < 0.001:
        like = ms["most_like"][0]
        out.print(f"  off-centre like {like['input']} off by {like['shift']:+.3g} {like['unit']} "
                  f"(match {like['cos2']:.0%}); combination {ms['components']}", markup=False,
                  soft_wrap=True)
    if sp["p"] < 0.001:
        for dirn in a["widest_directions"][:2]:
            like = dirn["most_like"][0]
            out.print(f"  spread ×{dirn['variance_ratio']:.2f} in variance (chance alone "
                      f"≈ ×{dirn['chance_edge']:.2f}) along {dirn['components']} — most like "
                      f"{like['input']} (match {like['cos2']:.0%})", markup=False, soft_wrap=True)
    # what explains the spread first: inputs that are off only because their
    # footprints overlap an attributed one are named after it, without a band
    named = {x["input"] for x in a.get("attribution", ())} | \
        {n for x in a.get("attribution", ()) for n in x["indistinguishable_from"]}
    if a.get("attribution"):
        out.print("  the spread is explained by: " + "; ".join(
            f"{x['input']} ({x['tolerance']}) built ×{x['band_factor']:.2f}"
            + (f" (or {', '.join(x['indistinguishable_from'])})" if x["indistinguishable_from"]
               else "") for x in a["attribution"]), markup=False, soft_wrap=True)
    for x in a.get("centre_attribution", ()):
        out.print(f"  the centre is explained by: {x['input']} ({x['tolerance']}) off by "
                  f"{x['offset']:+.3g} {x['offset_unit']} (p = {x['p']:.2g})", markup=False,
                  soft_wrap=True)
    centred = {x["input"] for x in a.get("centre_attribution", ())}
    overlap = []
    for row in a["inputs"]:
        if not row["off"] or row["input"] in named or row["input"] in centred:
            continue
        if a.get("attribution") or centred:
            overlap.append(row["input"])
            continue
        wide = (f"built ×{row['band_factor']:.2f} its band" if row["band_factor"] is not None
                else f"variance ×{row['variance_ratio']:.2f} along it")
        out.print(f"  [red]off[/red] {row['input']} ({row['tolerance']}): {wide} "
                  f"(p = {row['p_spread']:.2g}); centre {row['offset']:+.3g} {row['offset_unit']} "
                  f"(p = {row['p_centre']:.2g})", soft_wrap=True)
    if overlap:
        out.print(f"  also off along their own footprints, which overlap the above (no band of "
                  f"their own is shown): {', '.join(overlap)}", markup=False, soft_wrap=True)
    rob = a.get("robots_identified") or []
    if rob and rob[0]["identified_compliance"]:
        import statistics
        parts = []
        for i, x in enumerate(rob[0]["identified_compliance"]):
            vals = [r["identified_compliance"][i]["value"] for r in rob]
            parts.append(f"{x['joint']} {statistics.fmean(vals):.4g} rad/(N·m) "
                         f"(robots' sd {statistics.pstdev(vals):.2g})")
        out.print("  identified compliances: " + "; ".join(parts), markup=False, soft_wrap=True)
    rr = a.get("rerun")
    if rr:
        dsg, blt = rr["design"], rr["as_built"]
        changed = ", ".join(f"{c['input']} {c['design']} → {c['as_built']}" for c in rr["changes"])
        out.print(f"  rerun ({rr['samples']} robots, {rr['metric']} over the workspace) with "
                  f"{changed or 'the design tolerances (nothing differs)'}:", markup=False,
                  soft_wrap=True)
        for label, f in (("design", dsg), ("as built", blt)):
            out.print(f"    {label:9s} mean {f['mean_mm']:.3f}, P95 {f['p95_mm']:.3f}, P99.73 "
                      f"{f['p99_73_mm']:.3f} mm; yield (≤ {rr['spec_mm']:g} mm) "
                      f"{format_yield(f['yield'])}", markup=False, soft_wrap=True)
    flagged = a["robots_out_of_family"]
    out.print(f"  robots out of family (p < 0.0027): {', '.join(map(str, flagged)) or 'none'}",
              markup=False, soft_wrap=True)
    acc = a.get("accuracy")
    if acc:
        out.print(f"  workspace accuracy ({acc['metric']}, geometry): as built mean "
                  f"{acc['as_built']['mean_mm']:.3f} mm, P95 {acc['as_built']['p95_mm']:.3f} mm; "
                  f"design mean {acc['design']['mean_mm']:.3f} mm, P95 "
                  f"{acc['design']['p95_mm']:.3f} mm (KS p = {acc['ks_p']:.3g})", markup=False,
                  soft_wrap=True)
    for n in a["notes"]:
        out.print(f"  note: {n}", markup=False, soft_wrap=True)




def print_measured_robot(data: dict) -> None:
    """One robot calibrated from its measurement file."""
    c = data["calibration"]
    v = c["validation"]
    m = data["measurements"]
    out.print(f"[bold]{data['design']['name']}[/bold] — one measured robot, {m['file']} "
              f"({m['layout']} layout, {m['rows']} configurations)", soft_wrap=True)
    k = len(c["identified_compliance"])
    out.print(f"  {c['parameters_total']} geometric parameters"
              + (f" and {k} compliances" if k else "")
              + f": {c['parameters_identifiable']} directions identifiable, "
              f"{c['parameters_fitted']} fitted (condition number {c['condition_number']:.3g}); "
              f"{c['message']}", markup=False, soft_wrap=True)
    out.print(f"  residual RMS {fmt_mm(c['residual_rms_mm'])} mm (nominal model: "
              f"{fmt_mm(c['residual_rms_before_mm'])} mm)", markup=False)
    t = Table(title="Identified parameters (largest relative to their std)", title_justify="left")
    for col in ("parameter", "value", "std", "unit", "status"):
        t.add_column(col, justify="left" if col in ("parameter", "unit", "status") else "right")
    shown = sorted((p for p in c["identified"] if p["status"] in ("alone", "in_combination")),
                   key=lambda p: -abs(p["value"]) / max(p["std"], 1e-300))
    for p in shown[:12]:
        t.add_row(p["name"], f"{p['value']:+.4g}", f"{p['std']:.2g}", p["unit"], p["status"])
    out.print(t)
    _more(min(12, len(shown)), len(shown))
    for x in c["identified_compliance"]:
        k = x["stiffness_N_m_per_rad"]
        out.print(f"  compliance {x['joint']}: {x['value']:.4g} ± {x['std']:.2g} rad/(N·m)"
                  + (f" (stiffness {k:.4g} N·m/rad)" if k else ""), markup=False)
    for o in c["outliers"]:
        out.print(f"  outlier: line {o['line']} (configuration {o['configuration']}, "
                  f"p = {o['p']:.2g} < {o['threshold_p']:.2g})"
                  + (" — left out" if o["dropped"] else ""), markup=False)
    out.print(f"  validation ({v['method']}, instrument noise included): mean "
              f"{fmt_mm(v['mean_mm'])}, RMS {fmt_mm(v['rms_mm'])}, max {fmt_mm(v['max_mm'])} mm "
              f"(the noise alone: RMS {fmt_mm(v['noise_rms_mm'])} mm; the model's own, noise "
              f"taken out: RMS {fmt_mm(v['model_rms_mm'])} mm)", markup=False, soft_wrap=True)
    for n in c["notes"]:
        out.print(f"  note: {n}", markup=False, soft_wrap=True)
    for what, path in data.get("exports", {}).items():
        out.print(f"  wrote {what}: {path}", markup=False)
    if "verdict" in v:
        verdict = {"met": "[green]SPEC MET[/green]", "not_met": "[red]SPEC NOT MET[/red]",
                   "not_shown": "[yellow]SPEC NOT SHOWN[/yellow]"}[v["verdict"]]
        ci = v.get("metric_ci_mm")
        out.print(f"{verdict}: validated {v['metric']} {fmt_mm(v['metric_mm'])} mm"
                  + (f" (95 % interval {fmt_mm(ci[0])} … {fmt_mm(ci[1])})" if ci else "")
                  + f" against {v['spec_mm']:g} mm after calibration")


def print_calibrated_robot(data: dict) -> None:
    """`analyse --identified`: one calibrated robot over the workspace."""
    c = data["calibrated_robot"]
    dev, sd = c["deviation_from_nominal"], c["prediction_std"]
    out.print(f"[bold]{data['design']['name']}[/bold] — the robot calibrated in "
              f"{data['identified']['file']}, over {c['poses']} workspace poses", soft_wrap=True)
    out.print(f"  deviation from the nominal model: mean {fmt_mm(dev['mean_mm'])}, max "
              f"{fmt_mm(dev['max_mm'])} mm ({c['metric']} {fmt_mm(dev['metric_mm'])} mm against "
              f"the {dev['spec_mm']:g} mm spec: {'met' if dev['spec_met'] else 'not met'} "
              f"uncalibrated)", markup=False, soft_wrap=True)
    out.print(f"  prediction std of the calibrated model: mean {fmt_mm(sd['mean_mm'], 4)}, max "
              f"{fmt_mm(sd['max_mm'], 4)} mm (instrument noise of the calibration)",
              markup=False, soft_wrap=True)
