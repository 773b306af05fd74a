"""The report's sections of calibration: the simulated calibration and its
studies, the inverse mode (what is left, what to buy, what to tighten, keep or
loosen, the allocation) and one robot calibrated from its measurement file."""
from __future__ import annotations

import re
from itertools import groupby
from typing import Optional

from . import figures
from .report_blocks import (Cell, Details, Facts, Figure, Para, Row, Section, Table, allocation_sentences,
                            changed_tolerances, contributor_label, fmt_factor, fmt_mm,
                            fmt_mm_sig, fmt_pct, fmt_share, loosen_check_sentence,
                            ordered_recommendations)

# a study's x axis: (its key, the axis label with its unit, scale to that unit, log)
STUDY_AXES = {"measurements": ("measurements", "measurements per robot [count]", 1.0, True),
              "noise": ("noise_mm", "instrument noise σ [mm]", 1.0, True),
              "region": ("range_share", "calibrated region: share of each joint's range "
                                        "(mean over the joints) [%]", 100.0, False)}
STUDY_WHAT = {
    "measurements": "random measurement sets of growing size",
    "noise": "the same poses measured with the instrument's noise σ varied",
    "region": "calibrated in boxes of growing size, validated over the whole workspace",
    "selection": "the optimised pose set against a random set of the same size and region",
    "compliance": "compliance left out, modelled but not identified, identified (the thesis' "
                  "Table 1)"}
FIGURE_WORDS = {"mean": ("mean", figures.BLUE), "rms": ("RMS", figures.ORANGE),
                "max": ("max", figures.GREEN)}

def _c(x, fmt=fmt_mm):
    return Cell(fmt(x), x)


# -- the simulated calibration ----------------------------------------------------------------
def calibration_section(data: dict) -> Optional[Section]:
    cal = data.get("calibration")
    if not cal or "before" not in cal:
        return None
    blocks = []
    facts = [("identifiable parameters", f"{cal['parameters_identifiable']} of "
                                         f"{cal['parameters_total']}"
              + (f" (literature count {cal['literature_count']})" if "literature_count" in cal else "")),
             ("condition number", f"{cal['condition_number']:.3g}")]
    obs = cal.get("observability") or {}
    if obs:
        facts.append(("observability of the measured set",
                      ", ".join(f"{k} {v:.4g}" for k, v in obs.items())))
    s = cal.get("settings", {})
    if s:
        facts.append(("procedure", f"{s.get('measurements')} {s.get('measure')} measurements "
                                   f"({s.get('pose_selection')}, {s.get('index')}), noise σ "
                                   f"{s.get('noise_position_mm')} mm, measured at "
                                   f"{s.get('measured_point', 'robot.tool')}, {s.get('robots')} "
                                   f"robots, validated at {s.get('validation_poses')} "
                                   f"configurations"))
    comp = cal.get("identified_compliance_rad_per_Nm") or {}
    if comp:
        facts.append(("identified compliance (first robot)",
                      ", ".join(f"{j} {v * 1e6:.3g} µrad/(N·m)" for j, v in comp.items())))
    blocks.append(Facts(tuple(facts)))
    rows = []
    for label in ("before", "after"):
        b = cal[label]
        rows.append(Row((label, _c(b["mean_mm"]), _c(b["rms_mm"]), _c(b["max_mm"]),
                         Cell(fmt_pct(b.get("yield")) + (f" (≤ {b['spec_mm']:g} mm)"
                                                         if "spec_mm" in b else ""), b.get("yield")))))
    blocks.append(Table("Position error at the validation configurations, before and after "
                        "calibration", ("", "mean (mm)", "RMS (mm)", "max (mm)", "yield"), tuple(rows)))
    before, after = cal["before"].get("distribution"), cal["after"].get("distribution")
    if before and after and before.get("n") and after.get("n"):
        blocks.append(Figure("fig-cal-dist", figures.distribution(
            [("before calibration", before, figures.GREY), ("after calibration", after, figures.BLUE)],
            "fig-cal-dist", cal["after"].get("spec_mm"),
            xlabel=f"robot {cal['after'].get('metric', 'max')} error at the validation poses [mm]"),
            alt="Histograms and cumulative distributions of the calibrated robots' error before and "
                "after calibration, with the after-calibration promise.",
            caption=f"The {after['n']} simulated robots before and after calibration; dashed: the "
                    f"after-calibration promise."))
    if cal.get("unidentifiable"):
        blocks.append(Table(f"What the measurements cannot tell apart ({len(cal['unidentifiable'])} "
                            f"combinations)", ("combination",),
                            tuple(Row((u,)) for u in cal["unidentifiable"])))
    for w in cal.get("weak_directions", ()):
        blocks.append(Para(f"weak: {w}", "note"))
    for n in cal.get("notes", ()):
        blocks.append(Para(f"note: {n}", "note"))
    blocks.extend(_studies(cal.get("studies") or {}, cal["after"].get("spec_mm")))
    return Section("calibration", "Simulated calibration", tuple(blocks))


