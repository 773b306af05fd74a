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


_UNITS = {"length": {"mm": 1e3, "µm": 1e6, "um": 1e6, "m": 1.0},
          "angle": {"deg": 180 / np.pi, "°": 180 / np.pi, "arcsec": 180 / np.pi * 3600,
                    "arcmin": 180 / np.pi * 60, "mrad": 1e3, "µrad": 1e6, "urad": 1e6,
                    "rad": 1.0}}


def _band_text(inp, f) -> str:
    """The band ×f, in the unit the design wrote it in (mm / arcsec if unknown)."""
    if f == 1.0:
        return inp.text
    units = _UNITS["length" if inp.kind == "length" else "angle"]
    words = inp.text.replace("/", " ").split()
    unit = next((w for w in reversed(words) if w in units),
                "mm" if inp.kind == "length" else "arcsec")
    conv = units[unit]
    lo, hi = inp.low * f * conv, inp.high * f * conv
    if np.isclose(lo, -hi):
        return f"±{hi:.3g} {unit}"
    return f"+{hi:.3g}/{lo:+.3g} {unit}"


# -- allocation ---------------------------------------------------------------------------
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


def _within_forward_budget(removable, effects, gain, fwd0, fwd_limit):
    """The removable inputs, fewest forward effects first, while the
    uncalibrated figure F stays within fwd_limit, with F² = F0² + gain·(the
    geometric mean square added) (all of them without a forward figure)."""
    if fwd0 is None or gain is None or gain <= 0:
        return list(removable)
    allowed = (fwd_limit ** 2 - fwd0 ** 2) / gain
    out, grown = [], 0.0
    for j in sorted(removable, key=lambda j: effects[j].ms_before):
        extra = (LOOSEN_FACTOR ** 2 - 1.0) * effects[j].ms_before
        if grown + extra > allowed:
            break
        out.append(j)
        grown += extra
    return out


