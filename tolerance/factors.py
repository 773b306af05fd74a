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
from .sampling import Stream
from .stats import quantile_estimate, verdict

CONFIRM_TOP = 3          # variants confirmed by a full simulation
CONFIRM_ROBOTS = 64      # robots 0 … 63 simulated to confirm a variant, against its first
#                          order on the same robots (a paired check: the figures' intervals say
#                          what 64 robots can show)
TARGET_SPACING = 0.1     # m: targets on the flange this far from the measured point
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
    targets: Optional[int] = None        # that many targets on the flange, measured in position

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


@dataclass(frozen=True, eq=False)
class _Point:
    """Where an error after calibration is judged — the measured point or a
    used tool — at the validation poses: each source's displacement there
    (R, V, 3; drives (R, V, 3, k)), the calibrated model's prediction
    columns (geometric (V, 3, n_params), compliance (V, 3, k_c) or None),
    the simulated robots' error vectors (R, V, 3), and the taught point's
    frame (V, 3, 3) when the integrator teaches it (a linear projection)."""
    drives: np.ndarray
    encoder: np.ndarray
    bearing: np.ndarray
    instrument: np.ndarray
    tolerances: np.ndarray
    P_geo: np.ndarray
    P_c: Optional[np.ndarray]
    sim: np.ndarray
    taught: Optional[np.ndarray] = None
    rest: Optional[np.ndarray] = None
    completed: bool = False             # a used tool: predicted with the completed estimate

    def teach(self, e):
        if self.taught is None:
            return e
        from calibration.tools import teach
        return teach(e, self.taught)


def _offset_jacobian(J, r):
    """Position rows at a point r (V, 3) off the frame whose (p, ω) rows J
    (V, 6, k) are: J_p − r × J_ω (V, 3, k)."""
    return J[:, :3] - np.cross(r[:, :, None], J[:, 3:], axisa=1, axisb=1, axisc=1)