def _study_series(rows) -> list:
    """(label, key, dashed, colour) of each error figure the rows hold: after
    calibration solid, before dashed, one colour per figure."""
    out = []
    for when in ("after", "before"):
        for fig, (word, colour) in FIGURE_WORDS.items():
            key = f"{when}_{fig}_mm"
            if all(isinstance(r.get(key), (int, float)) for r in rows):
                out.append((f"{when}, {word}", key, when == "before", colour))
    return out


def _study_axis(name, rows):
    """(xs, xlabel, log, categories) of a study: its numeric axis when the rows
    have it, else the first column's values as categories."""
    num = lambda k: all(isinstance(r.get(k), (int, float)) and not isinstance(r.get(k), bool)
                        for r in rows)
    if name in STUDY_AXES and num(STUDY_AXES[name][0]):
        key, label, scale, log = STUDY_AXES[name]
        return [scale * r[key] for r in rows], label, log, None
    first = next(iter(rows[0]))
    if num(first):
        unit = "mm" if first.endswith("_mm") else "–"
        return [r[first] for r in rows], f"{first.replace('_mm', '').replace('_', ' ')} [{unit}]", \
            False, None
    cats = [str(r[first]) for r in rows]
    return list(range(len(rows))), first.replace("_", " "), False, cats


def _observability(rows: dict) -> list:
    corr = rows.get("spearman_vs_after_rms", {})
    sets = rows.get("sets") or []
    out = []
    names = [k for k in corr if sets and all(isinstance(r.get(k), (int, float)) for r in sets)]
    if names and all("after_rms_mm" in r for r in sets):
        titles = {k: f"{k}: ρ = {corr[k]:+.2f}" if corr[k] is not None else f"{k}: ρ —"
                  for k in names}
        out.append(Figure("fig-study-observability", figures.index_panels(
            sets, names, "fig-study-observability", "RMS after calibration [mm]", titles),
            alt="Scatter of each random pose set's observability indices against the RMS error "
                "after calibrating on it.",
            caption=f"Study: observability — {len(sets)} random pose sets of the same size and "
                    f"region: each index of the set (whitened, length-scaled stack, dimensionless) "
                    f"against the RMS error after calibration; ρ: Spearman correlation (a good "
                    f"predictor is strongly negative)."))
    out.append(Para(f"Observability study over {len(sets)} random sets: Spearman correlation of "
                    f"each index with the RMS after calibration — "
                    + ", ".join(f"{k} {v:+.2f}" if v is not None else f"{k} —"
                                for k, v in corr.items())
                    + (f" ({rows['reading']})" if rows.get("reading") else "") + "."))
    if sets:
        keys = list(sets[0])
        out.append(Details(f"The observability study's {len(sets)} pose sets", (Table(
            "Study: observability (index values; RMS in mm)",
            tuple(k.replace("_mm", " (mm)").replace("_", " ") for k in keys),
            tuple(Row(tuple(_c(r[k], lambda v: f"{v:.4g}") if isinstance(r[k], float)
                            else str(r[k]) for k in keys)) for r in sets), left=1),)))
    return out


