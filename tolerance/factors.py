"""What to buy: the error left after calibration split by its source, and
what each thing a manufacturer can change (a stiffer drive, finer encoders, a
better instrument, more measurements …) would make of it — on the same
robots (common random numbers), ranked by the spec's figure at the required
yield.

To first order the identification is linear (`calibration.transfer`'s
`linear_estimator`: θ̂ = E·y, y the whitened measured residual), so a
robot's error at the validation poses after calibration is a sum over its
sources s (tolerances, instrument noise, each compliant drive's deflection,
encoder quantisation, base-bearing tilt, an unknown instrument pose):

    after_r = Σ_s [v_s − P·E·y_s] + n_r

v_s the source's displacement of the tool point at the validation poses, y_s
what it does to the measurements, P the calibrated model's prediction there
(geometric and compliance columns), n_r what the linearisation misses (the
simulated robot's error minus the sum, kept as it is in every variant).
A variant rescales sources (stiffness ×2 halves a drive's deflection exactly
— linear drives, and three-segment drives with K1–K3 scaled and T1, T2 kept —
encoder counts ×4 divide the quantisation by 4, …) or changes the estimator
or the measured poses (measurements ×2, a 6-DoF instrument, …): then only
E, P and the measurement side are recomputed, for the same robots. The top
variants are confirmed by one full simulation each (`Simulator.run`).
Lengths in m inside; `to_dict` speaks mm.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
from typing import Optional

import numpy as np

from .propagate import robot_metric
from .stats import quantile_estimate, verdict

CONFIRM_TOP = 3          # variants confirmed by a full simulation
# Ranking needs the design's population (`calibration.robots`), not the one
# grown until the verdict is decided: robots 0 … R−1 of it, the same robots.


@dataclass(frozen=True)
class Variant:
    """One change a manufacturer can make. scales: source → factor on its
    displacement ('drive:<j>', 'bearing', 'encoder', 'noise'); the other
    fields change the estimator or the measured poses (None: as designed)."""
    factor: str
    change: str
    saving: bool = False
    scales: dict = field(default_factory=dict)
    measurements: Optional[int] = None
    select: Optional[str] = None
    region: Optional[np.ndarray] = None
    measure: Optional[str] = None
    noise_orientation: Optional[float] = None
    identify_compliance: Optional[bool] = None

    @property
    def new_poses(self) -> bool:
        return self.measurements is not None or self.select is not None or \
            self.region is not None


def _joint_jacobian6(model, q):
    """∂(p, ω)/∂q of the tool (P, 6, n) at the nominal, mounting frame."""
    M = model.link_transforms(None)
    J = model.joint_transforms(q)
    T = np.broadcast_to(M[0], q.shape[:-1] + (4, 4))
    axes, origins = [], []
    for i in range(model.n_joints):
        axes.append(T[..., :3, :3] @ model.axes[i])
        origins.append(T[..., :3, 3])
        T = T @ J[..., i, :, :] @ M[i + 1]
    p = T[..., :3, 3]
    out = np.zeros(q.shape[:-1] + (6, model.n_joints))
    for i, (a, o) in enumerate(zip(axes, origins)):
        if model.prismatic[i]:
            out[..., :3, i] = a
        else:
            out[..., :3, i] = np.cross(a, p - o)
            out[..., 3:, i] = a
    return out


def _tilt_effect(tilt, p):
    """Tool displacement (…, 6) of a bearing tilt Rx(t_x)·Ry(t_y) to first order."""
    w = np.zeros(tilt.shape[:-1] + (3,))
    w[..., :2] = tilt
    return np.concatenate([np.cross(w, p), w], axis=-1)


@dataclass(frozen=True)
class _Side:
    """Per robot, what each source does to the tool at one pose set (R, P, 6):
    drives (R, P, 6, k), encoder, bearing, instrument pose; noise draws in
    the base frame at unit σ (R, P, 3) for position and orientation."""
    drives: np.ndarray
    encoder: np.ndarray
    bearing: np.ndarray
    instrument: np.ndarray
    noise_p: np.ndarray
    noise_o: np.ndarray


class FactorStudy:
    """The design's calibrated robots broken into sources once; variants
    recombined from them (module docstring)."""

    def __init__(self, design, prepared, transfer, *, max_robots: Optional[int] = None):
        self.design, self.p, self.transfer = design, prepared, transfer
        sim = prepared.sim
        self.sim, self.case, self.model = sim, prepared.case, design.model
        if max_robots is None:
            max_robots = design.calibration.robots
        self.R = min(prepared.robots, int(max_robots))
        self.q, self.val = prepared.q, prepared.validation
        cm = sim.compliance if self.case.compliance else None
        self.drives = sorted(cm.drives) if cm is not None else []
        self.bearing = cm is not None and cm.bearing_stiffness is not None
        self.res = sim.resolution if self.case.encoder else None
        T_ib = sim.cal.T_instrument_base
        self.D_instr = np.eye(4) if self.case.instrument_known else \
            np.linalg.solve(T_ib, sim.instrument_true())
        self.R_ib = T_ib[:3, :3]
        self.deltas = prepared.main.deltas_true[:self.R]             # (R, n_params)
        self._sides, self._est = {}, {}
        self._validation()

    # -- the two sides -----------------------------------------------------------
    def _validation(self):
        """Validation displacements per source and the linearisation's residual."""
        from .chain import tool_poses
        model, val, R = self.model, self.val, self.R
        J6 = _joint_jacobian6(model, val)
        self.Jq_v = J6[:, :3]                                        # (V, 3, n)
        p0 = model.tool_position(val)
        k = len(self.drives)
        V = val.shape[0]
        drives, enc, bear = np.zeros((R, V, 3, k)), np.zeros((R, V, 3)), np.zeros((R, V, 3))
        truth = np.zeros((R, V, 3))
        # the simulation's own robots at the validation poses, all at once
        # (the same draws and deflections as its run)
        st = self.sim.true_state(self.case, val, R, role="validation")
        truth[:] = self.sim._mounted(model, st.q_link, None if not np.any(st.tilt) else st.tilt,
                                     self.deltas)[..., :3, 3]
        for r in range(R):
            e, q_link, tilt = st.encoder_errors[r], st.q_link[r], st.tilt[r]
            dq = q_link - (val + e)
            drives[r] = self.Jq_v[..., self.drives] * dq[:, None, self.drives]
            enc[r] = np.einsum("vin,vn->vi", self.Jq_v, e)
            bear[r] = _tilt_effect(tilt, p0)[..., :3]
        D = self.D_instr
        truth = truth @ D[:3, :3].T + D[:3, 3]
        self.v = {"drives": drives, "encoder": enc, "bearing": bear,
                  "instrument": (p0 @ D[:3, :3].T + D[:3, 3] - p0)[None].repeat(R, 0),
                  "tolerances": np.einsum("vip,rp->rvi", self.transfer.before, self.deltas)}
        main = self.p.main
        q_val = np.broadcast_to(val, (R,) + val.shape).copy()
        if main.compliance_hat is not None:
            q_val[..., self.sim.drive_joints] -= main.compliance_hat[:R, None, :] * \
                self.sim._torques(val)[None]
        pred = tool_poses(model, q_val, main.deltas_hat[:R])[1]
        self.sim_after = truth - pred                                # (R, V, 3)
        # the linear sum of the design's own estimator; what it misses is n_r
        lin = self._after(self._estimator(self._base_settings()), self._side(self.q), {})
        self.rest = self.sim_after - lin

    def _side(self, q):
        """Measurement-side displacements of every source at configurations q."""
        key = q.tobytes()
        if key in self._sides:
            return self._sides[key]
        model, R, m = self.model, self.R, q.shape[0]
        J6 = _joint_jacobian6(model, q)
        p0 = model.tool_position(q)
        k = len(self.drives)
        drives, enc, bear = np.zeros((R, m, 6, k)), np.zeros((R, m, 6)), np.zeros((R, m, 6))
        noise_p, noise_o = np.zeros((R, m, 3)), np.zeros((R, m, 3))
        # the draws of `simulate_measurements`, in its order, and the
        # deflections of the simulation's run (all robots at once)
        case = dataclasses.replace(self.case, measure="pose")
        st = self.sim.true_state(case, q, R, role="measured")
        cm = self.sim.compliance
        deflects = self.case.compliance and cm is not None and not cm.is_rigid
        for r in range(R):
            e = st.encoder_errors[r]
            noise_p[r] = st.noise_position[r] @ self.R_ib      # Rᵀ·n per row
            noise_o[r] = st.noise_orientation[r] @ self.R_ib
            if deflects:
                dq = st.q_link[r] - (q + e)
                drives[r] = J6[..., self.drives] * dq[:, None, self.drives]
                bear[r] = _tilt_effect(st.tilt[r], p0)
            enc[r] = np.einsum("min,mn->mi", J6, e)
        D = self.D_instr
        w = np.zeros(3)
        Rd = D[:3, :3]
        w[:] = 0.5 * np.array([Rd[2, 1] - Rd[1, 2], Rd[0, 2] - Rd[2, 0], Rd[1, 0] - Rd[0, 1]])
        instr = np.concatenate([p0 @ Rd.T + D[:3, 3] - p0, np.broadcast_to(w, (m, 3))], axis=1)
        side = _Side(drives, enc, bear, np.broadcast_to(instr, (R, m, 6)), noise_p, noise_o)
        self._sides[key] = side
        return side

    # -- estimators ----------------------------------------------------------------
    def _base_settings(self):
        c = self.case
        return (c.measure, c.noise_position,
                c.noise_orientation if c.measure == "pose" else None,
                bool(c.identify_compliance and self.sim.drive_joints), self.q.tobytes())

    def _estimator(self, settings):
        """(E, A_δ·D, w, P) of the linearised identification for settings
        (measure, σ_p, σ_o, identify compliance, poses)."""
        if settings in self._est:
            return self._est[settings]
        from calibration.transfer import linear_estimator
        measure, sp, so, ident, qkey = settings
        q = np.frombuffer(qkey).reshape(-1, self.model.n_joints)
        kw = {}
        if ident:
            kw = dict(compliance_torques=self.sim._torques(q),
                      compliance_joints=self.sim.drive_joints)
        est = linear_estimator(self.model, q, measure=measure, noise_position=sp,
                               noise_orientation=so,
                               tolerance_cov=self.design.tolerances.delta_cov, **kw)
        k = est.n_params
        P = self.transfer.before
        if ident:
            tau_v = self.sim._torques(self.val)                      # (V, k_c)
            Pc = -self.Jq_v[..., self.sim.drive_joints] * tau_v[:, None, :]
            P = np.concatenate([P, Pc], axis=-1)
        out = (est.E, est.A[:, :k] * est.D[:k], est.problem.w, P)
        self._est[settings] = out
        return out

    def _after(self, estimator, side, scales, *, only=None, noise=None):
        """After-calibration error vectors (R, V, 3) of the first-order robots:
        sources ×scales (only: that one source); noise σ_p (σ_o) the
        instrument's, default the design's."""
        E, Ad, w, P = estimator
        rows = w.size
        R = self.R
        sp, so = noise if noise is not None else (self.case.noise_position,
                                                  self.case.noise_orientation or 0.0)
        y = np.zeros((R, side.drives.shape[1], rows))
        v = np.zeros_like(self.sim_after)

        def add(name, meas, valid, a=1.0):
            nonlocal y, v
            if only is not None and name != only or a == 0.0:
                return
            y += a * meas[..., :rows] * w
            v += a * valid

        if only in (None, "tolerances"):
            yt = self.deltas @ Ad.T
            y += yt.reshape(R, -1, rows)
            v += self.v["tolerances"]
        for i, j in enumerate(self.drives):
            add(f"drive:{j}", side.drives[..., i], self.v["drives"][..., i],
                scales.get(f"drive:{j}", 1.0))
        add("encoder", side.encoder, self.v["encoder"], scales.get("encoder", 1.0))
        add("bearing", side.bearing, self.v["bearing"], scales.get("bearing", 1.0))
        add("instrument", side.instrument, self.v["instrument"])
        if only in (None, "noise"):
            n = np.concatenate([side.noise_p * sp, side.noise_o * so], axis=-1)
            y += n[..., :rows] * w
        theta = y.reshape(R, -1) @ E.T
        return v - np.einsum("vin,rn->rvi", P, theta)

    # -- the split ----------------------------------------------------------------------
    @cached_property
    def split(self) -> dict:
        """Mean square after calibration by source [m²] (drives one by one and
        their interaction: the deflections correlate over the poses)."""
        est, side = self._estimator(self._base_settings()), self._side(self.q)
        ms = lambda e: float(np.mean(np.sum(e * e, axis=-1)))
        names = self.model.joint_names
        out = {"instrument_noise": ms(self._after(est, side, {}, only="noise")),
               "tolerances": ms(self._after(est, side, {}, only="tolerances"))}
        drive_sum = 0.0
        zero = {f"drive:{j}": 0.0 for j in self.drives}
        for j in self.drives:
            out[f"drive_{names[j]}"] = ms(self._after(est, side, {}, only=f"drive:{j}"))
            drive_sum += out[f"drive_{names[j]}"]
        if len(self.drives) > 1:
            together = self._after(est, side, {}, only=None) - self._after(est, side, zero)
            out["drives_interaction"] = ms(together) - drive_sum
        if self.res is not None:
            out["encoder_quantisation"] = ms(self._after(est, side, {}, only="encoder"))
        if self.bearing:
            out["base_bearing"] = ms(self._after(est, side, {}, only="bearing"))
        if not self.case.instrument_known:
            out["instrument_pose"] = ms(self._after(est, side, {}, only="instrument"))
        out["non_linearity"] = ms(self.rest)
        out["total"] = ms(self.sim_after)
        out["cross_terms"] = out["total"] - sum(v for k, v in out.items() if k != "total")
        return out

    # -- variants ------------------------------------------------------------------------
    def variants(self) -> list:
        """What a manufacturer can change, for this design."""
        c, names, out = self.case, self.model.joint_names, []
        for j in self.drives:
            for a, saving in ((2.0, False), (0.5, True)):
                out.append(Variant(f"drive_{names[j]}_stiffness",
                                   f"{names[j]} drive stiffness ×{a:g}", saving,
                                   {f"drive:{j}": 1.0 / a}))
        if self.drives:
            out.append(Variant("link_side_encoders", "encoders on the link side of every "
                               "compliant drive (they see its deflection)", False,
                               {f"drive:{j}": 0.0 for j in self.drives}))
        if self.res is not None:
            out.append(Variant("encoder_counts", "encoder counts ×4", False, {"encoder": 0.25}))
        if self.bearing:
            out.append(Variant("base_bearing_stiffness", "base-bearing stiffness ×2", False,
                               {"bearing": 0.5}))
            out.append(Variant("base_bearing_stiffness", "base-bearing stiffness ×0.5", True,
                               {"bearing": 2.0}))
        out.append(Variant("instrument_noise", "instrument noise ×0.5", False, {"noise": 0.5}))
        out.append(Variant("instrument_noise", "instrument noise ×2", True, {"noise": 2.0}))
        if c.measure == "position":
            so = c.noise_orientation or c.noise_position / self.model.characteristic_length()
            out.append(Variant("instrument_6dof", f"a 6-DoF instrument (orientation σ "
                               f"{np.degrees(so) * 3600:.3g} arcsec per axis)", False,
                               measure="pose", noise_orientation=so))
        out.append(Variant("measurements", f"{2 * c.measurements} measurements instead of "
                           f"{c.measurements}", False, measurements=2 * c.measurements))
        other = "random" if c.select == "optimised" else "optimised"
        out.append(Variant("pose_selection", f"{other} instead of {c.select} poses",
                           other == "random", select=other))
        full = self.design.workspace.limits
        if not np.allclose(c.region, full):
            out.append(Variant("calibration_region", "calibration over the whole workspace "
                               "instead of the measured region", False, region=full))
        if self.sim.drive_joints:
            on = bool(c.identify_compliance)
            out.append(Variant("identify_compliance", "geometry only, compliance not "
                               "identified" if on else "one compliance per drive identified",
                               on, identify_compliance=not on))
        return out

    def _case(self, var: Variant):
        c = self.case
        kw = {}
        if var.measurements is not None:
            kw["measurements"] = var.measurements
        if var.select is not None:
            kw["select"] = var.select
        if var.region is not None:
            kw["region"] = var.region
        if var.measure is not None:
            kw.update(measure=var.measure, noise_orientation=var.noise_orientation)
        if var.identify_compliance is not None:
            kw["identify_compliance"] = var.identify_compliance
        if "noise" in var.scales:
            kw["noise_position"] = c.noise_position * var.scales["noise"]
            if c.noise_orientation is not None:
                kw["noise_orientation"] = (kw.get("noise_orientation") or c.noise_orientation) \
                    * var.scales["noise"]
        return dataclasses.replace(c, **kw) if kw else c

    def predict(self, var: Variant) -> np.ndarray:
        """|after| (R, V) of the first-order robots under a variant [m]."""
        case = self._case(var)
        q = self.sim.measurement_poses(case) if var.new_poses else self.q
        ident = bool(case.identify_compliance and self.sim.drive_joints)
        so = case.noise_orientation if case.measure == "pose" else None
        est = self._estimator((case.measure, case.noise_position, so, ident, q.tobytes()))
        e = self._after(est, self._side(q), var.scales,
                        noise=(case.noise_position, case.noise_orientation or 0.0)) + self.rest
        return np.linalg.norm(e, axis=-1)

    def simulate(self, var: Variant) -> np.ndarray:
        """|after| (R, V) of a full simulation of the same robots under a variant [m]."""
        case = self._case(var)
        sim = self.sim
        if any(k in var.scales for k in ("encoder", "bearing")) or \
                any(k.startswith("drive:") for k in var.scales):
            sim = _variant_simulator(self.sim, var.scales)
        q = sim.measurement_poses(case) if var.new_poses else self.q
        return sim.run(case, self.R, self.val, q_measured=q).error_after


