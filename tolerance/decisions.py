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
from functools import cached_property
from typing import Callable, NamedTuple, Optional

import numpy as np

from .allocation import GROWTH_WITHOUT_SPEC
from .stats import bonferroni_z, quantile_estimate, verdict, wilson_interval
from .tolerances import ToleranceSet

TIGHTEN_SHARE = 0.10     # of the after-calibration mean square: a driver worth tightening
LOOSEN_SHARE = 0.01      # below this share an input is a candidate to loosen
LOOSEN_FACTOR = 2.0      # the band a loosening proposes (checked by simulation)
TIGHTEN_FACTOR = 0.5
LOOSEN_ATTEMPTS = 3      # planned looks of the loosening check (Bonferroni over them)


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
    per_tool: Optional[dict] = None      # tool → (effect before, after) RMS [m]
    invisible: Optional[bool] = None     # no effect at all at the measured point


@dataclass(frozen=True)
class InverseResult:
    recommendations: tuple
    contributors: dict           # after-calibration mean square by origin [m²]
    after: dict                  # accuracy_block of the design's robots after calibration (mm)
    loosen_check: Optional[dict]
    allocation: Optional[dict]
    settings: dict = field(default_factory=dict)
    notes: tuple = ()
    factors: Optional[dict] = None   # factors.FactorsResult.to_dict(): what to buy
    sensitivity: Optional[dict] = None   # sensitivity_calibrated: Sobol after calibration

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
                "share_after": r.share_after, "reason": r.reason,
                **({} if r.per_tool is None else {
                    "invisible_to_measurement": bool(r.invisible),
                    "per_tool": {u: {"effect_before_mm": b * 1e3, "effect_after_mm": a * 1e3}
                                 for u, (b, a) in r.per_tool.items()}})}
                for r in self.recommendations],
            "loosen_check": self.loosen_check,
            "allocation": self.allocation,
            "notes": list(self.notes),
            **(self.factors or {}),
            **(self.sensitivity or {}),
        }


def _mm(x) -> str:
    """A length [m] as mm for a sentence; below a nanometre it is 0."""
    return "0" if abs(x) < 1e-9 else f"{x * 1e3:#.3g}"


MOVES_TOOL = 1e-9        # RMS [m] at a tool above which an input moves it