def _studies(studies: dict, promise) -> list:
    """Every study the result holds as a curve of the error after (and, where
    the study has it, before) calibration against what the study varies,
    with its table."""
    out = []
    for name, rows in studies.items():
        if isinstance(rows, dict):            # observability: indices of random sets
            out.extend(_observability(rows))
            continue
        if not rows:
            continue
        series = _study_series(rows)
        fid = "fig-study-" + re.sub(r"[^\w-]", "-", name)
        if series:
            xs, xlabel, logx, cats = _study_axis(name, rows)
            out.append(Figure(fid, figures.curves(
                [(label, xs, [r[key] for r in rows], dashed, colour)
                 for label, key, dashed, colour in series],
                fid, xlabel, "position error [mm]", logx=logx,
                ref=promise, categories=cats),
                alt=f"Study of {name}: the position error after calibration against {xlabel}.",
                caption=f"Study: {name} — " + STUDY_WHAT.get(name, f"varying {xlabel}")
                        + f" ({len(rows)} cases): the position error (mean, RMS, max over the "
                          f"robots and validation poses) after calibration"
                        + (" (solid) and before (dashed)" if any(s[2] for s in series) else "")
                        + (f"; dashed red: the promise {promise:g} mm" if promise is not None
                           else "") + "."))
        keys = list(rows[0])
        title = ("Compliance: what identifying it buys (Table 1 of the thesis)" if name == "compliance"
                 else f"Study: {name}")
        out.append(Table(title + " (mm)", tuple(k.replace("_mm", " (mm)").replace("_", " ")
                                                for k in keys),
                         tuple(Row(tuple(_c(r[k], lambda v: f"{v:.4g}") if isinstance(r[k], float)
                                         else str(r[k]) for k in keys)) for r in rows)))
    return out


# -- the inverse mode ---------------------------------------------------------------------------
def _contributors(inv) -> list:
    rms, share = inv["contributors_rms_mm"], inv["contributors_share"]
    keys = list(share)
    split = inv.get("after_split") or {}
    if split.get("rms_mm"):            # the finer split: noise, each drive, quantisation, …
        parts = [k for k in split["share"] if k != "total"]
        out = [Figure("fig-left", figures.hbars(
            [contributor_label(k) for k in parts], [100.0 * split["share"][k] for k in parts],
            "fig-left", "share of the after-calibration mean square [%]"),
            alt="Bar chart of what is left after calibration, per source.",
            caption="After calibration: each source's share of the robots' mean-square error "
                    f"(total {fmt_mm_sig(split['rms_mm'].get('total'))} mm RMS); cross terms are "
                    "what the sources' correlations add.")]
        out.append(Details("What is left, source by source", (Table(
            "After calibration, source by source", ("source", "RMS (mm)", "share of the mean square"),
            tuple(Row((contributor_label(k), _c(split["rms_mm"].get(k), fmt_mm_sig),
                       _c(split["share"][k], fmt_share))) for k in parts)),)))
    else:
        out = [Figure("fig-left", figures.hbars([contributor_label(k) for k in keys],
                                                [rms[k] for k in keys], "fig-left",
                                                "RMS after calibration [mm]"),
                      alt="Bar chart of what is left after calibration, per source.",
                      caption="After calibration: the RMS each source leaves (their mean squares "
                              f"add up to the total {fmt_mm_sig(rms['total'])} mm).")]
    rows = [Row((contributor_label(k), _c(rms[k], fmt_mm_sig), _c(share[k], fmt_share))) for k in keys]
    rows.append(Row(("total (the simulated robots)", _c(rms["total"], fmt_mm_sig), "")))
    out.append(Table("After calibration: what is left", ("origin", "RMS (mm)",
                                                         "share of the mean square"), tuple(rows),
                     note="RMS position error over the robots and the validation poses after "
                          "calibration; the shares add up to 100 %."))
    for tool, t in sorted((split.get("per_tool") or {}).items()):
        parts = [k for k in t.get("share", {}) if k != "total"]
        if not parts:
            continue
        fid = f"fig-left-{_slug(tool)}"
        out.append(Figure(fid, figures.hbars(
            [contributor_label(k) for k in parts], [100.0 * t["share"][k] for k in parts], fid,
            "share of the after-calibration mean square [%]"),
            alt=f"Bar chart of what is left after calibration at tool {tool}, per source.",
            caption=f"After calibration, at tool {tool}: each source's share of the robots' "
                    f"mean-square error there (total {fmt_mm_sig(t['rms_mm'].get('total'))} mm "
                    f"RMS)."))
        out.append(Details(f"What is left at tool {tool}, source by source", (Table(
            f"After calibration at tool {tool}, source by source",
            ("source", "RMS (mm)", "share of the mean square"),
            tuple(Row((contributor_label(k), _c(t["rms_mm"].get(k), fmt_mm_sig),
                       _c(t["share"][k], fmt_share))) for k in parts)),)))
    for tool, t in sorted((inv.get("per_tool") or {}).items()):
        tr = t.get("contributors_rms_mm") or {}
        tk = [k for k in tr if k != "total"]
        if tk:
            fid = f"fig-left-{len(out)}"
            out.append(Figure(fid, figures.hbars([contributor_label(k) for k in tk],
                                                 [tr[k] for k in tk], fid,
                                                 "RMS after calibration [mm]"),
                              alt=f"What is left after calibration at tool {tool}, per source.",
                              caption=f"Tool {tool}: the RMS each source leaves after calibration"
                                      + (f" (total {fmt_mm_sig(tr['total'])} mm)" if "total" in tr
                                         else "") + "."))
    return out