class FactorStudy:
    """The design's calibrated robots broken into sources once; variants
    recombined from them (module docstring), at the measured point (key
    None) and at every used tool (its name)."""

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
        # the measured point: robot.tool, or the used tool u it is measured at; the
        # estimator lives on the measured chain (errors δ' = δ'(δ, δ_u), M = ∂δ'/∂δ)
        from calibration.tools import measured_chain
        from .tools import measured_map, measured_prior
        self.chain, self.u = measured_chain(design)
        self.M = measured_map(design.model.n_params, self.u)
        self.Mi = np.linalg.inv(self.M)
        self.cov_u, self.mean_u = measured_prior(design, mean=True)
        self.deltas_u = sim.measured_deltas(self.deltas, 0, self.R)   # what is measured
        self.tools = tuple(getattr(design, "tools", ()) or ())
        self.keys = [None] + [t.name for t in self.tools]
        self._sides, self._est, self._stacks, self._predicted = {}, {}, {}, {}
        self._validation()

    @property
    def sim_after(self) -> np.ndarray:
        """The measured point's simulated error vectors (R, V, 3) [m]."""
        return self.points[None].sim

    @property
    def rest(self) -> np.ndarray:
        return self.points[None].rest

    # -- the two sides -----------------------------------------------------------
    def _validation(self):
        """Validation displacements per source and point, and the linearisation's residual."""
        from .chain import tool_poses
        model, val, R, sim = self.model, self.val, self.R, self.sim
        J6 = _joint_jacobian6(model, val)                             # (V, 6, n)
        T0 = model.tool_pose(val)
        p0 = T0[:, :3, 3]
        # the simulation's own robots at the validation poses, all at once
        # (the same draws and deflections as its run)
        st = sim.true_state(self.case, val, R, role="validation")
        main = self.p.main
        # the run's own error vectors when it kept them; the tools need the true frames
        kept = getattr(main, "residual_after", None)
        T_true = None
        if self.tools or kept is None:
            T_true = sim._mounted(model, st.q_link, None if not np.any(st.tilt) else st.tilt,
                                  self.deltas)                        # (R, V, 4, 4)
        e_enc = st.encoder_errors
        dq = st.q_link - (val + e_enc)
        D = self.D_instr
        q_val = np.broadcast_to(val, (R,) + val.shape).copy()
        tau_v = sim._torques(val) if sim.drive_joints else None       # (V, k_c)
        if main.compliance_hat is not None:
            q_val[..., sim.drive_joints] -= main.compliance_hat[:R, None, :] * tau_v[None]
        self.q_val = q_val
        k = len(self.drives)

        def point(r, P_geo, tol_v, truth, pred, taught=None):
            Jq = _offset_jacobian(J6, r)
            pu = p0 + r
            drives = Jq[None][..., self.drives] * dq[:, :, None, self.drives] if k else \
                np.zeros((R, val.shape[0], 3, 0))
            Pc = None if tau_v is None else -Jq[..., sim.drive_joints] * tau_v[:, None, :]
            err = pred if truth is None else truth @ D[:3, :3].T + D[:3, 3] - pred
            return _Point(drives, np.einsum("vin,rvn->rvi", Jq, e_enc),
                          _tilt_effect(st.tilt, pu)[..., :3],
                          (pu @ D[:3, :3].T + D[:3, 3] - pu)[None].repeat(R, 0),
                          tol_v, P_geo, Pc, err, taught)

        # the measured point's prediction columns per unit δ' (the estimator's unknowns)
        P0 = self.transfer.before if self.u is None else self.transfer.before @ self.Mi
        tol0 = np.einsum("vip,rp->rvi", P0, self.deltas_u)
        r0 = np.zeros_like(p0) if self.u is None else T0[:, :3, :3] @ self.u.offset
        if kept is not None:
            self.points = {None: point(r0, P0, tol0, None, kept[:R])}
        else:
            from .tools import tool_deltas
            hat = main.deltas_hat[:R] if self.u is None else tool_deltas(main.deltas_hat[:R], self.u)
            pred = tool_poses(self.chain, q_val, hat)[1]
            truth = T_true[..., :3, 3] if self.u is None else sim._mounted(
                self.chain, st.q_link, None if not np.any(st.tilt) else st.tilt,
                self.deltas_u)[..., :3, 3]
            self.points = {None: point(r0, P0, tol0, truth, pred)}
        if self.tools:
            self._tool_points(point, T0, T_true, q_val)
        # the linear sum of the design's own estimator; what it misses is n_r
        est, side = self._estimator(self._base_settings()), self._side(self.q)
        lin = self._after_all(est, side, {})
        for key, pt in self.points.items():
            self.points[key] = dataclasses.replace(pt, rest=pt.sim - lin[key])

    def _tool_points(self, point, T0, T_true, q_val):
        """The used tools' points: each carried rigidly on the measured frame
        with its own mount, predicted by the calibrated model completed with
        the Σ-weighted representative (`calibration.tools`), taught or not."""
        from calibration.identify import tool_poses
        from calibration.tools import completed_estimate, teach, teach_noise
        from .tools import mount_deltas, mount_of
        from .transforms import error_transform
        model, R, sim = self.model, self.R, self.sim
        hat = completed_estimate(self.design, self.p.main.deltas_hat[:R], self.q, self.case.measure)
        R_hat, p_hat = tool_poses(model, q_val, hat)
        J = model.error_jacobian(self.val, pose=True)                  # (V, 6, n_params)
        mounts = mount_deltas(self.design.tool_mounts, seed=sim.seed, start=0, stop=R)
        noise = teach_noise(sim.seed, self.tools, 0, R) if any(
            t.tcp_noise > 0 for t in self.tools) else None
        for t in self.tools:
            r = T0[:, :3, :3] @ t.offset
            Ju = _offset_jacobian(J, r)
            Pu = Ju if self.u is None else Ju @ self.Mi                # per unit δ'
            Ru = T0[:, :3, :3] @ t.T_rel[:3, :3]
            m = mount_of(mounts, t)                                    # (R, 6)
            tol_v = (np.einsum("vip,rp->rvi", Ju, self.deltas)
                     + np.einsum("vij,rj->rvi", Ru, m[:, 3:]))
            truth = (T_true @ t.T_rel @ error_transform(m)[:, None])[..., :3, 3]
            pred = p_hat + np.einsum("rvij,j->rvi", R_hat, t.offset)
            taught = None
            if t.tcp_calibration == "position":
                taught = Ru
                n = None if noise is None or t.tcp_noise <= 0 else \
                    noise[:, t.index] * t.tcp_noise
                pt = point(r, Pu, tol_v, truth, pred, taught)
                e = teach(pt.sim, R_hat @ t.T_rel[:3, :3], n)
                self.points[t.name] = dataclasses.replace(pt, sim=e, completed=True)
            else:
                self.points[t.name] = dataclasses.replace(point(r, Pu, tol_v, truth, pred),
                                                          completed=True)

    def _side(self, q):
        """Measurement-side displacements of every source at configurations q."""
        key = q.tobytes()
        if key in self._sides:
            return self._sides[key]
        model, R, m = self.chain, self.R, q.shape[0]       # at the measured point
        J6 = _joint_jacobian6(model, q)
        p0 = model.tool_position(q)
        k = len(self.drives)
        # the draws of `simulate_measurements`, in its order, and the
        # deflections of the simulation's run (all robots at once)
        case = dataclasses.replace(self.case, measure="pose")
        st = self.sim.true_state(case, q, R, role="measured")
        cm = self.sim.compliance
        deflects = self.case.compliance and cm is not None and not cm.is_rigid
        e = st.encoder_errors
        if deflects:
            dq = st.q_link - (q + e)
            drives = J6[None][..., self.drives] * dq[:, :, None, self.drives] if k else \
                np.zeros((R, m, 6, 0))
            bear = _tilt_effect(st.tilt, p0)
        else:
            drives, bear = np.zeros((R, m, 6, k)), np.zeros((R, m, 6))
        enc = np.einsum("min,rmn->rmi", J6, e)
        noise_p = st.noise_position @ self.R_ib                        # Rᵀ·n per row
        noise_o = st.noise_orientation @ self.R_ib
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
        """(E, A_δ·D, w, identifies compliance, Π) of the linearised
        identification for settings (measure, σ_p, σ_o, identify compliance,
        poses); Π the Σ-weighted completion of its stack (with used tools)."""
        if settings in self._est:
            return self._est[settings]
        from calibration.tools import measurement_stack
        from calibration.transfer import linear_estimator
        measure, sp, so, ident, qkey = settings
        q = np.frombuffer(qkey).reshape(-1, self.model.n_joints).copy()   # writeable: one compiled type
        kw = {}
        if ident:
            kw = dict(compliance_torques=self.sim._torques(q),
                      compliance_joints=self.sim.drive_joints)
        est = linear_estimator(self.chain, q, measure=measure, noise_position=sp,
                               noise_orientation=so, tolerance_cov=self.cov_u, **kw)
        k = est.n_params
        out = (est.E, est.A[:, :k] * est.D[:k], est.problem.w, ident,
               self._completion(measurement_stack(self.chain, q, measure))
               if self.tools else None)                 # the stack only for used tools
        self._est[settings] = out
        return out

    def _completion(self, A):
        """Π of a measurement stack when used tools need it (else None)."""
        if not self.tools:
            return None
        from calibration.tools import completion
        return completion(A, self.cov_u)

    def _theta(self, estimator, side, scales, *, only=None, noise=None):
        """Each robot's first-order estimate (R, n_unknowns) from its sources
        ×scales (only: that one source); noise σ_p (σ_o) the instrument's,
        default the design's."""
        E, Ad, w = estimator[:3]
        rows = w.size
        R = self.R
        sp, so = noise if noise is not None else (self.case.noise_position,
                                                  self.case.noise_orientation or 0.0)
        y = np.zeros((R, side.drives.shape[1], rows))

        def add(name, meas, a=1.0):
            if only is not None and name != only or a == 0.0:
                return
            y[...] += a * meas[..., :rows] * w

        if only in (None, "tolerances"):
            y += (self.deltas_u @ Ad.T).reshape(R, -1, rows)
        for i, j in enumerate(self.drives):
            add(f"drive:{j}", side.drives[..., i], scales.get(f"drive:{j}", 1.0))
        add("encoder", side.encoder, scales.get("encoder", 1.0))
        add("bearing", side.bearing, scales.get("bearing", 1.0))
        add("instrument", side.instrument)
        if only in (None, "noise"):
            n = np.concatenate([side.noise_p * sp, side.noise_o * so], axis=-1)
            y += n[..., :rows] * w
        return y.reshape(R, -1) @ E.T

    def _prediction(self, key, estimator):
        """(P (V, 3, n_unknowns), constant (V, 3)): the calibrated model's
        first-order prediction at a point, P·θ̂ + constant. At a used tool
        the estimate is completed, δ̂* = μ + Π(δ̂ − μ), so its columns are
        J_u·Π and the constant J_u·(I − Π)·μ."""
        pt = self.points[key]
        ident, Pi = estimator[3], estimator[4]
        P, const = pt.P_geo, None
        if pt.completed:
            mu = self.mean_u
            P = pt.P_geo @ Pi
            const = pt.P_geo @ (mu - Pi @ mu)
        if ident:
            P = np.concatenate([P, pt.P_c], axis=-1)
        return P, const

    def _sources(self, pt) -> list:
        """[(name, displacement (R, V, 3))] of a point's sources, in `_at`'s order."""
        return ([("tolerances", pt.tolerances)]
                + [(f"drive:{j}", pt.drives[..., i]) for i, j in enumerate(self.drives)]
                + [("encoder", pt.encoder), ("bearing", pt.bearing),
                   ("instrument", pt.instrument)])

    @staticmethod
    def _coefficient(name, scales, only=None) -> float:
        """A source's factor under a variant's scales (only: that source alone)."""
        if only is not None and name != only:
            return 0.0
        return 1.0 if name in ("tolerances", "instrument") else scales.get(name, 1.0)

    def _at(self, key, theta, estimator, scales, *, only=None):
        """After-calibration error vectors (R, V, 3) at a point of the
        first-order robots whose estimates are theta."""
        pt = self.points[key]
        v = np.zeros_like(pt.sim)
        for name, valid in self._sources(pt):
            a = self._coefficient(name, scales, only)
            if a != 0.0:
                v += a * valid
        P, const = self._prediction(key, estimator)
        if const is not None and only in (None, "tolerances"):
            v = v - const
        V = P.shape[0]
        return pt.teach(v - (theta @ P.reshape(V * 3, -1).T).reshape(v.shape))

    def _after(self, estimator, side, scales, *, only=None, noise=None, point=None):
        """After-calibration error vectors (R, V, 3) of the first-order robots
        at one point (None: the measured point)."""
        theta = self._theta(estimator, side, scales, only=only, noise=noise)
        return self._at(point, theta, estimator, scales, only=only)

    def _after_all(self, estimator, side, scales, *, only=None, noise=None) -> dict:
        """`_after` at every point, {key: (R, V, 3)} (one estimate per robot)."""
        theta = self._theta(estimator, side, scales, only=only, noise=noise)
        return {k: self._at(k, theta, estimator, scales, only=only) for k in self.keys}

    def _norms_all(self, estimator, side, scales, *, noise=None) -> dict:
        """|`_after_all` + what the linearisation misses| at every point,
        {key: (R, V)}: one compiled pass per point (`tolerance.recombine`)."""
        from .recombine import after_norms
        theta = self._theta(estimator, side, scales, noise=noise)
        out = {}
        for k in self.keys:
            pt = self.points[k]
            if pt.taught is not None:        # the taught point's projection: numpy
                out[k] = np.linalg.norm(self._at(k, theta, estimator, scales) + pt.rest,
                                        axis=-1)
                continue
            names, S = self._stacked(k)
            P, const = self._prediction(k, estimator)
            coef = np.array([self._coefficient(n, scales) for n in names])
            out[k] = after_norms(S, coef, const, theta, P, pt.rest)
        return out

    def _stacked(self, key):
        """(names, sources (R, V, 3, n_s)) of a point, stacked once."""
        if key not in self._stacks:
            src = self._sources(self.points[key])
            self._stacks[key] = ([n for n, _ in src], np.stack([v for _, v in src], axis=-1))
        return self._stacks[key]

    def transfer_at(self, key) -> tuple:
        """(T (V, 3, n_params), M (V, 3, 6) or None): the first-order map from
        a robot's errors δ (and its tool's mount δ_u) to what calibration
        leaves at a point, with the design's estimator (at the measured
        point T is `calibration.transfer`'s `after`)."""
        est = self._estimator(self._base_settings())
        E, Ad = est[:2]
        pt = self.points[key]
        P, _ = self._prediction(key, est)
        T = pt.P_geo - np.einsum("vin,np->vip", P, E @ Ad)         # J − P·(θ̂ per unit δ')
        Tu = T
        if self.u is not None:
            T = T @ self.M                                          # per unit δ
        if key is None:
            return T, None
        t = next(t for t in self.tools if t.name == key)
        M = np.zeros(T.shape[:2] + (6,))
        if self.u is not None and t.name == self.u.name:
            M = Tu[..., -6:].copy()          # the measured tool's mount: seen, as δ'_n is
        else:
            M[..., 3:] = self.model.tool_pose(self.val)[:, :3, :3] @ t.T_rel[:3, :3]
        if pt.taught is not None:
            T = np.moveaxis(pt.teach(np.moveaxis(T, -1, 0)), 0, -1)
            M = np.moveaxis(pt.teach(np.moveaxis(M, -1, 0)), 0, -1)
        return T, M

    # -- the split ----------------------------------------------------------------------
    @cached_property
    def splits(self) -> dict:
        """Mean square after calibration by source [m²] at every point, {key:
        split} (drives one by one and their interaction: the deflections
        correlate over the poses)."""
        est, side = self._estimator(self._base_settings()), self._side(self.q)
        ms = lambda e: float(np.mean(np.sum(e * e, axis=-1)))
        names = self.model.joint_names
        out = {k: {} for k in self.keys}

        def put(label, errs):
            for k in self.keys:
                out[k][label] = ms(errs[k])

        put("instrument_noise", self._after_all(est, side, {}, only="noise"))
        put("tolerances", self._after_all(est, side, {}, only="tolerances"))
        zero = {f"drive:{j}": 0.0 for j in self.drives}
        for j in self.drives:
            put(f"drive_{names[j]}", self._after_all(est, side, {}, only=f"drive:{j}"))
        if len(self.drives) > 1:
            a, b = self._after_all(est, side, {}), self._after_all(est, side, zero)
            for k in self.keys:
                out[k]["drives_interaction"] = ms(a[k] - b[k]) - sum(
                    out[k][f"drive_{names[j]}"] for j in self.drives)
        if self.res is not None:
            put("encoder_quantisation", self._after_all(est, side, {}, only="encoder"))
        if self.bearing:
            put("base_bearing", self._after_all(est, side, {}, only="bearing"))
        if not self.case.instrument_known:
            put("instrument_pose", self._after_all(est, side, {}, only="instrument"))
        for k, pt in self.points.items():
            s = out[k]
            s["non_linearity"] = ms(pt.rest)
            s["total"] = ms(pt.sim)
            s["cross_terms"] = s["total"] - sum(v for n, v in s.items() if n != "total")
        return out

    @property
    def split(self) -> dict:
        """`splits` at the measured point."""
        return self.splits[None]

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
        out += self.measurement_variants()
        more = " (the design's and as many more chosen for " + c.index + ")" \
            if c.select == "optimised" else ""
        out.append(Variant("measurements", f"{2 * c.measurements} measurements instead of "
                           f"{c.measurements}{more}", False, measurements=2 * c.measurements))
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

    def measurement_variants(self) -> list:
        """What measuring the flange's orientation would change: a 6-DoF
        instrument, or 2 / 3 targets on the flange (position measurement)."""
        c = self.case
        if c.measure != "position":
            return []
        so = c.noise_orientation or c.noise_position / self.model.characteristic_length()
        mm = TARGET_SPACING * 1e3
        return [Variant("instrument_6dof", f"a 6-DoF instrument (orientation σ "
                        f"{np.degrees(so) * 3600:.3g} arcsec per axis)", False,
                        measure="pose", noise_orientation=so),
                Variant("flange_targets", f"2 targets on the flange (the measured point and "
                        f"{mm:g} mm along the tool x axis)", False, targets=2),
                Variant("flange_targets", f"3 targets on the flange (the measured point and "
                        f"{mm:g} mm along the tool x and y axes)", False, targets=3)]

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
        if var.targets is not None:
            kw["targets"] = self._targets(var.targets)
        if "noise" in var.scales:
            kw["noise_position"] = c.noise_position * var.scales["noise"]
            if c.noise_orientation is not None:
                kw["noise_orientation"] = (kw.get("noise_orientation") or c.noise_orientation) \
                    * var.scales["noise"]
        return dataclasses.replace(c, **kw) if kw else c

    # -- several targets on the flange ------------------------------------------------------
    def _targets(self, K):
        """Target offsets t_k in the measured frame (K, 3) [m]: the point, then x, then y."""
        return np.array([[0.0, 0.0, 0.0], [TARGET_SPACING, 0.0, 0.0],
                         [0.0, TARGET_SPACING, 0.0]])[:K]

    def _target_side(self, K):
        """The measurement side as K targets' positions (R, m, 3K) per source
        (d_p − r_k × ω of each 6-vector), their noise one draw per target."""
        key = ("targets", K)
        if key in self._sides:
            return self._sides[key]
        side, q, R = self._side(self.q), self.q, self.R
        Rt = self.chain.tool_pose(q)[:, :3, :3]                   # about the measured point
        r = np.einsum("mij,kj->mki", Rt, self._targets(K))          # (m, K, 3)

        def at(x):                                                   # (…, m, 6[, k]) → (…, m, 3K[, k])
            tail = x.ndim == 4
            y = x if tail else x[..., None]
            dp, w = y[..., :3, :], y[..., 3:, :]
            out = dp[..., None, :, :] - np.cross(r[..., None], w[..., None, :, :],
                                                 axisa=-2, axisb=-2, axisc=-2)
            out = out.reshape(out.shape[:-3] + (3 * K, out.shape[-1]))
            return out if tail else out[..., 0]

        noise = [side.noise_p, side.noise_o]
        from calibration.studies import target_noise
        # drawn in the instrument frame, as the simulation adds them (Rᵀ·n per row)
        extra = [target_noise(self.sim.seed, 0, R, k, q.shape[0]) @ self.R_ib
                 for k in range(2, K)]
        ts = _Side(at(side.drives), at(side.encoder), at(side.bearing), at(side.instrument),
                   np.concatenate((noise + extra)[:K], axis=-1), np.zeros((R, q.shape[0], 0)))
        self._sides[key] = ts
        return ts

    def _target_estimator(self, K):
        """The linearised identification from K targets' positions at the
        design's poses (σ_p each): `linear_estimator`'s procedure on that
        stack — the same column scaling, weak directions left out the same way."""
        key = ("targets", K)
        if key in self._est:
            return self._est[key]
        from calibration.identify import _subspace
        from calibration.transfer import estimator_map, linear_estimator
        c, q, model, sim = self.case, self.q, self.chain, self.sim
        ident = bool(c.identify_compliance and sim.drive_joints)
        kw = dict(compliance_torques=sim._torques(q), compliance_joints=sim.drive_joints) \
            if ident else {}
        base = linear_estimator(model, q, measure="position", noise_position=c.noise_position,
                                tolerance_cov=self.cov_u, **kw)
        pm = base.problem
        Rt = model.tool_pose(q)[:, :3, :3]
        r = np.einsum("mij,kj->mki", Rt, self._targets(K))
        Jg = model.error_jacobian(q, pose=True)                          # (m, 6, n_params)
        cols = [Jg]
        if ident:
            tau = sim._torques(q)
            cols.append(-_joint_jacobian6(model, q)[..., sim.drive_joints] * tau[:, None, :])
        J = np.concatenate(cols, axis=-1)                                # (m, 6, n_unknowns)
        rows = [J[:, :3] - np.cross(r[:, k, :, None], J[:, 3:], axisa=1, axisb=1, axisc=1)
                for k in range(K)]
        A_si = np.stack(rows, axis=1).reshape(-1, J.shape[-1]) / c.noise_position
        A = A_si / pm.D                                                  # scaled: x = D·θ
        sub = _subspace(pm, A, self.cov_u, 1e-8)
        E = estimator_map(A, sub.fit, pm.D)
        k = pm.n_params
        out = (E, A[:, :k] * pm.D[:k], np.full(3 * K, 1.0 / c.noise_position), ident,
               self._completion(A_si[:, :k]))
        self._est[key] = out
        return out

    # -- one variant ----------------------------------------------------------------------
    def poses(self, var: Variant, sim=None) -> np.ndarray:
        """The measurement configurations of a variant: the design's, or new
        ones (random, another region, another selection). More optimised
        measurements keep the design's and add the rest greedily for the
        same index (O1 …): what a manufacturer extends a program with, and a
        fraction of a fresh selection's cost."""
        sim = sim or self.sim
        case = self._case(var)
        if not var.new_poses:
            return self.q
        grows = var.measurements is not None and var.select is None and var.region is None
        if not (grows and case.select == "optimised"):
            return sim.measurement_poses(case)
        key = ("augmented", case.measurements)
        if key not in self._sides:
            self._sides[key] = _augmented_poses(sim, case, self.q)
        return self._sides[key]

    def predict_all(self, var: Variant) -> dict:
        """|after| (R, V) at every point of the first-order robots under a variant [m]
        (kept: the confirmed variants ask again)."""
        hit = self._predicted.get(id(var))            # a variant holds a dict: not hashable
        if hit is not None and hit[0] is var:
            return hit[1]
        case = self._case(var)
        if var.targets is not None:
            est, side = self._target_estimator(var.targets), self._target_side(var.targets)
            noise = (case.noise_position, 0.0)
        else:
            q = self.poses(var)
            ident = bool(case.identify_compliance and self.sim.drive_joints)
            so = case.noise_orientation if case.measure == "pose" else None
            est = self._estimator((case.measure, case.noise_position, so, ident, q.tobytes()))
            side = self._side(q)
            noise = (case.noise_position, case.noise_orientation or 0.0)
        out = self._norms_all(est, side, var.scales, noise=noise)
        self._predicted[id(var)] = (var, out)
        return out

    def predict(self, var: Variant) -> np.ndarray:
        """|after| (R, V) at the measured point under a variant [m]."""
        return self.predict_all(var)[None]

    def simulable(self, var: Variant) -> Optional[str]:
        """None when `simulate` can run the variant, else why not."""
        return None

    def simulate_all(self, var: Variant, robots: Optional[int] = None) -> dict:
        """|after| (robots, V) at every point of a full simulation of the same
        robots (0 … robots−1, default all R) under a variant [m] (the used
        tools as `calibration.tools` judges them)."""
        case = self._case(var)
        sim = self.sim
        if any(k in var.scales for k in ("encoder", "bearing")) or \
                any(k.startswith("drive:") for k in var.scales):
            sim = _variant_simulator(self.sim, var.scales)
        q = self.poses(var, sim)
        robots = self.R if robots is None else min(int(robots), self.R)
        res = sim.run(case, robots, self.val, q_measured=q)
        out = {None: res.error_after}
        if self.tools:
            from calibration.tools import tool_errors_after
            prep = dataclasses.replace(self.p, sim=sim, case=case, q=q, robots=robots, main=res)
            out.update(tool_errors_after(self.design, prep))
        return out

    def simulate(self, var: Variant) -> np.ndarray:
        """|after| (R, V) at the measured point of a full simulation [m]."""
        return self.simulate_all(var)[None]