@dataclass(eq=False)
class ToolRules:
    """What calibration leaves of each input at the used tools (first order,
    `calibration.tools.tool_transfer`), the tools' after-calibration mean
    squares and verdicts, and the rules they impose on the recommendations."""
    transfer: object             # ToolTransfer
    totals: dict                 # tool → after-calibration mean square (Monte Carlo) [m²]
    verdicts: dict               # tool → verdict against the promise (None without one)
    n_design: int                # the design's inputs; the mount inputs follow
    measured: Optional[str] = None   # the used tool the robot is measured at (its mount is seen)

    def ms(self, tool, *, after=True):
        return self.transfer.mean_square(tool, after=after)

    def moved(self, j):
        """Tools input j moves after calibration, largest first: [(tool, RMS [m])]."""
        out = [(u, float(np.sqrt(self.ms(u)[j]))) for u in self.totals]
        return sorted([x for x in out if x[1] > MOVES_TOOL], key=lambda x: -x[1])

    def bound(self, j):
        moved = self.moved(j)
        if self.transfer.invisible[j] and moved:
            return moved[0][0], "invisible"
        for u, rms in moved:
            if rms ** 2 >= LOOSEN_SHARE * self.totals[u]:
                return u, "share"
        return None

    def amend(self, rec, j, study):
        """The recommendation with its per-tool effects; an input a used tool
        binds is never looser: `tighten` when that tool misses its promise,
        else `keep`, the tool named."""
        per = {u: (float(np.sqrt(self.ms(u, after=False)[j])), float(np.sqrt(self.ms(u)[j])))
               for u in self.totals}
        inv = bool(self.transfer.invisible[j])
        b = self.bound(j)
        action, factor, reason = rec.action, rec.factor, rec.reason
        if b is not None:
            u, kind = b
            rms = per[u][1]
            missed = self.verdicts.get(u) == "not_met"
            what = ("invisible to the measurement (no effect at the measured point), it moves "
                    f"tool {u} by {_mm(rms)} mm RMS after calibration" if kind == "invisible" else
                    f"calibration leaves {_mm(rms)} mm RMS of it at tool {u}, "
                    f"{rms ** 2 / max(self.totals[u], 1e-300):.0%} of that tool's mean square")
            if missed:
                action, factor = "tighten", TIGHTEN_FACTOR
                reason = f"{what}; tool {u} misses the promise"
            elif action != "tighten":
                action, factor = "keep", 1.0
                reason = f"{what}; not loosened for tool {u}" + (
                    " (its promise is not shown yet)" if self.verdicts.get(u) == "not_shown"
                    else "")
        elif inv and rec.action != "tighten":
            reason += "; invisible to the measurement, and it moves no used tool"
        return dataclasses.replace(rec, action=action, factor=factor, reason=reason,
                                   per_tool=per, invisible=inv)

    def mount_recommendations(self):
        """The tools' own mount inputs: never identified by the robot's
        calibration, so they stay whole at their tool."""
        t = self.transfer
        out = []
        for j in range(self.n_design, len(t.names)):
            name = t.names[j]
            u = name.split(".")[1]
            per = {v: (float(np.sqrt(self.ms(v, after=False)[j])), float(np.sqrt(self.ms(v)[j])))
                   for v in self.totals}
            if u == self.measured:
                out.append(self._measured_mount(j, name, per))
                continue
            rms = per[u][1]
            missed = self.verdicts.get(u) == "not_met"
            share = rms ** 2 / max(self.totals[u], 1e-300)
            action = "tighten" if missed and share >= TIGHTEN_SHARE else "keep"
            reason = (f"tool {u}'s own mount: the robot's calibration never identifies it, so all "
                      f"of it stays ({_mm(rms)} mm RMS, {share:.0%} of that tool's mean square)"
                      + ("; tool " + u + " misses the promise" if missed else "")
                      + (" — teaching its point (tcp_calibration: position) removes the "
                         "translations" if rms > MOVES_TOOL else ""))
            out.append(Recommendation(name, self._text(j), action,
                                      TIGHTEN_FACTOR if action == "tighten" else 1.0,
                                      per[u][0], rms, 0.0, share, reason, per, True))
        return out

    def _measured_mount(self, j, name, per):
        """The measured tool's own mount: the calibration at it sees it and
        identifies it into the tool transform — which then carries it to the
        other tools. Judged at the tool it leaves the largest share at."""
        u = self.measured
        shares = {v: per[v][1] ** 2 / max(self.totals[v], 1e-300) for v in per}
        v = max(shares, key=shares.get)
        missed = self.verdicts.get(v) == "not_met"
        action = "tighten" if missed and shares[v] >= TIGHTEN_SHARE else "keep"
        others = ", ".join(f"{_mm(per[w][1])} mm at tool {w}" for w in per if w != u)
        reason = (f"tool {u}'s own mount, seen by the calibration measured at it and "
                  f"identified into the tool transform: {_mm(per[u][1])} mm RMS left at tool {u}"
                  + (f", {others} (the estimate carries it there)" if others else "")
                  + (f"; tool {v} misses the promise" if missed else ""))
        return Recommendation(name, self._text(j), action,
                              TIGHTEN_FACTOR if action == "tighten" else 1.0, per[v][0],
                              per[v][1], 0.0, shares[v], reason, per, False)

    def _text(self, j):
        return self._mount_texts[j - self.n_design]

    def together(self):
        """Inputs with identical effect on every tool after calibration (the
        same columns up to sign, nonzero): the measurements cannot tell them
        apart and nothing downstream can either — reported together."""
        t = self.transfer
        cols = [np.concatenate([t.after[u][..., j].ravel() * np.sqrt(t.second_moments[j])
                                for u in self.totals]) for j in range(len(t.names))]
        groups, used = [], set()
        for a in range(len(cols)):
            na = np.linalg.norm(cols[a])
            if a in used or na <= MOVES_TOOL:
                continue
            grp = [a]
            for b in range(a + 1, len(cols)):
                nb = np.linalg.norm(cols[b])
                if b in used or nb <= MOVES_TOOL:
                    continue
                cos = abs(cols[a] @ cols[b]) / (na * nb)
                if cos >= 1.0 - 1e-9:
                    grp.append(b)
            if len(grp) > 1:
                used.update(grp)
                groups.append([t.names[k] for k in grp])
        return groups

    def instrument_note(self):
        """What a 6-DoF instrument or 2–3 flange targets would change."""
        t = self.transfer
        hidden = [j for j in range(len(t.names)) if t.invisible[j] and self.moved(j)]
        if not hidden:
            return None
        seen = [t.names[j] for j in hidden if t.orientation_visible[j]]
        never = [t.names[j] for j in hidden if not t.orientation_visible[j]]
        text = "invisible to the measurement but moving a used tool: " + ", ".join(
            t.names[j] for j in hidden)
        if seen:
            text += (f". A 6-DoF instrument (calibration.measure: pose) or 2–3 targets on the "
                     f"flange off the measured point would see {', '.join(seen)}: they turn "
                     f"the measured frame")
        if never:
            text += (f". No measurement of the robot sees {', '.join(never)} (the tools' own "
                     f"mounts): teach the tool point (tcp_calibration: position) or measure "
                     f"the tool")
        return text


class Judged(NamedTuple):
    """Each calibrated robot's metric as a promise judges it [m]: with used
    tools (`robot.tools`) the worst of them — a robot passes only if every
    used tool passes; `per_tool` {name: (R, V) errors}."""
    per_robot: np.ndarray
    per_tool: dict


def _per_robot(errors, metric):
    from .propagate import robot_metric
    return errors.per_robot if isinstance(errors, Judged) else robot_metric(errors, metric)


def judged(design, prepared, main=None):
    """The errors a promise judges of a calibrated population: the measured
    point's (R, V), or with used tools a `Judged` over them."""
    main = prepared.main if main is None else main
    if not getattr(design, "tools", ()):
        return main.error_after
    from calibration.tools import tool_errors_after
    from .propagate import robot_metric
    errs = tool_errors_after(design, prepared, main)
    worst = np.max([robot_metric(e, design.spec.metric) for e in errs.values()], axis=0)
    return Judged(worst, errs)


def _figure(errors, metric, yield_required):
    """The after-calibration figure a promise is judged on: the robot-level
    metric at the required yield [m]."""
    per_robot = _per_robot(errors, metric)
    return float(quantile_estimate(np.sort(per_robot), min(yield_required, 1.0),
                                   assume_sorted=True).value)


