"""Tolerance allocation for the inverse mode: the cheapest bands (cost
a + b/t of a band ±t, `tolerances.costs`) that keep the after-calibration
promise and the uncalibrated robots' limit — first order to choose, then
simulated on the same robots to verify.
"""
from __future__ import annotations

import numpy as np

MAX_FACTOR = 4.0         # bounds, relative to the design's bands: the first-order
MIN_FACTOR = 0.25        # model is not trusted beyond them


def allocate_factors(b, t0, constraints, *, lo=MIN_FACTOR, hi=MAX_FACTOR):
    """Factors f minimising Σ b_j/(f_j·t0_j) — the cost a + b/t of a band ±t
    — subject to Σ_j h_j·f_j² ≤ B for every (h, B) in `constraints` (mean
    squares that grow with the square of the band) and lo ≤ f_j ≤ hi.

    Returns (f, feasible); not feasible when even f = lo everywhere breaks a
    constraint. SLSQP with exact gradients from the design's bands (f = 1),
    or from lo when those break a constraint.
    """
    from scipy.optimize import minimize
    b, t0 = np.asarray(b, dtype=float), np.asarray(t0, dtype=float)
    cons = [(np.asarray(h, dtype=float), float(B)) for h, B in constraints]
    K = b.size
    if any(np.sum(h) * lo ** 2 > B for h, B in cons):
        return np.full(K, lo), False
    w = b / t0                                     # cost per unit of 1/f
    scale = max(np.sum(w), 1e-300)
    x0 = np.ones(K) if all(np.sum(h) <= B for h, B in cons) else np.full(K, lo)
    res = minimize(lambda f: np.sum(w / f) / scale, x0, jac=lambda f: -w / f ** 2 / scale,
                   method="SLSQP", bounds=[(lo, hi)] * K,
                   constraints=[{"type": "ineq", "fun": (lambda f, h=h, B=B: (B - h @ (f * f)) / B),
                                 "jac": (lambda f, h=h, B=B: -2.0 * h * f / B)}
                                for h, B in cons if B > 0],
                   options={"ftol": 1e-13, "maxiter": 500})
    f = np.clip(res.x, lo, hi)
    # SLSQP may end a hair outside a constraint: shrink onto it
    for h, B in cons:
        ms = h @ (f * f)
        if ms > B > 0:
            f = np.maximum(f * np.sqrt(B / ms), lo)
    return f, True


def allocate(study) -> dict:
    """The allocation of a `decisions._Study` (its design has costs): bands
    within [MIN_FACTOR, MAX_FACTOR] of the design's chosen on the first-order
    model, then simulated on the same robots; the upper bound is halved (up to
    three times) while the simulation disagrees."""
    from .decisions import GROWTH_WITHOUT_SPEC
    design, effects = study.design, study.effects
    tol, spec, costs = design.tolerances, design.spec, design.costs
    idx = [j for j, inp in enumerate(tol.inputs) if inp.kind in costs]
    if not idx:
        return {"note": "no cost is given for the kinds of these tolerances"}
    t0 = np.array([tol.inputs[j].half_width for j in idx])
    a = np.array([costs[tol.inputs[j].kind].a for j in idx])
    b = np.array([costs[tol.inputs[j].kind].b for j in idx])
    h = np.array([effects[j].ms_after for j in idx])
    g = np.array([effects[j].ms_before for j in idx])
    total, base_fig = study.total, study.base_fig
    # The after-calibration figure scales as the RMS does (ratio from the
    # design's robots); the uncalibrated one as F² = F0² + gain·(geometric
    # mean square added), gain from a short forward run with every band ×2.
    ratio = base_fig / np.sqrt(total) if total > 0 else 1.0
    # without a promise: today's figure, with the growth a loosening may take
    target = spec.after_calibration if spec.after_calibration is not None else \
        base_fig * (1.0 + GROWTH_WITHOUT_SPEC)
    constraints = [(h, (target / ratio) ** 2 - (total - h.sum()))]
    fwd0 = fwd_limit = None
    if study.forward is not None and g.sum() > 0:
        fwd0, fwd_limit = study.forward_now, study.forward_limit
        two = np.ones(tol.n_inputs)
        two[idx] = 2.0
        gain = (study.forward(tol.scaled(two)) ** 2 - fwd0 ** 2) / (3.0 * g.sum())
        if gain > 0:
            constraints.append((g, g.sum() + (fwd_limit ** 2 - fwd0 ** 2) / gain))
    hi, tries = MAX_FACTOR, []
    for _ in range(4):
        f, feasible = allocate_factors(b, t0, constraints, hi=hi)
        if not feasible:
            return {"feasible": False,
                    "note": f"the after-calibration floor (noise, drives, non-linearity: "
                            f"{np.sqrt(total - h.sum()) * 1e3:.3g} mm RMS) leaves no room for "
                            f"the tolerances: tighter bands cannot keep the promise"}
        scale = np.ones(tol.n_inputs)
        scale[idx] = f
        ok, fig, fwd1 = study.simulate(scale)
        row = {"max_factor": hi, "after_mm": fig * 1e3}
        if fwd1 is not None:
            row["before_mm"] = fwd1 * 1e3
        row["passed"] = bool(ok)
        tries.append(row)
        if ok:
            break
        hi = max(1.0, hi / 2.0)
    cost = lambda ff: float(np.sum(a + b / (ff * t0)))
    new = tol.scaled(scale)
    out = {
        "feasible": True, "verified": bool(ok), "target_mm": target * 1e3,
        "predicted_after_mm": float(ratio * np.sqrt(total - h.sum() + np.sum(h * f ** 2)) * 1e3),
        "simulated_after_mm": fig * 1e3, "tries": tries,
        "cost_design": cost(np.ones(len(idx))), "cost_allocated": cost(f),
        "bounds": [MIN_FACTOR, MAX_FACTOR],
        "tolerances": [{"name": tol.inputs[j].name, "design": tol.inputs[j].text,
                        "allocated": new.inputs[j].text, "factor": float(fk)}
                       for j, fk in zip(idx, f)],
    }
    if fwd0 is not None:
        out["before_design_mm"] = fwd0 * 1e3
        out["before_allocated_mm"] = tries[-1]["before_mm"]
        out["before_limit_mm"] = fwd_limit * 1e3
    return out
