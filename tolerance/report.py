"""HTML design report: results → small view objects → Jinja2 template.

One offline file (styles inline, the plot as inline SVG); numbers are
formatted by the tested filters below, never in the template.
"""
from __future__ import annotations

import io
from dataclasses import dataclass
from importlib import resources
from typing import Optional

import numpy as np


# -- formatting filters (tested) ---------------------------------------------------
def fmt_mm(x, digits: int = 3) -> str:
    """A length in mm for a table cell.

    >>> fmt_mm(0.12345), fmt_mm(None), fmt_mm(12.3456, 1)
    ('0.123', '—', '12.3')
    """
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "—"
    return f"{x:.{digits}f}"


def fmt_pct(y) -> str:
    """A share as a percentage; '100 %' only when it is exactly 1.

    >>> fmt_pct(0.99996), fmt_pct(1.0), fmt_pct(0.9973), fmt_pct(None)
    ('99.996 %', '100 %', '99.73 %', '—')
    """
    if y is None:
        return "—"
    if y >= 1.0:
        return "100 %"
    pct, digits = 100.0 * y, 2
    while digits < 8 and round(pct, digits) >= 100.0:
        digits += 1
    return f"{pct:.{digits}f} %"


def fmt_index(v, conf=None) -> str:
    """A sensitivity index with its 95 % half-width.

    >>> fmt_index(0.31234, 0.0456), fmt_index(None)
    ('0.312 ± 0.046', '—')
    """
    if v is None:
        return "—"
    return f"{v:.3f}" + ("" if conf is None else f" ± {conf:.3f}")


def fmt_mm_sig(x, sig: int = 3) -> str:
    """A length in mm to `sig` significant digits, without an exponent; below
    1e-6 mm (a nanometre: round-off of a removed error, not a length) it is 0.

    >>> fmt_mm_sig(0.18339), fmt_mm_sig(6.5e-17), fmt_mm_sig(0.0000123456), fmt_mm_sig(12.345)
    ('0.183', '0', '0.0000123', '12.3')
    >>> fmt_mm_sig(0.0999999), fmt_mm_sig(1234.5)
    ('0.100', '1234')
    """
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "—"
    if abs(x) < 1e-6:
        return "0"
    rounded = float(f"{x:.{sig}g}")           # 0.0999999 → 0.1: its decade, not x's
    digits = max(0, sig - 1 - int(np.floor(np.log10(abs(rounded)))))
    return f"{x:.{digits}f}"


def fmt_share(y) -> str:
    """A share of a mean square as a percentage, one decimal.

    >>> fmt_share(0.45512), fmt_share(2.3e-30), fmt_share(None)
    ('45.5 %', '0.0 %', '—')
    """
    return "—" if y is None else f"{100.0 * y:.1f} %"


def fmt_factor(f) -> str:
    """A band's scale factor (proposed or allocated band / the design's band).

    >>> fmt_factor(2.0), fmt_factor(0.5), fmt_factor(3.17480), fmt_factor(None)
    ('×2', '×0.5', '×3.17', '—')
    """
    return "—" if f is None else f"×{f:.3g}"


def fmt_interval(lo, hi, digits: int = 3) -> str:
    """
    >>> fmt_interval(0.1, 0.25)
    '0.100 … 0.250'
    """
    return f"{fmt_mm(lo, digits)} … {fmt_mm(hi, digits)}"


# -- view objects -----------------------------------------------------------------
@dataclass(frozen=True)
class Row:
    cells: tuple
    kind: str = ""           # a CSS class for the row (the inverse mode's action)


@dataclass(frozen=True)
class Table:
    title: str
    header: tuple
    rows: tuple
    note: str = ""
    left: int = 1            # leading columns of text (left-aligned); the rest are numbers
    trailing: int = 0        # … except these last columns of text (a reason, say)


@dataclass(frozen=True)
class InverseView:
    """The inverse mode's section: what is left after calibration, the
    recommendations, the loosening check and the allocation."""
    title: str
    contributors: Table
    recommendations: Table
    loosen_check: str
    allocation: tuple        # sentences
    allocation_table: Optional[Table]
    notes: tuple = ()        # the engine's warnings (promise missed, directions not fitted)


@dataclass(frozen=True)
class ReportView:
    title: str
    design_file: str
    sha256: str
    generated_at: str
    tool_version: str
    verdict: str
    verdict_ok: bool
    facts: tuple            # (label, value) pairs
    tables: tuple           # Table
    plot_svg: str
    notes: tuple
    inverse: Optional[InverseView] = None


