"""As-built feedback: real end-of-line measurements → the identified errors
of each robot → is production holding the tolerances the design assumed?

Only what the measurements identify can be judged (DOMAIN.md §5). To first
order the identification returns δ̂ = M·δ + E_g·n (`transfer.linear_estimator`:
M the geometric gain, E_g the noise gain, n the whitened instrument noise), so
if the robots are built to the design's tolerances, δ̂ has

    mean μ = M·E[δ],  covariance Σ = M·Σ_δ·Mᵀ + E_g·E_gᵀ.

In the k directions where Σ is not zero, z_r = Λ^-½·Uᵀ(δ̂_r − μ) is standard
normal for every robot r (Σ = U·Λ·Uᵀ). Then:
- a robot is out of family when |z_r|² is beyond the χ²_k quantile;
- production is off-centre when R·|z̄|² exceeds χ²_k (mean shift);
- production spreads more (or less) than assumed when Σ_r |z_r − z̄|² is off
  χ²_{(R−1)k}; the sample covariance's eigenvectors say which combination of
  parameters.
What the model does not carry — encoder quantisation, compliance that is not
identified — widens δ̂ a little; the result says so.

Measured at a used tool u (`calibration.tool`), the robots are identified on
the chain whose tool is u (`tolerance.tools.tool_model`, errors
δ' = δ'(δ, δ_u)) with its prior Σ' = M·Σ_δ·Mᵀ + Σ_u: the inputs judged are the
design's tolerances (through M = ∂δ'/∂δ) and u's own mount inputs
(`tools.u.*`, on the last six), since the measurements see that mount as
they see the tool transform; the robots' estimates are reported mapped back
to the chain's own tool (E(δ̂_n) = T_rel·E(δ̂'_n)·T_rel⁻¹), and their
accuracy is judged at u. Lengths in m inside.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy.stats import chi2, ks_2samp

from .identify import _describe_direction, identify, identify_population
from .single import _fitted_basis, _status
from .transfer import linear_estimator

ROBOT_ALPHA = 0.0027        # a robot out of family: beyond the 3σ-equivalent χ² quantile
POPULATION_ALPHA = 0.001    # population tests: p below this says "not holding"
BAND_LEVEL = 0.95           # confidence of the band factors' intervals
_RANK_RTOL = 1e-10
BAND_INTERVAL_METHOD = (
    "chi-square interval of the robots' variance along the input's footprint u_j (R − 1 "
    "degrees of freedom: s²(R−1)/χ²_(1∓level)/2), mapped through the expected variance "
    "there, e + (f² − 1)·|a_j|², to the band factor f = √(1 + (s² − e)/|a_j|²) (0 where that "
    "is negative); e = 1 for an input judged alone (the design's spread with the "
    "identification's own noise E_g·E_gᵀ, so that noise is accounted for), e with the bands "
    "attributed before it for the attribution; normal robots assumed (a uniform band's "
    "lighter tails make it conservative)")


def offset_interval(mean, var, na, robots, *, level=BAND_LEVEL) -> tuple:
    """The `level` confidence interval of an input's centre offset, in σ of
    the input, from the robots' mean `mean` and variance `var` (R − 1
    divisor) of their whitened identified errors along its footprint: the
    Student-t interval of the mean, (mean ± t·√(var/R)) / |a_j|.

    >>> lo, hi = offset_interval(0.0, 1.0, 1.0, 31)
    >>> round(lo, 3), round(hi, 3)
    (-0.367, 0.367)
    """
    from scipy.stats import t as t_dist
    half = float(t_dist.ppf(0.5 + level / 2, robots - 1) * np.sqrt(var / robots))
    return float((mean - half) / np.sqrt(na)), float((mean + half) / np.sqrt(na))


def band_factor_interval(var, na, robots, *, expected=1.0, level=BAND_LEVEL) -> tuple:
    """The `level` confidence interval of an input's band factor f (built
    band ÷ design band) from the robots' variance `var` along its footprint.

    var : sample variance (R − 1 divisor) of the R robots' whitened
        identified errors along the input's footprint u_j;
    na : |a_j|², the share of that variance one σ of input j makes;
    expected : the variance there without input j's excess (1: the design).
    If input j is built f times wider, var·(R−1)/σ² ~ χ²_(R−1) with σ² =
    expected + (f² − 1)·na; the chi-square interval of σ² maps monotonically
    to f.

    >>> lo, hi = band_factor_interval(1.0, 1.0, 31)
    >>> round(lo, 3), round(hi, 3)
    (0.799, 1.337)
    """
    dof = robots - 1
    s2 = (var * dof / chi2.ppf(0.5 + level / 2, dof), var * dof / chi2.ppf(0.5 - level / 2, dof))
    return tuple(float(np.sqrt(max(1.0 + (v - expected) / na, 0.0))) for v in s2)


@dataclass(frozen=True)
class ProductionCheck:
    robot_ids: tuple
    delta_hat: np.ndarray            # (R, n_params) identified errors [rad, m]
    k: int                           # directions judged
    d2: np.ndarray                   # (R,) |z_r|²
    mean_test: dict
    spread_test: dict
    directions: tuple                # widest sample directions: dicts
    mean_shift: dict
    accuracy: Optional[dict] = None
    notes: tuple = ()
    settings: dict = field(default_factory=dict)
    inputs: tuple = ()               # per-input tests: dicts (`_per_input`)
    attribution: tuple = ()          # the wider bands that explain the spread (`_attribute`)
    robots_identified: tuple = ()    # per robot: identified parameters, compliances, residuals
    centre_attribution: tuple = ()   # the offset inputs that explain the centre

    @property
    def robot_p(self) -> np.ndarray:
        return chi2.sf(self.d2, self.k)

    @property
    def flagged(self) -> tuple:
        return tuple(r for r, p in zip(self.robot_ids, self.robot_p) if p < ROBOT_ALPHA)

    @property
    def off_inputs(self) -> tuple:
        """Inputs whose own spread or centre is off (Bonferroni over the
        distinct footprints), most significant first: a band built wider
        also widens the inputs whose footprints overlap its own."""
        off = [r for r in self.inputs if r["off"]]
        return tuple(r["input"] for r in sorted(off, key=lambda r: min(r["p_spread"],
                                                                         r["p_centre"])))

    @property
    def holding(self) -> bool:
        return bool(self.mean_test["p"] >= POPULATION_ALPHA
                    and self.spread_test["p"] >= POPULATION_ALPHA and not self.off_inputs)

    def to_dict(self) -> dict:
        return {"holding": self.holding, "robots": len(self.robot_ids),
                "directions_judged": self.k, "mean_test": self.mean_test,
                "spread_test": self.spread_test, "widest_directions": list(self.directions),
                "mean_shift": self.mean_shift,
                "robots_out_of_family": list(self.flagged),
                "inputs": list(self.inputs), "inputs_off": list(self.off_inputs),
                "attribution": list(self.attribution),
                "centre_attribution": list(self.centre_attribution),
                "robot_p": {str(r): float(p) for r, p in zip(self.robot_ids, self.robot_p)},
                "robots_identified": list(self.robots_identified),
                "accuracy": self.accuracy, "notes": list(self.notes), "settings": self.settings}


def production_check(design, q, measured_positions, *, robot_ids=None, poses=None,
                     identify_compliance: Optional[bool] = None) -> ProductionCheck:
    """Judge R measured robots against the design's tolerances.

    q : (m, n) the configurations every robot was measured at, (R, m, n)
        each robot's own readings of the same program, or a list of R arrays
        (m_r, n) — robots measured at their own configurations [rad, m];
    measured_positions : (R, m, 3), or a list of R arrays (m_r, 3): tool
        points in the instrument frame of the design's `calibration` section [m].
    Readings within SAME_PROGRAM of each other share one estimator
    (linearised at their mean); otherwise each robot's estimator is
    linearised at its own configurations, each robot is whitened by its own
    expected covariance in the directions of the robots' average one, and
    the inputs' footprints are the robots' average.
    poses : (P, n) workspace poses for the robots' as-built accuracy (None: skip).
    identify_compliance : default the design's setting.
    """
    from tolerance.measurements import SAME_PROGRAM
    cal = design.calibration
    if cal is None:
        raise ValueError("the design has no `calibration` section: the instrument, its noise "
                         "and frame are needed to read the measurements")
    from .tools import measured_chain
    model, u = measured_chain(design)         # the chain whose tool is the measured point
    tol, G = judged_inputs(design, u)         # its inputs, and their map onto its errors
    qs, meas = _per_robot(q, measured_positions)
    R = len(meas)
    if R < 2:
        raise ValueError("the population tests need at least 2 robots")
    robot_ids = tuple(range(R)) if robot_ids is None else tuple(robot_ids)
    identify_c = cal.identify_compliance if identify_compliance is None else identify_compliance
    from tolerance.tools import measured_prior
    cov, mean_u = measured_prior(design, mean=True)
    drives = _drive_model(design)        # built once: each build makes a Pinocchio model
    same_shape = all(x.shape == qs[0].shape for x in qs)
    identical = same_shape and all(np.array_equal(x, qs[0]) for x in qs)
    same_program = same_shape and all(np.max(np.abs(x - qs[0]), initial=0.0) <= SAME_PROGRAM
                                      for x in qs)
    common = dict(noise_position=cal.noise_position, tolerance_cov=cov,
                  T_instrument_base=cal.T_instrument_base)
    if identical:
        pop = identify_population(model, qs[0], np.array(meas), **common,
                                  **_compliance(drives, qs[0], identify_c))
        delta_hat, comp_hat = pop.delta, pop.compliance
        rms_after = np.asarray(pop.residual_rms_after["position"])
    else:
        # each robot at its own readings (they differ by encoder counts, or more)
        fits = [identify(model, qs[r], meas[r], **common, **_compliance(drives, qs[r], identify_c))
                for r in range(R)]
        delta_hat = np.array([f.delta for f in fits])
        comp_hat = None if fits[0].compliance is None else np.array([f.compliance for f in fits])
        rms_after = np.array([f.residual_rms_after["position"] for f in fits])
    groups = [np.mean(qs, axis=0)] if same_program else qs
    ests, mus, Ss, Ms = [], [], [], []
    for qg in groups:
        kw = _compliance(drives, qg, identify_c)
        est = linear_estimator(model, qg, noise_position=cal.noise_position, tolerance_cov=cov,
                               scale_length=None, **kw)
        M = est.geometric_gain
        Eg = est.E[:est.n_params]
        # What the design's own drives make the identification read even on a
        # perfect robot (compliance it does not model exactly, or not at all) is
        # an offset of every robot's δ̂, not production's: take it from the
        # nominal robot, simulated without errors or noise.
        bias = _drive_bias(model, drives, qg, common, kw)
        ests.append(est)
        Ms.append(M)
        mus.append(M @ mean_u + bias)
        Ss.append(M @ cov @ M.T + Eg @ Eg.T)
    est, M = ests[0], np.mean(Ms, axis=0)
    lam, U = np.linalg.eigh(np.mean(Ss, axis=0))
    keep = lam > _RANK_RTOL * max(lam[-1], 1e-300)
    lam, U = lam[keep][::-1], U[:, keep][:, ::-1]
    k = int(lam.size)
    if k == 0:
        raise ValueError("the measurements identify nothing the tolerances move")
    C = tol.coefficient_matrix @ G.T                           # inputs → the measured chain's δ'
    foot = (C * tol.input_sigma[:, None])                      # one σ of each input, in δ'
    if same_program:
        mu = mus[0]
        z = ((delta_hat - mu) @ U) / np.sqrt(lam)             # (R, k)
        # Each input's footprint in z: one σ of input j moves z by a_j.
        a = (foot @ M.T @ U) / np.sqrt(lam)                   # (n_inputs, k)
    else:
        z, a = np.empty((R, k)), np.zeros((foot.shape[0], k))
        for r in range(R):
            L = np.linalg.cholesky(U.T @ Ss[r] @ U)
            z[r] = np.linalg.solve(L, U.T @ (delta_hat[r] - mus[r]))
            a += np.linalg.solve(L, U.T @ Ms[r] @ foot.T).T / R
    d2 = np.sum(z * z, axis=1)
    zbar = z.mean(axis=0)
    na = np.sum(a * a, axis=1)
    # An identified instrument pose is taken up by the base errors (the same
    # for every robot): the centre is then judged away from what they span.
    P_centre = np.eye(k)
    k_centre = k
    if not cal.instrument_known:
        base = np.array([np.r_[M[:, :6].T @ U][i] / np.sqrt(lam) for i in range(6)])
        Ub, sb, _ = np.linalg.svd(base.T, full_matrices=False)
        Ub = Ub[:, sb > 1e-9 * max(sb.max(), 1e-300)]
        P_centre = np.eye(k) - Ub @ Ub.T
        k_centre = k - Ub.shape[1]
    zc = P_centre @ zbar
    t_mean = float(R * zc @ zc)
    t_spread = float(np.sum((z - zbar) ** 2))
    dof_spread = (R - 1) * k
    mean_test = {"chi2": t_mean, "dof": k_centre, "p": float(chi2.sf(t_mean, k_centre))
                 if k_centre else 1.0,
                 "reading": "R·|z̄|² ~ χ²_k if the robots are centred as the design assumes"
                            + ("" if cal.instrument_known else
                               " (less what the base errors span: the instrument pose is "
                               "identified with them)")}
    p_wide = float(chi2.sf(t_spread, dof_spread))
    p_narrow = float(chi2.cdf(t_spread, dof_spread))
    spread_test = {"chi2": t_spread, "dof": dof_spread, "p": min(1.0, 2 * min(p_wide, p_narrow)),
                   "ratio": t_spread / dof_spread,
                   "reading": "Σ|z − z̄|² ~ χ²_(R−1)k if they spread as the tolerances say "
                              "(ratio > 1: wider)"}
    names = list(model.param_names)
    scale = est.D[:est.n_params]                              # angles as lengths (× L)
    to_delta = U * np.sqrt(lam)                               # z-direction → δ-direction
    words = lambda v: _describe_direction(_unit(v * scale), names)
    def most_like(v, shift=None):
        """Inputs whose footprint lines up best with the z-direction v."""
        cos2 = np.where(na > 0, (a @ v) ** 2 / np.maximum(na, 1e-300) / max(v @ v, 1e-300), 0.0)
        out = []
        for j in np.argsort(-cos2)[:3]:
            row = {"input": tol.inputs[j].name, "cos2": float(cos2[j])}
            if shift is not None and na[j] > 0:
                unit, conv = ("mm", 1e3) if tol.inputs[j].kind == "length" else \
                    ("arcsec", 180 / np.pi * 3600)
                row["shift"] = float((a[j] @ shift) / na[j] * tol.inputs[j].sigma * conv)
                row["unit"] = unit
            out.append(row)
        return out
    directions = []
    if R > k:
        Sz = np.cov(z, rowvar=False).reshape(k, k)
        w, V = np.linalg.eigh(Sz)
        # the largest eigenvalue of a sample covariance exceeds 1 by chance:
        # about (1 + √(k/(R−1)))² for R robots (Marchenko–Pastur edge)
        edge = (1.0 + np.sqrt(k / (R - 1))) ** 2
        for i in np.argsort(-w)[:3]:
            directions.append({"variance_ratio": float(w[i]), "chance_edge": float(edge),
                               "components": words(to_delta @ V[:, i]),
                               "most_like": most_like(V[:, i])})
    shift = float(np.sqrt(zbar @ zbar))
    mean_shift = {"sigma_of_mean": float(shift * np.sqrt(R)), "per_robot_sigma": shift,
                  "components": words(to_delta @ zbar) if shift > 0 else "",
                  "most_like": most_like(zbar, zbar) if shift > 0 else []}
    inputs, groups = _per_input(tol, a, na, z, zbar, R, P_centre)
    attribution = _attribute(tol, a, na, z, zbar, R, groups) if R > 2 else []
    notes = []
    if groups:
        notes.append("indistinguishable by these measurements (their footprints coincide): "
                     + "; ".join(" ≡ ".join(g) for g in groups))
    if not cal.instrument_known:
        notes.append("the instrument pose is identified (known: false): the base errors "
                     "absorb it, so their centre is not judged")
    if u is not None:
        notes.append(f"measured at the used tool {u.name!r}: identified on the chain whose tool "
                     f"is {u.name}, its mount inputs (tools.{u.name}.*) judged with the "
                     f"tolerances; the directions' tool.* are that chain's tool transform, the "
                     f"robots' identified errors the chain's own (its tool transform carrying "
                     f"the mount), their accuracy judged at {u.name}")
    if R <= k:
        notes.append(f"{R} robots for {k} directions: too few for the widest directions "
                     f"(the tests still hold)")
    if not same_program:
        notes.append("robots measured at their own configurations: each robot's estimator is "
                     "linearised at its own, each robot whitened by its own expected covariance "
                     "(in the directions of the robots' average), the inputs' footprints "
                     "averaged over the robots")
    if drives is not None and drives.drives and not identify_c:
        notes.append("the design has compliant drives whose compliance is not identified: "
                     "their deflection is read as geometry and can look like a spread")
    notes.append("encoder quantisation is not in the expected spread (it widens it slightly)")
    acc = _accuracy(design, poses, delta_hat, u) if poses is not None else None
    settings = {"measurements": [int(x.shape[0]) for x in qs] if not same_shape
                else int(qs[0].shape[0]),
                "own_readings": not identical, "own_configurations": not same_program,
                "noise_position_mm": cal.noise_position * 1e3,
                "identify_compliance": bool(identify_c and drives is not None and drives.drives), "robot_alpha": ROBOT_ALPHA,
                "population_alpha": POPULATION_ALPHA, "identifiable": est.rank,
                "band_factor_interval": {"level": BAND_LEVEL, "method": BAND_INTERVAL_METHOD},
                "offset_interval": {"level": BAND_LEVEL, "method": (
                    "Student-t interval of the robots' mean along the input's footprint, "
                    "(mean ± t_(R−1)·s/√R) / |a_j|, in σ of the input (offset_sigma_ci) and in "
                    "its unit (offset_ci); judged without the instrument-pose projection of the "
                    "centre test")},
                "fitted": est.fitted,
                "measured_point": "robot.tool" if u is None else f"tools.{u.name}"}
    # each robot reported in the chain's own errors (J: the map at its estimate)
    from .single import chain_map
    maps = [chain_map(design.model, u, np.r_[delta_hat[r], [] if comp_hat is None
                                             else comp_hat[r]]) for r in range(R)]
    if identical:
        ref = identify(model, qs[0], meas[0], **common, **_compliance(drives, qs[0], identify_c))
        E = ests[0].E
        std = [np.sqrt(np.sum((J @ E) ** 2, axis=1)) for _, J in maps]
        status = [_status(ref, _fitted_basis(ref), None if u is None else maps[0][1])] * R
        names = ref.names
    else:
        std = [np.sqrt(np.maximum(np.diag(J @ np.diag(f.param_std ** 2) @ J.T), 0.0))
               if u is not None else f.param_std for f, (_, J) in zip(fits, maps)]
        status = [_status(f, _fitted_basis(f), None if u is None else J)
                  for f, (_, J) in zip(fits, maps)]
        names = fits[0].names
    comp_joints = [model.joint_names[j] for j in
                   _compliance(drives, qs[0], identify_c).get("compliance_joints", [])]
    resid = _residuals(design, model, drives, qs, meas, delta_hat, comp_hat, identify_c)
    n_par = design.model.n_params
    delta_hat = np.array([th[:n_par] for th, _ in maps])    # the chain's own errors
    detail = tuple(_robot_row(rid, names, delta_hat[r],
                              None if comp_hat is None else comp_hat[r], comp_joints, std[r],
                              status[r], rms_after[r], resid[r])
                   for r, rid in enumerate(robot_ids))
    centre = _attribute_centre(tol, a, na, z, zbar, R, groups, P_centre)
    return ProductionCheck(robot_ids, delta_hat, k, d2, mean_test, spread_test,
                           tuple(directions), mean_shift, acc, tuple(notes), settings,
                           tuple(inputs), tuple(attribution), detail, tuple(centre))


def _per_robot(q, measured_positions):
    """(list of (m_r, n) readings, list of (m_r, 3) points), one per robot."""
    if isinstance(measured_positions, (list, tuple)):
        meas = [np.asarray(x, dtype=float) for x in measured_positions]
    else:
        arr = np.asarray(measured_positions, dtype=float)
        if arr.ndim != 3 or arr.shape[-1] != 3:
            raise ValueError(f"measured_positions must have shape (robots, m, 3), got {arr.shape}")
        meas = list(arr)
    if isinstance(q, (list, tuple)):
        qs = [np.asarray(x, dtype=float) for x in q]
    else:
        q = np.asarray(q, dtype=float)
        qs = [q] * len(meas) if q.ndim == 2 else list(q)
    if len(qs) != len(meas):
        raise ValueError(f"{len(qs)} robots' readings for {len(meas)} robots' measurements")
    for r, (qr, pr) in enumerate(zip(qs, meas)):
        if qr.ndim != 2 or pr.shape != (qr.shape[0], 3):
            raise ValueError(f"robot {r}: measured_positions must have shape "
                             f"({qr.shape[0] if qr.ndim == 2 else 'm'}, 3), got {pr.shape}")
    return qs, meas


def _residuals(design, model, drives, qs, meas, delta_hat, comp_hat, identify_c):
    """Per robot, |measured − identified model| at each of its configurations
    [m] (model: the measured chain, delta_hat its errors)."""
    from .identify import tool_poses
    T = design.calibration.T_instrument_base
    out = []
    for r, (q, p) in enumerate(zip(qs, meas)):
        q_eff = np.array(q, dtype=float)
        kw = _compliance(drives, q, identify_c)
        if comp_hat is not None and kw:
            q_eff[:, kw["compliance_joints"]] -= comp_hat[r] * kw["compliance_torques"]
        pred = tool_poses(model, q_eff, delta_hat[r])[1].reshape(-1, 3)
        out.append(np.linalg.norm(p - (pred @ T[:3, :3].T + T[:3, 3]), axis=-1))
    return out


def _robot_row(rid, names, delta, comp, joints, std, status, rms, resid):
    from .single import _param_row
    theta = np.r_[delta, [] if comp is None else comp]
    n = len(delta)
    return {"robot": str(rid),
            "identified": [_param_row(nm, v, s, st) for nm, v, s, st
                           in zip(names[:n], theta[:n], std[:n], status[:n])],
            "identified_compliance": [{"joint": j, "value": float(c), "std": float(s),
                                       "unit": "rad/(N*m)"}
                                      for j, c, s in zip(joints, theta[n:], std[n:])],
            "residual_rms_mm": float(rms * 1e3),
            "residuals_mm": [float(v * 1e3) for v in resid]}


def _one_per_footprint(tol, na, groups) -> list:
    """The inputs the measurements see (a nonzero footprint), one of each
    group of indistinguishable inputs: what an attribution may name."""
    twins = {name for g in groups for name in g[1:]}
    return [j for j in range(len(tol.inputs)) if na[j] > 1e-12
            and tol.inputs[j].name not in twins]


def _attribute_centre(tol, a, na, z, zbar, R, groups, P_centre, max_inputs=5):
    """Which offset inputs explain the centre, one at a time: the most
    significant input along its own footprint (a t-test against the robots'
    own spread there, so a band built wider does not pass for an offset) is
    given the offset the robots show there, its part is taken out of the
    mean, and the others are judged again — so inputs that were off only
    through overlap drop out."""
    from scipy.stats import t as t_dist
    if R < 3:
        return []
    Sobs = (z - zbar).T @ (z - zbar) / (R - 1)
    judged = _one_per_footprint(tol, na, groups)
    alpha = POPULATION_ALPHA / max(len(judged), 1)
    left = zbar.copy()
    out, chosen = [], set()
    for _ in range(max_inputs):
        best = None
        for j in judged:
            if j in chosen:
                continue
            uc = P_centre @ a[j]
            nc = float(np.sqrt(uc @ uc))
            if nc < 1e-6:
                continue
            sd = float(np.sqrt(max(uc @ Sobs @ uc, 1e-300))) / nc
            t = float(np.sqrt(R) * (uc @ left) / nc / sd)
            p = float(2 * t_dist.sf(abs(t), R - 1))
            if p < alpha and (best is None or p < best[1]):
                best = (j, p, float((uc @ left) / (nc * nc)))
        if best is None:
            break
        j, p, x = best                      # the offset, in σ of input j
        left = left - x * a[j]
        chosen.add(j)
        inp = tol.inputs[j]
        unit, conv = ("mm", 1e3) if inp.kind == "length" else ("arcsec", 180 / np.pi * 3600)
        out.append({"input": inp.name, "tolerance": inp.text, "offset": float(x * inp.sigma * conv),
                    "offset_unit": unit, "offset_si": float(x * inp.sigma), "p": p})
    return out


def _per_input(tol, a, na, z, zbar, R, P_centre):
    """For each input j, the robots along its own footprint u_j = a_j/|a_j|:
    their variance there (1 if production holds; 1 + (f² − 1)·|a_j|² if
    input j's band were f times wider, which gives f) and their centre (the
    offset of input j that explains it). p-values two-sided; an input is off
    when one is below POPULATION_ALPHA / (number of distinct footprints)."""
    judged = [j for j in range(len(tol.inputs)) if na[j] > 1e-12]
    unit = {j: a[j] / np.sqrt(na[j]) for j in judged}
    groups, seen = [], set()
    for j in judged:
        twins = [i for i in judged if i != j and abs(a[i] @ unit[j]) / np.sqrt(na[i]) > 0.999]
        if twins and tol.inputs[j].name not in seen:
            groups.append([tol.inputs[j].name] + [tol.inputs[i].name for i in twins])
            seen.update(groups[-1])
    # inputs with one footprint are one test: Bonferroni over the distinct ones
    distinct = len(judged) - sum(len(g) - 1 for g in groups)
    alpha = POPULATION_ALPHA / max(distinct, 1)
    rows = []
    zc = z - zbar
    for j in judged:
        u = a[j] / np.sqrt(na[j])
        var = float(np.sum((zc @ u) ** 2) / (R - 1))
        p_var = float(min(1.0, 2 * min(chi2.sf(var * (R - 1), R - 1), chi2.cdf(var * (R - 1), R - 1))))
        uc = P_centre @ u
        centred = float(np.sqrt(uc @ uc))
        if centred > 1e-6:
            t = float(np.sqrt(R) * (uc @ zbar) / centred)
            p_mean = float(chi2.sf(t * t, 1))           # two-sided normal
        else:
            t, p_mean = 0.0, 1.0                 # absorbed by the instrument pose
        inp = tol.inputs[j]
        unit, conv = ("mm", 1e3) if inp.kind == "length" else ("arcsec", 180 / np.pi * 3600)
        # the band factor is resolvable only where the input is a fair part
        # of the spread along its own footprint
        f = float(np.sqrt(max(1.0 + (var - 1.0) / na[j], 0.0))) if na[j] >= 0.1 else None
        ci = list(band_factor_interval(var, na[j], R)) if f is not None else None
        # the centre along the footprint in σ of the input, with its interval
        m = float(u @ zbar)
        off_sigma_ci = [float(v) for v in offset_interval(m, var, na[j], R)]
        rows.append({"input": inp.name, "tolerance": inp.text, "footprint": float(np.sqrt(na[j])),
                     "variance_ratio": var, "band_factor": f, "band_factor_ci": ci,
                     "p_spread": p_var,
                     "offset": float((u @ zbar) / np.sqrt(na[j]) * inp.sigma * conv),
                     "offset_ci": [v * inp.sigma * conv for v in off_sigma_ci],
                     "offset_sigma": float(m / np.sqrt(na[j])), "offset_sigma_ci": off_sigma_ci,
                     "offset_unit": unit, "p_centre": p_mean,
                     "off": bool(p_var < alpha or p_mean < alpha)})
    return rows, groups


def judged_inputs(design, u):
    """(ToleranceSet, G): the inputs the as-built check judges and the map
    of their parameters onto the measured chain's errors, δ' = G·δ_all.
    At robot.tool (u None) the design's tolerances and the identity; at a
    used tool u also u's mount inputs, over the chain's parameters then
    tools.u.* (G = [M | S]: M = ∂δ'/∂δ, S puts δ_u on the last six)."""
    from tolerance.tolerances import ToleranceSet
    from tolerance.tools import measured_map
    tol = design.tolerances
    n = design.model.n_params
    if u is None:
        return tol, np.eye(n)
    ms = design.tool_mounts
    prefix = f"tools.{u.name}."
    params = tuple(p for p in ms.param_names if p.startswith(prefix))
    mounts = tuple(i for i in ms.inputs if i.name.startswith(prefix))
    G = np.zeros((n, n + 6))
    G[:, :n] = measured_map(n, u)
    G[-6:, n:] = np.eye(6)
    return ToleranceSet(tuple(tol.inputs) + mounts, tuple(tol.param_names) + params), G


def _drive_model(design):
    """The design's drives and bearing under its nominal masses, or None."""
    from tolerance.drives import compliance_model, gravity_model
    if not design.drives and design.base_bearing is None:
        return None
    return compliance_model(design, gravity_model(design))


def _drive_bias(model, drives, q, common, kw):
    """δ̂ of the nominal robot (no errors, nominal masses, no noise, exact
    encoders) measured with the design's drives on the measured chain
    `model`: zero without drives."""
    from .simulate import simulate_measurements
    if drives is None or drives.is_rigid:
        return np.zeros(model.n_params)
    meas = simulate_measurements(model, np.zeros(model.n_params), q,
                                 compliance=drives, T_instrument_base=common["T_instrument_base"])
    return identify(model, q, meas.positions, **common, **kw).delta


def _attribute(tol, a, na, z, zbar, R, groups, max_inputs=5):
    """Which wider bands explain the spread, one at a time: the most
    significant input along its own footprint is given the band factor f
    the robots show there, the expected covariance of z becomes
    I + Σ (f² − 1)·a_j·a_jᵀ, and the others are judged again against it —
    so inputs that were off only because their footprints overlap a wider
    one drop out. Stops when none is off (same Bonferroni level)."""
    judged = _one_per_footprint(tol, na, groups)
    alpha = POPULATION_ALPHA / max(len(judged), 1)
    k = z.shape[1]
    Sobs = (z - zbar).T @ (z - zbar) / (R - 1)
    C = np.eye(k)
    out, chosen = [], set()
    for _ in range(max_inputs):
        best = None
        for j in judged:
            if j in chosen:
                continue
            u = a[j] / np.sqrt(na[j])
            e, v = float(u @ C @ u), float(u @ Sobs @ u)
            p = float(chi2.sf(v * (R - 1) / e, R - 1))               # wider than expected
            if p < alpha and (best is None or p < best[1]):
                best = (j, p, v, e)
        if best is None:
            break
        j, p, v, e = best
        f2 = max(1.0 + (v - e) / na[j], 1.0)
        C = C + (f2 - 1.0) * np.outer(a[j], a[j])
        chosen.add(j)
        group = next((g for g in groups if g[0] == tol.inputs[j].name), [tol.inputs[j].name])
        out.append({"input": tol.inputs[j].name, "tolerance": tol.inputs[j].text,
                    "band_factor": float(np.sqrt(f2)),
                    "band_factor_ci": list(band_factor_interval(v, na[j], R, expected=e)), "p": p,
                    "indistinguishable_from": group[1:]})
    return out


def _unit(v):
    """v scaled so that its largest component is ±1 (for words)."""
    big = np.max(np.abs(v))
    return v / big if big > 0 else v


def _compliance(drives, q, identify):
    """identify's compliance arguments: the drives' torques at q (nominal masses)."""
    if not identify or drives is None or not drives.drives:
        return {}
    joints = sorted(drives.drives)
    tau = drives.gravity.torques(np.asarray(q, dtype=float))[:, joints]
    return dict(compliance_torques=tau, compliance_joints=np.array(joints))


def _accuracy(design, poses, delta_hat, u=None) -> dict:
    """Geometric accuracy over the workspace of the identified robots and of
    the design's robots (same poses, metric as the spec), in mm; measured at
    a used tool u, at u (delta_hat the measured chain's errors; the design's
    robots with u's mount)."""
    from tolerance.propagate import propagate, robot_metric, robot_deltas
    model, spec = design.model, design.spec
    samples = max(2000, 10 * len(delta_hat))
    if u is None:
        p0 = model.tool_position(poses)
        built = robot_metric(np.linalg.norm(model.positions(poses, delta_hat) - p0, axis=-1),
                             spec.metric)
        ref = propagate(model, design.tolerances, poses, samples=samples,
                        seed=design.analysis.seed, metric=spec.metric,
                        accuracy=spec.accuracy).metric_per_robot
    else:
        from tolerance.tools import mount_deltas, mount_of, tool_deltas, tool_model
        chain = tool_model(model, u)
        p0 = chain.tool_position(poses)
        at_u = lambda d: robot_metric(np.linalg.norm(chain.positions(poses, d) - p0, axis=-1),
                                      spec.metric)
        built = at_u(delta_hat)
        seed = design.analysis.seed
        ref = np.concatenate([at_u(tool_deltas(
            robot_deltas(design.tolerances, seed, a, min(samples, a + 500)), u,
            mount_of(mount_deltas(design.tool_mounts, seed=seed, start=a,
                                  stop=min(samples, a + 500)), u)))
            for a in range(0, samples, 500)])
    q = lambda a, p: float(np.quantile(a, p) * 1e3)
    return {"metric": spec.metric, "geometry_only": True,
            "as_built": {"mean_mm": float(built.mean() * 1e3), "p95_mm": q(built, 0.95),
                         "max_mm": float(built.max() * 1e3)},
            "design": {"mean_mm": float(ref.mean() * 1e3), "p95_mm": q(ref, 0.95),
                       "p99_73_mm": q(ref, 0.9973)},
            "ks_p": float(ks_2samp(built, ref).pvalue),
            "reading": "the identified robots' errors over the workspace against the design's "
                       "Monte Carlo; the estimate's noise widens the as-built side a little"}

