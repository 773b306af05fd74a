"""`tolerance validate` and `tolerance init`."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import typer

from .common import (
    EXIT_MET,
    InputError,
    _run,
    app,
    write_atomic,
)
from .summary import out


@app.command()
def validate(design: Path = typer.Argument(..., help="design.yaml"),
             debug: bool = typer.Option(False, "--debug", help="show tracebacks of internal errors")):
    """Load and check a design file, and list its transform names."""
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
