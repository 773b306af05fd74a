"""One real robot calibrated from its own measurements: the identification
of the simulated calibration (`identify`, compliance when the design
identifies it, an unknown instrument pose absorbed by the base errors),
its residuals, outlying measurements, and its accuracy on held-out
measurements or by k-fold cross-validation.

Outliers (the rule). Rows are whitened by the instrument σ and taken in the
mounting frame; B is the scaled stack at the estimate restricted to the
fitted subspace, H = B(BᵀB)⁻¹Bᵀ its hat matrix, e the whitened residuals,
N − p their degrees of freedom. Configuration k (its r_k = 3 or 6 rows) has
the externally studentised statistic

    T_k = e_kᵀ (I − H_kk)⁻¹ e_k / (r_k · s²_(k)),
    s²_(k) = (|e|² − e_kᵀ (I − H_kk)⁻¹ e_k) / (N − p − r_k),

F(r_k, N − p − r_k)-distributed if the measurement is like the others; it is
an outlier when its p-value is below OUTLIER_ALPHA / m (Bonferroni over the
m configurations). `drop_outliers` leaves all of them out at once and
identifies again (once: the rule is not iterated).

Measured at a used tool u (`calibration.tool`), the measurements are of
the chain whose tool is u (`tolerance.tools.tool_model`): identified there,
with the prior Σ' = M·Σ·Mᵀ + Σ_u (u's mount band on the last six), residuals,
outliers and validation on that chain; the estimate is then mapped back to
the chain's own tool transform, E(δ̂_n) = T_rel·E(δ̂'_n)·T_rel⁻¹ (u's mount
error read into it, as the measurements cannot tell the two apart), its
covariance and status through the map's Jacobian at the estimate.

Validation: the held-out measurements' residuals against the calibrated
model — the instrument's noise included, as a user with a tracker sees
them — or, without a held-out file, k-fold cross-validation: configuration
i is in fold i mod k, each fold predicted by the identification from the
others. Lengths in m inside; `to_dict` speaks mm.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy.stats import f as f_dist

from tolerance.propagate import robot_metric
from tolerance.transforms import rotation_log

from .identify import generic_identifiable_count, identify, scaled_stack, tool_poses
from .studies import Simulator

OUTLIER_ALPHA = 0.01         # family-wise: Bonferroni over the configurations
FOLDS = 5
_FIT_RTOL = 1e-6             # a parameter's share of the fitted subspace that counts as "all"


@dataclass(frozen=True, eq=False)
class RobotCalibration:
    """Result of :func:`calibrate_robot` (SI).

    delta : (n_params,) [rad, m]; compliance : (k,) [rad/(N·m), m/N] or None;
    names : all unknowns; covariance : (N, N) of the estimate under the
    stated noise [SI²]; status : per unknown (`alone`, `in_combination`,
    `not_identified`, `weak`); residuals : (m, 3) measured − calibrated
    model, instrument frame [m], for the rows used; outliers : dicts.
    """
    delta: np.ndarray
    compliance: Optional[np.ndarray]
    compliance_joints: tuple
    names: tuple
    covariance: np.ndarray
    status: tuple
    combinations: tuple
    residuals: np.ndarray
    residuals_before: np.ndarray
    outliers: tuple
    validation: dict
    identification: object = field(repr=False)
    settings: dict = field(default_factory=dict)
    notes: tuple = ()

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))

    @property
    def theta(self) -> np.ndarray:
        """All unknowns [δ, c] in SI (δ the chain's own errors)."""
        return np.r_[self.delta, [] if self.compliance is None else self.compliance]

    def to_dict(self, spec=None) -> dict:
        out = {"kind": "measured-robot",
               "identified": [_param_row(nm, v, s, st) for nm, v, s, st
                              in zip(self.names, self.theta, self.std, self.status)],
               "combinations": list(self.combinations),
               "covariance": {"names": list(self.names),
                              "units": [_unit(nm)[0] for nm in self.names],
                              "matrix": (self.covariance * np.outer(*[[_unit(nm)[1]
                                                                       for nm in self.names]] * 2)
                                         ).tolist(),
                              "reading": "of the estimate under the stated instrument noise, "
                                         "in the units listed (mm, deg, rad/(N·m))"},
               "identified_compliance": [
                   {"joint": j, "value": float(c), "std": float(s), "unit": "rad/(N*m)",
                    "stiffness_N_m_per_rad": float(1.0 / c) if c > 0 else None}
                   for j, c, s in zip(self.compliance_joints,
                                      [] if self.compliance is None else self.compliance,
                                      self.std[len(self.delta):])],
               "residual_rms_mm": _rms_mm(self.residuals),
               "residual_rms_before_mm": _rms_mm(self.residuals_before),
               # |measured − calibrated| per configuration used, in the file's order (the report)
               "residuals_mm": np.round(np.linalg.norm(self.residuals, axis=-1) * 1e3, 6).tolist(),
               "parameters_total": int(len(self.delta)),
               "parameters_identifiable": int(self.identification.n_identifiable),
               "parameters_fitted": int(self.identification.n_fitted),
               "condition_number": float(self.identification.condition_number),
               "converged": bool(self.identification.success),
               "message": self.identification.message,
               "validation": dict(self.validation),
               "outliers": [dict(o) for o in self.outliers],
               "outlier_rule": (f"externally studentised residual of each configuration, "
                                f"F(r, N−p−r); outlier when p < {OUTLIER_ALPHA}/m "
                                f"(Bonferroni over the m configurations)"),
               "settings": dict(self.settings), "notes": list(self.notes)}
        if spec is not None and spec.after_calibration is not None:
            fig = self.validation[f"{spec.metric}_mm"]
            out["validation"]["spec_mm"] = spec.after_calibration * 1e3
            spec_mm = spec.after_calibration * 1e3
            met = bool(fig <= spec_mm)
            ci = self.validation.get("metric_ci_mm")
            # with an interval the verdict is shown only where the interval clears the spec
            verdict = ("met" if met else "not_met") if ci is None else \
                "met" if ci[1] <= spec_mm else "not_met" if ci[0] > spec_mm else "not_shown"
            out["validation"].update(spec_met=met, verdict=verdict)
        return out


def _param_row(name, value, std, status):
    unit, conv = _unit(name)
    return {"name": name, "value": float(value * conv), "unit": unit, "std": float(std * conv),
            "status": status}


def _unit(name):
    kind = name.rsplit(".", 1)[-1]
    if kind in ("dalpha", "dbeta", "dgamma"):
        return "deg", 180.0 / np.pi
    if kind in ("da", "db", "dc"):
        return "mm", 1e3
    return "rad/(N*m)", 1.0


def _rms_mm(res):
    return float(np.sqrt(np.mean(np.sum(res * res, axis=-1))) * 1e3) if len(res) else 0.0


def _metric_interval(norms, metric):
    """95 % interval of the metric over the configurations measured, as an
    estimate of the robot's over its workspace [m]: the mean square as a
    scaled χ² (rms), distribution-free order statistics (p95); None
    for max — the largest residual seen is not an estimate with an interval."""
    n = norms.size
    if metric == "rms" and n > 1:
        # the mean square as a scaled χ² with Satterthwaite's degrees of freedom
        # (3n for isotropic normal residuals): skewed as a mean of squares is
        from scipy.stats import chi2 as chi2_dist
        sq = norms ** 2
        ms, var = float(sq.mean()), float(sq.var(ddof=1))
        nu = 2.0 * n * ms * ms / max(var, 1e-300)
        return (float(np.sqrt(ms * nu / chi2_dist.ppf(0.975, nu))),
                float(np.sqrt(ms * nu / chi2_dist.ppf(0.025, nu))))
    if metric == "p95" and n >= 20:
        from scipy.stats import binom
        s = np.sort(norms)
        lo, hi = int(binom.ppf(0.025, n, 0.95)), int(binom.ppf(0.975, n, 0.95))
        return float(s[max(lo - 1, 0)]), float(s[min(hi, n - 1)])
    return None


def _figures(norms, metric) -> dict:
    ci = _metric_interval(norms, metric)
    return {"mean_mm": float(norms.mean() * 1e3), "rms_mm": float(np.sqrt(np.mean(norms ** 2)) * 1e3),
            "max_mm": float(norms.max() * 1e3),
            "p95_mm": float(np.percentile(norms, 95) * 1e3), "metric": metric,
            "metric_mm": float(robot_metric(norms[None], metric)[0] * 1e3),
            "metric_ci_mm": None if ci is None else [ci[0] * 1e3, ci[1] * 1e3],
            "configurations": int(norms.size)}


class _Fit:
    """One identification of one robot and its predictions."""

    def __init__(self, sim: Simulator, q, positions, rotations):
        cal = sim.cal
        self.sim, self.q = sim, q
        self.case = sim.base_case()
        self.pose = cal.measure == "pose" and rotations is not None
        self.kw = sim.compliance_arguments(self.case, q)
        # the measured chain (robot.tool, or the used tool measured at) and its prior
        self.res = identify(sim.chain, q, positions,
                            measured_rotations=rotations if self.pose else None,
                            noise_position=cal.noise_position,
                            noise_orientation=cal.noise_orientation if self.pose else None,
                            tolerance_cov=sim.identify_cov(),
                            T_instrument_base=cal.T_instrument_base, **self.kw)

    def predict(self, q):
        """Measured-point poses of the calibrated model at readings q, in the mounting frame."""
        q_eff = np.array(q, dtype=float)
        c = self.res.compliance
        if c is not None:
            tau = self.sim.compliance_arguments(self.case, q_eff)["compliance_torques"]
            q_eff[:, self.kw["compliance_joints"]] -= c * tau
        R, p = tool_poses(self.sim.chain, q_eff, self.res.delta)
        return R.reshape(-1, 3, 3), p.reshape(-1, 3)


def _to_base(cal, positions, rotations):
    T = np.linalg.inv(cal.T_instrument_base)
    p = positions @ T[:3, :3].T + T[:3, 3]
    R = None if rotations is None else T[:3, :3] @ rotations
    return p, R


def _residual_rows(fit, p_base, R_base, w):
    """Whitened residual rows (m·r,) in the mounting frame, and position residuals (m, 3)."""
    R_pred, p_pred = fit.predict(fit.q)
    dp = p_base - p_pred
    if fit.pose:
        dw = rotation_log(R_base @ np.swapaxes(R_pred, -1, -2))
        rows = np.concatenate([dp, dw], axis=1) * w
    else:
        rows = dp * w
    return rows.reshape(-1), dp


def _fitted_basis(res):
    """The subspace actually fitted: the identifiable one less its weak directions."""
    V = res.identifiable_basis
    W = [w.vector for w in res.weak_directions if w.at_nominal]
    if not W:
        return V
    W = np.array(W).T
    P = V - W @ (W.T @ V)
    U, s, _ = np.linalg.svd(P, full_matrices=False)
    return U[:, s > 0.5]


def _covariance(fit, Vf):
    """Covariance of θ and the hat matrix's diagonal blocks, from the scaled
    stack at the estimate (under the stated noise)."""
    cal = fit.sim.cal
    st = scaled_stack(fit.sim.chain, fit.q, fit.res.delta, measure="pose" if fit.pose else "position",
                      noise_position=cal.noise_position,
                      noise_orientation=cal.noise_orientation if fit.pose else None,
                      compliance=fit.res.compliance, **fit.kw)
    D = st.column_scale
    if Vf.shape[1] == 0:
        return np.zeros((D.size, D.size)), None, st.row_weight
    B = st.A @ Vf
    Q, R = np.linalg.qr(B)
    G = Vf @ np.linalg.inv(R)                 # Cov_x = G Gᵀ
    cov = (G @ G.T) / np.outer(D, D)
    return cov, Q, st.row_weight


def _status(res, Vf, J=None):
    """Per unknown: how much of its unit vector (scaled) the fitted and the
    weak subspaces hold; J (N, N): the unknowns reported are J·θ (the
    measured chain's mapped back), the subspaces mapped with them."""
    V = res.identifiable_basis
    weak = np.array([w.vector for w in res.weak_directions]).T if res.weak_directions \
        else np.zeros((V.shape[0], 0))
    if J is not None:
        D = res.column_scale
        Jx = (D[:, None] * J) / D[None, :]             # the map in scaled coordinates
        Vf, weak = _span(Jx @ Vf), _span(Jx @ weak)
    out = []
    for k in range(V.shape[0]):
        f_fit = float(np.sum(Vf[k] ** 2))
        f_weak = float(np.sum(weak[k] ** 2)) if weak.size else 0.0
        if f_fit > 1.0 - _FIT_RTOL:
            out.append("alone")
        elif f_fit < 1e-9:
            out.append("weak" if f_weak > 1e-9 else "not_identified")
        else:
            out.append("weak" if f_weak > f_fit else "in_combination")
    return tuple(out)


def _span(B):
    """An orthonormal basis of B's columns."""
    if B.shape[1] == 0:
        return B
    U, s, _ = np.linalg.svd(B, full_matrices=False)
    return U[:, s > 1e-12 * max(float(s[0]), 1e-300)]


def chain_map(model, u, theta) -> tuple:
    """(θ of the chain's own errors, J = ∂θ/∂θ' at the estimate) of an
    estimate θ' (n_unknowns,) on the chain measured at used tool u (None:
    robot.tool, θ itself and the identity): the last six of δ through
    E(δ̂_n) = T_rel·E(δ̂'_n)·T_rel⁻¹, the rest as they are; J's 6×6 block by
    central differences (step 1e-7)."""
    from tolerance.tools import from_tool_deltas
    theta = np.asarray(theta, dtype=float)
    J = np.eye(theta.size)
    if u is None:
        return theta, J
    n = model.n_params
    out = theta.copy()
    out[:n] = from_tool_deltas(theta[None, :n], u)[0]
    h = 1e-7
    steps = np.zeros((6, n))
    steps[:, -6:] = np.eye(6) * h
    plus = from_tool_deltas(theta[None, :n] + steps, u)[:, -6:]
    minus = from_tool_deltas(theta[None, :n] - steps, u)[:, -6:]
    J[n - 6:n, n - 6:n] = ((plus - minus) / (2 * h)).T
    return out, J


def _outliers(res_rows, Q, rows_per, n_fit, lines):
    m = res_rows.size // rows_per
    dof = res_rows.size - n_fit
    if Q is None or dof - rows_per < 1:
        return []
    e = res_rows.reshape(m, rows_per)
    Qk = Q.reshape(m, rows_per, -1)
    rss = float(res_rows @ res_rows)
    out = []
    for k in range(m):
        Mk = np.eye(rows_per) - Qk[k] @ Qk[k].T
        dk = float(e[k] @ np.linalg.solve(Mk, e[k]))
        s2 = (rss - dk) / (dof - rows_per)
        T = dk / (rows_per * max(s2, 1e-300))
        p = float(f_dist.sf(T, rows_per, dof - rows_per))
        if p < OUTLIER_ALPHA / m:
            out.append({"line": int(lines[k]), "configuration": k + 1, "statistic": float(T),
                        "p": p, "threshold_p": OUTLIER_ALPHA / m})
    return out


def _check_rows(model, m, k_c, rows_per, what):
    need = generic_identifiable_count(model, "pose" if rows_per == 6 else "position") + k_c
    if m * rows_per <= need:
        raise ValueError(f"{what}: {m} configurations give {m * rows_per} measurement rows, "
                         f"fewer than the {need} identifiable unknowns need (and a residual "
                         f"to judge them by)")


def calibrate_robot(design, q, positions, *, rotations=None, lines=None, validation=None,
                    drop_outliers: bool = False, folds: int = FOLDS) -> RobotCalibration:
    """Calibrate one robot from its measurements.

    q : (m, n) joint readings [rad, m]; positions : (m, 3) measured tool points
    in the instrument frame [m]; rotations : (m, 3, 3) or None (used when the
    design measures the pose). lines : (m,) line numbers, for the outliers.
    validation : (q_v, positions_v) held-out measurements, or None for
    `folds`-fold cross-validation.
    """
    if design.calibration is None:
        raise ValueError("the design has no `calibration` section: the instrument, its noise "
                         "and frame are needed to read the measurements")
    q = np.asarray(q, dtype=float)
    positions = np.asarray(positions, dtype=float)
    m = q.shape[0]
    lines = np.arange(1, m + 1) if lines is None else np.asarray(lines)
    sim = Simulator(design)
    cal, model = sim.cal, sim.chain            # the measured chain: its tool is the measured point
    notes = []
    pose = cal.measure == "pose"
    if pose and rotations is None:
        raise ValueError("the design measures the pose (calibration.measure: pose) but the file "
                         "has no orientation columns (phix1, phiy1, phiz1)")
    if not pose and rotations is not None:
        notes.append("orientation columns read but not used: the design measures positions "
                     "(calibration.measure: position)")
        rotations = None
    rows_per = 6 if pose else 3
    k_c = len(sim.compliance_arguments(sim.base_case(), q[:1]).get("compliance_joints", []))
    _check_rows(model, m, k_c, rows_per, "measurements")

    def fit_all(idx):
        f = _Fit(sim, q[idx], positions[idx], None if rotations is None else rotations[idx])
        Vf = _fitted_basis(f.res)
        cov, Q, w = _covariance(f, Vf)
        pb, Rb = _to_base(cal, positions[idx], None if rotations is None else rotations[idx])
        rows, dp = _residual_rows(f, pb, Rb, w)
        return f, Vf, cov, Q, rows, dp

    keep = np.arange(m)
    f, Vf, cov, Q, rows, dp = fit_all(keep)
    outliers = _outliers(rows, Q, rows_per, Vf.shape[1], lines)
    if drop_outliers and outliers:
        drop = {o["configuration"] - 1 for o in outliers}
        keep = np.array([k for k in range(m) if k not in drop])
        _check_rows(model, keep.size, k_c, rows_per, "measurements less the outliers")
        f, Vf, cov, Q, rows, dp = fit_all(keep)
        notes.append(f"{len(drop)} outlying configuration(s) left out (lines "
                     f"{', '.join(str(int(lines[k])) for k in sorted(drop))}); identified "
                     f"again once, without re-testing")
    for o in outliers:
        o["dropped"] = bool(drop_outliers)
    res = f.res
    theta, J = chain_map(sim.model, sim.measured, res.theta)
    n_par = sim.model.n_params
    T_ib = cal.T_instrument_base
    before = _to_base(cal, positions[keep], None)[0] - model.tool_position(q[keep])
    val = _validate(sim, design, f, q[keep], positions[keep],
                    None if rotations is None else rotations[keep], validation, folds)
    if not cal.instrument_known:
        notes.append("the instrument pose is identified (known: false): the base errors absorb "
                     "it, so the base parameters describe the robot in the instrument's frame "
                     "through the design's nominal instrument pose")
    if sim.measured is not None:
        notes.append(f"measured at the used tool {sim.measured.name!r}: identified on the chain "
                     f"whose tool is {sim.measured.name} (its mount band in the prior), the "
                     f"estimate mapped back to the chain's own tool transform, which carries "
                     f"that tool's mount error; the combinations name the measured chain's "
                     f"unknowns (its tool.* the tool transform carried to "
                     f"{sim.measured.name})")
    notes.extend(res.notes)
    settings = {"measurements": int(m), "used": int(keep.size), "measure": cal.measure,
                "noise_position_mm": cal.noise_position * 1e3,
                "identify_compliance": bool(f.kw), "instrument_known": bool(cal.instrument_known),
                "outlier_alpha": OUTLIER_ALPHA, "drop_outliers": bool(drop_outliers),
                "measured_point": "robot.tool" if sim.measured is None
                else f"tools.{sim.measured.name}"}
    joints = tuple(model.joint_names[j] for j in f.kw.get("compliance_joints", []))
    if sim.measured is not None:
        cov = J @ cov @ J.T
    return RobotCalibration(
        delta=theta[:n_par], compliance=res.compliance, compliance_joints=joints,
        names=tuple(res.names), covariance=cov,
        status=_status(res, Vf, None if sim.measured is None else J),
        combinations=tuple(res.unidentifiable),
        residuals=dp @ T_ib[:3, :3].T, residuals_before=before @ T_ib[:3, :3].T,
        outliers=tuple(outliers), validation=val, identification=res, settings=settings,
        notes=tuple(notes))


def _validate(sim, design, fit, q, positions, rotations, validation, folds):
    cal, metric = sim.cal, design.spec.metric
    if validation is not None:
        q_v, p_v = (np.asarray(a, dtype=float) for a in validation)
        pb = _to_base(cal, p_v, None)[0]
        norms = np.linalg.norm(pb - fit.predict(q_v)[1], axis=-1)
        out = _figures(norms, metric)
        out["method"] = "held_out"
        out["before"] = _figures(np.linalg.norm(pb - sim.chain.tool_position(q_v), axis=-1),
                                 metric)
    else:
        m = q.shape[0]
        k = int(min(folds, m))
        norms = np.empty(m)
        rows_per = 6 if fit.pose else 3
        for i in range(k):
            test = np.arange(i, m, k)
            train = np.setdiff1d(np.arange(m), test)
            _check_rows(sim.chain, train.size, len(fit.kw.get("compliance_joints", [])), rows_per,
                        f"cross-validation fold {i + 1} of {k}")
            fi = _Fit(sim, q[train], positions[train],
                      None if rotations is None or not fit.pose else rotations[train])
            pb = _to_base(cal, positions[test], None)[0]
            norms[test] = np.linalg.norm(pb - fi.predict(q[test])[1], axis=-1)
        out = _figures(norms, metric)
        out["method"] = f"{k}-fold cross-validation"
    noise = np.sqrt(3.0) * cal.noise_position
    out["noise_rms_mm"] = float(noise * 1e3)
    # the model's own error, the stated noise taken out of the RMS in quadrature
    out["model_rms_mm"] = float(np.sqrt(max(out["rms_mm"] ** 2 - (noise * 1e3) ** 2, 0.0)))
    out["reading"] = ("measured − calibrated model at configurations the identification did "
                      "not use; the instrument's noise is in these figures (noise_rms_mm: "
                      "√3·σ; model_rms_mm: the RMS with it taken out in quadrature)")
    return out
