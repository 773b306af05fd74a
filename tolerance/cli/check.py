"""`tolerance check`: batch checks for a design-review pipeline."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import (
    InputError,
    _client,
    _progress,
    _run,
    ALLOW_LARGE_HELP,
    app,
    check_outputs,
    _write_results,
    close_client,
)
from .summary import err, print_check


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
          html_out: Optional[Path] = typer.Option(None, "--html", help="write the HTML report here"),
          markdown: Optional[Path] = typer.Option(
              None, "--markdown", help="write a short Markdown summary here (a pull-request comment)"),
          scheduler: Optional[str] = typer.Option(
              None, "--scheduler", help="Dask scheduler address: one task per design"),
          allow_large: bool = typer.Option(False, "--allow-large", help=ALLOW_LARGE_HELP),
          quiet: bool = typer.Option(False, "--quiet", help="no summary, no progress"),
          debug: bool = typer.Option(False, "--debug", help="show tracebacks of internal errors")):
    """Batch check of many designs for a design-review pipeline.

    Every design's spec, and regressions against a baseline. Exit 0 all pass, 1 a
    spec missed or a regression, 2 an invalid design file, 3 an internal error
    (the worst one wins)."""
    def job():
        from ..checks import check_designs, junit_xml, load_baseline
        check_outputs(json_out, junit, html_out, markdown)
        base = None
        if baseline is not None:
            try:
                base = load_baseline(baseline)
            except (OSError, ValueError) as e:
                raise InputError("\n".join(f"--baseline {baseline}: {line}"
                                           for line in str(e).splitlines()))
        client = _client(scheduler)
        bar, cb = _progress(quiet, "checking", "designs")
        try:
            kw = dict(baseline=base, samples=samples, calibration=with_calibration,
                      client=client, progress=cb, allow_large=allow_large)
            if bar:
                with bar:
                    res = check_designs(designs, **kw)
            else:
                res = check_designs(designs, **kw)
        finally:
            close_client(client)
        extra = {junit: None if junit is None else junit_xml(res)}
        if markdown is not None:
            from ..report_fleet import check_markdown
            extra[markdown] = check_markdown(res)
        _write_results(res, json_out, html_out, extra=extra)
        if not quiet:
            print_check(res)
        else:       # a pipeline's log must still say why a design is invalid (exit 2)
            for e in res["designs"]:
                if e["status"] == "invalid":
                    err.print(e["message"].rstrip(), markup=False, soft_wrap=True)
                elif e["status"] == "error":
                    err.print(f"{e['file']}: internal error (a bug; the traceback is in the "
                              f"JSON's message)", markup=False, soft_wrap=True)
        return res["exit_code"]
    _run(job, debug)