def _augmented_poses(sim, case, q):
    """The design's optimised poses q and case.measurements − len(q) more
    from the same candidates, chosen greedily for the same index (no
    exchange: the design's stay)."""
    from calibration.poses import select_poses
    from .sampling import workspace_poses
    # the candidates `Simulator.measurement_poses` selects from
    cands = workspace_poses(case.region, case.candidates, "random", seed=sim.seed,
                            stream=Stream.CANDIDATE_POSES)
    # the design's poses are candidate rows, bit for bit: look them up (the
    # nearest row, as before, only for one that is not)
    rows = {}
    for i, c in enumerate(cands):
        rows.setdefault(c.tobytes(), i)
    idx = [rows[x.tobytes()] if x.tobytes() in rows else
           int(np.argmin(np.sum((cands - x) ** 2, axis=1))) for x in np.asarray(q, dtype=float)]
    if not np.allclose(cands[idx], q, rtol=0, atol=1e-12):
        return sim.measurement_poses(case)        # not from these candidates: select afresh
    from calibration import selection_cache
    kw = sim.compliance_arguments(case, cands)
    settings = dict(m=case.measurements, index=case.index, measure=case.measure,
                    noise_position=case.noise_position, noise_orientation=case.noise_orientation,
                    max_sweeps=0, start=tuple(idx))
    return cands[selection_cache.selected(
        sim.model, cands, case.measurements, settings, kw,
        lambda: select_poses(sim.model, cands, case.measurements, index=case.index,
                             measure=case.measure, noise_position=case.noise_position,
                             noise_orientation=case.noise_orientation, start=idx, max_sweeps=0,
                             **kw))]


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


