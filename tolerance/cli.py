"""Command line: the only module that prints or exits.

Exit codes: 0 done and spec met, 1 done and spec not met, 2 invalid input or
usage, 3 internal error (a bug; traceback only with --debug).
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import traceback
from importlib import resources
from pathlib import Path
from typing import Optional

import typer

from . import __version__
from .report import fmt_pct as format_yield
from .report import (allocation_sentences, changed_tolerances, contributor_label, fmt_factor,
                     fmt_mm_sig, fmt_share, loosen_check_sentence, ordered_recommendations)
from rich.console import Console
from rich.table import Table
from rich.text import Text

EXIT_MET, EXIT_NOT_MET, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
ISSUES_URL = "the project's issue tracker"

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Tolerance analysis of robot arms with simulated calibration.")
out = Console(highlight=False)
err = Console(stderr=True, highlight=False)


class InputError(Exception):
    """Bad input found by the CLI itself (exit code 2)."""


def write_atomic(path: Path, text: str) -> None:
    """Write text to path via a temporary file in the same folder, so that a
    reader never sees half a file and a failure leaves nothing behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)          # mkstemp makes it 0600: a result is for reading
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _run(fn, debug: bool):
    """Map outcomes to exit codes: a crash never looks like a failed spec."""
    from .schema import DesignError
    try:
        code = fn()
    except DesignError as e:
        err.print(str(e), soft_wrap=True, markup=False)
        raise typer.Exit(EXIT_INPUT)
    except InputError as e:
        err.print(f"error: {e}", soft_wrap=True, markup=False)
        raise typer.Exit(EXIT_INPUT)
    except typer.Exit:
        raise
    except KeyboardInterrupt:
        err.print("interrupted", markup=False)
        raise typer.Exit(EXIT_INTERNAL)
    except Exception as e:  # noqa: BLE001 — the last line of defence
        if debug:
            err.print(traceback.format_exc(), markup=False, soft_wrap=True)
        where = traceback.extract_tb(e.__traceback__)[-1]
        err.print(f"internal error (a bug, please report it at {ISSUES_URL}): "
                  f"{type(e).__name__}: {e} [at {Path(where.filename).name}:{where.lineno}]; "
                  f"rerun with --debug for the traceback", markup=False, soft_wrap=True)
        raise typer.Exit(EXIT_INTERNAL)
    raise typer.Exit(code)


def _progress(quiet: bool):
    """A rich progress bar on a terminal; nothing in CI logs or pipes."""
    if quiet or not sys.stderr.isatty() or os.environ.get("CI"):
        return None, None
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeRemainingColumn)
    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("robots"), TimeRemainingColumn(), console=err, transient=True)
    task = bar.add_task("Monte Carlo", total=None)
    return bar, (lambda done, total: bar.update(task, completed=done, total=total))


def _spinner(quiet: bool):
    """A spinner naming the current step (callable(str)), on a terminal only."""
    if quiet or not sys.stderr.isatty() or os.environ.get("CI"):
        return None, None
    from rich.progress import Progress, SpinnerColumn, TextColumn
    from calibration.studies import STUDIES
    bar = Progress(SpinnerColumn(), TextColumn("{task.description}"), console=err, transient=True)
    task = bar.add_task("calibrating the population")
    # calibrate_design reports a study by its bare name; the inverse mode says a whole step
    return bar, (lambda step: bar.update(
        task, description=f"study: {step}" if step in STUDIES else step))


def _calibrate_and_decide(d, *, seed, robots=None, studies=(), physical=True, quiet=False):
    """The calibration block and the inverse mode on the same robots:
    (calibration dict, inverse-mode dict). calibration_and_decisions keeps
    BLAS on one thread itself (identification matrices are tiny)."""
    from .decisions import calibration_and_decisions
    bar, say = _spinner(quiet)
    kw = dict(seed=seed, robots=robots, studies=studies, physical=physical, progress=say)
    if bar is None:
        cal, inv = calibration_and_decisions(d, **kw)
    else:
        with bar:
            cal, inv = calibration_and_decisions(d, **kw)
    return cal, inv.to_dict()