def _mm(x) -> str:
    """A length [m] as mm for a sentence; below a nanometre it is 0."""
    return "0" if abs(x) < 1e-9 else f"{x * 1e3:#.3g}"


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
    # By simulation: drives = what the rigid robots with exact encoders do
    # not have; the rest of the rigid robots' error is noise (first order, at
    # most what is there) and non-linearity. The parts then add up to the
    # total unless the drives' part is negative by chance (then 0).
    rigid_rest = max(rigid_ms - first, 0.0)
    contributors = {"total": total, "tolerances_first_order": first,
                    "instrument_noise": min(noise, rigid_rest),
                    "drives": max(total - rigid_ms, 0.0),
                    "non_linearity_and_rest": rigid_rest - min(noise, rigid_rest)}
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
    # Loosen (only while the after-calibration promise is kept) what
    # calibration removes, as far as the uncalibrated robots allow: within
    # their spec, or — when they miss it already — within GROWTH_WITHOUT_SPEC
    # of their figure. Fewest forward effects first; simulated on the same
    # robots, both sides, and cut back while the simulation disagrees.
    removable = [j for j, e in enumerate(effects) if e.ms_after < LOOSEN_SHARE * total] \
        if met else []
    fwd0 = forward(tol) if (forward is not None and removable) else None
    fwd_limit = None
    if fwd0 is not None:
        fwd_limit = spec.accuracy if fwd0 <= spec.accuracy else fwd0 * (1 + GROWTH_WITHOUT_SPEC)
    gain = None
    if fwd0 is not None and removable:
        # how the uncalibrated figure really grows with the geometric mean
        # square (the drives dilute it): one short forward run, all ×factor
        scale = np.ones(tol.n_inputs)
        scale[removable] = LOOSEN_FACTOR
        grown = (LOOSEN_FACTOR ** 2 - 1.0) * sum(effects[j].ms_before for j in removable)
        if grown > 0:
            gain = (forward(scaled_tolerances(tol, scale)) ** 2 - fwd0 ** 2) / grown
    cand = _within_forward_budget(removable, effects, gain, fwd0, fwd_limit)
    loosen_ok, check = False, None
    for attempt in range(3):
        if not cand:
            break
        scale = np.ones(tol.n_inputs)
        scale[cand] = LOOSEN_FACTOR
        say(f"loosening check ({len(cand)} inputs ×{LOOSEN_FACTOR:g})")
        # the calibration then knows the looser bands too (its weak-direction test)
        loose = sim.run(case, R, val, q_measured=q, scale=scale,
                        tolerance_cov=scaled_tolerances(tol, scale).delta_cov)
        loosen_ok, fig = acceptable(loose.error_after)
        check = {"inputs": [effects[j].name for j in cand], "factor": LOOSEN_FACTOR,
                 "robots": R, "figure": f"{metric} over the validation poses at the "
                                        f"{yreq:.4g} quantile of {R} robots",
                 "after_mm": base_fig * 1e3, "after_loosened_mm": fig * 1e3,
                 "promise_mm": None if promise is None else promise * 1e3,
                 "passed": bool(loosen_ok), "attempt": attempt + 1,
                 "left_out": [effects[j].name for j in removable if j not in cand]}
        if fwd0 is not None:
            fwd1 = forward(scaled_tolerances(tol, scale))
            check.update({"before_mm": fwd0 * 1e3, "before_loosened_mm": fwd1 * 1e3,
                          "before_limit_mm": fwd_limit * 1e3,
                          "before_spec_mm": spec.accuracy * 1e3})
            loosen_ok = loosen_ok and fwd1 <= fwd_limit * (1 + 1e-12)
            check["passed"] = bool(loosen_ok)
        if loosen_ok:
            break
        # keep the half with the smaller forward effects and try again
        cand = sorted(cand, key=lambda j: effects[j].ms_before)[:len(cand) // 2]
    if removable and not cand and check is None:
        notes.append("no band that calibration removes can be loosened without the "
                     "uncalibrated robots passing their limit")
    elif not met:
        notes.append("nothing is proposed looser while the after-calibration promise is missed")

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
            what = (f"calibration removes it ({_mm(eb)} → {_mm(ea)} mm RMS)" if e.ms_before > 1e-24
                    else "it moves no tool position (only the tool's orientation, which the "
                         "spec does not judge)")
            reason = (f"{what}; the same robots with this and the other {len(cand) - 1} such "
                      f"bands ×{f:g} calibrate to {check['after_loosened_mm']:#.3g} mm "
                      f"({check['after_mm']:#.3g} now)")
            if "before_mm" in check:
                reason += (f"; uncalibrated they reach {check['before_loosened_mm']:#.3g} mm "
                           f"({check['before_mm']:#.3g} now, limit {check['before_limit_mm']:#.3g})")
        elif j in removable and j not in cand and fwd_limit is not None:
            action, f = "keep", 1.0
            reason = (f"calibration removes it ({_mm(eb)} → {_mm(ea)} mm RMS), but its "
                      f"{_mm(eb)} mm RMS before calibration, loosened as well, would take the "
                      f"uncalibrated robots past {fwd_limit * 1e3:#.3g} mm" +
                      (" (their spec)" if fwd_limit == spec.accuracy else
                       f" ({GROWTH_WITHOUT_SPEC:.0%} above today's {fwd0 * 1e3:#.3g} mm; they "
                       f"miss their spec {spec.accuracy * 1e3:#.3g} mm already)"))
        elif j in cand:
            action, f = "keep", 1.0
            reason = (f"calibration removes it to first order ({_mm(eb)} → {_mm(ea)} mm RMS), "
                      f"but with the {len(cand)} such bands ×{LOOSEN_FACTOR:g} the simulation "
                      f"misses a limit (after calibration {check['after_loosened_mm']:#.3g} mm" +
                      (f", uncalibrated {check['before_loosened_mm']:#.3g} mm" if "before_mm" in check
                       else "") + ")")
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
    g = np.array([effects[j].ms_before for j in idx])
    total = contributors["total"]
    # The after-calibration figure scales as the RMS does (ratio from the
    # design's robots); the uncalibrated one as F² = F0² + gain·(geometric
    # mean square added), gain from a short forward run with every band ×2.
    ratio = base_fig / np.sqrt(total) if total > 0 else 1.0
    # without a promise: today's figure, with the growth a loosening may take
    target = spec.after_calibration if spec.after_calibration is not None else \
        base_fig * (1.0 + GROWTH_WITHOUT_SPEC)
    constraints = [(h, (target / ratio) ** 2 - (total - h.sum()))]
    fwd0 = fwd_limit = None
    if forward is not None and g.sum() > 0:
        fwd0 = forward(tol)
        fwd_limit = spec.accuracy if fwd0 <= spec.accuracy else fwd0 * (1 + GROWTH_WITHOUT_SPEC)
        two = np.ones(tol.n_inputs)
        two[idx] = 2.0
        gain = (forward(scaled_tolerances(tol, two)) ** 2 - fwd0 ** 2) / (3.0 * g.sum())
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
        res = sim.run(case, R, val, q_measured=q, scale=scale,
                      tolerance_cov=scaled_tolerances(tol, scale).delta_cov)
        ok, fig = acceptable(res.error_after)
        row = {"max_factor": hi, "after_mm": fig * 1e3}
        if fwd0 is not None:
            fwd1 = forward(scaled_tolerances(tol, scale))
            row["before_mm"] = fwd1 * 1e3
            ok = ok and fwd1 <= fwd_limit * (1 + 1e-12)
        row["passed"] = bool(ok)
        tries.append(row)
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
    if fwd0 is not None:
        out["before_design_mm"] = fwd0 * 1e3
        out["before_allocated_mm"] = tries[-1]["before_mm"]
        out["before_limit_mm"] = fwd_limit * 1e3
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