def _figures(errors, spec, promise, looks=1, per_robot=None):
    """The figures of one population of |after| (R, V) [m] → dict (mm);
    per_robot: the metric the figure and verdict judge (default the errors')."""
    own = np.sort(robot_metric(errors, spec.metric))
    per_robot = own if per_robot is None else np.sort(per_robot)
    fig = quantile_estimate(per_robot, spec.yield_required, assume_sorted=True)
    out = {"after_rms_mm": float(np.sqrt(np.mean(errors ** 2)) * 1e3),
           "after_p95_mm": float(quantile_estimate(own, 0.95, assume_sorted=True).value * 1e3),
           "figure_mm": fig.value * 1e3,
           "figure_ci_mm": [None if not np.isfinite(b) else b * 1e3 for b in (fig.low, fig.high)],
           "verdict": None}
    if promise is not None:
        out["verdict"] = verdict(int(np.count_nonzero(per_robot <= promise)), per_robot.size,
                                 spec.yield_required, looks=looks)
    return out


def _judged(errs: dict, spec, promise, looks, base=None) -> dict:
    """A row's figures from {point: |after| (R, V)}: RMS and P95 the measured
    point's; with used tools the figure and verdict judge every tool (a robot
    passes only if every used tool passes) and `per_tool` has each tool's
    figures; change_rms_pct against base (the same shape)."""
    tools = [k for k in errs if k is not None]
    worst = None
    if tools:
        worst = np.max([robot_metric(errs[u], spec.metric) for u in tools], axis=0)
    out = _figures(errs[None], spec, promise, looks, per_robot=worst)
    if tools:
        out["per_tool"] = {u: _figures(errs[u], spec, promise, looks) for u in tools}
    if base is not None:
        pct = lambda a, b: 100.0 * (a / b - 1.0) if b > 0 else 0.0
        out["change_rms_pct"] = pct(out["after_rms_mm"], base["after_rms_mm"])
        for u in tools:
            out["per_tool"][u]["change_rms_pct"] = pct(out["per_tool"][u]["after_rms_mm"],
                                                       base["per_tool"][u]["after_rms_mm"])
    return out


