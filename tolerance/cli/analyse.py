"""`tolerance analyse` and what it shares with `calibrate`: the calibration and
inverse mode on the design's robots, and their keys in the JSON."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import (
    MAX_SEED,
    EXIT_MET,
    EXIT_NOT_MET,
    InputError,
    ALLOW_LARGE_HELP,
    _client,
    check_budget,
    check_outputs,
    close_client,
    _progress,
    _run,
    _spinner,
    _write_results,
    app,
)
from .summary import (out, print_calibration, print_inverse, print_sensitivity_after_calibration,
                      print_summary)


def _calibrate_and_decide(d, *, seed, robots=None, studies=(), physical=True, quiet=False,
                          sensitivity=False, client=None):
    """The calibration block and the inverse mode on the same robots:
    (calibration dict, inverse-mode dict). calibration_and_decisions keeps
    BLAS on one thread itself (identification matrices are tiny)."""
    from ..decisions import calibration_and_decisions
    bar, say = _spinner(quiet)
    kw = dict(seed=seed, robots=robots, studies=studies, physical=physical, progress=say,
              sensitivity=sensitivity, client=client)
    if bar is None:
        cal, inv = calibration_and_decisions(d, **kw)
    else:
        with bar:
            cal, inv = calibration_and_decisions(d, **kw)
    return cal, inv.to_dict()


INVERSE_KEYS = ("settings", "after", "contributors_rms_mm", "contributors_share", "loosen_check",
                "factors", "after_split", "measurement_alternatives")


def add_calibration(data: dict, cal: dict, inv: dict) -> None:
    """The calibration and the inverse mode's keys of the JSON result."""
    data["calibration"] = cal
    data["accuracy_after_calibration"] = cal["after"]
    data["recommendations"] = inv["recommendations"]
    data["allocation"] = inv["allocation"]
    data["inverse"] = {k: inv[k] for k in INVERSE_KEYS if k in inv}
    data["inverse"]["notes"] = inv.get("notes", [])    # the engine's warnings, kept beside them
    for key in ("sensitivity_after_calibration", "sensitivity_after_calibration_details",
                "sensitivity_after_calibration_per_tool"):
        if key in inv:
            data[key] = inv[key]


def binding_verdicts(data: dict) -> dict:
    """The verdicts that set the exit code: {block: verdict} — the forward
    block and the after-calibration block (with a promise), as far as
    `spec.applies_to` makes them bind."""
    blocks = {"accuracy": data["accuracy"],
              "accuracy_after_calibration": data.get("accuracy_after_calibration") or {}}
    return {name: b["verdict"] for name, b in blocks.items()
            if b.get("verdict") is not None and b.get("binding", True)}


def all_binding_met(data: dict) -> bool:
    """Exit 0 only when every binding verdict is `met` (shown by its interval)."""
    return all(v == "met" for v in binding_verdicts(data).values())


