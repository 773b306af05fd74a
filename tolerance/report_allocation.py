"""The report's blocks of `tolerance allocate` (`allocation_at_edge`): each
allocation — with and without calibration — its constraints at their edge
and its bands, rendered from the JSON as written."""
from __future__ import annotations

from .report import Cell, Para, Row, Table, fmt_factor, fmt_mm_sig


def allocation_edge_blocks(alloc: dict) -> list:
    out = []
    for key, res in alloc.items():
        what = key.replace("_", " ")
        if not res.get("feasible"):
            out.append(Para(f"Allocation {what}: not feasible — {res.get('note', '')}."))
            continue
        out.append(Para(
            f"Allocation {what}: cost {res['cost_design']:.4g} → {res['cost_allocated']:.4g} "
            f"(design → allocated, in the units of tolerances.costs). At its edge: "
            f"{'yes' if res['at_edge'] else 'NO'} — every active constraint simulated within "
            f"{res['edge_window'][0]:g}–1.00 × its limit; exchange test (one band wider, the "
            f"others tightened to restore every constraint, the cost must not fall): "
            f"{'passed' if res['exchange_passed'] else 'NOT passed'}."))
        out.append(Table(
            f"Allocation {what}: constraints",
            ("constraint", "limit (mm)", "first order (mm)", "simulated (mm)", "× limit",
             "active", "yield at the limit"),
            tuple(Row((c["name"].replace("_", " "), Cell(fmt_mm_sig(c["limit_mm"]), c["limit_mm"]),
                       Cell(fmt_mm_sig(c["first_order_mm"]), c["first_order_mm"]),
                       Cell(fmt_mm_sig(c["simulated_mm"]), c["simulated_mm"]),
                       Cell(f"{c['ratio']:.3f}", c["ratio"]), "yes" if c["active"] else "no",
                       (c.get("verdict") or "").replace("_", " ")))
                  for c in res["constraints"]), trailing=2))
        out.append(Table(
            f"Allocation {what}: bands", ("input", "design", "allocated", "factor", "held at"),
            tuple(Row((t["name"], t["design"], t["allocated"],
                       Cell(fmt_factor(t["factor"]), t["factor"]), t["at_bound"] or ""))
                  for t in res["tolerances"]), left=3, trailing=1, sortable=True))
    return out
