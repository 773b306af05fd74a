"""`tolerance allocate`: the cheapest bands that keep every binding spec,
with and without calibration, simulated at their edge."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from .common import (
    EXIT_MET,
    EXIT_NOT_MET,
    InputError,
    _run,
    _spinner,
    _write_results,
    app,
)
from .summary import print_allocation_at_edge


@app.command()
def allocate(design: Path = typer.Argument(..., help="design.yaml with tolerances.costs"),
             seed: Optional[int] = typer.Option(None, "--seed", min=0, help="random seed"),
             json_out: Optional[Path] = typer.Option(None, "--json", help="write the JSON result here"),
             html_out: Optional[Path] = typer.Option(None, "--html",
                                                     help="write the HTML design report here"),
             quiet: bool = typer.Option(False, "--quiet", help="no summary, no progress"),
             debug: bool = typer.Option(False, "--debug", help="show tracebacks of internal errors")):
    """The cheapest tolerance bands that keep every binding spec, simulated at their edge.

    The widest, cheapest bands (tolerances.costs) that keep every binding spec, with
    and without calibration, each active constraint simulated at its limit."""
    def job():
        from threadpoolctl import threadpool_limits

        from ..allocation import allocate_at_edge, design_problems
        from ..analysis import analyse as run
        from ..decisions import forward_figure
        from ..schema import load_design
        d = load_design(design)
        if not d.costs:
            raise InputError(f"{design}: tolerances.costs: the design gives no costs to allocate "
                             f"with (a + b/t per kind or per input, or options per input)")
        bar, say = _spinner(quiet)
        res = run(d, seed=seed)
        data = res.to_dict()

        def work():
            with threadpool_limits(limits=1, user_api="blas"):
                prep = tr = None
                if d.calibration is not None:
                    from calibration.studies import prepare_calibration
                    from calibration.transfer import calibration_transfer
                    (say or (lambda _: None))("calibration of the design's robots")
                    prep = prepare_calibration(d, seed=seed)
                    sim, case, q, val = prep.sim, prep.case, prep.q, prep.validation
                    kw = sim.compliance_arguments(case, q)
                    if kw:
                        kw["compliance_torques_validation"] = sim._torques(val)
                    tr = calibration_transfer(
                        d.model, q, val, measure=case.measure,
                        noise_position=case.noise_position,
                        noise_orientation=case.noise_orientation if case.measure == "pose"
                        else None, tolerance_cov=d.tolerances.delta_cov, **kw)
                probs = design_problems(d, prepared=prep, transfer=tr,
                                        forward=forward_figure(d, seed=seed))
                return {k: allocate_at_edge(p, progress=say) for k, p in probs.items()}
        if bar is None:
            alloc = work()
        else:
            with bar:
                alloc = work()
        data["allocation_at_edge"] = alloc
        _write_results(data, json_out, html_out)      # the report renders allocation_at_edge
        if not quiet:
            print_allocation_at_edge(alloc)
        ok = all(r.get("feasible") and r.get("verified") and r.get("at_edge")
                 for r in alloc.values())
        return EXIT_MET if ok and alloc else EXIT_NOT_MET
    _run(job, debug)
