"""Tolerance allocation: the widest, cheapest bands that keep every binding
spec — the after-calibration promise and the uncalibrated robots' limit —
and a solution at its edge.

Costs (`tolerances.costs`) are a + b/t per band ±t (per kind, or per input),
or a table of discrete options per input. Each figure F is modelled to first
order as F² = α + β·Σ_j h_j·f_j² (f_j the factor on band j, h_j the mean
square input j brings at its design band: after calibration through
`calibration.transfer`, before it through the error Jacobian). The cheapest
factors under those constraints come from their Lagrangian: for prices λ_c
each band independently minimises cost_j(f) + (Σ_c λ_c·h_cj)·f², with λ_c by
bisection (exact for the reciprocal costs, a feasible choice for options).

At its edge the solution is simulated (the design's calibrated robots again,
common random numbers; a short forward Monte Carlo) and each constraint's
limit is rescaled by (limit / simulated)² until every active constraint sits
within EDGE_LOW … 1.00 × its limit. An exchange test then widens each free
band ×EXCHANGE (or to its next wider option), tightens the others to restore
every constraint, and checks that the cost does not fall. Lengths in m
inside, mm in the dicts.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

MAX_FACTOR = 4.0         # bounds, relative to the design's bands: the first-order
MIN_FACTOR = 0.25        # model is not trusted beyond them
GROWTH_WITHOUT_SPEC = 0.10   # without an after-calibration promise: tolerated growth
EDGE_LOW = 0.98          # an active constraint is at its edge within EDGE_LOW … 1 × its limit
EDGE_TARGET = 0.99       # where the rescaling aims
EDGE_ITERATIONS = 8
EXCHANGE = 1.2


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


# -- costs ------------------------------------------------------------------------------
@dataclass(frozen=True)
class BandCost:
    """The cost of one input's band as a function of its factor f on the
    design's band t0: a + b/(f·t0), f in [lo, hi]; or options (factors, costs)."""
    index: int
    name: str
    t0: float
    a: float = 0.0
    b: float = 0.0
    options: Optional[tuple] = None          # (factors (k,), costs (k,)), factors increasing
    lo: float = MIN_FACTOR
    hi: float = MAX_FACTOR

    def cost(self, f) -> float:
        if self.options is not None:
            fs, cs = self.options
            return float(cs[int(np.argmin(np.abs(fs - f)))])
        return float(self.a + self.b / (f * self.t0))

    def best(self, price: float) -> float:
        """argmin cost(f) + price·f²."""
        if self.options is not None:
            fs, cs = self.options
            return float(fs[int(np.argmin(cs + price * fs * fs - 1e-15 * fs))])
        if price <= 0:
            return self.hi
        return float(np.clip((self.b / (2.0 * price * self.t0)) ** (1.0 / 3.0), self.lo, self.hi))

    @property
    def tightest(self) -> float:
        return float(self.options[0][0]) if self.options is not None else self.lo

    @property
    def widest(self) -> float:
        return float(self.options[0][-1]) if self.options is not None else self.hi

    def wider(self, f) -> Optional[float]:
        """The exchange step: ×EXCHANGE, or the next wider option (None at the end)."""
        if self.options is not None:
            fs = self.options[0]
            k = int(np.argmin(np.abs(fs - f)))
            return float(fs[k + 1]) if k + 1 < fs.size else None
        g = f * EXCHANGE
        return None if f >= self.hi * (1 - 1e-9) else float(min(g, self.hi))

    def bound(self, f) -> Optional[str]:
        if abs(f - self.widest) <= 1e-9 * self.widest:
            return "upper" if self.options is None else "widest option"
        if abs(f - self.tightest) <= 1e-9 * self.tightest:
            return "lower" if self.options is None else "tightest option"
        return None


def band_costs(tolerances, costs) -> list:
    """BandCost of every input with a cost (per input first, then per kind)."""
    from .schema import Cost, CostOptions
    out = []
    for j, inp in enumerate(tolerances.inputs):
        c = costs.get(inp.name, costs.get(inp.kind))
        t0 = inp.half_width
        if isinstance(c, Cost):
            out.append(BandCost(j, inp.name, t0, c.a, c.b))
        elif isinstance(c, CostOptions):
            fs = np.asarray(c.half_widths) / t0
            out.append(BandCost(j, inp.name, t0, options=(fs, np.asarray(c.costs, dtype=float)),
                                lo=float(fs[0]), hi=float(fs[-1])))
    return out