@dataclass(eq=False)
class _Study:
    """The design's calibrated robots and what is known of them, for the
    decisions: the first-order effects, the figures, and simulated variants."""
    design: object
    prepared: object             # calibration.studies.Prepared
    effects: list
    transfer: object
    forward: Optional[Callable]
    say: Callable

    @property
    def applies_to(self) -> str:
        return getattr(self.design.spec, "applies_to", "both")

    @property
    def forward_only(self) -> bool:
        """`spec.applies_to: uncalibrated`: only the uncalibrated spec binds, and
        the decisions reduce to the forward ones (effects before calibration)."""
        return self.applies_to == "uncalibrated"

    @property
    def forward_binds(self) -> bool:
        """The uncalibrated robots limit the proposals (not with `calibrated`)."""
        return self.forward is not None and self.applies_to != "calibrated"

    @property
    def promise(self):
        """The limit the decisions judge: the after-calibration promise, or the
        uncalibrated spec when only it binds."""
        if self.forward_only:
            return self.design.spec.accuracy
        return self.design.spec.after_calibration

    def ms(self, j) -> float:
        """Input j's first-order mean square on the figure that binds [m²]."""
        e = self.effects[j]
        return e.ms_before if self.forward_only else e.ms_after

    @cached_property
    def total(self) -> float:
        if self.forward_only:
            return self.ms_forward
        return float(np.mean(self.prepared.main.error_after ** 2))

    @cached_property
    def ms_forward(self) -> float:
        """First-order mean square of all inputs before calibration [m²]."""
        return float(sum(e.ms_before for e in self.effects))

    @cached_property
    def base_fig(self) -> float:
        if self.forward_only:
            return self.forward_now
        s = self.design.spec
        return _figure(self.judged_main, s.metric, s.yield_required)

    @cached_property
    def judged_main(self):
        return judged(self.design, self.prepared)

    @property
    def met(self) -> bool:
        """The promise is shown met by the design's robots (its interval
        clears the required yield), or there is no promise."""
        if self.forward_only:
            return self.forward_met
        return self.promise is None or self.after_verdict == "met"

    @cached_property
    def after_verdict(self) -> Optional[str]:
        if self.promise is None:
            return None
        return _verdict_of(self.judged_main, self.design.spec, self.promise,
                           looks=getattr(self.prepared, "looks", 1))

    @cached_property
    def forward_now(self) -> float:
        return self.forward(self.design.tolerances)

    @cached_property
    def forward_met(self) -> bool:
        """The uncalibrated robots of the short forward run show their spec met."""
        return self.forward.verdict(self.design.tolerances) == "met"

    @cached_property
    def forward_limit(self) -> float:
        """The uncalibrated robots' limit on a proposal: their spec while it is
        shown met; when it is missed (or not shown), today's figure on the
        same robots — no proposal makes a missed spec worse."""
        return self.design.spec.accuracy if self.forward_met else self.forward_now

    def forward_ok(self, tolerances):
        """(the uncalibrated robots with these bands keep their limit, figure):
        the spec shown met again (its interval, the same robots), or today's
        figure not exceeded when the spec is missed already."""
        fwd = self.forward(tolerances)
        if self.forward_met:
            return self.forward.verdict(tolerances) == "met", fwd
        return fwd <= self.forward_now * (1 + 1e-12), fwd

    def acceptable(self, errors):
        """(the after-calibration errors keep the promise, figure): with a
        promise, its verdict on these robots is `met` (Bonferroni over the
        loosening check's attempts); without one, the figure grows by at most
        GROWTH_WITHOUT_SPEC on the same robots (a paired comparison)."""
        fig = _figure(errors, self.design.spec.metric, self.design.spec.yield_required)
        if self.promise is not None:
            return _verdict_of(errors, self.design.spec, self.promise,
                               looks=LOOSEN_ATTEMPTS) == "met", fig
        return fig <= self.base_fig * (1.0 + GROWTH_WITHOUT_SPEC), fig

    def simulate(self, scale):
        """The same robots with bands ×scale, calibrated with the looser bands
        as the identification's prior: (within every limit, after-calibration
        figure, uncalibrated figure or None)."""
        p, tol = self.prepared, self.design.tolerances
        looser = tol.scaled(scale)
        if self.forward_only:
            ok, fwd = self.forward_ok(looser)
            return ok, fwd, fwd
        res, self.last_first_order = simulate_rescaled(
            p, scale, looser.delta_cov, self.design.calibration.robots, self.promise,
            self.design.spec.metric)
        errors = judged(self.design, p, res)
        ok, fig = self.acceptable(errors)
        self.last_errors = errors
        fwd = None
        if self.forward is not None:
            fwd_ok, fwd = self.forward_ok(looser)
            ok = ok and (fwd_ok or not self.forward_binds)
        return ok, fig, fwd

    def contributors(self) -> dict:
        """After-calibration mean square by origin. By simulation: drives =
        what rigid robots with exact encoders do not have; the rest of the
        rigid robots' error is noise (first order, at most what is there) and
        non-linearity. The parts add up to the total unless the drives' part
        comes out negative by chance (then 0)."""
        p = self.prepared
        # a split of mean squares, not a verdict: the design's population
        # (robots 0 … R−1 of a grown one) estimates it to well under 1 %
        R = min(p.robots, int(self.design.calibration.robots))
        if p.sim.drives_inert(p.case):
            # no compliant drive, bearing or encoder: the design's robots are the rigid ones
            rigid_after = p.main.error_after[:R]
        else:
            self.say("rigid robots with exact encoders")
            rigid_after = p.sim.run(dataclasses.replace(p.case, compliance=False, encoder=False),
                                    R, p.validation, q_measured=p.q).error_after
        rigid_ms = float(np.mean(rigid_after ** 2))
        noise = float(np.mean(self.transfer.noise_ms))
        first = float(sum(e.ms_after for e in self.effects))
        rigid_rest = max(rigid_ms - first, 0.0)
        total = float(np.mean(p.main.error_after[:R] ** 2))      # the same robots
        return {"total": total, "tolerances_first_order": first,
                "instrument_noise": min(noise, rigid_rest),
                "drives": max(total - rigid_ms, 0.0),
                "non_linearity_and_rest": rigid_rest - min(noise, rigid_rest)}

    def tighten(self, contributors):
        """(inputs to tighten, whether halving them closes the gap, notes):
        with a promise that is missed, the fewest top drivers whose halving
        (¾ of their mean square) closes the gap; without one, the drivers."""
        effects, total, promise = self.effects, self.total, self.promise
        if promise is None:
            return {j for j in range(len(effects)) if self.ms(j) >= TIGHTEN_SHARE * total}, \
                True, []
        if self.met:
            return set(), True, []
        if self.base_fig <= promise:
            R = self.prepared.robots
            return set(), True, [
                f"the {R} calibrated robots cannot show the promise {promise * 1e3:.3g} mm at "
                f"the required yield (their interval does not clear it): nothing is proposed "
                f"looser; more robots (calibration.max_robots) would decide it"]
        need = total * (1.0 - (promise / self.base_fig) ** 2)    # the figure scales as the RMS
        chosen, removed = set(), 0.0
        for j in sorted(range(len(effects)), key=lambda j: -self.ms(j)):
            if removed >= need or self.ms(j) < LOOSEN_SHARE * total:
                break
            chosen.add(j)
            removed += self.ms(j) * (1.0 - TIGHTEN_FACTOR ** 2)
        if self.forward_only:
            return chosen, removed >= need, [
                f"uncalibrated the robots reach {self.base_fig * 1e3:.3g} mm, not their spec "
                f"{promise * 1e3:.3g} mm (spec.applies_to: uncalibrated: only it binds)"]
        parts = {k: v for k, v in contributors.items() if k != "total"}
        top = max(parts, key=parts.get)
        total = contributors["total"]
        notes = [f"after calibration the robots reach {self.base_fig * 1e3:.3g} mm, not the "
                 f"promised {promise * 1e3:.3g} mm; the largest part of the mean square is "
                 f"{top.replace('_', ' ')} ({parts[top] / total:.0%})"]
        if removed < need:
            notes.append("halving the tolerances that matter would not be enough: what limits "
                         "the calibrated robots is the instrument noise, the drives or the "
                         "non-linearity — measure more or better, identify the compliance")
        return chosen, removed >= need, notes

    def loosen(self):
        """Loosen (only while the after-calibration promise is kept) what
        calibration removes, as far as the uncalibrated robots allow, fewest
        uncalibrated effects first; simulated on the same robots and cut back
        while the simulation disagrees.
        Returns (removable, candidates, passed, check or None, notes)."""
        effects, tol, total = self.effects, self.design.tolerances, self.total
        removable = [j for j in range(len(effects)) if self.ms(j) < LOOSEN_SHARE * total
                     and self.tool_bound(j) is None] if self.met else []
        gain = None
        if self.forward_binds and removable:
            # how the uncalibrated figure really grows with the geometric mean
            # square (the drives dilute it): one short forward run, all ×factor
            scale = np.ones(tol.n_inputs)
            scale[removable] = LOOSEN_FACTOR
            grown = (LOOSEN_FACTOR ** 2 - 1.0) * sum(effects[j].ms_before for j in removable)
            if grown > 0:
                gain = (self.forward(tol.scaled(scale)) ** 2 - self.forward_now ** 2) / grown
        cand = _within_forward_budget(removable, effects, gain,
                                      self.forward_now if gain is not None else None,
                                      self.forward_limit if gain is not None else None)
        ok, check = False, None
        spec, R = self.design.spec, self.prepared.robots
        for attempt in range(LOOSEN_ATTEMPTS):
            if not cand:
                break
            scale = np.ones(tol.n_inputs)
            scale[cand] = LOOSEN_FACTOR
            self.say(f"loosening check ({len(cand)} inputs ×{LOOSEN_FACTOR:g})")
            ok, fig, fwd = self.simulate(scale)
            check = {"inputs": [effects[j].name for j in cand], "factor": LOOSEN_FACTOR,
                     "robots": R, "figure": self._check_figure_text(),
                     "after_mm": self.base_fig * 1e3, "after_loosened_mm": fig * 1e3,
                     "promise_mm": None if self.promise is None else self.promise * 1e3,
                     "passed": bool(ok), "attempt": attempt + 1,
                     "left_out": [effects[j].name for j in removable if j not in cand]}
            if self.promise is not None and not self.forward_only:
                check.update(_yield_keys(self.last_errors, spec, self.promise, LOOSEN_ATTEMPTS))
            if getattr(self, "last_first_order", None) is not None:
                check["first_order"] = self.last_first_order
            if fwd is not None:
                check.update({"before_mm": self.forward_now * 1e3,
                              "before_loosened_mm": fwd * 1e3,
                              "before_limit_mm": self.forward_limit * 1e3
                              if self.forward_binds else None,
                              "before_spec_mm": spec.accuracy * 1e3,
                              "before_binds": self.forward_binds})
            if ok:
                break
            # keep the half with the smaller uncalibrated effects and try again
            cand = sorted(cand, key=lambda j: effects[j].ms_before)[:len(cand) // 2]
        notes = []
        if removable and not cand and check is None:
            notes.append("no band that calibration removes can be loosened without the "
                         "uncalibrated robots passing their limit")
        elif not self.met and not self.forward_only and self.after_verdict != "not_shown":
            notes.append("nothing is proposed looser while the after-calibration promise is "
                         "missed")
        return removable, cand, ok, check, notes

    def _check_figure_text(self) -> str:
        spec, R = self.design.spec, self.prepared.robots
        if self.forward_only:
            return (f"{spec.metric} over the workspace poses of the uncalibrated robots; passed "
                    f"when the spec's verdict on the same robots is met")
        if self.promise is None:
            return (f"{spec.metric} over the validation poses at the {spec.yield_required:.4g} "
                    f"quantile of the same {R} robots (paired)")
        return (f"{spec.metric} over the validation poses; passed when the yield's interval "
                f"(Bonferroni over {LOOSEN_ATTEMPTS} attempts) clears {spec.yield_required:.4g}")

    tools = None                 # ToolRules with used tools (robot.tools)

    def tool_bound(self, j):
        """(tool, reason kind) when a used tool keeps input j from being
        loosened: invisible to the measurement and moving that tool, or a
        share of what that tool keeps after calibration; else None."""
        return None if self.tools is None else self.tools.bound(j)

    def recommendation(self, j, tighten, reach, removable, cand, loosen_ok, check):
        rec = self._recommendation(j, tighten, reach, removable, cand, loosen_ok, check)
        if self.tools is None:
            return rec
        return self.tools.amend(rec, j, self)

    def _recommendation(self, j, tighten, reach, removable, cand, loosen_ok, check):
        e, promise, total, spec = self.effects[j], self.promise, self.total, self.design.spec
        share_b = e.ms_before / self.ms_forward if self.ms_forward > 0 else 0.0
        share_a = e.ms_after / total if total > 0 else 0.0
        eb, ea = np.sqrt(e.ms_before), np.sqrt(e.ms_after)
        if self.forward_only:
            return self._forward_recommendation(j, tighten, cand, loosen_ok, check)
        left = (f"{_mm(ea)} mm RMS after calibration ({_mm(eb)} before), {share_a:.0%} of its "
                f"mean square")
        action, f = "keep", 1.0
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
            if check.get("before_limit_mm") is not None:
                reason += (f"; uncalibrated they reach {check['before_loosened_mm']:#.3g} mm "
                           f"({check['before_mm']:#.3g} now, limit {check['before_limit_mm']:#.3g})")
            elif "before_mm" in check:
                reason += (f"; uncalibrated they reach {check['before_loosened_mm']:#.3g} mm "
                           f"({check['before_mm']:#.3g} now; spec.applies_to: calibrated, so "
                           f"that sets no limit)")
        elif j in removable and j not in cand and self.forward_binds:
            limit = self.forward_limit
            reason = (f"calibration removes it ({_mm(eb)} → {_mm(ea)} mm RMS), but its "
                      f"{_mm(eb)} mm RMS before calibration, loosened as well, would take the "
                      f"uncalibrated robots past {limit * 1e3:#.3g} mm" +
                      (" (their spec)" if self.forward_met else
                       f" (today's figure: they do not show their spec "
                       f"{spec.accuracy * 1e3:#.3g} mm, and no proposal makes it worse)"))
        elif j in cand:
            reason = (f"calibration removes it to first order ({_mm(eb)} → {_mm(ea)} mm RMS), "
                      f"but with the {len(cand)} such bands ×{LOOSEN_FACTOR:g} the simulation "
                      f"misses a limit (after calibration {check['after_loosened_mm']:#.3g} mm" +
                      (f", uncalibrated {check['before_loosened_mm']:#.3g} mm"
                       if "before_mm" in check else "") + ")")
        elif not self.met and self.after_verdict == "not_shown":
            reason = f"{left}; the promise is not shown yet, so nothing is loosened"
        elif not self.met:
            reason = f"{left}: a smaller part of what misses the promise"
        else:
            reason = left + ("; the promise is met" if promise is not None else "")
        return Recommendation(e.name, e.text, action, f, float(eb), float(ea), float(share_b),
                              float(share_a), reason)


    def _forward_recommendation(self, j, tighten, cand, loosen_ok, check):
        """`spec.applies_to: uncalibrated`: the forward decisions alone."""
        e = self.effects[j]
        share = e.ms_before / self.ms_forward if self.ms_forward > 0 else 0.0
        eb, ea = np.sqrt(e.ms_before), np.sqrt(e.ms_after)
        left = f"{_mm(eb)} mm RMS uncalibrated, {share:.0%} of the first-order mean square"
        action, f = "keep", 1.0
        if j in tighten:
            action, f = "tighten", TIGHTEN_FACTOR
            reason = f"{left}; among the fewest whose halving closes the gap to the spec"
        elif j in cand and loosen_ok:
            action, f = "loosen", LOOSEN_FACTOR
            reason = (f"{left}; the same uncalibrated robots with this and the other "
                      f"{len(cand) - 1} such bands ×{f:g} reach {check['before_loosened_mm']:#.3g} "
                      f"mm ({check['before_mm']:#.3g} now) and still show the spec")
        else:
            reason = left + ("; the spec is met" if self.met else "")
        reason += " (spec.applies_to: uncalibrated)"
        return Recommendation(e.name, e.text, action, f, float(eb), float(ea), float(share),
                              float(e.ms_after / max(self.prepared_total, 1e-300)), reason)

    @cached_property
    def prepared_total(self) -> float:
        return float(np.mean(self.prepared.main.error_after ** 2))


def judged_on_tools(block: dict, per_robot, limit, required, looks, names) -> dict:
    """`block` with its yield and verdict judged on every used tool (a robot
    passes only if every one passes); its figures stay the measured point's."""
    from .stats import yield_judgement
    k, n = int(np.count_nonzero(per_robot <= limit)), per_robot.size
    y = wilson_interval(k, n)
    block.update({"yield": y.value, "yield_ci": [y.low, y.high],
                  **yield_judgement(k, n, required, looks=looks),
                  "judged_on": "every used tool: " + ", ".join(names)})
    return block


def after_block(design, prepared, errors) -> dict:
    """`accuracy_after_calibration`: the measured point's figures, and with
    used tools `per_tool` blocks (same keys) and the verdict on all of them."""
    from calibration.studies import accuracy_block
    spec, promise = design.spec, design.spec.after_calibration
    req = spec.yield_required if promise else None
    looks = getattr(prepared, "looks", 1)
    out = accuracy_block(prepared.main.error_after, spec.metric, promise, req, looks=looks)
    u = getattr(prepared.sim, "measured", None)
    out["measured_point"] = "robot.tool" if u is None else f"tools.{u.name}"
    if isinstance(errors, Judged):
        out["figures_of"] = f"the measured point ({out['measured_point']})"
    if isinstance(errors, Judged):
        out["per_tool"] = {u: accuracy_block(e, spec.metric, promise, req, looks=looks)
                           for u, e in errors.per_tool.items()}
        if promise is not None:
            judged_on_tools(out, errors.per_robot, promise, req, looks, list(errors.per_tool))
    if "verdict" in out:
        out["binding"] = binds(spec, calibrated=True)
    return out


def _verdict_of(errors, spec, limit, *, looks=1) -> str:
    per_robot = _per_robot(errors, spec.metric)
    return verdict(int(np.count_nonzero(per_robot <= limit)), per_robot.size,
                   spec.yield_required, looks=looks)


FIRST_ORDER_MARGIN = 10.0    # robots this many confirmed deviations from the limit: exact


def simulate_rescaled(prepared, scale, tolerance_cov, confirm: int, limit=None,
                      metric: str = "max"):
    """The prepared robots with bands ×scale, calibrated with the looser
    prior: (CaseResult, how it was simulated). Each robot's calibration is
    carried to first order in the change (`Simulator.rerun`): when the looser
    prior fits the same directions, its estimate moves by the linearised
    identification's response and its validation errors by the nominal
    Jacobians (no new measurement or identification); otherwise it is
    measured and identified again and only the validation is carried. The
    first `confirm` robots are simulated exactly and the largest deviation is
    reported. When any robot's first-order figure lies within
    FIRST_ORDER_MARGIN deviations of the limit (its verdict could turn), or
    the run has no residual vectors, all robots are simulated exactly."""
    p = prepared
    exact = lambda stop: p.sim.run(p.case, stop, p.validation, q_measured=p.q, scale=scale,
                                   tolerance_cov=tolerance_cov)
    if p.main.residual_after is None or p.robots <= confirm:
        return exact(p.robots), None
    gain = p.sim.rerun_gain(p.case, p.q, tolerance_cov)
    fo = p.sim.rerun(p.main, p.validation, scale=scale, tolerance_cov=tolerance_cov, gain=gain)
    sure = exact(confirm)
    dev = float(np.max(np.abs(fo.error_after[:confirm] - sure.error_after)))
    how = {"robots": p.robots, "confirmed_exactly": confirm, "max_deviation_mm": dev * 1e3,
           "method": ("estimates moved by the linearised identification's response to the "
                      "change (the looser prior fits the same directions)" if gain is not None
                      else "measured and identified again") +
                     "; validation errors carried to first order in the change (nominal "
                     "Jacobians), the first robots simulated exactly"}
    if limit is not None:
        from .propagate import robot_metric
        near = np.abs(robot_metric(fo.error_after, metric) - limit) <= FIRST_ORDER_MARGIN * dev
        if np.any(near):
            how.update(method=f"exact: {int(np.count_nonzero(near))} robots within "
                              f"{FIRST_ORDER_MARGIN:g} deviations of the limit",
                       confirmed_exactly=p.robots)
            return exact(p.robots), how
    # the confirmed robots are exact; the rest first order
    fo = dataclasses.replace(fo, error_after=np.concatenate(
        [sure.error_after, fo.error_after[confirm:]]), residual_after=np.concatenate(
        [sure.residual_after, fo.residual_after[confirm:]]))
    return fo, how


def _yield_keys(errors, spec, limit, looks) -> dict:
    per_robot = _per_robot(errors, spec.metric)
    k, n = int(np.count_nonzero(per_robot <= limit)), per_robot.size
    y = wilson_interval(k, n)
    return {"after_loosened_yield": y.value, "after_loosened_yield_ci": [y.low, y.high],
            "after_loosened_verdict": verdict(k, n, spec.yield_required, looks=looks)}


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


def inverse_mode(design, *, seed: Optional[int] = None, robots: Optional[int] = None,
                 forward: Optional[Callable] = None, prepared=None,
                 progress: Optional[Callable[[str], None]] = None,
                 factors: bool = True) -> InverseResult:
    """Recommendations (and allocation, with costs) for a design with a
    `calibration` section.

    forward : optional callable(ToleranceSet) → forward accuracy figure [m]
        of the uncalibrated robots, to say what a loosening costs before
        calibration (the CLI passes a short Monte Carlo).
    prepared : `calibration.studies.Prepared` — the design's robots already
        calibrated (shared with the calibration block).
    """
    from calibration.studies import prepare_calibration
    from calibration.tools import measured_transfer
    from .allocation import allocate

    say = progress or (lambda _: None)
    if prepared is None:
        say("calibration of the design's robots")
        prepared = prepare_calibration(design, seed=seed, robots=robots)
    sim, case, q, val = prepared.sim, prepared.case, prepared.q, prepared.validation
    tol = design.tolerances
    kw = sim.compliance_arguments(case, q)
    if kw:
        kw["compliance_torques_validation"] = sim._torques(val)
    transfer = measured_transfer(                 # at the measured point, per unit δ
        design, q, val, measure=case.measure, noise_position=case.noise_position,
        noise_orientation=case.noise_orientation if case.measure == "pose" else None,
        tolerance_cov=tol.delta_cov, **kw)
    study = _Study(design, prepared, input_effects(tol, transfer), transfer, forward, say)
    if getattr(design, "tools", ()):
        study.tools = _tool_rules(design, prepared, study)
    contributors = study.contributors()
    notes = []
    if transfer.n_fitted < transfer.n_identifiable:
        notes.append(f"{transfer.n_identifiable - transfer.n_fitted} of {transfer.n_identifiable} "
                     f"identifiable directions are left out of the fit: the instrument noise "
                     f"would make their estimate wider than the tolerances spread them, so what "
                     f"they carry stays after calibration")
    tighten, reach, more = study.tighten(contributors)
    notes += more
    removable, cand, loosen_ok, check, more = study.loosen()
    notes += more
    recs = [study.recommendation(j, tighten, reach, removable, cand, loosen_ok, check)
            for j in range(len(study.effects))]
    tools_out = None
    if study.tools is not None:
        recs += study.tools.mount_recommendations()
        note = study.tools.instrument_note()
        if note:
            notes.append(note)
        tools_out = {"together": study.tools.together(),
                     "invisible_to_measurement": [n for n, v in zip(
                         study.tools.transfer.names, study.tools.transfer.invisible) if v],
                     "completion": "Σ-weighted minimum-norm representative of the estimate "
                                   "(independent of column scaling)",
                     "verdicts": study.tools.verdicts}
    allocation = None
    if design.costs:
        say("allocation")
        allocation = allocate(study)
    after = after_block(design, prepared, study.judged_main)
    settings = {"robots": prepared.robots, "validation_poses": int(val.shape[0]),
                "measurements": int(q.shape[0]), "seed": sim.seed,
                "tighten_share": TIGHTEN_SHARE, "loosen_share": LOOSEN_SHARE,
                "loosen_factor": LOOSEN_FACTOR,
                "first_order": "calibration.transfer (linearised identification)",
                "spec_applies_to": study.applies_to,
                "measured_point": after["measured_point"],
                "growth": getattr(prepared, "growth", None),
                "identifiable": transfer.n_identifiable, "fitted": transfer.n_fitted}
    bought = None
    if factors:                   # what to buy (tolerance.factors)
        from .factors import what_to_buy
        bought = what_to_buy(design, prepared, transfer, progress=say).to_dict()
    if tools_out is not None:
        settings["tools"] = tools_out
    return InverseResult(tuple(recs), contributors, after, check, allocation, settings,
                         tuple(notes), bought)


def _tool_rules(design, prepared, study) -> ToolRules:
    from calibration.tools import tool_transfer
    from .propagate import robot_metric
    j = study.judged_main
    spec, promise = design.spec, design.spec.after_calibration
    looks = getattr(prepared, "looks", 1)
    totals = {u: float(np.mean(e ** 2)) for u, e in j.per_tool.items()}
    verdicts = {}
    for u, e in j.per_tool.items():
        m = robot_metric(e, spec.metric)
        verdicts[u] = None if promise is None else verdict(
            int(np.count_nonzero(m <= promise)), m.size, spec.yield_required, looks=looks)
    tt = tool_transfer(design, prepared.q, prepared.validation, prepared.case.measure)
    from .tools import measured_tool
    u = measured_tool(design)
    rules = ToolRules(tt, totals, verdicts, design.tolerances.n_inputs,
                      None if u is None else u.name)
    rules._mount_texts = [inp.text for inp in design.tool_mounts.inputs] \
        if design.tool_mounts is not None else []
    return rules


FORWARD_ROBOTS = 2000     # the short forward Monte Carlo that prices a loosening before calibration


class ForwardFigure:
    """The uncalibrated robots of a short forward Monte Carlo for any set of
    bands: the same poses, drives and robots for every set (common random
    numbers). `figure(tol)` is their metric at the required yield [m],
    `figure.verdict(tol)` the spec's verdict with its interval."""

    def __init__(self, design, *, seed: Optional[int] = None, samples: int = FORWARD_ROBOTS,
                 physical: bool = True):
        from .analysis import design_poses
        self.design, self.samples = design, samples
        self.seed = design.analysis.seed if seed is None else int(seed)
        self.poses = design_poses(design, self.seed)
        self.effects = None
        if physical:
            from calibration.physical import forward_effects
            self.effects = forward_effects(design, self.poses, seed=self.seed)
        self._cache = {}

    def robots(self, tolerances) -> np.ndarray:
        """Each robot's metric over the poses (samples,) [m]."""
        from .propagate import propagate
        key = (tuple(tolerances.input_sigma), tuple(tolerances.input_mean),
               tuple(inp.half_width for inp in tolerances.inputs))
        if key not in self._cache:
            spec = self.design.spec
            r = propagate(self.design.model, tolerances, self.poses, samples=self.samples,
                          seed=self.seed, metric=spec.metric, accuracy=spec.accuracy,
                          effects=self.effects)
            self._cache[key] = r.metric_per_robot        # 8 bytes a robot: keep them all
        return self._cache[key]

    def __call__(self, tolerances) -> float:
        m = self.robots(tolerances)
        return float(quantile_estimate(np.sort(m), self.design.spec.yield_required,
                                       assume_sorted=True).value)

    def verdict(self, tolerances) -> str:
        m, spec = self.robots(tolerances), self.design.spec
        return verdict(int(np.count_nonzero(m <= spec.accuracy)), m.size, spec.yield_required)


def forward_figure(design, *, seed: Optional[int] = None, samples: int = FORWARD_ROBOTS,
                   physical: bool = True) -> ForwardFigure:
    """`ForwardFigure` of the design (kept as the name callers know)."""
    return ForwardFigure(design, seed=seed, samples=samples, physical=physical)


GROWTH_BLOCK = 256        # robots: the population grows in aligned blocks, doubling


def growth_schedule(start: int, max_robots: int, required: Optional[float] = None,
                    block: int = GROWTH_BLOCK) -> list:
    """The planned looks of a growing calibrated population: its first
    `start` robots; then the decisive look n₁, the smallest multiple of
    `block` at which a population whose every robot keeps the promise shows
    the `required` yield with the schedule's own interval (Wilson, two-sided,
    1 − 0.05/looks); then 2·n₁, 4·n₁ … below `max_robots`, and `max_robots`
    (for populations with a few misses). Fixed in advance, so that the
    verdict's interval can be widened for every look (Bonferroni) whatever
    the robots turn out to show.

    Why not the doubling 256, 512, 1024 …: a yield is shown no earlier than
    at n₁ — those looks could only find it missed sooner, and each of them
    widens every interval, pushing n₁ up (the PUMA's 99.73 %: 2,575 robots
    at six looks, so 4,096 simulated; 2,117 at three, so 2,304). Without a
    required yield the schedule doubles from `block`.

    >>> growth_schedule(200, 4096, 0.9973)
    [200, 2304, 4096]
    >>> growth_schedule(200, 4096, 0.99), growth_schedule(200, 4096, 0.95)
    ([200, 768, 1536, 3072, 4096], [200, 256, 512, 1024, 2048, 4096])
    >>> growth_schedule(200, 4096), growth_schedule(500, 100, 0.9973)
    ([200, 256, 512, 1024, 2048, 4096], [500])
    >>> growth_schedule(200, 4096, 0.9999)        # not showable below the cap
    [200, 4096]
    """
    def plan(first):
        looks, size = [int(start)], int(first)
        while size <= max_robots:
            if size > looks[-1]:
                looks.append(size)
            size *= 2
        if max_robots > looks[-1]:
            looks.append(int(max_robots))
        return looks
    if required is None:
        return plan(block)
    for n_looks in range(2, 64):
        n1 = _all_kept_shows(required, n_looks)
        looks = plan(max(block, -(-n1 // block) * block)) if n1 is not None else plan(2**62)
        if len(looks) <= n_looks:
            return looks
    return plan(block)


def _all_kept_shows(required: float, looks: int) -> Optional[int]:
    """Smallest n at which n robots out of n show `required` with the
    Wilson interval of `looks` planned looks (None: never, required = 1)."""
    if not required < 1.0:
        return None
    z2 = bonferroni_z(looks) ** 2
    n = max(1, int(np.floor(z2 * required / (1.0 - required))))
    while wilson_interval(n, n, np.sqrt(z2)).low < required:       # n/(n + z²) ≥ required
        n += 1
    return n


def _joined(a, b):
    """CaseResult of robots a then b (the same case, measurement poses and validation)."""
    cat = lambda x, y: None if x is None else np.concatenate([x, y])
    return dataclasses.replace(
        a, error_before=cat(a.error_before, b.error_before),
        error_after=cat(a.error_after, b.error_after), converged=cat(a.converged, b.converged),
        deltas_true=cat(a.deltas_true, b.deltas_true), deltas_hat=cat(a.deltas_hat, b.deltas_hat),
        compliance_hat=cat(a.compliance_hat, b.compliance_hat),
        residual_after=cat(a.residual_after, b.residual_after))


def grow(design, prepared, *, max_robots: Optional[int] = None,
         progress: Optional[Callable[[str], None]] = None):
    """The calibrated population grown on `growth_schedule` until the
    after-calibration verdict is decided (met or not met, with its interval
    over all planned looks) or `calibration.max_robots` is reached. Robot r's
    draws depend only on (seed, stream, r): growing only adds robots.
    Without a binding promise there is nothing to decide: no growth."""
    spec, say = design.spec, progress or (lambda _: None)
    if not binds(spec, calibrated=True):
        return prepared
    cap = design.calibration.max_robots if max_robots is None else int(max_robots)
    looks = growth_schedule(prepared.robots, cap, spec.yield_required)
    p, main, n = prepared, prepared.main, prepared.robots
    history = []
    for size in looks:
        if size > n:
            say(f"calibration of robots {n} … {size - 1} (the verdict is not shown yet)")
            more = p.sim.run(p.case, size, p.validation, q_measured=p.q, start=n)
            main, n = _joined(main, more), size
        v = _verdict_of(judged(design, p, main), spec, spec.after_calibration, looks=len(looks))
        history.append({"robots": n, "verdict": v})
        if v != "not_shown":
            break
    growth = {"planned_looks": looks, "looks": history, "max_robots": cap,
              "block": GROWTH_BLOCK,
              "rule": "Wilson interval at 1 − 0.05/looks (Bonferroni over the planned looks)"}
    return dataclasses.replace(p, robots=n, main=main, looks=len(looks), growth=growth)


def calibration_and_decisions(design, *, seed: Optional[int] = None,
                              robots: Optional[int] = None, studies=(), physical: bool = True,
                              progress: Optional[Callable[[str], None]] = None,
                              sensitivity=False, factors: bool = True, client=None):
    """The calibration block (`calibration.studies.calibrate_design`) and the
    inverse mode on the same calibrated robots: (dict, InverseResult). The
    population grows (`grow`) until its verdict is decided, unless `robots`
    fixes it; sensitivity (True or a Sobol N): also Sobol after calibration;
    factors: what to buy (`tolerance.factors`, on by default); client: a
    `dask.distributed.Client` the calibrated robots run on, block by block
    (the same numbers as here)."""
    from calibration.studies import calibrate_design, prepare_calibration
    from threadpoolctl import threadpool_limits
    say = progress or (lambda _: None)
    # tiny matrices: one BLAS thread is several times faster than OpenBLAS's default
    with threadpool_limits(limits=1, user_api="blas"):
        say("calibration of the design's robots")
        prep = prepare_calibration(design, seed=seed, robots=robots, client=client)
        prep = grow(design, prep, max_robots=robots, progress=progress)
        cal = calibrate_design(design, prepared=prep, studies=studies, progress=progress)
        inv = inverse_mode(design, prepared=prep, progress=progress,
                           forward=forward_figure(design, seed=seed, physical=physical),
                           factors=factors)
        if sensitivity:
            from .sensitivity_calibrated import sensitivity_after_calibration_json
            say("Sobol sensitivity after calibration")
            n = None if sensitivity is True else int(sensitivity)     # True, or its N
            inv = dataclasses.replace(inv, sensitivity=sensitivity_after_calibration_json(
                design, prep, n=n))
    cal["after"] = inv.after          # the same robots: with used tools, judged on them
    return cal, inv


def binds(spec, *, calibrated: bool) -> bool:
    """Whether the spec of calibrated (or uncalibrated) robots binds: sets the
    exit code and limits the proposals (`spec.applies_to`)."""
    applies = getattr(spec, "applies_to", "both")
    if calibrated:
        return spec.after_calibration is not None and applies != "uncalibrated"
    return applies != "calibrated"