def _pct(v):
    return "—" if v is None else f"{v:+.1f}"


def _factors(factors, settings=None, promise=None) -> list:
    if not factors:
        return []
    labels = [f.get("change") or f.get("factor") for f in factors]
    fig = [f.get("figure_mm") for f in factors]
    ci = [f.get("figure_ci_mm") or (None, None) for f in factors]
    base = ((settings or {}).get("base") or {}).get("figure_mm")
    svg = figures.hbars(labels, [0.0 if v is None else v for v in fig], "fig-factors",
                        "spec figure after calibration [mm]", low=[c[0] for c in ci],
                        high=[c[1] for c in ci], ref=promise, mark=base, logx=True,
                        colours=[figures.GREY if f.get("saving") else figures.BLUE for f in factors])
    out = [Figure("fig-factors", svg,
                  alt="Bar chart of the after-calibration spec figure each change would give, "
                      "with its interval.",
                  caption="What to buy: the after-calibration figure "
                          + (f"({settings['figure']}) " if settings and settings.get("figure") else "")
                          + "with each change, on the same robots; bars: 95 % interval; dotted: "
                            "today's design; dashed: the promise; grey: savings.")]
    tools = _tools_of(factors)

    def at_tool(f, u):
        b = (f.get("per_tool") or {}).get(u) or {}
        return (_c(b.get("figure_mm"), fmt_mm_sig), _ci_text(b.get("figure_ci_mm")))
    rows = tuple(Row((f.get("change") or f.get("factor"),
                      _c(f.get("change_rms_pct"), _pct), _c(f.get("after_rms_mm"), fmt_mm_sig),
                      _c(f.get("after_p95_mm"), fmt_mm_sig), _c(f.get("figure_mm"), fmt_mm_sig),
                      _ci_text(ci_))
                     + tuple(c for u in tools for c in at_tool(f, u))
                     + (_c((f.get("simulated") or {}).get("change_rms_pct"), _pct),
                        (f.get("verdict") or "").replace("_", " ")))
                 for f, ci_ in zip(factors, ci))
    judged = "judged on every used tool" if tools else "at the measured point"
    out.append(Table("What to buy, ranked (largest gain first, then the savings)",
                     ("change", "RMS change (%)", "RMS after (mm)", "P95 after (mm)",
                      f"spec figure, {judged} (mm)", "95 % interval")
                     + tuple(h for u in tools for h in (f"figure at {u} (mm)",
                                                        f"95 % interval at {u}"))
                     + ("simulated RMS change (%)", "verdict"),
                     rows, left=1, trailing=1, sortable=True,
                     note="Recombined to first order from each robot's sources; the top ones "
                          "confirmed by a simulation (simulated RMS change)."
                          + (" RMS and P95 are the measured point's; the spec figure and verdict "
                             "judge every used tool (a robot passes only if every one passes)."
                             if tools else "")))
    return out


