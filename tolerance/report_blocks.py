"""The building blocks of the HTML design report: the tested formatting
filters, the document blocks a section is made of (cells, tables, figures,
paragraphs, details, sections, verdicts, the report) and the sentences on
the inverse mode that the terminal summary shares. The sections
(`report_forward`, `report_calibration`, `report_fleet`) are built from
these; `report` puts them together and renders the page."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import ClassVar, Optional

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


def fmt_ppm(x) -> str:
    """Parts per million, three significant digits.

    >>> fmt_ppm(885000.0), fmt_ppm(12.345), fmt_ppm(0.0), fmt_ppm(None)
    ('885000 ppm', '12.3 ppm', '0 ppm', '—')
    """
    if x is None:
        return "—"
    if x == 0:
        return "0 ppm"
    return f"{fmt_mm_sig(x)} ppm"


# -- blocks: what a section is made of -----------------------------------------------
@dataclass(frozen=True)
class Cell:
    """A table cell: its text and, for sorting, the JSON's value."""
    text: str
    value: Optional[float] = None

    @property
    def value_attr(self) -> str:
        return json.dumps(self.value)


def cell(text, value=None) -> Cell:
    return text if isinstance(text, Cell) else Cell(str(text), value)


@dataclass(frozen=True)
class Row:
    cells: tuple
    kind: str = ""           # a CSS class for the row (the inverse mode's action)

    def __post_init__(self):
        object.__setattr__(self, "cells", tuple(cell(c) for c in self.cells))


@dataclass(frozen=True)
class Table:
    title: str
    header: tuple
    rows: tuple
    note: str = ""
    left: int = 1            # leading columns of text (left-aligned); the rest are numbers
    trailing: int = 0        # … except these last columns of text (a reason, say)
    sortable: bool = False
    block: ClassVar[str] = "table"


@dataclass(frozen=True)
class Figure:
    id: str
    svg: str
    alt: str
    caption: str
    block: ClassVar[str] = "figure"


@dataclass(frozen=True)
class Para:
    text: str
    cls: str = ""
    id: str = ""
    block: ClassVar[str] = "para"


@dataclass(frozen=True)
class Facts:
    pairs: tuple             # (label, value)
    block: ClassVar[str] = "facts"


@dataclass(frozen=True)
class Details:
    summary: str
    blocks: tuple
    printed: bool = True     # opened on paper; False: its summary only (long, and in the JSON)
    block: ClassVar[str] = "details"


@dataclass(frozen=True)
class Section:
    id: str
    title: str
    blocks: tuple
    major: bool = True       # printed from a new page


@dataclass(frozen=True)
class Verdict:
    label: str
    status: str              # met | not_met | not_shown | holding | not_holding | …
    text: str


@dataclass(frozen=True)
class Report:
    title: str
    kind: str
    verdicts: tuple
    key_facts: tuple
    sections: tuple
    footer: tuple            # (label, value)
    generated_at: str
    notes: tuple = field(default_factory=tuple)

    @property
    def figures(self) -> list:
        out = []

        def walk(blocks):
            for b in blocks:
                if isinstance(b, Figure):
                    out.append(b)
                elif isinstance(b, Details):
                    walk(b.blocks)
        for s in self.sections:
            walk(s.blocks)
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
