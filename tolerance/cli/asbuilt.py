"""`tolerance asbuilt`: as-built feedback from end-of-line measurements."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .. import __version__
from .common import (
    EXIT_MET,
    EXIT_NOT_MET,
    InputError,
    _run,
    _write_results,
    app,
    check_outputs,
)
from .summary import print_asbuilt


@app.command()
def asbuilt(design: Path = typer.Argument(..., help="the design the robots were built to"),
            measurements: Path = typer.Argument(..., help="end-of-line measurements (CSV)"),
            json_out: Optional[Path] = typer.Option(None, "--json", help="write the JSON result here"),
            html_out: Optional[Path] = typer.Option(None, "--html", help="write an HTML report"),
            rerun: bool = typer.Option(False, "--rerun",
                                       help="re-run the design analysis with the spreads and "
                                            "centres production shows where they differ"),
            samples: Optional[int] = typer.Option(None, "--samples", min=1,
                                                  help="simulated robots of --rerun (default: "
                                                       "the design's)"),
            quiet: bool = typer.Option(False, "--quiet", help="no summary, no progress"),
            debug: bool = typer.Option(False, "--debug", help="show tracebacks of internal errors")):
    """As-built feedback: is production holding the design's tolerances?

    Identify each measured robot and judge whether production holds the
    tolerances the design assumed. Exit 0 holding, 1 not holding, 2 bad input.

    CSV: robot,<joint>_deg|_rad|_mm …,x_mm,y_mm,z_mm (or FIGAROH's layout with a robot column) —
    one row per configuration, points in the instrument frame of the design's calibration
    section; robots running the same program (readings within 0.01 rad) share one estimator,
    robots measured at their own configurations each have their own."""
    def job():
        from calibration.asbuilt import production_check

        from ..analysis import SCHEMA_VERSION, design_poses
        from ..measurements import MeasurementError, read_end_of_line
        from ..drawing import tolerances_as_written
        from ..schema import load_design
        if samples is not None and not rerun:
            raise InputError("--samples: only with --rerun")
        check_outputs(json_out, html_out)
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
            rr = None
            if rerun:
                from calibration.asbuilt_rerun import rerun as rerun_design
                rr = rerun_design(d, res, samples=samples)
        data = {"schema_version": SCHEMA_VERSION, "tool_version": __version__, "kind": "fleet",
                "design": {"name": d.name, "file": str(d.path), "sha256": d.sha256,
                           "tolerances": tolerances_as_written(d.tolerances)},   # the report's
                "measurements": str(measurements), "as_built": res.to_dict()}
        if rr is not None:
            data["as_built"]["rerun"] = rr
        _write_results(data, json_out, html_out)
        if not quiet:
            print_asbuilt(data)
        return EXIT_MET if res.holding else EXIT_NOT_MET
    _run(job, debug)