def _tools_of(rows) -> list:
    """The used tools that rows carry figures for (`per_tool`), in order."""
    out = []
    for r in rows:
        out += [u for u in (r.get("per_tool") or {}) if u not in out]
    return out


def _ci_text(ci) -> str:
    """A figure's 95 % interval in mm; an open upper end (too few robots to
    bound the quantile) as ≥ its lower end.

    >>> _ci_text([0.0937, None]), _ci_text([0.1, 0.125]), _ci_text(None)
    ('≥ 0.0937', '0.100 … 0.125', '—')
    """
    if not ci:
        return "—"
    lo, hi = ci
    if lo is None and hi is None:
        return "—"
    if hi is None:
        return f"≥ {fmt_mm_sig(lo)}"
    return f"{fmt_mm_sig(lo)} … {fmt_mm_sig(hi)}"


def _slug(name) -> str:
    return re.sub(r"[^\w-]", "-", str(name))


def _alternatives(rows) -> list:
    """`inverse.measurement_alternatives`: what measuring more (orientation,
    flange targets) would give, at the measured point or at each used tool."""
    if not rows:
        return []
    tools = _tools_of(rows)
    where = [(u, f"at {u}") for u in tools] or [(None, "")]

    def figs(r, u):
        b = r if u is None else ((r.get("per_tool") or {}).get(u) or {})
        return (_c(b.get("figure_mm"), fmt_mm_sig), _ci_text(b.get("figure_ci_mm")))

    def how(r):
        if r.get("not_simulated"):
            return f"first order ({r['not_simulated']})" if isinstance(r["not_simulated"], str) \
                else "first order"
        return "simulated" if r.get("simulated") else "first order"
    head = ("measurement", "RMS change (%)") + tuple(
        h for _, w in where for h in (f"figure {w} (mm)".replace("  ", " "),
                                      f"95 % interval {w}".strip()))
    return [Table("Measuring more: the instrument and the targets on the flange", head + ("how",),
                  tuple(Row((r.get("change") or r.get("factor"), _c(r.get("change_rms_pct"), _pct))
                            + tuple(c for u, _ in where for c in figs(r, u)) + (how(r),))
                        for r in rows), left=1, trailing=1,
                  note="The after-calibration figure at the required yield with each way of "
                       "measuring, on the same robots.")]


def _effect_range(recs, key) -> Cell:
    vals = [r[key] for r in recs]
    lo, hi = min(vals), max(vals)
    text = fmt_mm_sig(lo) if fmt_mm_sig(lo) == fmt_mm_sig(hi) else f"{fmt_mm_sig(lo)} … {fmt_mm_sig(hi)}"
    return Cell(text, hi)