# -- constraints and the solver ---------------------------------------------------------
@dataclass
class Constraint:
    """F(f)² = α + β·Σ h_j f_j² ≤ (κ·)limit² for one figure F [m]."""
    name: str
    h: np.ndarray                # (n_inputs,) [m²] at the design's bands
    alpha: float                 # [m²]
    beta: float
    limit: float                 # [m]
    kappa: float = EDGE_TARGET ** 2   # the simulation's correction of the limit (squared);
    # it starts aiming inside the edge window, not at the limit itself
    history: list = field(default_factory=list)

    def budget(self) -> float:
        return (self.kappa * self.limit ** 2 - self.alpha) / self.beta

    def first_order(self, f) -> float:
        return float(np.sqrt(max(self.alpha + self.beta * np.sum(self.h * f * f), 0.0)))


def solve_bands(items, constraints, n_inputs, fixed=None):
    """Cheapest factors (n_inputs,) under the constraints' budgets: (f, λ, feasible).
    Inputs without a cost stay at 1 (their h counts at f = 1); fixed: {index: f}."""
    fixed = dict(fixed or {})
    free = [it for it in items if it.index not in fixed]
    base = np.ones(n_inputs)
    for j, v in fixed.items():
        base[j] = v
    idx = np.array([it.index for it in free], dtype=int)
    # prices are found in normalised units: costs over the design's, h over the budget
    unit_cost = max(sum(it.cost(1.0) for it in items), 1e-300)
    H = []
    for c in constraints:
        B = c.budget()
        rest = float(np.sum(np.delete(c.h * base * base, idx))) if idx.size else \
            float(np.sum(c.h * base * base))
        H.append((c.h[idx] if idx.size else np.zeros(0), B - rest))

    def factors(lam):
        price = np.zeros(len(free))
        for (h, B), l in zip(H, lam):
            if B > 0:
                price += l * h / B
        f = base.copy()
        for k, it in enumerate(free):
            f[it.index] = it.best(price[k] * unit_cost)
        return f

    def ok(f, c):
        h, B = H[c]
        return np.sum(h * f[idx] ** 2) <= B * (1 + 1e-12) if idx.size else B >= 0

    tight = base.copy()
    for it in free:
        tight[it.index] = it.tightest
    if any(not ok(tight, c) for c in range(len(H))):
        return tight, np.full(len(H), np.inf), False
    lam = np.zeros(len(H))
    for _ in range(30):                      # coordinate passes over the constraints
        before = lam.copy()
        for c in range(len(H)):
            lam[c] = 0.0
            if ok(factors(lam), c):
                continue
            lo, hi = 1e-12, 1.0
            while not ok(factors(np.where(np.arange(len(H)) == c, hi, lam)), c):
                hi *= 4.0
                if hi > 1e15:
                    break
            for _ in range(80):
                mid = np.sqrt(lo * hi)
                trial = np.where(np.arange(len(H)) == c, mid, lam)
                lo, hi = (lo, mid) if ok(factors(trial), c) else (mid, hi)
            lam[c] = hi
        if np.allclose(lam, before, rtol=1e-9, atol=0):
            break
    f = factors(lam)
    return f, lam, all(ok(f, c) for c in range(len(H)))


def total_cost(items, f) -> float:
    return float(sum(it.cost(f[it.index]) for it in items))


# -- the allocation at its edge ---------------------------------------------------------
@dataclass
class Problem:
    """What an allocation needs: the inputs' costs, the constraints, and a
    simulation callable(scale (n_inputs,)) → {constraint name: figure [m]}."""
    tolerances: object
    items: list
    constraints: list
    simulate: Callable
    label: str = ""


