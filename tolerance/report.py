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


@dataclass(frozen=True)
class Table:
    title: str
    header: tuple
    rows: tuple
    note: str = ""
    left: int = 1            # leading columns of text (left-aligned); the rest are numbers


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
                      notes=tuple(result.get("notes", ())))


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
