"""`tolerance calibrate`: the simulated calibration with its studies."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .. import __version__
from .analyse import _calibrate_and_decide, add_calibration
from .common import (
    EXIT_MET,
    EXIT_NOT_MET,
    InputError,
    _run,
    _write_results,
    app,
)
from .summary import print_calibration, print_inverse


@app.command()
def calibrate(design: Path = typer.Argument(..., help="design.yaml with a calibration section"),
              robots: Optional[int] = typer.Option(None, "--robots", min=1,
                                                   help="simulated robots (overrides the file)"),
              seed: Optional[int] = typer.Option(None, "--seed", min=0),
              studies: str = typer.Option("selection,measurements,noise,compliance,region,observability",
                                          "--studies", help="comma-separated, or 'none'"),
              json_out: Optional[Path] = typer.Option(None, "--json"),
              html_out: Optional[Path] = typer.Option(None, "--html", help="write the HTML report here"),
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
                "kind": "simulated-population",
                "design": {"name": d.name, "file": str(d.path), "sha256": d.sha256},
                "seed": cal["settings"]["seed"]}
        add_calibration(data, cal, inv)
        _write_results(data, json_out, html_out)
        if not quiet:
            print_calibration(data)
            print_inverse(data)
        met = cal["after"].get("spec_met")
        return EXIT_NOT_MET if met is False else EXIT_MET
    _run(job, debug)
