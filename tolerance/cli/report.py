"""`tolerance report`: the HTML report of any saved JSON result."""
from __future__ import annotations

import json
from pathlib import Path

import typer

from .common import EXIT_MET, InputError, _run, app, write_atomic


def read_result(path: Path) -> dict:
    """A result written by `analyse`, `calibrate`, `check`, `asbuilt` or
    `allocate` with --json; InputError naming the file otherwise."""
    from ..limits import DATA, FileTooLarge, read_limited
    try:
        text = read_limited(path, DATA, "a result JSON file").decode("utf-8")
    except FileTooLarge as e:
        raise InputError(f"{path}: {e}")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read it ({e})")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(f"{path}: line {e.lineno}, column {e.colno}: not JSON ({e.msg})")
    if not isinstance(data, dict) or not ({"accuracy", "calibration", "as_built", "designs",
                                           "allocation", "allocation_at_edge",
                                           "calibrated_robot"} & set(data)):
        raise InputError(f"{path}: not a tolerance result (no accuracy, calibration, as_built, "
                         f"designs, allocation or calibrated_robot key)")
    return data


@app.command()
def report(result: Path = typer.Argument(..., help="a JSON result (from --json)"),
           output: Path = typer.Option(..., "-o", "--output", help="the HTML report to write"),
           debug: bool = typer.Option(False, "--debug", help="show tracebacks of internal errors")):
    """Rebuild the HTML design report of a saved JSON result.

    Any command's result: the same page as that command's own --html, apart from the date it
    was generated."""
    def job():
        from datetime import datetime, timezone

        from ..report import render_report
        data = read_result(result)
        try:
            html = render_report(data, datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"{result}: the result is incomplete or from another version "
                             f"({type(e).__name__}: {e})")
        write_atomic(output, html)
        return EXIT_MET
    _run(job, debug)