INVERSE_KEYS = ("settings", "after", "contributors_rms_mm", "contributors_share", "loosen_check")


def add_calibration(data: dict, cal: dict, inv: dict) -> None:
    """The calibration and the inverse mode's keys of the JSON result."""
    data["calibration"] = cal
    data["accuracy_after_calibration"] = cal["after"]
    data["recommendations"] = inv["recommendations"]
    data["allocation"] = inv["allocation"]
    data["inverse"] = {k: inv[k] for k in INVERSE_KEYS}
    data["inverse"]["notes"] = inv.get("notes", [])    # the engine's warnings, kept beside them


def _fmt_mm(x, digits=3):
    return "—" if x is None else f"{x:.{digits}f}"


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
        t.add_row(label, _fmt_mm(acc[f"{key}_mm"]), f"{_fmt_mm(lo)} … {_fmt_mm(hi)}")
    t.add_row("max", _fmt_mm(acc["max_mm"]), "")
    lo, hi = acc["yield_ci"]
    t.add_row(f"yield (≤ {acc['spec_accuracy_mm']:g} mm)", format_yield(acc["yield"]),
              f"{format_yield(lo)} … {format_yield(hi)}")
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
                    _fmt_mm(c["mean_offset_mm"], 4))
    out.print(top)
    if "sensitivity" in result:
        print_sensitivity(result)
    for note in result.get("notes", []):
        out.print(f"note: {note}", markup=False)
    verdict = "[green]SPEC MET[/green]" if acc["spec_met"] else "[red]SPEC NOT MET[/red]"
    req = acc["yield_required"]
    line = (f"{verdict}: yield {format_yield(acc['yield'])} against the required "
            f"{format_yield(req)} for {acc['metric']} error ≤ {acc['spec_accuracy_mm']:g} mm.")
    if acc["spec_met"] and not acc["yield_lower_bound_clears"]:
        n = acc["robots_needed_for_confidence"]
        line += (f" The 95 % interval's lower bound does not clear it"
                 + (f": about {n} simulated robots would at this rate." if n else "."))
    out.print(line)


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


