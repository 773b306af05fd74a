"""Command line: the only package that prints or exits (the commands here,
their terminal summaries in `summary`).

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

from .. import __version__
from .summary import (err, out, print_asbuilt, print_calibration, print_check, print_inverse,
                      print_summary)

EXIT_MET, EXIT_NOT_MET, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
ISSUES_URL = "the project's issue tracker"

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Tolerance analysis of robot arms with simulated calibration.")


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


def _write_results(data: dict, json_out, html_out, view) -> None:
    """The JSON and (with view: generated-at text → report view) the HTML
    report. The report is rendered before anything is written, so a failure
    there leaves no file behind; each file is written atomically."""
    html = None
    if html_out is not None:
        from datetime import datetime, timezone
        from ..report import render_html
        html = render_html(view(datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")))
    if json_out is not None:
        write_atomic(json_out, json.dumps(data, indent=1, allow_nan=False))
    if html is not None:
        write_atomic(html_out, html)


def _run(fn, debug: bool):
    """Map outcomes to exit codes: a crash never looks like a failed spec."""
    from ..schema import DesignError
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


def _progress(quiet: bool, what: str = "Monte Carlo", unit: str = "robots"):
    """A rich progress bar on a terminal; nothing in CI logs or pipes."""
    if quiet or not sys.stderr.isatty() or os.environ.get("CI"):
        return None, None
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeRemainingColumn)
    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn(unit), TimeRemainingColumn(), console=err, transient=True)
    task = bar.add_task(what, total=None)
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
    from ..decisions import calibration_and_decisions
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
        from ..analysis import analyse as run
        from ..schema import load_design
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
        from ..report import build_view
        _write_results(data, json_out, html_out,
                       lambda when: build_view(data, when, calibration=cal))
        if not quiet:
            print_summary(data)
            if cal is not None:
                print_calibration(data)
                print_inverse(data)
            elif d.calibration is not None:
                out.print("The design has a calibration section: `--calibration` adds the "
                          "simulated calibration and which tolerances to tighten, keep or "
                          "loosen once the robots are calibrated.", markup=False, soft_wrap=True)
        met = res.spec_met and (cal is None or cal["after"].get("spec_met") is not False)
        return EXIT_MET if met else EXIT_NOT_MET
    _run(job, debug)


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
        from ..analysis import SCHEMA_VERSION
        from ..schema import load_design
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
        from ..checks import check_designs, junit_xml, load_baseline
        base = None
        if baseline is not None:
            try:
                base = load_baseline(baseline)
            except (OSError, ValueError) as e:
                raise InputError(f"--baseline {baseline}: {e}")
        client = _client(scheduler)
        bar, cb = _progress(quiet, "checking", "designs")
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


@app.command()
def asbuilt(design: Path = typer.Argument(..., help="the design the robots were built to"),
            measurements: Path = typer.Argument(..., help="end-of-line measurements (CSV)"),
            json_out: Optional[Path] = typer.Option(None, "--json"),
            html_out: Optional[Path] = typer.Option(None, "--html", help="write an HTML report"),
            quiet: bool = typer.Option(False, "--quiet"),
            debug: bool = typer.Option(False, "--debug")):
    """As-built feedback: identify each measured robot and judge whether production holds
    the tolerances the design assumed. Exit 0 holding, 1 not holding, 2 bad input.

    CSV: robot,<joint>_deg|_rad|_mm …,x_mm,y_mm,z_mm — one row per configuration, every robot
    running the same program (readings within 0.01 rad), points in the instrument frame of the
    design's calibration section."""
    def job():
        from calibration.asbuilt import production_check
        from ..analysis import SCHEMA_VERSION, design_poses
        from ..measurements import MeasurementError, read_end_of_line
        from ..schema import load_design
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
        from ..report import build_asbuilt_view
        _write_results(data, json_out, html_out, lambda when: build_asbuilt_view(data, when))
        if not quiet:
            print_asbuilt(data)
        return EXIT_MET if res.holding else EXIT_NOT_MET
    _run(job, debug)


@app.command()
def validate(design: Path = typer.Argument(..., help="design.yaml"),
             debug: bool = typer.Option(False, "--debug")):
    """Load and check a design file only."""
    def job():
        from ..schema import load_design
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
