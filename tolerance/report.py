"""HTML design report: a JSON result → sections of small blocks → one Jinja2
template.

The report renders whatever the result holds, in the order a review reads
it; each section is built only when its keys are there (`report_forward`,
`report_calibration`, `report_fleet`; figures in `figures`). One offline file:
styles, script and figures inline. Numbers are formatted by the tested
filters of `report_blocks`, never in the template, and a sortable cell carries the JSON's
value in `data-value`.
"""
from __future__ import annotations

import json
from importlib import resources
from typing import Optional

# the blocks, filters and sentences, also importable from here (the CLI's summary uses them)
from .report_blocks import (CONTRIBUTOR_LABELS, Cell, Details, Facts, Figure,  # noqa: F401
                            Para, Report, Row, Section, Table, Verdict, allocation_sentences,
                            cell, changed_tolerances, contributor_label, fmt_factor, fmt_index,
                            fmt_interval, fmt_mm, fmt_mm_sig, fmt_pct, fmt_ppm, fmt_share,
                            loosen_check_sentence, ordered_recommendations)


# -- which result this is --------------------------------------------------------------
def result_kind(data: dict) -> str:
    """The result's `kind`, or what its keys say it is (results written before
    the key existed)."""
    if data.get("kind"):
        return data["kind"]
    if "designs" in data and "summary" in data:
        return "check"
    if "as_built" in data:
        return "fleet"
    if data.get("calibration", {}).get("kind") or "identified" in data.get("calibration", {}):
        return data["calibration"].get("kind", "measured-robot")
    return "simulated-population"


def _title(data: dict, kind: str) -> str:
    if kind == "check":
        return f"Design check — {len(data.get('designs', []))} designs"
    name = data.get("design", {}).get("name", "design")
    return {"fleet": f"{name} — as built", "measured-robot": f"{name} — one robot calibrated",
            "calibrated-robot": f"{name} — one calibrated robot over the workspace"}.get(kind, name)


def build_report(data: dict, generated_at: str) -> Report:
    """The report of a JSON result (as written: lists, not tuples)."""
    from . import report_calibration as cal
    from . import report_fleet as fleet
    from . import report_forward as fwd
    from . import report_identified as ident
    kind = result_kind(data)
    builders = (fwd.capability_section, fwd.design_section, fwd.distribution_section,
                fwd.workspace_section, fwd.contributors_section, cal.calibration_section,
                cal.inverse_section, cal.one_robot_section, ident.calibrated_robot_section,
                fleet.as_built_section, fleet.check_section)
    sections = tuple(s for s in (b(data) for b in builders) if s is not None)
    return Report(title=_title(data, kind), kind=kind,
                  verdicts=tuple(fwd.verdicts(data) + ident.verdicts(data)),
                  key_facts=tuple(fwd.key_facts(data) + ident.key_facts(data)), sections=sections,
                  footer=tuple(footer_facts(data, generated_at)), generated_at=generated_at,
                  notes=tuple(data.get("notes", ())))


def footer_facts(data: dict, generated_at: str) -> list:
    d = data.get("design", {})
    run = data.get("run", {})
    out = [("tool", f"tolerance {data.get('tool_version', '?')} (result schema "
                    f"{data.get('schema_version', '?')}, kind {result_kind(data)})")]
    if "seed" in data:
        out.append(("seed", str(data["seed"])))
    if d.get("file"):
        out.append(("design file", d["file"]))
        out.append(("sha256", d.get("sha256", "")))
    out.append(("generated", generated_at))
    if run.get("wall_s") is not None:
        out.append(("run time", f"{run['wall_s']:.1f} s wall"))
    elif data.get("timing"):
        out.append(("run time", f"{sum(data['timing'].values()):.1f} s (timed steps)"))
    if run.get("command"):
        out.append(("command", run["command"]))
    return out


# -- HTML --------------------------------------------------------------------------------
def _template_source(name: str) -> str:
    pkg = resources.files("tolerance").joinpath("templates")
    if pkg.is_dir():                       # installed: the templates are package data
        return pkg.joinpath(name).read_text(encoding="utf-8")
    from pathlib import Path                # the source tree, without installing
    return (Path(__file__).resolve().parents[1] / "templates" / name).read_text(encoding="utf-8")


def render_html(report: Report) -> str:
    import jinja2
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True)
    tpl = env.from_string(_template_source("report.html.j2"))
    return tpl.render(r=report, css=_template_source("report.css"),
                      script=_template_source("report.js"))


def roundtrip(data: dict) -> dict:
    """The result as `tolerance report` reads it back: a direct run renders
    from this, so both give the same page."""
    return json.loads(json.dumps(data, allow_nan=False))


def render_report(data: dict, generated_at: str) -> str:
    """The HTML page of a result (any kind)."""
    return render_html(build_report(roundtrip(data), generated_at))


# names the commands used before the report rendered any result
def build_view(data: dict, generated_at: str, calibration: Optional[dict] = None) -> Report:
    return build_report(roundtrip(data), generated_at)