@app.command()
def analyse(design: Path = typer.Argument(..., help="design.yaml"),
            samples: Optional[int] = typer.Option(None, "--samples", min=1,
                                                  help="simulated robots (overrides the file)"),
            seed: Optional[int] = typer.Option(None, "--seed", min=0, help="random seed"),
            json_out: Optional[Path] = typer.Option(None, "--json", help="write the JSON result here"),
            html_out: Optional[Path] = typer.Option(None, "--html", help="write the HTML design report here"),
            sensitivity: Optional[bool] = typer.Option(
                None, "--sensitivity/--no-sensitivity",
                help="Sobol sensitivity (default: when the design asks for it)"),
            sobol_n: Optional[int] = typer.Option(None, "--sobol-n", min=2,
                                                  help="Sobol base sample N (a power of two)"),
            fast_sensitivity: bool = typer.Option(
                False, "--fast-sensitivity",
                help="RBD-FAST from the Monte-Carlo sample instead of Sobol (S1 only)"),
            linear: bool = typer.Option(
                False, "--linear", help="first-order model where a check shows it within 1 %% "
                                        "of the exact one (else the exact model runs)"),
            with_calibration: bool = typer.Option(
                False, "--calibration",
                help="also run the simulated calibration and the inverse mode: which "
                     "tolerances to tighten, keep or loosen (no studies; same JSON and report)"),
            scheduler: Optional[str] = typer.Option(
                None, "--scheduler",
                help="address of a Dask scheduler (tcp://host:8786) to run the Monte Carlo on"),
            geometry_only: bool = typer.Option(
                False, "--geometry-only",
                help="leave out drive compliance, bearing tilt and encoder quantisation"),
            quiet: bool = typer.Option(False, "--quiet", help="no summary, no progress bar"),
            debug: bool = typer.Option(False, "--debug", help="show tracebacks of internal errors")):
    """Forward mode: Monte-Carlo accuracy of robots built to the design."""
    def job():
        from .analysis import analyse as run
        from .schema import load_design
        if sobol_n is not None and sobol_n & (sobol_n - 1):
            raise InputError(f"--sobol-n must be a power of two such as 1024, got {sobol_n}")
        d = load_design(design)
        kw = dict(samples=samples, seed=seed, sensitivity=sensitivity, sobol_n=sobol_n,
                  sensitivity_method="rbd_fast" if fast_sensitivity else None,
                  method="linear" if linear else "exact", physical=not geometry_only)
        client = _client(scheduler)
        if client is not None:
            kw["client"] = client
        try:
            bar, cb = _progress(quiet)
            if bar:
                with bar:
                    res = run(d, progress=cb, **kw)
            else:
                res = run(d, **kw)
        finally:
            if client is not None:
                client.close()
        data = res.to_dict()
        cal = None
        if with_calibration:
            if d.calibration is None:
                raise InputError(f"{design}: --calibration needs a `calibration` section")
            cal, inv = _calibrate_and_decide(d, seed=seed, physical=not geometry_only,
                                             quiet=quiet)
            add_calibration(data, cal, inv)
        html = None
        if html_out is not None:
            from datetime import datetime, timezone
            from .report import build_view, render_html
            html = render_html(build_view(data, datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
                                          calibration=cal))
        if json_out is not None:
            write_atomic(json_out, json.dumps(data, indent=1, allow_nan=False))
        if html is not None:
            write_atomic(html_out, html)
        if not quiet:
            print_summary(data)
            if cal is not None:
                print_calibration(data)
                print_inverse(data)
        met = res.spec_met and (cal is None or cal["after"].get("spec_met") is not False)
        return EXIT_MET if met else EXIT_NOT_MET
    _run(job, debug)


