"""What every command shares: the Typer app, exit codes, atomic writes, the
mapping of outcomes to exit codes, progress bars and the Dask client."""
from __future__ import annotations

import json
import os
import shlex
import sys
import tempfile
import time
import traceback
from pathlib import Path

import typer

from .summary import err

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


def _write_results(data: dict, json_out, html_out, view=None) -> None:
    """The JSON and the HTML report of a result (any kind), both stamped with
    the command line and its wall time. The report is rendered from the JSON
    as written (`tolerance report` gives the same page) and before anything
    is written, so a failure there leaves no file behind; each file is
    written atomically. (`view` is no longer used: the report renders the
    result itself.)"""
    stamp_run(data)
    html = None
    if html_out is not None:
        from datetime import datetime, timezone

        from ..report import render_report
        html = render_report(data, datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
    if json_out is not None:
        write_atomic(json_out, json.dumps(data, indent=1, allow_nan=False))
    if html is not None:
        write_atomic(html_out, html)


_STARTED = {"t": None, "command": None}


def stamp_run(data: dict) -> dict:
    """`run`: the command line and the wall time so far (once per result)."""
    if "run" not in data and _STARTED["t"] is not None:
        data["run"] = {"command": _STARTED["command"],
                       "wall_s": round(time.perf_counter() - _STARTED["t"], 3)}
    return data


def _command_line():
    """The command as typed, rebuilt from the parsed parameters (the same in a
    shell and under a test runner)."""
    try:                                       # typer ≥ 0.22 carries its own click
        from typer._click.globals import get_current_context
    except ImportError:
        from click import get_current_context
    ctx = get_current_context(silent=True)
    if ctx is None:
        return None
    parts = ["tolerance", ctx.info_name or ""]
    for p in ctx.command.params:
        v = ctx.params.get(p.name)
        if getattr(p, "param_type_name", "") == "argument":
            parts += [str(x) for x in (v if isinstance(v, (list, tuple)) else [v]) if x is not None]
        elif v is None or v == p.default or v == () or not p.opts:
            continue
        elif v is True:
            parts.append(p.opts[0])
        elif v is False:
            if p.secondary_opts:
                parts.append(p.secondary_opts[0])
        else:
            parts += [p.opts[0], str(v)]
    return " ".join(shlex.quote(x) for x in parts)


def _run(fn, debug: bool):
    """Map outcomes to exit codes: a crash never looks like a failed spec."""
    from ..schema import DesignError
    _STARTED.update(t=time.perf_counter(), command=_command_line())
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
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )
    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn(unit), TimeRemainingColumn(), console=err, transient=True)
    task = bar.add_task(what, total=None)
    return bar, (lambda done, total: bar.update(task, completed=done, total=total))


def _spinner(quiet: bool):
    """A spinner naming the current step (callable(str)), on a terminal only."""
    if quiet or not sys.stderr.isatty() or os.environ.get("CI"):
        return None, None
    from calibration.studies import STUDIES
    from rich.progress import Progress, SpinnerColumn, TextColumn
    bar = Progress(SpinnerColumn(), TextColumn("{task.description}"), console=err, transient=True)
    task = bar.add_task("calibrating the population")
    # calibrate_design reports a study by its bare name; the inverse mode says a whole step
    return bar, (lambda step: bar.update(
        task, description=f"study: {step}" if step in STUDIES else step))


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