def _variant_simulator(sim, scales):
    """The same robots (masses, draws) with drives, bearing or encoders changed:
    a fresh simulator (none of the design's cached deflections) sharing only
    the selected measurement poses."""
    from tolerance.compliance import ComplianceModel, HarmonicDriveStiffness, LinearStiffness
    from calibration.studies import Simulator
    out = Simulator(sim.design, seed=sim.seed)
    out._poses = sim._poses
    cm = sim.compliance
    if cm is not None:
        drives = {}
        for j, s in cm.drives.items():
            a = scales.get(f"drive:{j}", 1.0)        # factor on the deflection
            if a == 0.0:
                continue                               # link-side encoder: the servo holds the link
            if isinstance(s, LinearStiffness):
                s = LinearStiffness(s.k / a)
            elif isinstance(s, HarmonicDriveStiffness):
                s = HarmonicDriveStiffness(s.T1, s.T2, s.K1 / a, s.K2 / a, s.K3 / a)
            else:
                raise ValueError(f"no rule to scale a {type(s).__name__}")
            drives[j] = s
        kb = cm.bearing_stiffness
        if kb is not None:
            kb = tuple(k / scales.get("bearing", 1.0) for k in kb)
        out.compliance = ComplianceModel(cm.gravity, drives, kb)
    if sim.resolution is not None:
        out.resolution = sim.resolution * scales.get("encoder", 1.0)
    return out