def _accuracy_table(acc) -> Table:
    rows = [Row((label, fmt_mm(acc[f"{key}_mm"]), fmt_interval(*acc[f"{key}_ci_mm"])))
            for label, key in (("mean", "mean"), ("P95", "p95"), ("P99.73", "p99_73"))]
    rows.append(Row(("max", fmt_mm(acc["max_mm"]), "")))
    rows.append(Row((f"yield (≤ {acc['spec_accuracy_mm']:g} mm)", fmt_pct(acc["yield"]),
                     f"{fmt_pct(acc['yield_ci'][0])} … {fmt_pct(acc['yield_ci'][1])}")))
    return Table(f"Position error of the tool point over the population (mm; robot metric: "
                 f"{acc['metric']} over the workspace poses)",
                 ("figure", "value", "95 % interval"), tuple(rows))


def _contribution_table(an) -> Table:
    rows = tuple(Row((c["name"], c["tolerance"], c["distribution"],
                      fmt_pct(c["linear_share"]), fmt_mm(c["mean_offset_mm"], 4)))
                 for c in an["contributions"][:15])
    return Table("Largest first-order contributors", ("input", "tolerance", "distribution",
                                                      "share of the mean-square error",
                                                      "mean offset (mm)"), rows,
                 note="First-order (RSS) shares: ‖J_k‖²σ_k² over Σ_j ‖J_j‖²σ_j², pooled over "
                      "the workspace poses; not a Sobol index of the metric.")


def _sensitivity_table(result) -> Optional[Table]:
    if "sensitivity" not in result:
        return None
    det = result["sensitivity_details"]
    rows = sorted(result["sensitivity"],
                  key=lambda r: -(r["ST"] if r["ST"] is not None else (r["S1"] or 0.0)))
    return Table(f"Sensitivity: {det['output']} — {det['method']}, N = {det['n']}",
                 ("input", "on the drawing", "S1 ± CI", "ST ± CI", "linear share"),
                 tuple(Row((r["name"], det["descriptions"].get(r["name"], ""),
                            fmt_index(r["S1"], r["S1_conf"]), fmt_index(r["ST"], r["ST_conf"]),
                            fmt_pct(r["linear_share"]))) for r in rows[:15]),
                 note="S1, ST: Sobol first-order and total indices with 95 % intervals; "
                      "S1 < ST is expected for the max and RMS metrics.", left=2)


def _calibration_tables(cal) -> list:
    out = []
    rows = []
    for label in ("before", "after"):
        b = cal[label]
        rows.append(Row((label, fmt_mm(b["mean_mm"]), fmt_mm(b["rms_mm"]), fmt_mm(b["max_mm"]),
                         fmt_pct(b.get("yield")) + (f" (≤ {b['spec_mm']:g} mm)" if "spec_mm" in b else ""))))
    out.append(Table(f"Simulated calibration: identifiable {cal['parameters_identifiable']} of "
                     f"{cal['parameters_total']} parameters, condition number "
                     f"{cal['condition_number']:.3g}",
                     ("", "mean (mm)", "RMS (mm)", "max (mm)", "yield"), tuple(rows)))
    if cal["unidentifiable"]:
        out.append(Table("Unidentifiable combinations", ("combination",),
                         tuple(Row((u,)) for u in cal["unidentifiable"]), left=1))
    return out


# -- the inverse mode (shared with the terminal summary) ---------------------------
CONTRIBUTOR_LABELS = {
    "tolerances_first_order": "tolerances (first order)",
    "instrument_noise": "instrument noise",
    "drives": "drives (compliance, encoder quantisation)",
    "non_linearity_and_rest": "non-linearity and the rest",
}
_ACTION_RANK = {"tighten": 0, "keep": 1, "loosen": 2}


def contributor_label(key: str) -> str:
    return CONTRIBUTOR_LABELS.get(key, key.replace("_", " "))


def ordered_recommendations(recs) -> list:
    """Tighten first (largest share after calibration first), then keep (same
    order), then loosen (largest effect before calibration first: the bands
    that buy the most)."""
    def key(r):
        rank = _ACTION_RANK.get(r["action"], len(_ACTION_RANK))
        return rank, -(r["effect_before_mm"] if r["action"] == "loosen" else r["share_after"])
    return sorted(recs, key=key)