def allocate_at_edge(problem: Problem, *, progress=None) -> dict:
    """Solve, simulate, rescale each active constraint's limit by
    (limit/simulated)² until it is simulated within EDGE_LOW … 1 × its limit,
    then the exchange test. Returns the JSON-ready dict (mm)."""
    say = progress or (lambda _: None)
    tol, items, cons = problem.tolerances, problem.items, problem.constraints
    n = tol.n_inputs
    if not items:
        return {"feasible": False, "note": "no cost is given for these tolerances"}
    design_cost = total_cost(items, np.ones(n))
    iterations, sims, f, lam, edge = [], {}, np.ones(n), None, False
    for it in range(EDGE_ITERATIONS):
        f, lam, feasible = solve_bands(items, cons, n)
        if not feasible:
            # the first-order model says no: the simulation at the tightest bands decides
            say(f"allocation{problem.label}: simulating the tightest bands")
            sims = problem.simulate(f)
            broken = [c for c in cons if sims[c.name] > c.limit]
            if not broken:
                for c in cons:
                    if c.first_order(f) > np.sqrt(c.kappa) * c.limit:
                        c.history.append((c.kappa, sims[c.name]))
                        c.kappa = _next_kappa(c)
                iterations.append({"step": it + 1, "tightest_bands": True})
                continue
            return {"feasible": False, "constraints": _constraint_rows(cons, f, sims, lam),
                    "note": "even the tightest bands miss " + ", ".join(
                        f"{c.name.replace('_', ' ')} (simulated {sims[c.name] * 1e3:.3g} mm, "
                        f"limit {c.limit * 1e3:.3g} mm)" for c in broken) +
                            ": what is not a tolerance (drives, encoders, noise, non-linearity) "
                            "leaves no room",
                    "cost_design": design_cost, "iterations": iterations}
        say(f"allocation{problem.label}: simulating (step {it + 1})")
        sims = problem.simulate(f)
        row = {"step": it + 1, "cost": total_cost(items, f)}
        edge = True
        for c, l in zip(cons, lam):
            s = sims[c.name]
            c.history.append((c.kappa, s))
            active = l > 0
            row[c.name] = {"kappa": c.kappa, "first_order_mm": c.first_order(f) * 1e3,
                           "simulated_mm": s * 1e3, "active": bool(active)}
            within = s <= c.limit * (1 + 1e-12)
            if not within or (active and s < EDGE_LOW * c.limit):
                edge = False
        iterations.append(row)
        if edge:
            break
        for c, l in zip(cons, lam):
            s = sims[c.name]
            if s > c.limit or (l > 0 and s < EDGE_LOW * c.limit):
                c.kappa = _next_kappa(c)
    exchange = _exchange(items, cons, f, n) if edge else []
    cost = total_cost(items, f)
    new = tol.scaled(f)
    return {
        "feasible": True, "at_edge": bool(edge),
        "verified": bool(all(sims[c.name] <= c.limit * (1 + 1e-12) for c in cons)),
        "edge_window": [EDGE_LOW, 1.0],
        "constraints": _constraint_rows(cons, f, sims, lam),
        "iterations": iterations,
        "exchange": exchange,
        "exchange_passed": bool(edge and all(e["passed"] for e in exchange)),
        "cost_design": design_cost, "cost_allocated": cost,
        "bounds": [MIN_FACTOR, MAX_FACTOR],
        "tolerances": [{"name": it.name, "design": tol.inputs[it.index].text,
                        "allocated": new.inputs[it.index].text,
                        "factor": float(f[it.index]),
                        "cost_design": it.cost(1.0), "cost_allocated": it.cost(f[it.index]),
                        "at_bound": it.bound(f[it.index])} for it in items],
        "factors": [float(x) for x in f],
    }


def _next_kappa(c: Constraint) -> float:
    """The limit's correction: ×(limit/simulated)² first, then the secant
    through the last two simulations (F² is nearly linear in κ)."""
    (k1, s1) = c.history[-1]
    target = EDGE_TARGET * c.limit
    if len(c.history) >= 2:
        k0, s0 = c.history[-2]
        if abs(s1 * s1 - s0 * s0) > 1e-6 * s1 * s1 and k1 != k0:
            k = k1 + (target ** 2 - s1 * s1) * (k1 - k0) / (s1 * s1 - s0 * s0)
            if k > 0:
                return float(k)
    return float(k1 * (target / s1) ** 2)


def _constraint_rows(cons, f, sims, lam):
    """Per constraint: limit, first order, simulated, active; `verdict` is the
    yield's at the limit (at the edge the sample can seldom show it)."""
    verdicts = (sims or {}).get("verdicts", {})
    return [{"name": c.name, "limit_mm": c.limit * 1e3, "first_order_mm": c.first_order(f) * 1e3,
             "simulated_mm": None if sims is None else sims[c.name] * 1e3,
             "ratio": None if sims is None else sims[c.name] / c.limit,
             "active": bool(l > 0) if np.isfinite(l) else True, "kappa": c.kappa,
             "verdict": verdicts.get(c.name)}
            for c, l in zip(cons, lam)]


def _exchange(items, cons, f, n):
    """Each free band one step wider, the others re-solved to restore every
    constraint (the simulation-corrected model): the cost must not fall."""
    base = total_cost(items, f)
    out = []
    for it in items:
        g = it.wider(f[it.index])
        if g is None:
            continue
        f2, _, ok = solve_bands(items, cons, n, fixed={it.index: g})
        c2 = total_cost(items, f2) if ok else None
        out.append({"name": it.name, "factor": g, "cost": c2,
                    "passed": bool(c2 is None or c2 >= base * (1 - 1e-9))})
    return out


# -- the design's problems ----------------------------------------------------------------
def _binding(spec):
    return getattr(spec, "applies_to", "both")


