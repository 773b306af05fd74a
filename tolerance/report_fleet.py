"""The report's sections of real robots in numbers: the as-built check of a
fleet and a batch check of designs."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from . import figures
from .report_blocks import Cell, Details, Facts, Figure, Para, Row, Section, Table, fmt_factor, fmt_mm, fmt_pct


def _c(x, fmt):
    return Cell(fmt(x), x)


def _p(v):
    return f"{v:.2g}"


def _off_ci(r) -> str:
    """A centre offset's interval in its unit, as the offset is shown.

    >>> _off_ci({"offset_ci": [-0.01234, 0.0051], "offset_unit": "mm"})
    '-0.0123 … +0.0051 mm'
    """
    ci = r.get("offset_ci")
    return "" if not ci else f"{ci[0]:+.3g} … {ci[1]:+.3g} {r['offset_unit']}"


def _ci(ci) -> str:
    """A band factor's interval, three decimals (an end just above 1 must not
    read as 1).

    >>> _ci([0.7991, 1.00149])
    '×0.799 … ×1.001'
    """
    return f"×{ci[0]:.3f} … ×{ci[1]:.3f}"


# -- as built -----------------------------------------------------------------------------------
def as_built_section(data: dict) -> Optional[Section]:
    a = data.get("as_built")
    if not a:
        return None
    m, sp = a["mean_test"], a["spread_test"]
    explained = "; ".join(f"{x['input']} ({x['tolerance']}) built {fmt_factor(x['band_factor'])}"
                          + (f" (95 % interval {_ci(x['band_factor_ci'])})"
                             if x.get("band_factor_ci") else "")
                          for x in a.get("attribution", ())) or "nothing is off"
    blocks = [Facts((("measurements", str(data.get("measurements", ""))), ("robots", str(a["robots"])),
                     ("the spread is explained by", explained),
                     ("identified directions judged", str(a["directions_judged"])),
                     ("centre", f"χ² {m['chi2']:.1f} on {m['dof']}, p = {m['p']:.3g}"),
                     ("spread", f"{sp['ratio']:.3f} of the assumed, p = {sp['p']:.3g}"),
                     ("robots out of family (p < 0.0027)",
                      ", ".join(map(str, a["robots_out_of_family"])) or "none")))]
    shown = [r for r in a["inputs"] if r.get("band_factor") is not None]
    if shown:
        shown = sorted(shown, key=lambda r: -r["band_factor"])
        ci = [r.get("band_factor_ci") for r in shown]
        have_ci = all(c is not None for c in ci)
        blocks.append(Figure("fig-asbuilt", figures.hbars(
            [r["input"] for r in shown], [r["band_factor"] for r in shown], "fig-asbuilt",
            "band built ÷ design band", low=[c[0] for c in ci] if have_ci else None,
            high=[c[1] for c in ci] if have_ci else None, ref=1.0,
            colours=[figures.RED if r["off"] else figures.BLUE for r in shown]),
            alt="Bar chart of each input's band as built divided by its design band.",
            caption="Each tolerance input's band as built ÷ its design band (where the input is "
                    "a fair part of the spread along its footprint"
                    + ("; bars: 95 % interval of each on its own, not simultaneous over "
                       "the inputs" if have_ci else "")
                    + "); dashed: 1, the design; red: off."))
    centred = [r for r in shown if r.get("offset_sigma_ci")]
    if centred:
        centred = sorted(centred, key=lambda r: -abs(r["offset_sigma"]))
        blocks.append(Figure("fig-asbuilt-centre", figures.hbars(
            [r["input"] for r in centred], [r["offset_sigma"] for r in centred],
            "fig-asbuilt-centre", "centre offset as built ÷ the input's σ",
            low=[r["offset_sigma_ci"][0] for r in centred],
            high=[r["offset_sigma_ci"][1] for r in centred], ref=0.0,
            colours=[figures.RED if r["off"] else figures.BLUE for r in centred]),
            alt="Bar chart of each input's centre offset as built, in σ of the input, with its "
                "interval.",
            caption="Each tolerance input's centre as built, the offset along its footprint in σ "
                    "of the input (the same inputs as above; bars: 95 % interval of each on its "
                    "own); dashed: 0, the design's centre; red: off."))
    rows = []
    have_ci = any(r.get("band_factor_ci") for r in a["inputs"])
    have_off = any(r.get("offset_ci") for r in a["inputs"])
    for r in sorted(a["inputs"], key=lambda r: min(r["p_spread"], r["p_centre"])):
        ci = r.get("band_factor_ci")
        rows.append(Row((r["input"], r["tolerance"], "off" if r["off"] else "holding",
                         _c(r["band_factor"], lambda v: "" if v is None else fmt_factor(v)))
                        + ((_ci(ci) if ci else "",) if have_ci else ())
                        + (_c(r["p_spread"], _p), Cell(f"{r['offset']:+.3g} {r['offset_unit']}", r["offset"]))
                        + ((_off_ci(r),) if have_off else ())
                        + (_c(r["p_centre"], _p),), kind="tighten" if r["off"] else ""))
    method = (a.get("settings") or {}).get("band_factor_interval") or {}
    off_method = (a.get("settings") or {}).get("offset_interval") or {}
    blocks.append(Table("Each tolerance input along its own footprint",
                        ("input", "tolerance", "verdict", "band built")
                        + (("band built, 95 % interval",) if have_ci else ())
                        + ("p (spread)", "centre offset") + (("centre, 95 % interval",) if have_off else ())
                        + ("p (centre)",), tuple(rows), left=3,
                        sortable=True,
                        note="band built: the band the robots' spread along the input's footprint "
                             "implies, relative to the design's; an input is off when a p-value is "
                             "below 0.001 divided by the number of distinct footprints."
                             + (f" Interval: {method['method']}." if method.get("method") else "")
                             + (f" Centre's interval: {off_method['method']}."
                                if off_method.get("method") else "")))
    if a.get("widest_directions"):
        blocks.append(Table("Widest directions of the spread", (
            "variance ratio", "by chance up to", "combination (angles × L, as lengths)", "most like"),
            tuple(Row((_c(d["variance_ratio"], lambda v: f"{v:.2f}"),
                       _c(d["chance_edge"], lambda v: f"{v:.2f}"), d["components"],
                       d["most_like"][0]["input"])) for d in a["widest_directions"]),
            left=0, trailing=2))
    blocks += _robots_identified(a.get("robots_identified") or [], data)
    acc = a.get("accuracy")
    if acc:
        blocks.append(Table(f"Workspace accuracy ({acc['metric']} over the poses, geometry), mm",
                            ("robots", "mean", "P95"),
                            (Row(("as built (identified)", _c(acc["as_built"]["mean_mm"], fmt_mm),
                                  _c(acc["as_built"]["p95_mm"], fmt_mm))),
                             Row(("design (Monte Carlo)", _c(acc["design"]["mean_mm"], fmt_mm),
                                  _c(acc["design"]["p95_mm"], fmt_mm)))),
                            note=f"two-sample KS p = {acc['ks_p']:.3g}"))
    rerun = a.get("rerun")
    if isinstance(rerun, dict) and rerun.get("design"):
        keys = [("mean_mm", "mean (mm)", fmt_mm), ("p95_mm", "P95 (mm)", fmt_mm),
                ("p99_73_mm", "P99.73 (mm)", fmt_mm), ("yield", f"yield (≤ {rerun['spec_mm']:g} mm)",
                                                       fmt_pct)]
        blocks.append(Table(f"The fleet re-run: the design's Monte Carlo with the bands and centres "
                            f"production shows ({rerun['samples']} robots, {rerun['metric']} metric)",
                            ("population",) + tuple(h for _, h, _ in keys),
                            tuple(Row((label,) + tuple(_c(rerun[k].get(key), f) for key, _, f in keys))
                                  for label, k in (("design", "design"), ("as built", "as_built"))),
                            note="changed: " + ("; ".join(
                                c if isinstance(c, str) else ", ".join(f"{k} {v}" for k, v in c.items())
                                for c in rerun.get("changes", ())) or "nothing (production holds the "
                                                                     "design's bands and centres)")))
    blocks += [Para(f"note: {n}", "note") for n in a.get("notes", ())]
    return Section("as-built", "As built", tuple(blocks))


# -- batch check -------------------------------------------------------------------------------
CHECK_FIGURES = (("mean_mm", "mean (mm)", fmt_mm), ("p99_73_mm", "P99.73 (mm)", fmt_mm),
                 ("yield", "yield", fmt_pct), ("after_calibration_p95_mm", "after cal. P95 (mm)",
                                               fmt_mm))


def check_section(data: dict) -> Optional[Section]:
    if "designs" not in data or "summary" not in data:
        return None
    designs = data["designs"]
    shown = [k for k in CHECK_FIGURES if any(k[0] in e["figures"] for e in designs)]
    rows = []
    for e in designs:
        f = e["figures"]
        regs = ", ".join(f"{r['figure']} {r['baseline']:.4g} → {r['now']:.4g}" for r in e["regressions"])
        rows.append(Row((Path(e["file"]).name, e["status"], e.get("name") or "")
                        + tuple(_c(f.get(k), fmt) for k, _, fmt in shown) + (regs,),
                        kind=e["status"]))
    blocks = [Table("Designs", ("file", "status", "design") + tuple(h for _, h, _ in shown)
                    + ("regressions against the baseline",), tuple(rows), left=3, trailing=1,
                    sortable=True)]
    changes = baseline_changes(data)
    if changes:
        blocks.append(Figure("fig-check", figures.hbars(
            [c[0] for c in changes], [c[1] for c in changes], "fig-check",
            "P99.73 change against the baseline [%]",
            colours=[figures.RED if c[2] else figures.BLUE for c in changes]),
            alt="Bar chart of each design's P99.73 change against the baseline.",
            caption="Each design's P99.73 against its baseline entry, in per cent of the "
                    "baseline's (red: a regression beyond the margin)."))
    for e in designs:
        if e["status"] in ("invalid", "error"):
            blocks.append(Para(f"{Path(e['file']).name}: {e['message'].rstrip()}", "note"))
    blocks += [Para(f"note: {n}", "note") for n in data.get("notes", ())]
    if data.get("baseline_designs_not_checked"):
        blocks.append(Para("In the baseline but not checked: "
                           + ", ".join(data["baseline_designs_not_checked"]), "note"))
    return Section("check", "Batch check", tuple(blocks), major=False)


def baseline_changes(data: dict) -> list:
    """(file name, P99.73 change against the baseline [%], regressed) per design
    that has a baseline entry with that figure."""
    out = []
    for e in data["designs"]:
        base = ((e.get("baseline") or {}).get("figures") or {}).get("p99_73_mm")
        now = e["figures"].get("p99_73_mm")
        if base and now is not None:
            out.append((Path(e["file"]).name, 100.0 * (now - base) / base, bool(e["regressions"])))
    return out


def check_markdown(data: dict) -> str:
    """A short summary of a batch check for a pull-request comment."""
    s = data["summary"]
    ok = data.get("exit_code", 1) == 0
    lines = [f"### Tolerance check: {'pass' if ok else 'FAIL'} (exit {data.get('exit_code')})", "",
             ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in s.items() if v), "",
             "| file | status | mean (mm) | P99.73 (mm) | yield | regressions |",
             "|---|---|---:|---:|---:|---|"]
    for e in data["designs"]:
        f = e["figures"]
        regs = "; ".join(f"{r['figure']} {r['baseline']:.4g} → {r['now']:.4g}" for r in e["regressions"])
        lines.append(f"| `{_md(Path(e['file']).name)}` | {e['status']} | {fmt_mm(f.get('mean_mm'))} | "
                     f"{fmt_mm(f.get('p99_73_mm'))} | "
                     f"{fmt_pct(f.get('yield')) if 'yield' in f else ''} | {_md(regs)} |")
    return "\n".join(lines) + "\n"


def _md(text: str) -> str:
    return str(text).replace("|", "\\|").replace("`", "'").replace("\n", " ")


def _robots_identified(robots: list, data: dict) -> list:
    """Each robot's identified parameters against the design's bands: a strip
    per parameter identified alone, in units of its half-band; every value in
    a folded table."""
    if not robots:
        return []
    bands = {t["name"]: t for t in data.get("design", {}).get("tolerances", ())
             if not t.get("feature") and t.get("limits")}
    names = [p["name"] for p in robots[0]["identified"]
             if p.get("status") == "alone" and p["name"] in bands]
    out = []
    if names:
        vals = []
        for n in names:
            lo, hi = bands[n]["limits"]
            mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
            vals.append([(next(p["value"] for p in r["identified"] if p["name"] == n) - mid) / half
                         for r in robots])
        out.append(Figure("fig-robots", figures.band_strips(
            names, vals, "fig-robots", "identified value − band centre, ÷ the design's half-band"),
            alt="Each robot's identified parameters against the design's tolerance bands.",
            caption=f"The {len(robots)} robots' identified parameters (those identified alone), "
                    f"each robot a dot, in units of the design's half-band around its centre: "
                    f"dashed, the band's limits (the identification's own noise included)."))
    tables = []
    for r in robots:
        rows = tuple(Row((p["name"], Cell(f"{p['value']:+.4g}", p["value"]), p.get("unit", ""),
                          _c(p.get("std"), lambda v: "—" if v is None else f"{v:.3g}"),
                          p.get("status", ""))) for p in r["identified"])
        note = (f"residual RMS {fmt_mm(r['residual_rms_mm'])} mm"
                if r.get("residual_rms_mm") is not None else "")
        tables.append(Table(f"Robot {r['robot']}", ("parameter", "value", "unit", "std", "status"),
                            rows, trailing=1, sortable=True, note=note))
    out.append(Details(f"The {len(robots)} robots' identified parameters, one by one (on screen; "
                       f"in the JSON's as_built.robots_identified)", tuple(tables), printed=False))
    return out