def loosen_check_sentence(check, settings=None, after=None) -> str:
    """One sentence on the loosening check (`inverse.loosen_check`); `after`
    (`inverse.after`) tells why it did not run."""
    if check is None:
        if (after or {}).get("spec_met") is False:
            # the inverse mode loosens nothing while the promise is missed
            return ("Loosening check: not run — the calibrated robots miss the "
                    "after-calibration promise, so no band is proposed looser.")
        below = (settings or {}).get("loosen_share")
        return ("Loosening check: not run — no input leaves less than "
                + (fmt_share(below) if below is not None else "the threshold")
                + " of the after-calibration mean square.")
    promise = (f"the promise {check['promise_mm']:g} mm" if check.get("promise_mm") is not None
               else "the design's own figure (no after-calibration spec)")
    text = (f"Loosening check: the {len(check['inputs'])} inputs that calibration removes, all "
            f"{fmt_factor(check['factor'])} together on the same {check['robots']} robots — "
            f"{check['figure']}: {fmt_mm_sig(check['after_mm'])} → "
            f"{fmt_mm_sig(check['after_loosened_mm'])} mm after calibration, against {promise}: "
            + ("passed, so they are proposed looser" if check["passed"]
               else "not passed, so they keep the design's bands"))
    if check.get("before_mm") is not None:
        text += (f"; uncalibrated the same figure goes {fmt_mm_sig(check['before_mm'])} → "
                 f"{fmt_mm_sig(check['before_loosened_mm'])} mm")
    return text + "."


def allocation_sentences(alloc, robots=None) -> tuple:
    """What the allocation (`allocation`) found, in sentences."""
    if alloc is None:
        return ("Allocation: not run — the design gives no tolerances.costs.",)
    if "feasible" not in alloc:
        return (f"Allocation: {alloc['note']}.",)
    if not alloc["feasible"]:
        return (f"Allocation not feasible: {alloc['note']}.",)
    lo, hi = alloc["bounds"]
    on = f"the same {robots} robots" if robots else "the same robots"
    out = [f"Allocation (cost a + b/t per band, bands within {fmt_factor(lo)} … {fmt_factor(hi)} "
           f"of the design's): cost {alloc['cost_design']:.4g} → {alloc['cost_allocated']:.4g} "
           f"(design → allocated, in the units of tolerances.costs)."]
    verdict = ("verified" if alloc["verified"]
               else "NOT verified — the simulation misses the target: do not use these bands")
    out.append(f"After-calibration figure: predicted {fmt_mm_sig(alloc['predicted_after_mm'])} mm "
               f"(first order), simulated {fmt_mm_sig(alloc['simulated_after_mm'])} mm on {on}, "
               f"target {fmt_mm_sig(alloc['target_mm'])} mm: {verdict}.")
    if len(alloc["tries"]) > 1:      # the upper bound was lowered: say what each try gave
        out.append("Tries (largest factor → simulated figure): " + "; ".join(
            f"{fmt_factor(t['max_factor'])} → {fmt_mm_sig(t['after_mm'])} mm "
            f"({'kept' if t['passed'] else 'missed'})" for t in alloc["tries"]) + ".")
    if alloc.get("before_design_mm") is not None:
        out.append(f"Uncalibrated robots: {fmt_mm_sig(alloc['before_design_mm'])} mm with the "
                   f"design's bands, {fmt_mm_sig(alloc['before_allocated_mm'])} mm with the "
                   f"allocated ones.")
    return tuple(out)


def changed_tolerances(alloc) -> list:
    """The allocated bands that differ from the design's."""
    if not alloc or not alloc.get("feasible"):
        return []
    return [t for t in alloc["tolerances"] if abs(t["factor"] - 1.0) > 1e-9]


def _inverse_contributors_table(inv) -> Table:
    rms, share = inv["contributors_rms_mm"], inv["contributors_share"]
    rows = [Row((contributor_label(k), fmt_mm_sig(rms[k]), fmt_share(share[k]))) for k in share]
    rows.append(Row(("total (the simulated robots)", fmt_mm_sig(rms["total"]), "")))
    return Table("After calibration: what is left", ("origin", "RMS (mm)",
                                                     "share of the mean square"), tuple(rows),
                 note="RMS position error over the robots and the validation poses after "
                      "calibration. Tolerances and instrument noise to first order; the drives "
                      "are what rigid robots with exact encoders, calibrated the same way, do not "
                      "have; non-linearity and the rest is what those robots have beyond the "
                      "first order. The shares add up to 100 % (the drives' part is set to 0 "
                      "should it come out negative by chance).")


