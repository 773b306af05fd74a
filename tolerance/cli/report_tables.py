"""The allocation at its edge (`tolerance allocate`) as report sections,
added to the report that `report.build_view` makes of the forward result."""
from __future__ import annotations

import dataclasses


def with_sections(view, sections):
    """The report with these sections after its own."""
    return dataclasses.replace(view, sections=tuple(view.sections) + tuple(sections)) \
        if sections else view


def allocation_sections(alloc: dict) -> list:
    """One section per allocation (with / without calibration)."""
    from ..report import Para, Row, Section, Table, fmt_factor, fmt_mm_sig
    out = []
    for key, res in alloc.items():
        what = key.replace("_", " ")
        if not res.get("feasible"):
            out.append(Section(f"allocation-{key}", f"Allocation {what}: not feasible",
                               (Para(res.get("note", "")),)))
            continue
        blocks = (
            Para(f"Cost {res['cost_design']:.4g} → {res['cost_allocated']:.4g} (design → "
                 f"allocated, in the units of tolerances.costs). At its edge: "
                 f"{'yes' if res['at_edge'] else 'NO'} — every active constraint simulated "
                 f"within {res['edge_window'][0]:g}–1.00 × its limit; exchange test (one band "
                 f"wider, the others tightened to restore every constraint, the cost must not "
                 f"fall): {'passed' if res['exchange_passed'] else 'NOT passed'}."),
            Table("Constraints", ("constraint", "limit (mm)", "first order (mm)",
                                  "simulated (mm)", "× limit", "active", "yield at the limit"),
                  tuple(Row((c["name"].replace("_", " "), fmt_mm_sig(c["limit_mm"]),
                             fmt_mm_sig(c["first_order_mm"]), fmt_mm_sig(c["simulated_mm"]),
                             f"{c['ratio']:.3f}", "yes" if c["active"] else "no",
                             c.get("verdict") or ""))
                        for c in res["constraints"]), trailing=2),
            Table("Bands", ("input", "design", "allocated", "factor", "held at"),
                  tuple(Row((t["name"], t["design"], t["allocated"], fmt_factor(t["factor"]),
                             t["at_bound"] or "")) for t in res["tolerances"]),
                  left=3, trailing=1, sortable=True))
        out.append(Section(f"allocation-{key}", f"Allocation {what}", blocks))
    return out
