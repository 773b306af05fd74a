"""What every command shares: the Typer app, exit codes, signals, the
writing of a command's outputs (all or none), the mapping of outcomes to exit
codes, progress bars and the Dask client."""
from __future__ import annotations

import contextlib
import errno
import json
import os
import shlex
import signal
import sys
import tempfile
import threading
import time
import traceback
import warnings
from pathlib import Path
from typing import Optional

import typer
from typer.core import TyperOption

from .summary import err, out

EXIT_MET, EXIT_NOT_MET, EXIT_INPUT, EXIT_INTERNAL = 0, 1, 2, 3
# the shell's convention: 128 + the signal's number
EXIT_SIGNAL = {signal.SIGINT: 130, signal.SIGTERM: 143}
ISSUES_URL = "the project's issue tracker"
# schema.MAX_SEED, kept here too so that parsing options imports no numerics
MAX_SEED = (1 << 62) - 1

# A flag takes no value: Typer's rich help would still print '<bool>' in its
# type column (a metavar of "" is the per-option cure; this is it for all).
_display_type_rich = TyperOption.display_type_rich
TyperOption.display_type_rich = (
    lambda self, ctx: None if self.is_flag else _display_type_rich(self, ctx))

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Tolerance analysis of robot arms with simulated calibration.")


def _show_version(value: bool):
    if value:
        from .. import __version__
        out.print(f"tolerance {__version__}", markup=False)
        raise typer.Exit(EXIT_MET)


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_show_version,
                                       is_eager=True, help="print the version and exit")):
    """Tolerance analysis of robot arms with simulated calibration.

    Exit codes: 0 done and spec met, 1 spec not met, 2 invalid input,
    3 internal error, 130 interrupted (Ctrl-C), 143 terminated.
    """


class InputError(Exception):
    """Bad input found by the CLI itself (exit code 2)."""


class OutputError(InputError):
    """An output that cannot be written: `cannot write PATH: reason` (exit 2)."""

    def __init__(self, path, reason):
        super().__init__(f"cannot write {path}: {reason}")


class Interrupted(BaseException):
    """SIGINT or SIGTERM, raised where the program is so that every `finally`
    (temporary files, a Dask client) runs before the exit code 130 or 143.
    A BaseException, like KeyboardInterrupt: `except Exception` lets it by."""

    def __init__(self, signum):
        super().__init__(signal.Signals(signum).name)
        self.code = EXIT_SIGNAL.get(signum, 128 + signum)


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def install_signal_handlers() -> None:
    """SIGINT and SIGTERM raise `Interrupted` (the console script's main only:
    a library or test process keeps its own handlers)."""
    for s in EXIT_SIGNAL:
        signal.signal(s, _raise_interrupted)


@contextlib.contextmanager
def signals_blocked():
    """SIGINT and SIGTERM held back (delivered on exit), so that a set of
    renames is never cut in half. Deferred by Python-level handlers rather
    than a thread's signal mask: the kernel hands a process-directed signal
    to any thread that does not block it (numba's, BLAS's, Dask's), and
    Python then runs the handler in the main thread all the same."""
    if threading.current_thread() is not threading.main_thread():
        yield                       # only the main thread may set handlers
        return
    pending, old = [], {}
    for s in EXIT_SIGNAL:
        old[s] = signal.getsignal(s)
        signal.signal(s, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if pending:
            signal.raise_signal(pending[0])     # now, with the handler it had


def _reason(e: OSError) -> str:
    if e.errno == errno.EROFS:
        return "read-only file system"
    if e.errno == errno.ENOSPC:
        return "no space left on device"
    return (e.strerror or str(e)).lower()


def check_outputs(*paths) -> None:
    """Refuse, before any work, an output path that cannot be written: a
    folder in the way, a parent that is a file, a folder without write
    permission. (A full disk shows only when writing: `write_outputs`.)"""
    for path in paths:
        if path is None:
            continue
        path = Path(path)
        if path.is_dir():
            raise OutputError(path, "is a folder")
        if path.exists() and not os.access(path, os.W_OK) and not os.access(path.parent, os.W_OK):
            raise OutputError(path, "permission denied")
        parent = path.parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise OutputError(path, f"{parent} is a file, not a folder")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise OutputError(path, f"permission denied (folder {parent})")


def write_outputs(files: dict) -> None:
    """Write a command's outputs all or none: {path: text or bytes}.

    Every file is first written in full to a temporary file beside it; only
    then are they all renamed into place, with SIGINT and SIGTERM blocked.
    Any failure (permission, a folder in the way, a full disk) removes the
    temporary files, leaves every existing file as it was and raises
    `OutputError`.
    """
    files = {Path(p): v for p, v in files.items() if p is not None}
    check_outputs(*files)
    temps = []
    path = None
    try:
        for path, content in files.items():
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            temps.append((tmp, path))
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)      # mkstemp makes it 0600: a result is for reading
            data = content.encode("utf-8") if isinstance(content, str) else content
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())           # a full disk shows here, not after the rename
        with signals_blocked():
            for tmp, path in temps:
                os.replace(tmp, path)
            temps = []
    except OSError as e:
        raise OutputError(path, _reason(e)) from None
    finally:
        for tmp, _ in temps:
            Path(tmp).unlink(missing_ok=True)