def _recommendations_table(recs, settings) -> Table:
    rows = tuple(Row((r["name"], r["tolerance"], r["action"], fmt_factor(r["factor"]),
                      fmt_mm_sig(r["effect_before_mm"]), fmt_mm_sig(r["effect_after_mm"]),
                      fmt_share(r["share_before"]), fmt_share(r["share_after"]), r["reason"]),
                     kind=r["action"])
                 for r in ordered_recommendations(recs))
    return Table("Recommendations", ("input", "tolerance", "action", "factor (band / design band)",
                                     "effect before (mm RMS)", "effect after (mm RMS)",
                                     "share before", "share after", "reason"), rows,
                 note=f"Effect: the RMS position error the input alone brings at the "
                      f"{settings['validation_poses']} validation poses, to first order, "
                      f"without and with calibration. Share before: of the uncalibrated "
                      f"first-order mean square; share after: of the after-calibration mean "
                      f"square of the simulated robots. Tighten from a share after of "
                      f"{fmt_share(settings['tighten_share'])}; below "
                      f"{fmt_share(settings['loosen_share'])} an input is proposed "
                      f"{fmt_factor(settings['loosen_factor'])} when the check below passes.",
                 left=3, trailing=1)


def _allocation_table(alloc) -> Optional[Table]:
    changed = changed_tolerances(alloc)
    if not changed:
        return None
    return Table("Allocated tolerances (the bands that change)",
                 ("input", "design", "allocated", "factor (allocated / design band)"),
                 tuple(Row((t["name"], t["design"], t["allocated"], fmt_factor(t["factor"])))
                       for t in changed), left=3)


def inverse_view(result: dict) -> Optional[InverseView]:
    """The inverse-mode section, when the result has recommendations."""
    if "recommendations" not in result:
        return None
    inv, alloc = result["inverse"], result.get("allocation")
    settings = inv["settings"]
    return InverseView(
        title="Inverse mode: which tolerances to tighten, keep or loosen",
        contributors=_inverse_contributors_table(inv),
        recommendations=_recommendations_table(result["recommendations"], settings),
        loosen_check=loosen_check_sentence(inv["loosen_check"], settings, inv.get("after")),
        allocation=allocation_sentences(alloc, settings.get("robots")),
        allocation_table=_allocation_table(alloc), notes=tuple(inv.get("notes", ())))