@app.command()
def analyse(design: Path = typer.Argument(..., help="design.yaml"),
            samples: Optional[int] = typer.Option(None, "--samples", min=1,
                                                  help="simulated robots (overrides the file)"),
            seed: Optional[int] = typer.Option(None, "--seed", min=0, max=MAX_SEED, help="random seed"),
            json_out: Optional[Path] = typer.Option(None, "--json", help="write the JSON result here"),
            html_out: Optional[Path] = typer.Option(None, "--html", help="write the HTML design report here"),
            json_robots: bool = typer.Option(
                False, "--json-robots", help="also every simulated robot's metric in the JSON"),
            sensitivity: Optional[bool] = typer.Option(
                None, "--sensitivity/--no-sensitivity",
                help="Sobol sensitivity (default: when the design asks for it)"),
            sobol_n: Optional[int] = typer.Option(None, "--sobol-n", min=2,
                                                  help="Sobol base sample N (a power of two)"),
            fast_sensitivity: bool = typer.Option(
                False, "--fast-sensitivity",
                help="RBD-FAST from the Monte-Carlo sample instead of Sobol (S1 only)"),
            linear: bool = typer.Option(
                False, "--linear", help="first-order model where a check shows it within 1 % "
                                        "of the exact one (else the exact model runs)"),
            with_calibration: Optional[bool] = typer.Option(
                None, "--calibration/--no-calibration",
                help="the simulated calibration and the inverse mode — which tolerances to "
                     "tighten, keep or loosen (no studies; same JSON and report). Default: "
                     "on when the design has a `calibration` section"),
            scheduler: Optional[str] = typer.Option(
                None, "--scheduler",
                help="address of a Dask scheduler (tcp://host:8786) to run the Monte Carlo and "
                     "the calibrated robots on"),
            geometry_only: bool = typer.Option(
                False, "--geometry-only",
                help="leave out drive compliance, bearing tilt and encoder quantisation"),
            allow_large: bool = typer.Option(False, "--allow-large", help=ALLOW_LARGE_HELP),
            identified: Optional[Path] = typer.Option(
                None, "--identified", help="identified.yaml of one calibrated robot: that robot "
                                           "over the workspace instead of a population"),
            quiet: bool = typer.Option(False, "--quiet", help="no summary, no progress bar"),
            debug: bool = typer.Option(False, "--debug", help="show tracebacks of internal errors")):
    """Monte-Carlo accuracy of robots built to the design, and once calibrated.

    With a `calibration` section, also the simulated calibration and the inverse
    mode (unless --no-calibration)."""
    def job():
        if identified is not None:
            from .measured import analyse_identified
            return analyse_identified(design, identified, json_out=json_out, html_out=html_out,
                                      quiet=quiet)
        from ..analysis import analyse as run
        from ..schema import load_design
        if sobol_n is not None and sobol_n & (sobol_n - 1):
            raise InputError(f"--sobol-n must be a power of two such as 1024, got {sobol_n}")
        check_outputs(json_out, html_out)
        d = load_design(design)
        kw = dict(samples=samples, seed=seed, sensitivity=sensitivity, sobol_n=sobol_n,
                  sensitivity_method="rbd_fast" if fast_sensitivity else None,
                  method="linear" if linear else "exact", physical=not geometry_only)
        client = _client(scheduler)
        if client is not None:
            kw["client"] = client
        try:
            check_budget(d, allow_large=allow_large, client=client, quiet=quiet, samples=samples,
                         sensitivity=sensitivity, sobol_n=sobol_n,
                         calibration=d.calibration is not None if with_calibration is None
                         else with_calibration)
            bar, cb = _progress(quiet)
            if bar:
                with bar:
                    res = run(d, progress=cb, **kw)
            else:
                res = run(d, **kw)
            data = res.to_dict(robots=json_robots)
            cal = None
            if with_calibration and d.calibration is None:
                raise InputError(f"{design}: --calibration needs a `calibration` section")
            run_calibration = d.calibration is not None if with_calibration is None \
                else with_calibration
            if run_calibration:
                # the calibrated robots run on the cluster too, block by block
                cal, inv = _calibrate_and_decide(d, seed=seed, physical=not geometry_only,
                                                 quiet=quiet, client=client,
                                                 sensitivity=("sensitivity_details" in data) and
                                                 (sobol_n or True))
                add_calibration(data, cal, inv)
        finally:
            close_client(client)
        _write_results(data, json_out, html_out)
        if not quiet:
            print_summary(data)
            if cal is not None:
                print_calibration(data)
                print_inverse(data)
                if "sensitivity_after_calibration" in data:
                    print_sensitivity_after_calibration(data)
            elif d.calibration is not None:
                out.print("The simulated calibration and the inverse mode were left out "
                          "(--no-calibration).", markup=False, soft_wrap=True)
        return EXIT_MET if all_binding_met(data) else EXIT_NOT_MET
    _run(job, debug)