def _recommendations(recs, settings) -> list:
    ordered = ordered_recommendations(recs)
    rows = []
    for (action, factor), group in groupby(ordered, key=lambda r: (r["action"], r["factor"])):
        group = list(group)
        rows.append(Row((action, ", ".join(r["name"] for r in group), Cell(str(len(group)), len(group)),
                         _c(factor, fmt_factor), _effect_range(group, "effect_before_mm"),
                         _effect_range(group, "effect_after_mm")), kind=f"{action} group"))
    tools = sorted({u for r in ordered for u in (r.get("per_tool") or {})})

    def at_tool(r, u):
        return _c(((r.get("per_tool") or {}).get(u) or {}).get("effect_after_mm"), fmt_mm_sig)
    full = Table("Every recommendation with its reason", (
        "input", "tolerance", "action", "factor (band / design band)", "effect before (mm RMS)",
        "effect after (mm RMS)") + tuple(f"after, at {u} (mm RMS)" for u in tools)
        + ("share before", "share after", "reason"),
        tuple(Row((r["name"], r["tolerance"], r["action"], _c(r["factor"], fmt_factor),
                   _c(r["effect_before_mm"], fmt_mm_sig), _c(r["effect_after_mm"], fmt_mm_sig))
                  + tuple(at_tool(r, u) for u in tools)
                  + (_c(r["share_before"], fmt_share), _c(r["share_after"], fmt_share), r["reason"]),
                  kind=r["action"]) for r in ordered), left=3, trailing=1, sortable=True)
    note = (f"Effect: the RMS position error the input alone brings at the "
            f"{settings.get('validation_poses')} validation poses, to first order, without and "
            f"with calibration. Tighten from a share after of "
            f"{fmt_share(settings.get('tighten_share'))}; below "
            f"{fmt_share(settings.get('loosen_share'))} an input is proposed "
            f"{fmt_factor(settings.get('loosen_factor'))} when the loosening check passes.")
    return [Table("Recommendations, grouped by action", ("action", "inputs", "count", "factor",
                                                         "effect before (mm RMS)",
                                                         "effect after (mm RMS)"),
                  tuple(rows), left=2, note=note),
            Details(f"The {len(ordered)} recommendations one by one, with their reasons", (full,))]


def _allocation(alloc, robots) -> list:
    out = [Para(line) for line in allocation_sentences(alloc, robots)]
    changed = changed_tolerances(alloc)
    if changed:
        out.append(Table("Allocated tolerances (the bands that change)",
                         ("input", "design", "allocated", "factor (allocated / design band)"),
                         tuple(Row((t["name"], t["design"], t["allocated"], _c(t["factor"], fmt_factor)))
                               for t in changed), left=3, sortable=True))
    edges = (alloc or {}).get("edge_checks") or (alloc or {}).get("constraints")
    if isinstance(edges, list) and edges and isinstance(edges[0], dict):
        keys = list(edges[0])
        out.append(Table("Allocation: the constraints at their edge", tuple(keys),
                         tuple(Row(tuple(_c(e.get(k), lambda v: f"{v:.4g}") if isinstance(e.get(k), float)
                                         else str(e.get(k, "")) for k in keys)) for e in edges),
                         left=len(keys)))
    return out