def per_pose_svg(result) -> str:
    """Per-pose RMS error, Monte Carlo against first order, as inline SVG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    acc = result["accuracy"]
    mc = np.asarray(acc["per_pose"]["rms_mm"])
    an = np.asarray(acc["analytic"]["per_pose"]["rms_mm"])
    mx = np.asarray(acc["per_pose"]["max_mm"])
    order = np.argsort(mc)
    fig, ax = plt.subplots(figsize=(7.5, 2.8))
    x = np.arange(mc.size)
    ax.plot(x, mx[order], ".", ms=3, color="#bbbbbb", label="largest over robots")
    ax.plot(x, mc[order], "-", color="#1f5fa8", label="RMS over robots (Monte Carlo)")
    ax.plot(x, an[order], "--", color="#d4631c", label="RMS, first order")
    ax.set_xlabel("workspace pose (sorted by Monte-Carlo RMS)")
    ax.set_ylabel("position error [mm]")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    buf = io.StringIO()
    fig.savefig(buf, format="svg")
    plt.close(fig)
    svg = buf.getvalue()
    return svg[svg.index("<svg"):]


def build_view(result: dict, generated_at: str, calibration: Optional[dict] = None) -> ReportView:
    acc = result["accuracy"]
    met = acc["spec_met"]
    verdict = (f"{'Spec met' if met else 'Spec not met'}: yield {fmt_pct(acc['yield'])} against the "
               f"required {fmt_pct(acc['yield_required'])} for {acc['metric']} error ≤ "
               f"{acc['spec_accuracy_mm']:g} mm")
    if met and not acc["yield_lower_bound_clears"]:
        n = acc["robots_needed_for_confidence"]
        verdict += (" — the 95 % interval's lower bound does not clear it"
                    + (f"; about {n} simulated robots would at this rate" if n else ""))
    s = result["settings"]
    eff = s["effects"]
    effects = ", ".join(name for key, name in (("compliance", "drive compliance"),
                                               ("bearing_tilt", "bearing tilt"),
                                               ("encoder_quantisation", "encoder quantisation"))
                        if eff.get(key)) or "none"
    facts = (("simulated robots", str(s["samples"])), ("workspace poses", str(s["poses"])),
             ("seed", str(result["seed"])), ("model", s["model"]),
             ("effects beside the tolerances", effects),
             ("not modelled", s["not_modelled"]))
    tables = [_accuracy_table(acc), _contribution_table(acc["analytic"])]
    sens = _sensitivity_table(result)
    if sens is not None:
        tables.append(sens)
    if calibration is not None:
        tables.extend(_calibration_tables(calibration))
    return ReportView(title=result["design"]["name"], design_file=result["design"]["file"],
                      sha256=result["design"]["sha256"], generated_at=generated_at,
                      tool_version=result["tool_version"], verdict=verdict, verdict_ok=met,
                      facts=facts, tables=tuple(tables), plot_svg=per_pose_svg(result),
                      notes=tuple(result.get("notes", ())), inverse=inverse_view(result))


def build_asbuilt_view(data: dict, generated_at: str) -> ReportView:
    """The as-built check (`tolerance asbuilt --json`'s data) as a report:
    the verdict, the population tests, every input's own test, the widest
    directions, the robots out of family and the workspace accuracy."""
    a = data["as_built"]
    m, sp = a["mean_test"], a["spread_test"]
    off = a["inputs_off"]
    verdict = (f"Production is {'holding' if a['holding'] else 'not holding'} the design's "
               f"tolerances ({a['robots']} measured robots" +
               (f"; off: {', '.join(off)})" if off else ")"))
    explained = "; ".join(f"{x['input']} ({x['tolerance']}) built {fmt_factor(x['band_factor'])}"
                          for x in a.get("attribution", ())) or "nothing is off"
    facts = (("measurements", data["measurements"]), ("robots", str(a["robots"])),
             ("the spread is explained by", explained),
             ("identified directions judged", str(a["directions_judged"])),
             ("centre", f"χ² {m['chi2']:.1f} on {m['dof']}, p = {m['p']:.3g}"),
             ("spread", f"{sp['ratio']:.3f} of the assumed, p = {sp['p']:.3g}"),
             ("robots out of family (p < 0.0027)",
              ", ".join(map(str, a["robots_out_of_family"])) or "none"))
    rows = []
    for r in sorted(a["inputs"], key=lambda r: min(r["p_spread"], r["p_centre"])):
        band = "" if r["band_factor"] is None else fmt_factor(r["band_factor"])
        rows.append(Row((r["input"], r["tolerance"], "off" if r["off"] else "holding", band,
                         f"{r['p_spread']:.2g}", f"{r['offset']:+.3g} {r['offset_unit']}",
                         f"{r['p_centre']:.2g}"), kind="tighten" if r["off"] else ""))
    inputs = Table("Each tolerance input along its own footprint",
                   ("input", "tolerance", "verdict", "band built", "p (spread)", "centre offset",
                    "p (centre)"), tuple(rows), left=3,
                   note="band built: the band the robots' spread along the input's footprint "
                        "implies, relative to the design's (shown where the input is a fair "
                        "part of that spread); an input is off when a p-value is below 0.001 "
                        "divided by the number of distinct footprints (inputs the measurements "
                        "cannot tell apart count once).")
    tables = [inputs]
    if a["widest_directions"]:
        tables.append(Table("Widest directions of the spread", (
            "variance ratio", "by chance up to", "combination (angles × L, as lengths)",
            "most like"), tuple(Row((f"{d['variance_ratio']:.2f}", f"{d['chance_edge']:.2f}",
                                     d["components"], d["most_like"][0]["input"]))
                                for d in a["widest_directions"]), left=0, trailing=2))
    acc = a.get("accuracy")
    if acc:
        tables.append(Table(f"Workspace accuracy ({acc['metric']} over the poses, geometry), mm",
                            ("robots", "mean", "P95"),
                            (Row(("as built (identified)", fmt_mm(acc["as_built"]["mean_mm"]),
                                  fmt_mm(acc["as_built"]["p95_mm"]))),
                             Row(("design (Monte Carlo)", fmt_mm(acc["design"]["mean_mm"]),
                                  fmt_mm(acc["design"]["p95_mm"])))),
                            note=f"two-sample KS p = {acc['ks_p']:.3g}"))
    return ReportView(title=f"{data['design']['name']} — as built", design_file=data["design"]["file"],
                      sha256=data["design"]["sha256"], generated_at=generated_at,
                      tool_version=data["tool_version"], verdict=verdict,
                      verdict_ok=bool(a["holding"]), facts=facts, tables=tuple(tables),
                      plot_svg="", notes=tuple(a["notes"]))


def render_html(view: ReportView) -> str:
    import jinja2
    from markupsafe import Markup
    text = resources.files("tolerance").joinpath("templates", "report.html.j2") \
        if resources.files("tolerance").joinpath("templates").is_dir() else None
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True)
    source = text.read_text(encoding="utf-8") if text is not None else _source_template()
    tpl = env.from_string(source)
    return tpl.render(v=view, plot=Markup(view.plot_svg))


def _source_template() -> str:
    """The template from the source tree (running without installing)."""
    from pathlib import Path
    return (Path(__file__).resolve().parents[1] / "templates" / "report.html.j2").read_text(
        encoding="utf-8")