def design_problems(design, *, prepared=None, transfer=None, forward=None, seed=None):
    """The allocation problems of a design: {'with_calibration': Problem,
    'without_calibration': Problem} (the first only with a calibration section
    and an after-calibration figure to keep). forward: callable(ToleranceSet)
    → uncalibrated figure [m] (`decisions.forward_figure`)."""
    from .propagate import robot_metric
    from .stats import quantile_estimate, verdict
    tol, spec = design.tolerances, design.spec
    items = band_costs(tol, design.costs)
    C = tol.coefficient_matrix
    m2 = tol.input_mean ** 2 + tol.input_sigma ** 2
    binding = _binding(spec)
    out = {}
    fwd_cons = None
    if forward is not None and binding in ("both", "uncalibrated"):
        fwd_cons = _forward_constraint(design, forward, C, m2)

    def fwd_sim(scale):
        return forward(tol.scaled(scale))

    def fwd_verdict(scale, limit):
        robots = getattr(forward, "robots", None)
        if robots is None:
            return None
        m = robots(tol.scaled(scale))
        return verdict(int(np.count_nonzero(m <= limit)), m.size, spec.yield_required)

    # without calibration: the uncalibrated spec must be met
    if fwd_cons is not None:
        c = fwd_cons(spec.accuracy)
        out["without_calibration"] = Problem(
            tol, items, [c], lambda s: {c.name: fwd_sim(s),
                                        "verdicts": {c.name: fwd_verdict(s, c.limit)}},
            " without calibration")
    if prepared is not None and transfer is not None and binding != "uncalibrated":
        p = prepared
        h = transfer.mean_square(C, m2, after=True)
        total = float(np.mean(p.main.error_after ** 2))

        def figure(errors):
            per = np.sort(robot_metric(errors, spec.metric))
            return float(quantile_estimate(per, spec.yield_required, assume_sorted=True).value)
        base_fig = figure(p.main.error_after)
        ratio = base_fig / np.sqrt(total) if total > 0 else 1.0
        promise = spec.after_calibration
        target = promise if promise is not None else base_fig * (1 + GROWTH_WITHOUT_SPEC)
        cons = [Constraint("after_calibration", h, ratio ** 2 * (total - h.sum()), ratio ** 2,
                           target)]
        if fwd_cons is not None and binding == "both":
            now = forward(tol)
            # a spec already missed: no band may take the figure above today's
            cons.append(fwd_cons(spec.accuracy if now <= spec.accuracy else now))

        def sim(scale):
            res = p.sim.run(p.case, p.robots, p.validation, q_measured=p.q, scale=scale,
                            tolerance_cov=tol.scaled(scale).delta_cov)
            per = robot_metric(res.error_after, spec.metric)
            got = {"after_calibration": figure(res.error_after), "verdicts": {
                "after_calibration": verdict(int(np.count_nonzero(per <= cons[0].limit)),
                                             per.size, spec.yield_required,
                                             looks=getattr(p, "looks", 1))}}
            if len(cons) > 1:
                got["uncalibrated"] = fwd_sim(scale)
                got["verdicts"]["uncalibrated"] = fwd_verdict(scale, cons[1].limit)
            return got
        out["with_calibration"] = Problem(tol, items, cons, sim, " with calibration")
    return out


def _forward_constraint(design, forward, C, m2):
    """F² = F0² + γ·Σ g_j (f_j² − 1), g_j each input's first-order mean
    square before calibration, γ from one forward run with every band ×2."""
    from .analysis import design_poses
    tol = design.tolerances
    q = design_poses(design, design.analysis.seed)
    J = design.model.error_jacobian(q)                            # (P, 3, n_params)
    e = np.einsum("vip,kp->kvi", J, C)
    g = m2 * np.mean(np.sum(e * e, axis=2), axis=1)
    F0 = forward(tol)
    F2 = forward(tol.scaled(np.full(tol.n_inputs, 2.0)))
    gamma = max((F2 ** 2 - F0 ** 2) / (3.0 * max(g.sum(), 1e-300)), 1e-12)
    return lambda limit: Constraint("uncalibrated", g, F0 ** 2 - gamma * g.sum(), gamma, limit)


def allocate(study) -> dict:
    """The inverse mode's allocation (`decisions._Study`, its design has
    costs): the allocation with calibration at its edge, with the keys the
    report reads."""
    probs = design_problems(study.design, prepared=study.prepared, transfer=study.transfer,
                            forward=study.forward)
    prob = probs.get("with_calibration")
    if prob is None or not prob.items:
        return {"note": "no cost is given for the kinds of these tolerances"}
    res = allocate_at_edge(prob, progress=study.say)
    if not res["feasible"]:
        return res
    rows = {c["name"]: c for c in res["constraints"]}
    after = rows["after_calibration"]
    res.update({"target_mm": after["limit_mm"], "predicted_after_mm": after["first_order_mm"],
                "simulated_after_mm": after["simulated_mm"],
                "tries": [{"max_factor": MAX_FACTOR, "after_mm": after["simulated_mm"],
                           "passed": res["verified"]}]})
    if "uncalibrated" in rows:
        res.update({"before_design_mm": study.forward_now * 1e3,
                    "before_allocated_mm": rows["uncalibrated"]["simulated_mm"],
                    "before_limit_mm": rows["uncalibrated"]["limit_mm"]})
    return res