def _at_edge(alloc: dict) -> list:
    """`tolerance allocate`'s allocations (`allocation_at_edge`): per problem the
    cost before and after, each constraint simulated against its limit, the bands."""
    out = []
    for key, res in alloc.items():
        what = key.replace("_", " ")
        if not res.get("feasible"):
            out.append(Para(f"Allocation {what}: not feasible — {res.get('note', '')}."))
            continue
        lo, hi = res.get("edge_window", (0.98, 1.0))
        out.append(Para(f"Allocation {what}: cost {res['cost_design']:.4g} → "
                        f"{res['cost_allocated']:.4g} (design → allocated, in the units of "
                        f"tolerances.costs); at its edge: {'yes' if res.get('at_edge') else 'NO'} "
                        f"— every active constraint simulated within {lo:g}–{hi:.2f} × its limit; "
                        f"exchange test (one band wider, the others tightened to restore every "
                        f"constraint, the cost must not fall): "
                        f"{'passed' if res.get('exchange_passed') else 'NOT passed'}."))
        out.append(Table(f"Allocation {what}: constraints", (
            "constraint", "limit (mm)", "first order (mm)", "simulated (mm)", "× limit", "active",
            "yield at the limit"),
            tuple(Row((c["name"].replace("_", " "), _c(c["limit_mm"], fmt_mm_sig),
                       _c(c["first_order_mm"], fmt_mm_sig), _c(c["simulated_mm"], fmt_mm_sig),
                       _c(c["ratio"], lambda v: f"{v:.3f}"), "yes" if c["active"] else "no",
                       (c.get("verdict") or "").replace("_", " ")))
                  for c in res["constraints"]), trailing=2))
        bands = res["tolerances"]
        fid = f"fig-bands-{len(out)}"
        out.append(Figure(fid, figures.hbars(
            [t["name"] for t in bands], [t["factor"] for t in bands], fid,
            "allocated band ÷ design band", ref=1.0, logx=True,
            colours=[figures.GREY if t.get("at_bound") else figures.BLUE for t in bands]),
            alt=f"Bar chart of each band's allocated factor, {what}.",
            caption=f"Allocation {what}: each band as allocated ÷ the design's (dashed: 1; grey: "
                    f"held at a bound)."))
        out.append(Details(f"Allocation {what}: bands ({len(bands)} inputs)", (Table(
            f"Allocation {what}: bands", ("input", "design", "allocated", "factor", "held at"),
            tuple(Row((t["name"], t["design"], t["allocated"], _c(t["factor"], fmt_factor),
                       t.get("at_bound") or "")) for t in bands),
            left=3, trailing=1, sortable=True),)))
    return out


def inverse_section(data: dict) -> Optional[Section]:
    if data.get("allocation_at_edge") and "recommendations" not in data:
        return Section("allocation", "Allocation at its edge",
                       tuple(_at_edge(data["allocation_at_edge"])))
    if "recommendations" not in data or "inverse" not in data:
        if data.get("allocation"):          # `tolerance allocate` alone
            robots = data["allocation"].get("robots")
            return Section("allocation", "Allocation", tuple(_allocation(data["allocation"], robots)))
        return None
    inv = data["inverse"]
    settings = inv.get("settings", {})
    promise = (inv.get("after") or {}).get("spec_mm")
    after = data.get("accuracy_after_calibration") or {}
    per_tool = after.get("per_tool") or {}
    tool_blocks = []
    if per_tool and after.get("rms_mm") is not None:
        labels = [f"the measured point ({after.get('measured_point', 'robot.tool')})"] + \
            [f"tool {u}" for u in per_tool]
        tool_blocks.append(Figure("fig-tools", figures.hbars(
            labels, [after["rms_mm"]] + [b.get("rms_mm") or 0.0 for b in per_tool.values()],
            "fig-tools", "RMS position error after calibration [mm]"),
            alt="Bar chart of the RMS error after calibration at the measured point and at each "
                "used tool.",
            caption="After calibration, per tool: the RMS position error over the robots and "
                    "validation poses at the point the calibration measured and at each tool the "
                    "robot is used with (what the measurements cannot see moves the others)."))
    blocks = tool_blocks + _contributors(inv) + _factors(inv.get("factors"), (inv.get("after_split") or {})
                                           .get("settings"), promise)
    blocks += _alternatives(inv.get("measurement_alternatives"))
    blocks += _recommendations(data["recommendations"], settings)
    blocks += [Para(f"note: {n}", "note") for n in inv.get("notes", ())]
    blocks.append(Para(loosen_check_sentence(inv.get("loosen_check"), settings, inv.get("after")),
                       id="loosen-check"))
    if "allocation" in data:
        blocks += _allocation(data["allocation"], settings.get("robots"))
    if data.get("allocation_at_edge"):
        blocks += _at_edge(data["allocation_at_edge"])
    return Section("inverse", "Inverse mode: which tolerances to tighten, keep or loosen",
                   tuple(blocks))


# -- one robot calibrated from its file -----------------------------------------------------------
def _std(v):
    return "—" if v is None else f"{v:.3g}"