def print_calibration(result: dict) -> None:
    c = result["calibration"]
    s = c["settings"]
    out.print(f"[bold]{result['design']['name']}[/bold] — simulated calibration: {s['robots']} robots, "
              f"{s['measurements']} {s['measure']} measurements ({s['pose_selection']}, {s['index']}), "
              f"noise σ {s['noise_position_mm']:g} mm, validated on {s['validation_poses']} "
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


@app.command()
def calibrate(design: Path = typer.Argument(..., help="design.yaml with a calibration section"),
              robots: Optional[int] = typer.Option(None, "--robots", min=1,
                                                   help="simulated robots (overrides the file)"),
              seed: Optional[int] = typer.Option(None, "--seed", min=0),
              studies: str = typer.Option("selection,measurements,noise,compliance,region,observability",
                                          "--studies", help="comma-separated, or 'none'"),
              json_out: Optional[Path] = typer.Option(None, "--json"),
              quiet: bool = typer.Option(False, "--quiet"),
              debug: bool = typer.Option(False, "--debug")):
    """Simulated calibration: identifiability, accuracy before and after, the studies, and
    the inverse mode (which tolerances to tighten, keep or loosen)."""
    def job():
        from calibration.studies import STUDIES
        from .analysis import SCHEMA_VERSION
        from .schema import load_design
        chosen = () if studies.strip() == "none" else tuple(x.strip() for x in studies.split(",") if x.strip())
        bad = [x for x in chosen if x not in STUDIES]
        if bad:
            raise InputError(f"--studies: unknown {', '.join(bad)}; choose from {', '.join(STUDIES)}")
        d = load_design(design)
        if d.calibration is None:
            raise InputError(f"{design}: the design has no `calibration` section")
        cal, inv = _calibrate_and_decide(d, seed=seed, robots=robots, studies=chosen, quiet=quiet)
        data = {"schema_version": SCHEMA_VERSION, "tool_version": __version__,
                "design": {"name": d.name, "file": str(d.path), "sha256": d.sha256},
                "seed": cal["settings"]["seed"]}
        add_calibration(data, cal, inv)
        if json_out is not None:
            write_atomic(json_out, json.dumps(data, indent=1, allow_nan=False))
        if not quiet:
            print_calibration(data)
            print_inverse(data)
        met = cal["after"].get("spec_met")
        return EXIT_NOT_MET if met is False else EXIT_MET
    _run(job, debug)


@app.command()
def check(designs: list[Path] = typer.Argument(..., help="design files (a shell glob works)"),
          baseline: Optional[Path] = typer.Option(
              None, "--baseline", help="the JSON of an earlier `tolerance check`: flag figures "
                                       "worse than it by more than spec.regression_margin (5 %)"),
          samples: Optional[int] = typer.Option(None, "--samples", min=100,
                                                help="simulated robots per design"),
          with_calibration: bool = typer.Option(
              False, "--calibration", help="also judge the after-calibration promise"),
          json_out: Optional[Path] = typer.Option(None, "--json", help="write the batch result here"),
          junit: Optional[Path] = typer.Option(None, "--junit", help="write JUnit XML here"),
          scheduler: Optional[str] = typer.Option(
              None, "--scheduler", help="Dask scheduler address: one task per design"),
          quiet: bool = typer.Option(False, "--quiet"),
          debug: bool = typer.Option(False, "--debug")):
    """Batch check for a design-review pipeline: every design's spec, and regressions against
    a baseline. Exit 0 all pass, 1 a spec missed or a regression, 2 an invalid design file,
    3 an internal error (the worst one wins)."""
    def job():
        from .checks import check_designs, junit_xml, load_baseline
        base = None
        if baseline is not None:
            try:
                base = load_baseline(baseline)
            except (OSError, ValueError) as e:
                raise InputError(f"--baseline {baseline}: {e}")
        client = _client(scheduler)
        bar, cb = _progress(quiet)
        try:
            kw = dict(baseline=base, samples=samples, calibration=with_calibration,
                      client=client, progress=cb)
            if bar:
                with bar:
                    res = check_designs(designs, **kw)
            else:
                res = check_designs(designs, **kw)
        finally:
            if client is not None:
                client.close()
        if json_out is not None:
            write_atomic(json_out, json.dumps(res, indent=1, allow_nan=False))
        if junit is not None:
            write_atomic(junit, junit_xml(res))
        if not quiet:
            print_check(res)
        return res["exit_code"]
    _run(job, debug)


def _client(scheduler):
    if scheduler is None:
        return None
    try:
        from distributed import Client
    except ImportError:
        raise InputError("--scheduler needs dask.distributed: pip install 'robot-tolerance[dask]'")
    try:
        return Client(scheduler, timeout="5s")
    except (OSError, TimeoutError) as e:
        raise InputError(f"--scheduler {scheduler}: cannot connect ({e})")


CHECK_STYLE = {"met": "green", "not_met": "red", "regression": "red", "invalid": "yellow",
               "error": "magenta"}


def print_check(res: dict) -> None:
    t = Table(title="Design check", title_justify="left")
    for c in ("design", "status", "mean (mm)", "P99.73 (mm)", "yield", "regressions"):
        t.add_column(c, justify="left" if c in ("design", "status", "regressions") else "right")
    for e in res["designs"]:
        f = e["figures"]
        regs = ", ".join(f"{r['figure']} {r['baseline']:.4g} → {r['now']:.4g}"
                         for r in e["regressions"])
        t.add_row(Text(e["name"] or e["file"]), Text(e["status"], style=CHECK_STYLE[e["status"]]),
                  _fmt_mm(f.get("mean_mm")), _fmt_mm(f.get("p99_73_mm")),
                  format_yield(f["yield"]) if "yield" in f else "", Text(regs))
    out.print(t)
    for e in res["designs"]:
        if e["status"] in ("invalid", "error"):
            out.print(e["message"].rstrip(), markup=False, soft_wrap=True)
    s = res["summary"]
    out.print(", ".join(f"{v} {k.replace('_', ' ')}" for k, v in s.items() if v)
              + f" — exit {res['exit_code']}", markup=False)
    if res["baseline_designs_not_checked"]:
        out.print("in the baseline but not checked: " + ", ".join(res["baseline_designs_not_checked"]),
                  markup=False, soft_wrap=True)


@app.command()
def asbuilt(design: Path = typer.Argument(..., help="the design the robots were built to"),
            measurements: Path = typer.Argument(..., help="end-of-line measurements (CSV)"),
            json_out: Optional[Path] = typer.Option(None, "--json"),
            quiet: bool = typer.Option(False, "--quiet"),
            debug: bool = typer.Option(False, "--debug")):
    """As-built feedback: identify each measured robot and judge whether production holds
    the tolerances the design assumed. Exit 0 holding, 1 not holding, 2 bad input.

    CSV: robot,<joint>_deg|_rad|_mm …,x_mm,y_mm,z_mm — one row per configuration, every robot
    running the same program (readings within 0.01 rad), points in the instrument frame of the
    design's calibration section."""
    def job():
        from calibration.asbuilt import production_check
        from .analysis import SCHEMA_VERSION, design_poses
        from .measurements import MeasurementError, read_end_of_line
        from .schema import load_design
        d = load_design(design)
        if d.calibration is None:
            raise InputError(f"{design}: the as-built check needs the design's `calibration` "
                             f"section (instrument frame and noise)")
        try:
            eol = read_end_of_line(measurements, d.model)
        except MeasurementError as e:
            raise InputError(str(e))
        from threadpoolctl import threadpool_limits
        with threadpool_limits(limits=1, user_api="blas"):
            res = production_check(d, eol.q, eol.positions, robot_ids=eol.robots,
                                   poses=design_poses(d, d.analysis.seed))
        data = {"schema_version": SCHEMA_VERSION, "tool_version": __version__,
                "design": {"name": d.name, "file": str(d.path), "sha256": d.sha256},
                "measurements": str(measurements), "as_built": res.to_dict()}
        if json_out is not None:
            write_atomic(json_out, json.dumps(data, indent=1, allow_nan=False))
        if not quiet:
            print_asbuilt(data)
        return EXIT_MET if res.holding else EXIT_NOT_MET
    _run(job, debug)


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
    for row in a["inputs"]:
        if not row["off"]:
            continue
        wide = (f"built ×{row['band_factor']:.2f} its band" if row["band_factor"] is not None
                else f"variance ×{row['variance_ratio']:.2f} along it")
        out.print(f"  [red]off[/red] {row['input']} ({row['tolerance']}): {wide} "
                  f"(p = {row['p_spread']:.2g}); centre {row['offset']:+.3g} {row['offset_unit']} "
                  f"(p = {row['p_centre']:.2g})", soft_wrap=True)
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


@app.command()
def validate(design: Path = typer.Argument(..., help="design.yaml"),
             debug: bool = typer.Option(False, "--debug")):
    """Load and check a design file only."""
    def job():
        from .schema import load_design
        d = load_design(design)
        m = d.model
        out.print(f"{design}: valid — {m.n_joints} joints ({m.convention}), {m.n_params} error "
                  f"parameters, {d.tolerances.n_inputs} toleranced inputs.")
        return EXIT_MET
    _run(job, debug)


@app.command()
def init(path: Path = typer.Argument(Path("design.yaml"), help="where to write the starter design"),
         force: bool = typer.Option(False, "--force", help="overwrite an existing file")):
    """Write an annotated starter design (a PUMA-560-type arm)."""
    def job():
        if path.exists() and not force:
            raise InputError(f"{path} exists; use --force to overwrite it")
        text = resources.files("tolerance").joinpath("starter.yaml").read_text(encoding="utf-8")
        write_atomic(path, text)
        out.print(f"wrote {path}: edit it, then run `tolerance analyse {path}`")
        return EXIT_MET
    _run(job, False)


def main():  # console script
    app()


if __name__ == "__main__":
    main()