def _figures(errors, spec, promise, looks=1):
    """The figures of one population of |after| (R, V) [m] → dict (mm)."""
    per_robot = np.sort(robot_metric(errors, spec.metric))
    fig = quantile_estimate(per_robot, spec.yield_required, assume_sorted=True)
    out = {"after_rms_mm": float(np.sqrt(np.mean(errors ** 2)) * 1e3),
           "after_p95_mm": float(quantile_estimate(per_robot, 0.95, assume_sorted=True).value
                                 * 1e3),
           "figure_mm": fig.value * 1e3,
           "figure_ci_mm": [None if not np.isfinite(b) else b * 1e3 for b in (fig.low, fig.high)],
           "verdict": None}
    if promise is not None:
        out["verdict"] = verdict(int(np.count_nonzero(per_robot <= promise)), per_robot.size,
                                 spec.yield_required, looks=looks)
    return out


@dataclass(frozen=True)
class FactorsResult:
    factors: list                   # dicts, best first, then the savings
    split: dict                     # mean square after calibration by source [m²]
    settings: dict

    def to_dict(self) -> dict:
        total = max(self.split["total"], 1e-300)
        return {"factors": self.factors,
                "after_split": {
                    "rms_mm": {k: float(np.sqrt(max(v, 0.0)) * 1e3) for k, v in self.split.items()},
                    "share": {k: float(v / total) for k, v in self.split.items() if k != "total"},
                    "settings": self.settings}}


