"""The inverse mode: which tolerances to tighten, keep or loosen once the
robots are calibrated, and (with costs) the cheapest tolerances that keep the
after-calibration promise.

An error that the identification removes costs little after calibration
however loose its tolerance; what is left comes from what calibration cannot
remove (DOMAIN.md §5). Per tolerance input j, with E[x_j²] = μ_j² + σ_j²:

    effect before  √(E[x_j²]·mean_v |J_v·c_j|²)       (forward, first order)
    effect after   √(E[x_j²]·mean_v |T_v·c_j|²)       (`calibration.transfer`)

at the validation poses. The rest of the after-calibration error — the
instrument noise through the estimate, the drives (compliance and encoder
quantisation) and non-linearity — comes from the Monte-Carlo calibration of
the design's robots. A loosening is proposed only after the same robots
(common random numbers) have been calibrated again with the looser bands and
still meet the promise; an allocation only after it has been simulated the
same way. Lengths in m inside, mm in `to_dict`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from .stats import quantile_estimate
from .tolerances import ToleranceSet

TIGHTEN_SHARE = 0.10     # of the after-calibration mean square: a driver worth tightening
LOOSEN_SHARE = 0.01      # below this share an input is a candidate to loosen
LOOSEN_FACTOR = 2.0      # the band a loosening proposes (checked by simulation)
TIGHTEN_FACTOR = 0.5
MAX_FACTOR = 4.0         # allocation bounds, relative to the design's bands
MIN_FACTOR = 0.25
GROWTH_WITHOUT_SPEC = 0.10   # without an after-calibration spec: tolerated growth of its figure


@dataclass(frozen=True)
class InputEffect:
    """First-order effect of one tolerance input at the validation poses [m²]."""
    name: str
    text: str
    kind: str
    ms_before: float
    ms_after: float


def input_effects(tolerances: ToleranceSet, transfer) -> list:
    """Per input: mean square position error it brings alone, before and after calibration."""
    C = tolerances.coefficient_matrix
    m2 = tolerances.input_mean ** 2 + tolerances.input_sigma ** 2
    before = transfer.mean_square(C, m2, after=False) if tolerances.n_inputs else np.zeros(0)
    after = transfer.mean_square(C, m2, after=True) if tolerances.n_inputs else np.zeros(0)
    return [InputEffect(inp.name, inp.text, inp.kind, float(b), float(a))
            for inp, b, a in zip(tolerances.inputs, before, after)]


def scaled_tolerances(tolerances: ToleranceSet, scale) -> ToleranceSet:
    """The same inputs with their bands scaled: [low, high] → scale·[low, high]
    (so with the same deviates every input value scales by its factor)."""
    scale = np.broadcast_to(np.asarray(scale, dtype=float), (tolerances.n_inputs,))
    inputs = tuple(dataclasses.replace(inp, low=inp.low * f, high=inp.high * f,
                                       text=_band_text(inp, f))
                   for inp, f in zip(tolerances.inputs, scale))
    return ToleranceSet(inputs, tolerances.param_names)


def _band_text(inp, f) -> str:
    if f == 1.0:
        return inp.text
    unit, conv = ("mm", 1e3) if inp.kind == "length" else ("arcsec", 180 / np.pi * 3600)
    lo, hi = inp.low * f * conv, inp.high * f * conv
    if np.isclose(lo, -hi):
        return f"±{hi:.3g} {unit}"
    return f"+{hi:.3g}/{lo:+.3g} {unit}"


# -- allocation ---------------------------------------------------------------------------
def allocate_factors(h, b, t0, budget, *, lo=MIN_FACTOR, hi=MAX_FACTOR):
    """Factors f minimising Σ b_j/(f_j·t0_j) subject to Σ h_j·f_j² ≤ budget,
    lo ≤ f_j ≤ hi (the cost a + b/t of a band ±t, and a mean square that
    grows with the square of the band).

    h : (K,) mean square each input brings at f = 1 [m²]; b : (K,) cost per
    unit of 1/t; t0 : (K,) the design's half-bands. Returns (f, feasible):
    stationarity gives f_j = (b_j / (2λ·h_j·t0_j))^(1/3), clipped, with λ
    found by bisection (the constrained mean square falls as λ grows); not
    feasible when even f = lo everywhere exceeds the budget.
    """
    h, b, t0 = (np.asarray(a, dtype=float) for a in (h, b, t0))
    if np.sum(h * lo ** 2) > budget:
        return np.full(h.shape, lo), False
    if np.sum(h * hi ** 2) <= budget:
        return np.full(h.shape, hi), True
    pos = h > 0

    def f_of(lam):
        f = np.full(h.shape, hi)
        f[pos] = np.clip((b[pos] / (2.0 * lam * h[pos] * t0[pos])) ** (1.0 / 3.0), lo, hi)
        return f

    a, z = 1e-300, 1.0
    while np.sum(h * f_of(z) ** 2) > budget:
        z *= 16.0
    for _ in range(200):                          # bisection in log λ
        mid = np.sqrt(a * z)
        if np.sum(h * f_of(mid) ** 2) > budget:
            a = mid
        else:
            z = mid
        if z / a < 1.0 + 1e-12:
            break
    return f_of(z), True


# -- the inverse mode ---------------------------------------------------------------------
@dataclass(frozen=True)
class Recommendation:
    name: str
    tolerance: str
    action: str                  # tighten | keep | loosen
    factor: float                # proposed band / design band
    effect_before: float         # RMS [m]
    effect_after: float          # RMS [m]
    share_before: float          # of the first-order forward mean square
    share_after: float           # of the after-calibration mean square (Monte Carlo)
    reason: str


@dataclass(frozen=True)
class InverseResult:
    recommendations: tuple
    contributors: dict           # after-calibration mean square by origin [m²]
    after: dict                  # accuracy_block of the design's robots after calibration (mm)
    loosen_check: Optional[dict]
    allocation: Optional[dict]
    settings: dict = field(default_factory=dict)
    notes: tuple = ()

    def to_dict(self) -> dict:
        mm = lambda x: float(np.sqrt(max(x, 0.0)) * 1e3)
        return {
            "settings": self.settings,
            "after": self.after,
            "contributors_rms_mm": {k: mm(v) for k, v in self.contributors.items()},
            "contributors_share": {k: float(v / max(self.contributors["total"], 1e-300))
                                   for k, v in self.contributors.items() if k != "total"},
            "recommendations": [{
                "name": r.name, "tolerance": r.tolerance, "action": r.action,
                "factor": r.factor, "effect_before_mm": r.effect_before * 1e3,
                "effect_after_mm": r.effect_after * 1e3, "share_before": r.share_before,
                "share_after": r.share_after, "reason": r.reason} for r in self.recommendations],
            "loosen_check": self.loosen_check,
            "allocation": self.allocation,
            "notes": list(self.notes),
        }


def _mm(x) -> str:
    """A length [m] as mm for a sentence; below a nanometre it is 0."""
    return "0" if abs(x) < 1e-9 else f"{x * 1e3:.3g}"


def _figure(errors, metric, yield_required):
    """The after-calibration figure a promise is judged on: the robot-level
    metric at the required yield [m]."""
    from calibration.studies import robot_metric_of
    per_robot = robot_metric_of(errors, metric)
    return float(quantile_estimate(np.sort(per_robot), min(yield_required, 1.0),
                                   assume_sorted=True).value)


def inverse_mode(design, *, seed: Optional[int] = None, robots: Optional[int] = None,
                 forward: Optional[Callable] = None, prepared=None,
                 progress: Optional[Callable[[str], None]] = None) -> InverseResult:
    """Recommendations (and allocation, with costs) for a design with a
    `calibration` section.

    forward : optional callable(ToleranceSet) → forward accuracy figure [m]
        of the uncalibrated robots, to say what a loosening costs before
        calibration (the CLI passes a short Monte Carlo).
    prepared : `calibration.studies.Prepared` — the design's robots already
        calibrated (shared with the calibration block).
    """
    from calibration.studies import accuracy_block, prepare_calibration
    from calibration.transfer import calibration_transfer

    say = progress or (lambda _: None)
    if prepared is None:
        say("calibration of the design's robots")
        prepared = prepare_calibration(design, seed=seed, robots=robots)
    sim, case, q, val, R, base = (prepared.sim, prepared.case, prepared.q, prepared.validation,
                                  prepared.robots, prepared.main)
    tol, spec = design.tolerances, design.spec
    kw = {}
    if case.identify_compliance and sim.drive_joints:
        kw = dict(compliance_torques=sim._torques(q), compliance_torques_validation=sim._torques(val),
                  compliance_joints=np.array(sim.drive_joints))
    transfer = calibration_transfer(
        design.model, q, val, measure=case.measure, noise_position=case.noise_position,
        noise_orientation=case.noise_orientation if case.measure == "pose" else None,
        tolerance_cov=tol.delta_cov, **kw)
    effects = input_effects(tol, transfer)

    say("rigid robots with exact encoders")
    rigid = sim.run(dataclasses.replace(case, compliance=False, encoder=False), R, val,
                    q_measured=q)
    total = float(np.mean(base.error_after ** 2))
    rigid_ms = float(np.mean(rigid.error_after ** 2))
    noise = float(np.mean(transfer.noise_ms))
    first = float(sum(e.ms_after for e in effects))
    contributors = {"total": total, "tolerances_first_order": first, "instrument_noise": noise,
                    "drives": max(total - rigid_ms, 0.0),
                    "non_linearity_and_rest": max(rigid_ms - noise - first, 0.0)}
    metric, yreq, promise = spec.metric, spec.yield_required, spec.after_calibration
    after = accuracy_block(base.error_after, metric, promise, yreq if promise else None)
    base_fig = _figure(base.error_after, metric, yreq)

    def acceptable(errors):
        fig = _figure(errors, metric, yreq)
        if promise is not None:
            return fig <= promise, fig
        return fig <= base_fig * (1.0 + GROWTH_WITHOUT_SPEC), fig

    K = len(effects)
    ms_fwd = sum(e.ms_before for e in effects)
    met = promise is None or base_fig <= promise
    notes = []
    if transfer.n_fitted < transfer.n_identifiable:
        notes.append(f"{transfer.n_identifiable - transfer.n_fitted} of {transfer.n_identifiable} "
                     f"identifiable directions are left out of the fit: the instrument noise "
                     f"would make their estimate wider than the tolerances spread them, so what "
                     f"they carry stays after calibration")
    # Tighten: with a promise that is missed, the fewest top drivers whose
    # halving (¾ of their mean square) closes the gap; without one, the drivers.
    tighten, reach = set(), True
    if not met:
        need = total * (1.0 - (promise / base_fig) ** 2)    # the figure scales as the RMS
        removed = 0.0
        for j in sorted(range(K), key=lambda j: -effects[j].ms_after):
            if removed >= need or effects[j].ms_after < LOOSEN_SHARE * total:
                break
            tighten.add(j)
            removed += effects[j].ms_after * (1.0 - TIGHTEN_FACTOR ** 2)
        reach = removed >= need
        parts = {k: v for k, v in contributors.items() if k != "total"}
        top = max(parts, key=parts.get)
        notes.append(f"after calibration the robots reach {base_fig * 1e3:.3g} mm, not the "
                     f"promised {promise * 1e3:.3g} mm; the largest part of the mean square is "
                     f"{top.replace('_', ' ')} ({parts[top] / total:.0%})")
        if not reach:
            notes.append("halving the tolerances that matter would not be enough: what limits "
                         "the calibrated robots is the instrument noise, the drives or the "
                         "non-linearity — measure more or better, identify the compliance")
    elif promise is None:
        tighten = {j for j, e in enumerate(effects) if e.ms_after >= TIGHTEN_SHARE * total}
    # Loosen (only while the promise is kept) together all that calibration
    # removes, and check it on the same robots.
    cand = [j for j, e in enumerate(effects) if e.ms_after < LOOSEN_SHARE * total] if met else []
    loosen_ok, check = False, None
    if cand:
        scale = np.ones(tol.n_inputs)
        scale[cand] = LOOSEN_FACTOR
        say(f"loosening check ({len(cand)} inputs ×{LOOSEN_FACTOR:g})")
        # the calibration then knows the looser bands too (its weak-direction test)
        loose = sim.run(case, R, val, q_measured=q, scale=scale,
                        tolerance_cov=scaled_tolerances(tol, scale).delta_cov)
        loosen_ok, fig = acceptable(loose.error_after)
        check = {"inputs": [effects[j].name for j in cand], "factor": LOOSEN_FACTOR,
                 "robots": R, "figure": f"{metric} over the validation poses at the "
                                        f"{yreq:.4g} quantile of robots",
                 "after_mm": base_fig * 1e3, "after_loosened_mm": fig * 1e3,
                 "promise_mm": None if promise is None else promise * 1e3,
                 "passed": bool(loosen_ok)}
        if forward is not None:
            check["before_mm"] = forward(tol) * 1e3
            check["before_loosened_mm"] = forward(scaled_tolerances(tol, scale)) * 1e3

    recs = []
    for j, e in enumerate(effects):
        share_b = e.ms_before / ms_fwd if ms_fwd > 0 else 0.0
        share_a = e.ms_after / total if total > 0 else 0.0
        eb, ea = np.sqrt(e.ms_before), np.sqrt(e.ms_after)
        left = f"{_mm(ea)} mm RMS after calibration ({_mm(eb)} before), {share_a:.0%} of its mean square"
        if j in tighten:
            action, f = "tighten", TIGHTEN_FACTOR
            reason = (f"calibration cannot remove it here: {left}" +
                      ("" if promise is None else f"; among the fewest whose halving closes the "
                                                  f"gap to {promise * 1e3:.3g} mm"
                       if reach else "; halving it helps, but does not reach the promise alone"))
        elif j in cand and loosen_ok:
            action, f = "loosen", LOOSEN_FACTOR
            reason = (f"calibration removes it ({_mm(eb)} → {_mm(ea)} mm RMS); the same "
                      f"robots with this and the other {len(cand) - 1} such bands ×{f:g} calibrate "
                      f"to {check['after_loosened_mm']:.3g} mm ({check['after_mm']:.3g} now)")
            if "before_mm" in check:
                reason += (f"; uncalibrated they would reach {check['before_loosened_mm']:.3g} mm "
                           f"({check['before_mm']:.3g} now)")
        elif j in cand:
            action, f = "keep", 1.0
            reason = (f"calibration removes it to first order ({_mm(eb)} → {_mm(ea)} mm "
                      f"RMS), but with all such bands ×{LOOSEN_FACTOR:g} the robots calibrate to "
                      f"{check['after_loosened_mm']:.3g} mm, " +
                      ("past the promise" if promise is not None else
                       f"more than {GROWTH_WITHOUT_SPEC:.0%} above {check['after_mm']:.3g} mm"))
        elif not met:
            action, f = "keep", 1.0
            reason = f"{left}: a smaller part of what misses the promise"
        else:
            action, f = "keep", 1.0
            reason = left + ("; the promise is met" if promise is not None else "")
        recs.append(Recommendation(e.name, e.text, action, f, float(eb), float(ea),
                                   float(share_b), float(share_a), reason))

    allocation = None
    if design.costs:
        say("allocation")
        allocation = _allocate(design, sim, case, q, val, R, effects, contributors, base_fig,
                               acceptable, forward)
    settings = {"robots": R, "validation_poses": int(val.shape[0]),
                "measurements": int(q.shape[0]), "seed": sim.seed,
                "tighten_share": TIGHTEN_SHARE, "loosen_share": LOOSEN_SHARE,
                "loosen_factor": LOOSEN_FACTOR,
                "first_order": "calibration.transfer (linearised identification)",
                "identifiable": transfer.n_identifiable, "fitted": transfer.n_fitted}
    return InverseResult(tuple(recs), contributors, after, check, allocation, settings,
                         tuple(notes))


def _allocate(design, sim, case, q, val, R, effects, contributors, base_fig, acceptable,
              forward):
    """Cheapest bands within [MIN_FACTOR, MAX_FACTOR] of the design's that the
    first-order model says keep the promise, then simulated; the upper bound
    is halved (up to three times) while the simulation disagrees."""
    tol, spec = design.tolerances, design.spec
    costs = design.costs
    idx = [j for j, inp in enumerate(tol.inputs) if inp.kind in costs]
    if not idx:
        return {"note": "no cost is given for the kinds of these tolerances"}
    t0 = np.array([tol.inputs[j].half_width for j in idx])
    a = np.array([costs[tol.inputs[j].kind].a for j in idx])
    b = np.array([costs[tol.inputs[j].kind].b for j in idx])
    h = np.array([effects[j].ms_after for j in idx])
    total = contributors["total"]
    # The figure scales as the RMS does (ratio from the design's robots).
    ratio = base_fig / np.sqrt(total) if total > 0 else 1.0
    target = spec.after_calibration if spec.after_calibration is not None else base_fig
    budget = (target / ratio) ** 2 - (total - h.sum())
    hi, tries = MAX_FACTOR, []
    for _ in range(4):
        f, feasible = allocate_factors(h, b, t0, budget, hi=hi)
        if not feasible:
            return {"feasible": False,
                    "note": f"the after-calibration floor (noise, drives, non-linearity: "
                            f"{np.sqrt(total - h.sum()) * 1e3:.3g} mm RMS) leaves no room for "
                            f"the tolerances: tighter bands cannot keep the promise"}
        scale = np.ones(tol.n_inputs)
        scale[idx] = f
        res = sim.run(case, R, val, q_measured=q, scale=scale,
                      tolerance_cov=scaled_tolerances(tol, scale).delta_cov)
        ok, fig = acceptable(res.error_after)
        tries.append({"max_factor": hi, "after_mm": fig * 1e3, "passed": bool(ok)})
        if ok:
            break
        hi = max(1.0, hi / 2.0)
    cost = lambda ff: float(np.sum(a + b / (ff * t0)))
    new = scaled_tolerances(tol, scale)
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
    if forward is not None:
        out["before_design_mm"] = forward(tol) * 1e3
        out["before_allocated_mm"] = forward(new) * 1e3
    return out


FORWARD_ROBOTS = 2000     # the short forward Monte Carlo that prices a loosening before calibration


def forward_figure(design, *, seed: Optional[int] = None, samples: int = FORWARD_ROBOTS,
                   physical: bool = True) -> Callable:
    """callable(ToleranceSet) → the uncalibrated robots' metric at the
    required yield [m]: the same poses, drives and robots for every set."""
    from .analysis import design_poses
    from .propagate import propagate
    seed = design.analysis.seed if seed is None else int(seed)
    poses = design_poses(design, seed)
    effects = None
    if physical:
        from calibration.physical import forward_effects
        effects = forward_effects(design, poses, seed=seed)
    spec = design.spec

    def figure(tolerances):
        r = propagate(design.model, tolerances, poses, samples=samples, seed=seed,
                      metric=spec.metric, accuracy=spec.accuracy, effects=effects)
        return float(quantile_estimate(np.sort(r.metric_per_robot), spec.yield_required,
                                       assume_sorted=True).value)
    return figure


def calibration_and_decisions(design, *, seed: Optional[int] = None,
                              robots: Optional[int] = None, studies=(), physical: bool = True,
                              progress: Optional[Callable[[str], None]] = None):
    """The calibration block (`calibration.studies.calibrate_design`) and the
    inverse mode on the same calibrated robots: (dict, InverseResult)."""
    from calibration.studies import calibrate_design, prepare_calibration
    from threadpoolctl import threadpool_limits
    say = progress or (lambda _: None)
    # tiny matrices: one BLAS thread is several times faster than OpenBLAS's default
    with threadpool_limits(limits=1, user_api="blas"):
        say("calibration of the design's robots")
        prep = prepare_calibration(design, seed=seed, robots=robots)
        cal = calibrate_design(design, prepared=prep, studies=studies, progress=progress)
        inv = inverse_mode(design, prepared=prep, progress=progress,
                           forward=forward_figure(design, seed=seed, physical=physical))
    return cal, inv
