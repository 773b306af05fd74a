"""`tolerance calibrate`: the simulated calibration with its studies."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .. import __version__
from .analyse import _calibrate_and_decide, add_calibration
from .common import (
    MAX_SEED,
    EXIT_MET,
    EXIT_NOT_MET,
    InputError,
    _run,
    ALLOW_LARGE_HELP,
    _client,
    app,
    close_client,
    check_budget,
    _write_results,
    check_outputs,
)
from .summary import print_calibration, print_inverse


@app.command()
def calibrate(design: Path = typer.Argument(..., help="design.yaml with a calibration section"),
              robots: Optional[int] = typer.Option(None, "--robots", min=1,
                                                   help="simulated robots (overrides the file)"),
              seed: Optional[int] = typer.Option(None, "--seed", min=0, max=MAX_SEED,
                                                 help="random seed (overrides the file)"),
              studies: Optional[str] = typer.Option(
                  None, "--studies", help="comma-separated, or 'none' (default: selection,"
                                          "measurements,noise,compliance,region,observability)"),
              measurements: Optional[Path] = typer.Option(
                  None, "--measurements", help="one real robot's measurement file (FIGAROH's "
                                               "layout or the end-of-line CSV): calibrate it"),
              validate: Optional[Path] = typer.Option(
                  None, "--validate", help="held-out measurements of that robot (else 5-fold "
                                           "cross-validation)"),
              drop_outliers: bool = typer.Option(False, "--drop-outliers",
                                                 help="leave outlying measurements out"),
              json_out: Optional[Path] = typer.Option(None, "--json", help="write the JSON result here"),
              allow_large: bool = typer.Option(False, "--allow-large", help=ALLOW_LARGE_HELP),
              html_out: Optional[Path] = typer.Option(None, "--html",
                                                      help="write the HTML report here"),
              export_parameters: Optional[Path] = typer.Option(
                  None, "--export-parameters", help="identified.yaml (with --measurements)"),
              export_urdf: Optional[Path] = typer.Option(
                  None, "--export-urdf", help="calibrated.urdf (with --measurements)"),
              scheduler: Optional[str] = typer.Option(
                  None, "--scheduler", help="address of a Dask scheduler (tcp://host:8786) to "
                                            "run the simulated robots on, block by block, and "
                                            "the studies' points and pose selections side by "
                                            "side (the same numbers as a local run)"),
              quiet: bool = typer.Option(False, "--quiet", help="no summary, no progress"),
              debug: bool = typer.Option(False, "--debug", help="show tracebacks of internal errors")):
    """Simulated calibration, its studies and which tolerances to tighten; or one real robot.

    Identifiability, accuracy before and after calibration, the studies, and the
    inverse mode (which tolerances to tighten, keep or loosen). With --measurements: one
    real robot calibrated from its file; exit 0 when its validated accuracy meets
    spec.after_calibration, 1 when not."""
    def job():
        if measurements is not None:
            from .measured import calibrate_measured
            clash = [o for o, v in (("--robots", robots), ("--studies", studies)) if v is not None]
            if clash:
                raise InputError(f"--measurements calibrates one measured robot: "
                                 f"{' and '.join(clash)} belong to the simulated calibration")
            return calibrate_measured(design, measurements, validate=validate,
                                      drop_outliers=drop_outliers, json_out=json_out,
                                      html_out=html_out, export_parameters=export_parameters,
                                      export_urdf=export_urdf, quiet=quiet)
        only = [o for o, v in (("--validate", validate), ("--drop-outliers", drop_outliers),
                               ("--export-parameters", export_parameters),
                               ("--export-urdf", export_urdf)) if v]
        if only:
            raise InputError(f"{', '.join(only)}: only with --measurements (a measured robot)")
        from calibration.studies import STUDIES

        from ..analysis import SCHEMA_VERSION
        from ..schema import load_design
        studies_ = studies if studies is not None else \
            "selection,measurements,noise,compliance,region,observability"
        chosen = () if studies_.strip() == "none" else tuple(x.strip() for x in studies_.split(",") if x.strip())
        bad = [x for x in chosen if x not in STUDIES]
        if bad:
            raise InputError(f"--studies: unknown {', '.join(bad)}; choose from {', '.join(STUDIES)}")
        check_outputs(json_out, html_out)
        d = load_design(design)
        if d.calibration is None:
            raise InputError(f"{design}: the design has no `calibration` section")
        client = _client(scheduler)
        try:
            check_budget(d, allow_large=allow_large, client=client, quiet=quiet, samples=0,
                         sensitivity=False, calibration=True)
            cal, inv = _calibrate_and_decide(d, seed=seed, robots=robots, studies=chosen,
                                             quiet=quiet, client=client)
        finally:
            close_client(client)
        data = {"schema_version": SCHEMA_VERSION, "tool_version": __version__,
                "kind": "simulated-population",
                "design": {"name": d.name, "file": str(d.path), "sha256": d.sha256},
                "seed": cal["settings"]["seed"]}
        add_calibration(data, cal, inv)
        _write_results(data, json_out, html_out)
        if not quiet:
            print_calibration(data)
            print_inverse(data)
        # with a promise: exit 0 only when its verdict is `met` (shown by its interval)
        after = cal["after"]
        verdict = after.get("verdict") if after.get("binding", True) else None
        return EXIT_NOT_MET if verdict not in (None, "met") else EXIT_MET
    _run(job, debug)