def what_to_buy(design, prepared, transfer, *, confirm: int = CONFIRM_TOP,
                progress=None) -> FactorsResult:
    """`inverse.factors` of a calibrated design (module docstring): every
    variant recombined to first order, the top `confirm` upgrades simulated."""
    say = progress or (lambda _: None)
    say("what to buy: the robots' error by source")
    st = FactorStudy(design, prepared, transfer)
    spec = design.spec
    promise = spec.after_calibration
    looks = getattr(prepared, "looks", 1)       # the population's planned looks (growth)
    base = _figures(np.linalg.norm(st.sim_after, axis=-1), spec, promise, looks)
    rows = []
    for var in st.variants():
        say(f"what to buy: {var.change}")
        fig = _figures(st.predict(var), spec, promise, looks)
        fig["change_rms_pct"] = 100.0 * (fig["after_rms_mm"] / base["after_rms_mm"] - 1.0)
        rows.append((var, {"factor": var.factor, "change": var.change, **fig,
                           "saving": var.saving}))
    key = lambda vr: (vr[1]["figure_mm"], vr[1]["after_rms_mm"])
    ups = sorted([vr for vr in rows if not vr[0].saving], key=key)
    downs = sorted([vr for vr in rows if vr[0].saving], key=key)
    for var, row in ups[:confirm]:
        say(f"what to buy: simulating {var.change}")
        sim = _figures(st.simulate(var), spec, promise, looks)
        sim["change_rms_pct"] = 100.0 * (sim["after_rms_mm"] / base["after_rms_mm"] - 1.0)
        row["simulated"] = sim
    settings = {"robots": st.R, "base": base, "confirmed": min(confirm, len(ups)),
                "figure": f"{spec.metric} over the validation poses at the "
                          f"{spec.yield_required:.4g} quantile of {st.R} robots",
                "method": "first-order recombination of each robot's sources "
                          "(calibration.transfer.linear_estimator), same robots",
                "judged_at": "the measured point (robot.tool)"}
    notes = []
    if getattr(design, "tools", ()):
        notes.append("judged at the measured point only: the used tools (robot.tools) are not "
                     "split by source yet")
    if st.R < prepared.robots:
        notes.append(f"ranked on robots 0 … {st.R - 1} of the {prepared.robots}: figures, "
                     f"intervals and verdicts are those robots' (fewer than the population's "
                     f"verdict was decided on, so a verdict may stay not_shown)")
    if notes:
        settings["notes"] = notes
    return FactorsResult([r for _, r in ups + downs], st.split, settings)