def _mm_split(split: dict) -> dict:
    total = max(split["total"], 1e-300)
    return {"rms_mm": {k: float(np.sqrt(max(v, 0.0)) * 1e3) for k, v in split.items()},
            "share": {k: float(v / total) for k, v in split.items() if k != "total"}}


@dataclass(frozen=True)
class FactorsResult:
    factors: list                   # dicts, best first, then the savings
    split: dict                     # mean square after calibration by source [m²]
    settings: dict
    split_per_tool: dict = field(default_factory=dict)     # tool → split [m²]
    measurement_alternatives: list = field(default_factory=list)

    def to_dict(self) -> dict:
        split = {**_mm_split(self.split), "settings": self.settings}
        if self.split_per_tool:
            split["per_tool"] = {u: _mm_split(s) for u, s in self.split_per_tool.items()}
        out = {"factors": self.factors, "after_split": split}
        if self.measurement_alternatives:
            out["measurement_alternatives"] = self.measurement_alternatives
        return out


def what_to_buy(design, prepared, transfer, *, confirm: int = CONFIRM_TOP,
                progress=None) -> FactorsResult:
    """`inverse.factors` of a calibrated design (module docstring): every
    variant recombined to first order, the top `confirm` upgrades simulated;
    with used tools judged on every tool, and each tool's figures beside."""
    say = progress or (lambda _: None)
    say("what to buy: the robots' error by source")
    st = FactorStudy(design, prepared, transfer)
    spec = design.spec
    promise = spec.after_calibration
    looks = getattr(prepared, "looks", 1)       # the population's planned looks (growth)
    base = _judged({k: np.linalg.norm(pt.sim, axis=-1) for k, pt in st.points.items()},
                   spec, promise, looks)
    rows = []
    for var in st.variants():
        say(f"what to buy: {var.change}")
        fig = _judged(st.predict_all(var), spec, promise, looks, base)
        row = {"factor": var.factor, "change": var.change, **fig, "saving": var.saving}
        why = st.simulable(var)
        if why is not None:
            row["not_simulated"] = why
        rows.append((var, row))
    key = lambda vr: (vr[1]["figure_mm"], vr[1]["after_rms_mm"])
    ups = sorted([vr for vr in rows if not vr[0].saving], key=key)
    downs = sorted([vr for vr in rows if vr[0].saving], key=key)
    # the top upgrades a simulation can run, whatever their kind (drives, bearing,
    # link-side encoders, instrument, poses …)
    confirmed = [vr for vr in ups if st.simulable(vr[0]) is None][:confirm]
    n = min(CONFIRM_ROBOTS, st.R)
    base_n = _judged({k: np.linalg.norm(pt.sim[:n], axis=-1) for k, pt in st.points.items()},
                     spec, promise, looks)
    for var, row in confirmed:
        say(f"what to buy: simulating {var.change} on {n} robots")
        sim = _judged(st.simulate_all(var, robots=n), spec, promise, looks, base_n)
        same = _judged({k: e[:n] for k, e in st.predict_all(var).items()}, spec, promise, looks,
                       base_n)
        row["simulated"] = {**sim, "robots": n, "first_order_same_robots": same}
    alternatives = []
    for var in st.measurement_variants():
        row = next(r for v, r in rows if (v.factor, v.change) == (var.factor, var.change))
        alternatives.append({k: row[k] for k in ("factor", "change", "after_rms_mm",
                                                 "figure_mm", "figure_ci_mm", "verdict",
                                                 "change_rms_pct", "per_tool", "simulated",
                                                 "not_simulated") if k in row})
    if alternatives:
        alternatives.insert(0, {"factor": "as_designed",
                                "change": f"as designed ({st.case.measure} of the measured "
                                          f"point)", **base, "change_rms_pct": 0.0})
    mp = "robot.tool" if st.u is None else f"tools.{st.u.name}"
    settings = {"robots": st.R, "base": base, "confirmed": len(confirmed),
                "confirmation": f"robots 0 … {n - 1} simulated with the change (Simulator.run); "
                                f"change_rms_pct against the same robots as designed, "
                                f"first_order_same_robots the first order on them",
                "figure": f"{spec.metric} over the validation poses at the "
                          f"{spec.yield_required:.4g} quantile of {st.R} robots",
                "method": "first-order recombination of each robot's sources "
                          "(calibration.transfer.linear_estimator), same robots",
                "judged_at": f"the measured point ({mp})" if not st.tools else
                             "every used tool (a robot passes only if every one passes): "
                             + ", ".join(t.name for t in st.tools) + "; after_rms_mm, "
                             f"after_p95_mm and change_rms_pct are the measured point's ({mp}), "
                             "per_tool each tool's",
                "measured_point": mp}
    if any(v.targets for v in st.variants()):
        settings["flange_targets"] = (f"targets {TARGET_SPACING * 1e3:g} mm apart on the "
                                      f"measured frame, each measured in position with the "
                                      f"instrument's σ (the identification fits all their "
                                      f"rows); simulated like any variant when confirmed")
    notes = []
    if st.R < prepared.robots:
        notes.append(f"ranked on robots 0 … {st.R - 1} of the {prepared.robots}: figures, "
                     f"intervals and verdicts are those robots' (fewer than the population's "
                     f"verdict was decided on, so a verdict may stay not_shown)")
    if notes:
        settings["notes"] = notes
    return FactorsResult([r for _, r in ups + downs], st.split, settings,
                         {u: st.splits[u] for u in st.keys if u is not None}, alternatives)
