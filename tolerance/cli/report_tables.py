"""Report tables of the decisions that the report itself does not build —
what to buy (`inverse.factors`) and the allocation at its edge — added to
the report view (`report.build_view`) by the commands."""
from __future__ import annotations

import dataclasses

from .summary import FACTOR_ROWS, factor_sentence


def with_tables(view, tables):
    """The report view with these tables after its own."""
    return dataclasses.replace(view, tables=tuple(view.tables) + tuple(tables)) if tables else view


def factor_tables(data: dict) -> list:
    """What to buy, in words and figures (the upgrades first, then the savings)."""
    from ..report import Row, Table, fmt_mm_sig
    rows = (data.get("inverse") or {}).get("factors")
    if not rows:
        return []
    ups = [r for r in rows if not r.get("saving")][:FACTOR_ROWS]
    downs = [r for r in rows if r.get("saving")][:FACTOR_ROWS]

    def row(r):
        sim = r.get("simulated")
        lo, hi = r["figure_ci_mm"]
        ci = f"{fmt_mm_sig(lo) if lo is not None else '—'} … {fmt_mm_sig(hi) if hi is not None else '—'}"
        return Row((r["change"], fmt_mm_sig(r["after_rms_mm"]), f"{r['change_rms_pct']:+.0f} %",
                    fmt_mm_sig(r["figure_mm"]), ci, r["verdict"] or "",
                    "" if sim is None else f"{fmt_mm_sig(sim['after_rms_mm'])} ({sim['change_rms_pct']:+.0f} %)"))
    header = ("change", "RMS after (mm)", "RMS change", "figure (mm)", "figure 95 % interval (mm)",
              "verdict", "simulated RMS (mm)")
    return [Table("What to buy: changes, on the same robots after calibration",
                  header, tuple(row(r) for r in ups + downs),
                  note=(f"Best: {factor_sentence(ups[0])}. " if ups else "") +
                       "First order: each robot's error after calibration split by source "
                       "(tolerances, instrument noise, each drive, encoders, bearing) and "
                       "recombined for each change; the top ones simulated in full. Figure: the "
                       "spec's metric at the required yield. The first rows are upgrades, best "
                       "first; the last rows, savings.", left=1)]


def allocation_tables(alloc: dict) -> list:
    """The allocations as report tables (`report.Table`)."""
    from ..report import Row, Table, fmt_factor, fmt_mm_sig
    out = []
    for key, res in alloc.items():
        what = key.replace("_", " ")
        if not res.get("feasible"):
            out.append(Table(f"Allocation {what}: not feasible", ("note",),
                             (Row((res.get("note", ""),)),)))
            continue
        out.append(Table(
            f"Allocation {what}: constraints (cost {res['cost_design']:.4g} → "
            f"{res['cost_allocated']:.4g})",
            ("constraint", "limit (mm)", "first order (mm)", "simulated (mm)", "× limit", "active"),
            tuple(Row((c["name"].replace("_", " "), fmt_mm_sig(c["limit_mm"]),
                       fmt_mm_sig(c["first_order_mm"]), fmt_mm_sig(c["simulated_mm"]),
                       f"{c['ratio']:.3f}", "yes" if c["active"] else "no"))
                  for c in res["constraints"]),
            note=f"At its edge: {'yes' if res['at_edge'] else 'NO'} (every active constraint "
                 f"simulated within {res['edge_window'][0]:g}–1.00 × its limit); exchange "
                 f"test {'passed' if res['exchange_passed'] else 'NOT passed'}."))
        out.append(Table(f"Allocation {what}: bands", ("input", "design", "allocated", "factor",
                                                       "held at"),
                         tuple(Row((t["name"], t["design"], t["allocated"],
                                    fmt_factor(t["factor"]), t["at_bound"] or ""))
                               for t in res["tolerances"]), left=3, trailing=1))
    return out