def one_robot_section(data: dict) -> Optional[Section]:
    cal = data.get("calibration", {})
    ident = cal.get("identified")
    if not ident:
        return None
    items = ident.items() if isinstance(ident, dict) else ((p.get("name"), p) for p in ident)
    rows = tuple(Row((name, Cell(f"{p['value']:+.4g}", p["value"]), p.get("unit", ""),
                      _c(p.get("std"), _std), p.get("status", "")), kind=p.get("status", ""))
                 for name, p in items)
    facts = []
    m = data.get("measurements")
    if isinstance(m, dict):
        facts.append(("measurements", f"{m.get('file')} ({m.get('layout')}, {m.get('rows')} rows)"))
    if "parameters_identifiable" in cal:
        facts.append(("identifiable / total", f"{cal['parameters_identifiable']} / "
                                              f"{cal['parameters_total']} (condition number "
                                              f"{cal.get('condition_number', float('nan')):.3g})"))
    if cal.get("residual_rms_mm") is not None:
        before = cal.get("residual_rms_before_mm")
        facts.append(("residual RMS", f"{fmt_mm(cal['residual_rms_mm'])} mm"
                      + (f" (nominal model: {fmt_mm(before)} mm)" if before is not None else "")))
    val = cal.get("validation")
    if val:
        facts.append((f"validation ({val.get('method', '')})",
                       f"mean {fmt_mm(val.get('mean_mm'))} · RMS {fmt_mm(val.get('rms_mm'))} · "
                       f"max {fmt_mm(val.get('max_mm'))} mm"))
    outl = cal.get("outliers") or []
    facts.append(("outlying measurements", ", ".join(
        f"line {o['line']} (configuration {o.get('configuration')})" if isinstance(o, dict) and "line" in o
        else str(o) for o in outl) or "none"))
    if cal.get("outlier_rule"):
        facts.append(("outlier rule", cal["outlier_rule"]
                      + ("; left out" if cal.get("settings", {}).get("drop_outliers") else "")))
    exported = data.get("exports") or cal.get("exported")
    if exported:
        facts.append(("exported", ", ".join(f"{k}: {v}" for k, v in exported.items())
                      if isinstance(exported, dict) else str(exported)))
    blocks = [Facts(tuple(facts))]
    res = cal.get("residuals_mm")
    if res:
        dropped = cal.get("settings", {}).get("drop_outliers")
        flagged = [] if dropped else [o["configuration"] - 1 for o in outl
                                      if isinstance(o, dict) and "configuration" in o]
        blocks.append(Figure("fig-residuals", figures.residuals(res, "fig-residuals", flagged,
                                                                "|measured − calibrated| [mm]"),
                             alt="Bar chart of each measurement's residual after the "
                                 "identification, outliers in red.",
                             caption="Residual of each configuration used, |measured − calibrated "
                                     "model| (red: flagged as outlying)."))
    comp = cal.get("identified_compliance") or []
    if comp:
        blocks.append(Table("Identified compliances", ("joint", "compliance", "std", "unit",
                                                       "stiffness (N·m/rad)"),
                            tuple(Row((x["joint"], _c(x["value"], lambda v: f"{v:.4g}"),
                                       _c(x.get("std"), _std), x.get("unit", ""),
                                       _c(x.get("stiffness_N_m_per_rad"),
                                          lambda v: "—" if v is None else f"{v:.4g}")))
                                  for x in comp), left=1))
    blocks.append(Table("Identified parameters", ("parameter", "value", "unit", "std", "status"),
                        rows, left=1, trailing=1, sortable=True,
                        note="alone: identified by itself; in_combination: only as one of the "
                             "combinations below; weak: barely visible to these measurements "
                             "(not fitted); not_identified: invisible to them. The covariance "
                             "is in the JSON."))
    combos = cal.get("combinations")
    if combos:
        blocks.append(Table("Identified only in combination", ("combination",),
                            tuple(Row((str(c),)) for c in combos)))
    blocks += [Para(f"note: {n}", "note") for n in cal.get("notes", ())]
    return Section("one-robot", "One robot calibrated from its measurements", tuple(blocks))
