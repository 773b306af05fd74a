"""The design's forward analysis again with the tolerances production shows
(`tolerance asbuilt --rerun`): the bands the as-built check's attribution
finds wider and the centres its centre attribution finds moved, beside the
design's own figures, on the same robots' deviates, poses and drive effects
(common random numbers), so that the difference is the tolerances'."""
from __future__ import annotations

from typing import Optional

import numpy as np

from .asbuilt import ProductionCheck


def as_built_tolerances(tol, check: ProductionCheck):
    """The design's tolerances with the spreads and centres production shows
    where they differ: each input of the attribution gets its band × the
    factor the robots show, each input of the centre attribution its band
    moved by the offset they show. Returns (ToleranceSet, changes)."""
    from dataclasses import replace

    from tolerance.tolerances import ToleranceSet
    names = tol.names
    factors = np.ones(tol.n_inputs)
    # a measured tool's mount inputs (tools.u.*) are judged too, but do not move robot.tool
    for row in check.attribution:
        if row["input"] in names:
            factors[names.index(row["input"])] = row["band_factor"]
    built = tol.scaled(factors)
    shift = np.zeros(tol.n_inputs)
    for row in check.centre_attribution:
        if row["input"] in names:
            shift[names.index(row["input"])] = row["offset_si"]
    def moved(inp, s):
        unit, conv = ("mm", 1e3) if inp.kind == "length" else ("arcsec", 180 / np.pi * 3600)
        return replace(inp, low=inp.low + s, high=inp.high + s,
                       text=f"{inp.text}, centre {s * conv:+.3g} {unit}")
    built = ToleranceSet(tuple(moved(inp, s) if s else inp
                               for inp, s in zip(built.inputs, shift)), built.param_names)
    changes = []
    for j, inp in enumerate(tol.inputs):
        if factors[j] != 1.0 or shift[j] != 0.0:
            unit, conv = ("mm", 1e3) if inp.kind == "length" else ("arcsec", 180 / np.pi * 3600)
            changes.append({"input": inp.name, "design": inp.text, "as_built": built.inputs[j].text,
                            "band_factor": float(factors[j]), "offset": float(shift[j] * conv),
                            "offset_unit": unit})
    return built, changes


def rerun(design, check: ProductionCheck, *, samples: Optional[int] = None,
          seed: Optional[int] = None) -> dict:
    """The design's forward analysis again with the tolerances production
    shows (`as_built_tolerances`), beside the design's own: the same robots'
    deviates, poses and drive effects (common random numbers), so the
    difference is the tolerances'. Figures in mm."""
    from tolerance.propagate import propagate
    from tolerance.sampling import Stream, workspace_poses

    from tolerance.drives import forward_effects
    samples = design.analysis.samples if samples is None else int(samples)
    seed = design.analysis.seed if seed is None else int(seed)
    ws, spec = design.workspace, design.spec
    poses = workspace_poses(ws.limits, ws.n_poses, ws.sampling, seed=seed, stream=Stream.POSES)
    effects = forward_effects(design, poses, seed=seed)
    built, changes = as_built_tolerances(design.tolerances, check)
    kw = dict(samples=samples, seed=seed, metric=spec.metric, accuracy=spec.accuracy,
              yield_required=spec.yield_required, effects=effects)
    fig = {}
    for what, tol in (("design", design.tolerances), ("as_built", built)):
        res = propagate(design.model, tol, poses, **kw)
        m = res.metric_per_robot
        fig[what] = {"mean_mm": float(m.mean() * 1e3),
                     "p95_mm": float(np.quantile(m, 0.95) * 1e3),
                     "p99_73_mm": float(np.quantile(m, 0.9973) * 1e3),
                     "max_mm": float(m.max() * 1e3),
                     "yield": float(res.yield_fraction.value),
                     "yield_ci": [float(res.yield_fraction.low), float(res.yield_fraction.high)],
                     "spec_met": bool(res.spec_met)}
    return {"changes": changes, "samples": samples, "seed": seed, "metric": spec.metric,
            "spec_mm": spec.accuracy * 1e3, "design": fig["design"], "as_built": fig["as_built"],
            "reading": "the design's Monte Carlo again with the bands and centres production "
                       "shows where they differ from the design (same robots' deviates, poses "
                       "and drive effects), beside the design's own"}