def write_atomic(path: Path, text: str) -> None:
    """One output (see `write_outputs`)."""
    write_outputs({path: text})


def _write_results(data: dict, json_out, html_out, extra=None) -> None:
    """The JSON and the HTML report of a result (any kind), all or none, both
    stamped with the command line and its wall time. The report is rendered
    from the JSON as written (`tolerance report` gives the same page) before
    anything is written. `extra`: more {path: text} to write with them."""
    stamp_run(data)
    html = None
    if html_out is not None:
        from datetime import datetime, timezone

        from ..report import render_report
        html = render_report(data, datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC"))
    files = dict(extra or {})
    if json_out is not None:
        files[json_out] = json.dumps(data, indent=1, allow_nan=False)
    if html is not None:
        files[html_out] = html
    write_outputs(files)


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


def _interrupted(e) -> int:
    code = e.code if isinstance(e, Interrupted) else EXIT_SIGNAL[signal.SIGINT]
    err.print("interrupted" if code == 130 else "terminated", markup=False)
    return code


def _run(fn, debug: bool):
    """Map outcomes to exit codes: a crash never looks like a failed spec.
    The design's warnings (`schema.DesignWarning`) are printed, once each."""
    from ..schema import DesignError, DesignWarning
    _STARTED.update(t=time.perf_counter(), command=_command_line())
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", DesignWarning)
            try:
                from ..jit import compile_notice
                # the first run compiles the kernels: say so (once) rather than sit silent
                with compile_notice(lambda m: err.print(m, markup=False, soft_wrap=True),
                                    terminal=sys.stderr.isatty() and not os.environ.get("CI")):
                    code = fn()
            finally:
                seen = set()
                for w in caught:
                    if issubclass(w.category, DesignWarning) and str(w.message) not in seen:
                        seen.add(str(w.message))
                        err.print(str(w.message), soft_wrap=True, markup=False)
    except DesignError as e:
        err.print(str(e), soft_wrap=True, markup=False)
        raise typer.Exit(EXIT_INPUT)
    except InputError as e:
        err.print(f"error: {e}", soft_wrap=True, markup=False)
        raise typer.Exit(EXIT_INPUT)
    except typer.Exit:
        raise
    except (KeyboardInterrupt, Interrupted) as e:
        raise typer.Exit(_interrupted(e))
    except Exception as e:  # noqa: BLE001 — the last line of defence
        if debug:
            err.print(traceback.format_exc(), markup=False, soft_wrap=True)
        where = traceback.extract_tb(e.__traceback__)[-1]
        err.print(f"internal error (a bug, please report it at {ISSUES_URL}): "
                  f"{type(e).__name__}: {e} [at {Path(where.filename).name}:{where.lineno}]; "
                  f"rerun with --debug for the traceback", markup=False, soft_wrap=True)
        raise typer.Exit(EXIT_INTERNAL)
    raise typer.Exit(code)


def main(argv: Optional[list] = None):
    """The console script: signals as exit codes 130/143 wherever they land,
    also outside a command's body (where Typer would say 'Aborted!', exit 1)."""
    install_signal_handlers()
    try:
        app(args=argv)
    except (KeyboardInterrupt, Interrupted) as e:
        sys.exit(_interrupted(e))


def check_budget(design, *, allow_large: bool, client=None, quiet: bool = False,
                 **overrides) -> None:
    """Refuse a run whose memory estimate is beyond half the machine's (or a
    worker's) memory, unless allow_large; say the time of a long one."""
    from ..budget import estimate, too_large
    est = estimate(design, **overrides)
    why = too_large(est, client)
    if why is not None and not allow_large:
        raise InputError(f"{design.path}: {why}")
    if not quiet and (why is not None or est.seconds > 60):
        err.print(f"{design.path}: {est.text()} (an estimate)", markup=False, soft_wrap=True)


ALLOW_LARGE_HELP = "run even when the memory estimate is beyond half the machine's memory"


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
    except (ValueError, TypeError) as e:   # not an address at all
        raise InputError(f"--scheduler {scheduler!r}: not a scheduler address such as "
                         f"tcp://host:8786 ({e})")


def close_client(client) -> None:
    """Close a Dask client in about 2 s at most, on an interrupt too: the
    scheduler then releases every task only this client wanted."""
    if client is None:
        return
    with contextlib.suppress(Exception):
        client.close(timeout=2)
