"""Simulated calibration of a design's robots, and the seed's studies.

One calibration case: measurement configurations (optimised or random, in
the measured region) → for each simulated robot, what the instrument records
(true errors δ, encoder quantisation, joint compliance under gravity and
payload with the robot's own masses, instrument noise) → identification
(shared nominal factorisation, Gauss–Newton finish) → validation on fresh
configurations over the whole workspace against the true robot
(quantisation and compliance included, instrument noise not).

Robots are the forward Monte Carlo's robots 0 … R−1 (same seed, same
stream); each robot's masses, measurement noise and validation encoder
errors come from its own block of their streams, so a robot is the same
whatever else is simulated. Lengths in m inside; `to_dict` speaks mm.
"""
from __future__ import annotations

import copy
import dataclasses
import threading
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.spatial.transform import Rotation
from scipy.stats import spearmanr

from tolerance.deflect_near import deflect_near
from tolerance.distribution import distribution_summary
from tolerance.near_chain import near_positions
from tolerance.jit import in_pool, pool, stopping, threads
from tolerance.propagate import robot_metric
from tolerance.sampling import Stream, block_rng, draw_inputs, workspace_poses
from tolerance.stats import quantile_estimate, wilson_interval, yield_judgement
from tolerance.transforms import homogeneous, rot_x, rot_y

from tolerance.tools import (from_tool_deltas, measured_prior, measured_tool, mount_deltas,
                             mount_of, tool_deltas, tool_model)

from .identify import _chain, identify, identify_population, tool_poses
from .physical import compliance_model, encoder_resolutions, gravity_model
from . import selection_cache
from .poses import select_poses
from .simulate import simulate_measurements

MASS_TOLERANCE = 0.05      # true link masses differ from the model's by ±5 % (uniform)
PAYLOAD_TOLERANCE = 0.10   # and the payload by ±10 %
STUDY_ROBOTS = 40          # robots per point of a study (a study has many points)
STUDY_VALIDATION = 200     # validation configurations per study point
INSTRUMENT_ERROR = (1e-3, np.radians(0.05))   # σ of an unknown instrument pose [m, rad]
ROBOT_BLOCK = 256          # robots simulated at once in Simulator.run (memory only)
MIN_BLOCK = 16             # robots a block at least when a small run is split over threads
# Blocks run side by side on the kernels' thread pool: the simulator's kept
# draws, deflections and torques are read and stored under this lock (module
# level: a simulator is copied and pickled for Dask workers).
_KEPT = threading.RLock()
KEPT_DEFLECTIONS = 96      # blocks of deflections kept between runs (they do not depend on δ)


@dataclass(frozen=True)
class Case:
    """Settings of one calibration run (SI)."""
    measurements: int
    measure: str
    noise_position: float
    noise_orientation: Optional[float]
    region: np.ndarray                 # (n, 2) joint box measured in
    select: str = "optimised"          # optimised | random
    index: str = "O1"
    candidates: int = 2000
    compliance: bool = True            # compliance in the true robot
    encoder: bool = True               # quantisation in the true robot
    identify_compliance: bool = False
    instrument_known: bool = True
    targets: Optional[np.ndarray] = None   # (K, 3) points on the measured frame, each measured
    #                                        in position (measure: position) [m]


@dataclass(frozen=True)
class CaseResult:
    case: Case
    q_measured: np.ndarray             # (m, n)
    observability: dict                # O1 … O5 of the measured set (nominal, scaled)
    error_before: np.ndarray           # (R, V) |dp| at the validation poses [m]
    error_after: np.ndarray            # (R, V)
    converged: np.ndarray              # (R,)
    deltas_true: np.ndarray            # (R, n_params)
    deltas_hat: np.ndarray             # (R, n_params)
    compliance_hat: Optional[np.ndarray]
    residual_after: Optional[np.ndarray] = None   # (R, V, 3) true − calibrated model [m]

    def summary(self, metric="max"):
        return {"before": accuracy_block(self.error_before, metric),
                "after": accuracy_block(self.error_after, metric)}


def accuracy_block(errors, metric="max", spec=None, yield_required=None, *, looks=1) -> dict:
    """Position-error figures of a population at validation poses, in mm;
    with a required yield, its verdict (`tolerance.stats.yield_judgement`,
    `looks` planned looks at a growing population)."""
    per_robot = robot_metric(errors, metric)
    out = {"mean_mm": float(errors.mean() * 1e3),
           "rms_mm": float(np.sqrt(np.mean(errors**2)) * 1e3),
           "max_mm": float(errors.max() * 1e3),
           "metric": metric,
           "robot_metric_mean_mm": float(per_robot.mean() * 1e3)}
    if per_robot.size >= 20:
        out["robot_metric_p95_mm"] = float(quantile_estimate(per_robot, 0.95).value * 1e3)
    if spec is not None:
        k = int(np.count_nonzero(per_robot <= spec))
        y = wilson_interval(k, per_robot.size)
        out.update({"spec_mm": spec * 1e3, "yield": y.value, "yield_ci": [y.low, y.high]})
        out["distribution"] = distribution_summary(per_robot * 1e3)   # for the report
        if yield_required is not None:
            out["yield_required"] = yield_required
            out.update(yield_judgement(k, per_robot.size, yield_required, looks=looks))
    return out


@dataclass(frozen=True)
class TrueState:
    """Simulated robots at commanded configurations (robot-major).

    encoder_errors : (R, m, n) motor position − reading [rad, m]
    q_link : (R, m, n) link values after the drives' deflection
    tilt : (R, m, 2) bearing tilt or None (no tilt)
    noise_position, noise_orientation : (R, m, 3) standard normal draws of
        the instrument noise (measured configurations only), or None
    """
    encoder_errors: np.ndarray
    q_link: np.ndarray
    tilt: Optional[np.ndarray]
    noise_position: Optional[np.ndarray] = None
    noise_orientation: Optional[np.ndarray] = None


class Simulator:
    """The calibration-side view of a design, built once."""

    def __init__(self, design, seed: Optional[int] = None):
        cal = design.calibration
        if cal is None:
            raise ValueError("the design has no `calibration` section")
        self.design = design
        self.model = design.model
        self.tolerances = design.tolerances
        self.cal = cal
        self.seed = design.analysis.seed if seed is None else int(seed)
        self.gravity = gravity_model(design)
        self.compliance = compliance_model(design, self.gravity)
        self.resolution = encoder_resolutions(design)
        self.drive_joints = sorted(self.compliance.drives) if self.compliance else []
        self._robots = {}
        self._poses = {}
        self._pop = None
        self._deflections = {}
        self._kept_draws = {}
        self._jac_key = self._jac = None
        self._rows = None
        self._tau = {}
        self.client = None          # a dask.distributed.Client: blocks of robots run there
        # the measured point: robot.tool, or the used tool `calibration.tool` names —
        # then robots are measured, identified and validated on the chain whose
        # tool is u (its errors δ' = tool_deltas(δ, u, δ_u)); results in δ
        self.measured = measured_tool(design)
        self.chain = self.model if self.measured is None else tool_model(self.model, self.measured)

    # -- robots ------------------------------------------------------------------
    def robot(self, r: int):
        """(true δ, true compliance model or None) of robot r."""
        if r not in self._robots:
            x = draw_inputs(self.tolerances, seed=self.seed, start=r, stop=r + 1)[0]
            cm = None
            if self.compliance is not None:
                cm = self.compliance.perturbed(MASS_TOLERANCE, payload_tolerance=PAYLOAD_TOLERANCE,
                                               rng=block_rng(self.seed, Stream.MASSES, r))
            self._robots[r] = (x, self.tolerances.to_deltas(x[None])[0], cm)
        return self._robots[r][1:]

    def robot_inputs(self, r: int) -> np.ndarray:
        """Robot r's random inputs x (n_inputs,) [m, rad]."""
        self.robot(r)
        return self._robots[r][0]

    def measured_deltas(self, deltas, a: int, b: int) -> np.ndarray:
        """The measured chain's errors δ' of robots a … b−1 with chain errors
        `deltas`: u's mount errors from their own stream (the forward mode's
        draws) folded into the last six; δ itself when robot.tool is measured."""
        u = self.measured
        if u is None:
            return deltas
        mounts = mount_deltas(self.design.tool_mounts, seed=self.seed, start=a, stop=b)
        return tool_deltas(deltas, u, mount_of(mounts, u))

    def chain_deltas(self, deltas_u) -> np.ndarray:
        """An estimate on the measured chain mapped back to the chain's own
        errors (E(δ̂_n) = T_rel·E(δ̂'_n)·T_rel⁻¹: u's mount error included, as a
        real calibration at u identifies it)."""
        return deltas_u if self.measured is None else from_tool_deltas(deltas_u, self.measured)

    def identify_cov(self, tolerance_cov=None):
        """Σ of the measured chain's errors the identification assumes."""
        if self.measured is None:
            return self.tolerances.delta_cov if tolerance_cov is None else tolerance_cov
        return measured_prior(self.design, tolerance_cov)

    def base_case(self) -> Case:
        c = self.cal
        return Case(measurements=c.measurements, measure=c.measure,
                    noise_position=c.noise_position, noise_orientation=c.noise_orientation,
                    region=c.limits, select=c.pose_select, index=c.observability_index,
                    candidates=c.candidates, identify_compliance=c.identify_compliance,
                    instrument_known=c.instrument_known)

    def instrument_true(self):
        """The instrument's real pose: the nominal one off by INSTRUMENT_ERROR (σ)."""
        from tolerance.transforms import error_transform
        rng = block_rng(self.seed, Stream.INSTRUMENT, 0)
        sig = np.array([INSTRUMENT_ERROR[1]] * 3 + [INSTRUMENT_ERROR[0]] * 3)
        return self.cal.T_instrument_base @ error_transform(rng.standard_normal(6) * sig)

    def validation_poses(self, n: int):
        ws = self.design.workspace
        return workspace_poses(ws.limits, n, "random", seed=self.seed,
                               stream=Stream.VALIDATION_POSES)

    def compliance_arguments(self, case: Case, q) -> dict:
        """identify's compliance arguments for configurations q: the drives'
        torques there when the case identifies compliance (else none)."""
        if case.identify_compliance and self.drive_joints:
            return dict(compliance_torques=self._torques(q), compliance_joints=self.drive_joints)
        return {}

    def _torques(self, q):
        if not self.drive_joints:
            return None
        # a what-if copy shares the dict: the torques are kept with whose they are
        key = (q.shape, q.tobytes(), tuple(self.drive_joints))
        with _KEPT:
            hit = self._tau.get(key)
            if hit is None or hit[0] is not self.gravity:
                if len(self._tau) > 8:
                    self._tau.clear()
                hit = self._tau[key] = (self.gravity, self.gravity.torques(q)[:, self.drive_joints])
        return hit[1]

    # -- measurement configurations ------------------------------------------------
    def measurement_poses(self, case: Case, *, variant: int = 0) -> np.ndarray:
        """The case's measurement configurations (selections are cached: the
        studies ask for the same ones many times)."""
        key = self._poses_key(case, variant)
        if key not in self._poses:
            self._poses[key] = self._measurement_poses(case, variant)
        return self._poses[key]

    @staticmethod
    def _poses_key(case: Case, variant: int = 0):
        return (case.measurements, case.measure, case.noise_position, case.noise_orientation,
                case.region.tobytes(), case.select, case.index, case.candidates,
                case.identify_compliance, variant)

    def _measurement_poses(self, case: Case, variant: int) -> np.ndarray:
        if case.select == "random":
            return workspace_poses(case.region, case.measurements, "random", seed=self.seed,
                                   stream=Stream.CALIBRATION_POSES)  if variant == 0 else \
                self._random_set(case, variant)
        cands = workspace_poses(case.region, case.candidates, "random", seed=self.seed,
                                stream=Stream.CANDIDATE_POSES)
        kw = self.compliance_arguments(case, cands)
        # O1 has a determinant-lemma update; the others need a spectrum per
        # candidate and swap, so their exchange phase gets fewer sweeps.
        settings = dict(m=case.measurements, index=case.index, measure=case.measure,
                        noise_position=case.noise_position,
                        noise_orientation=case.noise_orientation,
                        max_sweeps=10 if case.index == "O1" else 2,
                        rng=(self.seed, int(Stream.CALIBRATION_POSES), 0))
        idx = selection_cache.selected(
            self.chain, cands, case.measurements, settings, kw,
            lambda: select_poses(self.chain, cands, case.measurements, index=case.index,
                                 measure=case.measure, noise_position=case.noise_position,
                                 noise_orientation=case.noise_orientation,
                                 max_sweeps=settings["max_sweeps"],
                                 rng=block_rng(self.seed, Stream.CALIBRATION_POSES, 0), **kw))
        return cands[idx]

    def _random_set(self, case, variant):
        rng = block_rng(self.seed, Stream.CALIBRATION_POSES, variant)
        lo, hi = case.region[:, 0], case.region[:, 1]
        return lo + rng.random((case.measurements, lo.size)) * (hi - lo)

    def observability(self, case: Case, q) -> dict:
        res = identify(self.chain, q, self.chain.tool_position(q), noise_position=case.noise_position,
                       noise_orientation=case.noise_orientation,
                       measured_rotations=self.chain.tool_pose(q)[..., :3, :3]
                       if case.measure == "pose" else None, max_iter=1)
        return res.observability()

    # -- the population, robot-major arrays -------------------------------------------
    def population(self, stop: int):
        """Inputs x (stop, n_inputs), errors δ (stop, n_params), link masses
        (stop, n) and payload masses (stop,) of robots 0 … stop−1 (None, None
        for the masses without drives). Robot r's rows are `robot(r)`'s:
        counter-based inputs, masses from its own block of Stream.MASSES."""
        with _KEPT:
            return self._population(stop)

    def _population(self, stop: int):
        have = 0 if self._pop is None else self._pop[0].shape[0]
        if stop > have:
            x, d, lm, pm = self._draw(have, stop)
            if self._pop is not None:
                x, d = np.concatenate([self._pop[0], x]), np.concatenate([self._pop[1], d])
                if lm is not None:
                    lm, pm = np.concatenate([self._pop[2], lm]), np.concatenate([self._pop[3], pm])
            self._pop = (x, d, lm, pm)
        x, d, lm, pm = self._pop
        return x[:stop], d[:stop], None if lm is None else lm[:stop], \
            None if pm is None else pm[:stop]

    def rows(self, a: int, b: int):
        """`population`'s rows a … b−1, drawn alone when they are not kept
        (a worker simulating one block draws only its own robots)."""
        with _KEPT:
            have = 0 if self._pop is None else self._pop[0].shape[0]
            if b <= have:
                return tuple(None if v is None else v[a:b] for v in self._pop)
            if a <= have:
                return tuple(None if v is None else v[a:b] for v in self.population(b))
            if self._rows is None or self._rows[0] != (a, b):
                self._rows = ((a, b), self._draw(a, b))
            return self._rows[1]

    def _draw(self, a, b):
        x = draw_inputs(self.tolerances, seed=self.seed, start=a, stop=b)
        d = self.tolerances.to_deltas(x)
        lm = pm = None
        if self.compliance is not None:
            g = self.compliance.gravity
            n = self.model.n_joints
            tol = np.r_[np.full(n, MASS_TOLERANCE), PAYLOAD_TOLERANCE]
            # perturb_masses, robot by robot (one generator each), in arrays
            eps = np.array([block_rng(self.seed, Stream.MASSES, r).uniform(-1.0, 1.0, n + 1)
                            for r in range(a, b)]).reshape(-1, n + 1) * tol
            lm = np.maximum(g.masses * (1.0 + eps[:, :n]), 0.0)
            pm = np.maximum(g.payload_mass * (1.0 + eps[:, n]), 0.0)
        return x, d, lm, pm

    def _draws(self, stream, a, b, shape_of, key=None):
        """Per-robot draws of robots a … b−1 from their own blocks of a stream:
        shape_of(rng) draws one robot's arrays (a tuple); kept under key."""
        k = (self.seed, stream, key, a, b)
        with _KEPT:
            if key is not None and k in self._kept_draws:
                return self._kept_draws[k]
        first = shape_of(block_rng(self.seed, stream, a))
        out = tuple(None if x is None else np.empty((b - a,) + x.shape) for x in first)
        for r in range(a, b):
            part = first if r == a else shape_of(block_rng(self.seed, stream, r))
            for o, x in zip(out, part):
                if o is not None:
                    o[r - a] = x
        if key is not None:
            with _KEPT:
                if len(self._kept_draws) >= KEPT_DEFLECTIONS:
                    self._kept_draws.pop(next(iter(self._kept_draws)))
                self._kept_draws[k] = out
        return out

    def _links(self, role, q, e, res, a, b, lm, pm, cm_on):
        """(q_link, tilt) of robots a … b−1 at motor positions q + e (R, m, n),
        e drawn with resolutions res; the deflections (which do not depend on
        δ) are kept for the next run of this compliance model."""
        q_motor = q[None] + e if e is not None else np.broadcast_to(q, (b - a,) + q.shape)
        if not cm_on:
            return np.array(q_motor), None
        key = (role, q.shape, q.tobytes(), None if e is None else np.asarray(res).tobytes(), a, b)
        with _KEPT:
            hit = self._deflections.get(key)
        # a copy of the simulator with other drives shares the dict: check whose it is
        if hit is None or hit[0] is not self.compliance:
            d = deflect_near(self.compliance, q, e, lm, pm)
            hit = (self.compliance, d.q_link, d.tilt if np.any(d.tilt != 0.0) else None)
            # every block of a grown population, measured and validation sets,
            # for the design and a what-if model or two (~16 MB per block)
            with _KEPT:
                if len(self._deflections) >= KEPT_DEFLECTIONS:
                    self._deflections.pop(next(iter(self._deflections)))
                self._deflections[key] = hit
        return hit[1:]

    def _state(self, case: Case, role: str, q, a: int, b: int) -> "TrueState":
        """Robots a … b−1 at commanded configurations q as `run` simulates
        them: role "measured" (the draws of `simulate_measurements` from
        Stream.NOISE: encoder, position noise, orientation noise) or
        "validation" (`true_positions`' encoder draws from Stream.ENCODER)."""
        m, n = q.shape
        pose = case.measure == "pose" or case.targets is not None   # targets: a second draw
        _, _, lm, pm = self.rows(a, b)
        cm_on = case.compliance and self.compliance is not None and not self.compliance.is_rigid
        res = self.resolution if case.encoder else None
        n_pos = n_rot = None
        if role == "measured":
            res_m = np.zeros(n) if res is None else res
            u, n_pos, n_rot = self._draws(
                Stream.NOISE, a, b, lambda g: (g.random((m, n)), g.standard_normal((m, 3)),
                                               g.standard_normal((m, 3)) if pose else None),
                key=(m, n, pose))
            e, res_key = (u - 0.5) * res_m, res_m
        elif res is not None and np.any(res > 0.0):
            (u,) = self._draws(Stream.ENCODER, a, b, lambda g: (g.random((m, n)),), key=(m, n))
            e, res_key = (u - 0.5) * res, res
        else:
            e = res_key = None
        ql, tilt = self._links(role, q, e, res_key, a, b, lm if cm_on else None,
                               pm if cm_on else None, cm_on)
        return TrueState(np.zeros((b - a,) + q.shape) if e is None else e, ql, tilt, n_pos, n_rot)

    def drives_inert(self, case: Case) -> bool:
        """True when switching `case`'s compliance and encoder quantisation
        off changes nothing simulated: no compliant drive or bearing deflects
        and no encoder quantises (`_state` then draws and computes the same)."""
        cm = self.compliance
        still = not case.compliance or cm is None or cm.is_rigid
        exact = not case.encoder or self.resolution is None or not np.any(self.resolution > 0)
        return still and exact

    def true_state(self, case: Case, q, robots: int, *, role: str = "validation") -> "TrueState":
        """`_state` of robots 0 … robots−1 (what-if studies that take the
        simulated robots apart: the same draws and deflections as `run`)."""
        parts = [self._state(case, role, np.asarray(q, dtype=float), a, b)
                 for a, b in robot_spans(0, robots)]
        cat = lambda k: None if getattr(parts[0], k) is None else \
            np.concatenate([getattr(p, k) for p in parts])
        st = TrueState(*(cat(f.name) for f in dataclasses.fields(TrueState)))
        if st.tilt is None:
            st = dataclasses.replace(st, tilt=np.zeros(st.q_link.shape[:2] + (2,)))
        return st

    @staticmethod
    def _mounted(model, q_link, tilt, deltas):
        """Noise-free tool poses T (R, m, 4, 4) of robots at their link values
        (simulate.true_poses, robot-major)."""
        Rr, p = tool_poses(model, q_link, deltas)
        T = np.zeros(p.shape[:2] + (4, 4))
        T[..., :3, :3], T[..., :3, 3], T[..., 3, 3] = Rr, p, 1.0
        if tilt is not None:
            T = homogeneous(rot_x(tilt[..., 0]) @ rot_y(tilt[..., 1]), np.zeros(3)) @ T
        return T

    @staticmethod
    def _mounted_positions(model, q_link, tilt, deltas, q_ref):
        """The tool positions (R, m, 3) of `_mounted`, without building the
        4×4 poses: the chain near the commanded q_ref (m, n) (`near_chain`),
        the bearing tilt Rx(t_x)·Ry(t_y) applied to the positions component by
        component (the validation needs no rotations)."""
        p = near_positions(model, q_ref, q_link, deltas)
        if tilt is None:
            return p
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        ca, sa = np.cos(tilt[..., 0]), np.sin(tilt[..., 0])
        cb, sb = np.cos(tilt[..., 1]), np.sin(tilt[..., 1])
        x1, z1 = cb * x + sb * z, cb * z - sb * x          # Ry(t_y)
        out = np.empty_like(p)
        out[..., 0], out[..., 1], out[..., 2] = x1, ca * y - sa * z1, sa * y + ca * z1
        return out

    # -- one case --------------------------------------------------------------------
    def run(self, case: Case, robots: int, validation: np.ndarray, *, q_measured=None,
            scale=None, tolerance_cov=None, start: int = 0,
            block: Optional[int] = None) -> CaseResult:
        """Calibrate robots start … robots−1 and validate them.

        start : the first robot (a population grows by whole robots: robot r
            is the same whatever else is simulated, and whatever the block).

        scale : (n_inputs,) factors on the tolerance bands — robot r then has
            inputs scale·x_r (a band ±t becomes ±scale·t; the same robots,
            masses, noise and encoder errors: common random numbers).
        tolerance_cov : Σ_δ the identification assumes (weak directions);
            default the design's.
        block : robots simulated at once, and one task each on a Dask cluster
            (`client`); robot r's figures are the same, bit for bit, whatever
            the block or the worker: its draws come from its own blocks of the
            streams and every step is row by row.
        """
        q = np.asarray(self.measurement_poses(case) if q_measured is None else q_measured,
                       dtype=float)
        validation = np.asarray(validation, dtype=float)
        self._check_scale(scale)
        parts = self._blocks(_run_block, start, robots, block,
                             (case, q, validation, scale, tolerance_cov))
        cat = lambda k: None if parts[0][k] is None else np.concatenate([p[k] for p in parts])
        return CaseResult(case, q, self.observability(case, q), cat("before"), cat("after"),
                          cat("converged"), cat("deltas"), cat("delta_hat"), cat("compliance"),
                          cat("residual"))

    def rerun(self, base: CaseResult, validation, *, scale, tolerance_cov=None,
              block: Optional[int] = None, gain=None) -> CaseResult:
        """`run` of base's robots (0 … R−1) with bands ×scale, the same draws:
        measured and identified exactly; validated to first order in the
        change — residual' = residual + J_v·((δ'−δ) − (δ̂'−δ̂)) + J_q·(ĉ'−ĉ)·τ,
        J_v, J_q the nominal chain's error and joint Jacobians at the
        validation poses. The term left out is of second order: the tool's
        movement times the robot's distance from the nominal chain (its errors,
        deflections and instrument frame, ~1e-3 rad) — under a micrometre for
        the PUMA's bands ×3 to ×10. Each validation FK is replaced by a
        product with one (V·3, n_params) matrix, so a re-simulation costs the
        measurements and identifications. `error_before` stays base's (the
        uncalibrated robots are the forward Monte Carlo's business).

        gain : (n_unknowns, n_params), optional — the linearised
            identification's response of the estimate to the measured chain's
            errors, G = E·A_δ (`calibration.transfer.linear_estimator`). With
            it the identification is carried to first order too — Δθ̂ = G·Δδ,
            the measurements moved by the nominal stack — for a prior that
            fits the same directions as base's (then E, and G, are the same):
            an error of the same order as the validation's, the robot's
            distance from the nominal chain times the change, and no
            measurement or identification at all."""
        if base.residual_after is None:
            raise ValueError("rerun needs the base run's residual vectors")
        validation = np.asarray(validation, dtype=float)
        self._check_scale(scale)
        R = base.deltas_true.shape[0]
        parts = self._blocks(_rerun_block, 0, R, block,
                             (base.case, base.q_measured, validation, scale, tolerance_cov,
                              gain),
                             per_block=lambda a, b: (
                                 base.deltas_true[a:b], base.deltas_hat[a:b],
                                 None if base.compliance_hat is None else base.compliance_hat[a:b],
                                 base.residual_after[a:b], base.converged[a:b]))
        cat = lambda k: None if parts[0][k] is None else np.concatenate([p[k] for p in parts])
        residual = cat("residual")
        return CaseResult(base.case, base.q_measured, base.observability, base.error_before,
                          np.linalg.norm(residual, axis=-1), cat("converged"), cat("deltas"),
                          cat("delta_hat"), cat("compliance"), residual)

    def rerun_gain(self, case: Case, q, tolerance_cov):
        """`rerun`'s gain G = E·A_δ (the measured chain's linearised
        identification at the measurement configurations q) when the prior
        tolerance_cov fits the same directions as the design's — then both
        priors give the same E — else None (and for flange targets, which the
        linearisation does not know)."""
        if case.targets is not None:
            return None
        from .transfer import linear_estimator
        pose = case.measure == "pose"
        kw = self.compliance_arguments(case, q)
        est = [linear_estimator(self.chain, q, measure=case.measure,
                                noise_position=case.noise_position,
                                noise_orientation=case.noise_orientation if pose else None,
                                tolerance_cov=self.identify_cov(cov), **kw)
               for cov in (None, tolerance_cov)]
        if not np.array_equal(est[0].E, est[1].E):
            return None
        k = est[1].n_params
        return est[1].E @ (est[1].A[:, :k] * est[1].D[:k])

    def _blocks(self, fn, start, stop, block, shared, per_block=None):
        """fn(sim, *shared, a, b, *per_block(a, b)) for the blocks of robots
        start … stop−1, in order: here, or one task per block on `client`
        (the simulator shipped with each, without its kept draws and
        deflections)."""
        spans = robot_spans(start, stop, block)
        extra = (lambda a, b: ()) if per_block is None else per_block
        if self.client is None:
            if len(spans) < 2 or threads() < 2 or in_pool():
                return [fn(self, *shared, a, b, *extra(a, b)) for a, b in spans]
            # side by side on the kernels' pool: a block's own compiled loops
            # then run inline (in_pool), its numpy and LAPACK work release the
            # GIL, and every robot is computed by the same code, so the same bits
            futures = [pool().submit(fn, self, *shared, a, b, *extra(a, b)) for a, b in spans]
            with stopping(futures):
                return [f.result() for f in futures]
        # the simulator (~0.2 MB) goes with every task, not scattered: a task
        # then carries all it needs, and the scheduler can run it again on
        # another worker when one is lost (scattered data has no recipe, so a
        # worker stalled in a first compile took its tasks' input with it)
        client, light = self.client, self.for_worker()
        futures = [client.submit(_on_worker, fn, light, shared, a, b, extra(a, b), pure=False)
                   for a, b in spans]
        return [f.result() for f in futures]

    def for_worker(self) -> "Simulator":
        """A copy to ship: no client, nothing kept (each task starts afresh)."""
        out = copy.copy(self)
        out.client = None
        out._deflections, out._kept_draws, out._robots = {}, {}, {}
        out._pop = out._rows = None
        out._poses, out._tau = dict(self._poses), dict(self._tau)
        return out

    def _check_scale(self, scale):
        if scale is None:
            return
        scale = np.asarray(scale, dtype=float)
        if scale.shape != (self.tolerances.n_inputs,) or np.any(~(scale > 0)):
            raise ValueError(f"scale must hold {self.tolerances.n_inputs} positive factors")

    def _validate(self, case, validation, truth, pop):
        """(before, residual) of robots whose true tool positions at the
        validation poses are `truth`, identified as `pop`."""
        model = self.chain
        if not case.instrument_known:
            # both sides in the instrument frame, then back through the nominal pose
            D = self._instrument_offset(case)
            truth = truth @ D[:3, :3].T + D[:3, 3]
        before = np.linalg.norm(truth - model.tool_position(validation), axis=-1)
        q_val = np.broadcast_to(validation, (truth.shape[0],) + validation.shape).copy()
        if pop.compliance is not None:
            tau = self._torques(validation)                                      # (V, k)
            q_val[..., self.drive_joints] -= pop.compliance[:, None, :] * tau[None]
        return before, truth - near_positions(model, validation, q_val, pop.delta)

    def _first_order(self, case, validation, change, dc):
        """The change of the residuals at the validation poses (R, V, 3) that
        an error change `change` (R, n_params) left after the identification
        and a compliance change dc (R, k) or None bring, to first order."""
        J_v, J_q = self._validation_jacobians(validation)
        V = validation.shape[0]
        d = (change @ J_v.reshape(V * 3, -1).T).reshape(change.shape[0], V, 3)
        if dc is not None:
            # pred(q − ĉ·τ): ∂pred/∂ĉ_k = −J_q[:, k]·τ_k, so −Δpred = +J_q·(Δĉ·τ)
            tau = self._torques(validation)                               # (V, k)
            d += np.einsum("vik,rk->rvi", J_q[..., self.drive_joints] * tau[:, None, :], dc)
        if not case.instrument_known:
            d = d @ self._instrument_offset(case)[:3, :3].T
        return d

    def _validation_jacobians(self, validation):
        """(J_v (V, 3, n_params), J_q (V, 3, n)) of the nominal chain (kept)."""
        key = validation.tobytes()
        with _KEPT:
            if self._jac_key != key:
                _, _, Jd, Jq = _chain(self.chain, validation, np.zeros((1, self.model.n_params)),
                                      pose=False, joint=True)
                self._jac = (np.ascontiguousarray(Jd[0, :, :3]),
                             np.ascontiguousarray(Jq[0, :, :3]))
                self._jac_key = key
            return self._jac

    def _deltas(self, start, robots, scale):
        """δ of robots start … robots−1, with bands ×scale when given."""
        X, deltas = self.rows(start, robots)[:2]
        if scale is None:
            return deltas
        return self.tolerances.to_deltas(np.asarray(scale, dtype=float) * X)

    def _instrument(self, case):
        # An unknown instrument pose: the robot really stands at T_true; the
        # identification uses the nominal one and the base errors absorb the
        # difference (As_0·E(δ_0) spans any left-hand error). Accuracy is then
        # judged in the instrument's frame, where the calibrated model is right.
        return self.cal.T_instrument_base if case.instrument_known else self.instrument_true()

    def _instrument_offset(self, case):
        """Where the instrument really is, in the frame of the nominal pose the
        identification assumes (identity when the pose is known)."""
        return np.linalg.solve(self.cal.T_instrument_base, self._instrument(case))

    def _measure(self, case, q, deltas, a, b, *, validation):
        """What the instrument records of robots a … b−1 (errors `deltas`) at
        q (positions (R, m, 3), rotations (R, m, 3, 3) or None), and with
        validation poses the true tool positions there (R, V, 3), base frame;
        `deltas` the measured chain's (`measured_deltas`)."""
        model, pose = self.chain, case.measure == "pose"
        T_true = self._instrument(case)
        sp = np.broadcast_to(np.asarray(case.noise_position, dtype=float), (3,))
        so = np.broadcast_to(np.asarray(case.noise_orientation if pose and
                                        case.noise_orientation is not None else 0.0,
                                        dtype=float), (3,))
        st = self._state(case, "measured", q, a, b)
        meas_R = None
        if case.targets is not None:
            return self._measure_targets(case, q, deltas, a, b, st, T_true, sp), None, \
                self._validation_truth(case, deltas, a, b, validation)
        if pose:
            T_inst = T_true @ self._mounted(model, st.q_link, st.tilt, deltas)
            p_true, true_R = T_inst[..., :3, 3], T_inst[..., :3, :3]
            if np.any(so > 0.0):
                noise = Rotation.from_rotvec((st.noise_orientation * so).reshape(-1, 3))
                meas_R = noise.as_matrix().reshape(true_R.shape) @ true_R
            else:
                meas_R = true_R
        else:
            p_true = self._mounted_positions(model, st.q_link, st.tilt, deltas, q) \
                @ T_true[:3, :3].T + T_true[:3, 3]
        meas_p = p_true + st.noise_position * sp if np.any(sp > 0.0) else p_true
        return meas_p, meas_R, self._validation_truth(case, deltas, a, b, validation)

    def _validation_truth(self, case, deltas, a, b, validation):
        if validation is None:
            return None
        st = self._state(case, "validation", validation, a, b)
        return self._mounted_positions(self.chain, st.q_link, st.tilt, deltas, validation)

    def _measure_targets(self, case, q, deltas, a, b, st, T_true, sp):
        """The K targets' recorded positions (R, m, K, 3), instrument frame:
        target 0 with the position-noise draw, 1 with the orientation-noise
        draw, the others with `target_noise`."""
        T = T_true @ self._mounted(self.chain, st.q_link, st.tilt, deltas)
        p = T[..., None, :3, 3] + np.einsum("rmij,kj->rmki", T[..., :3, :3], case.targets)
        K = len(case.targets)
        draws = [st.noise_position, st.noise_orientation][:K] + \
            [target_noise(self.seed, a, b, k, q.shape[0]) for k in range(2, K)]
        return p + np.stack(draws, axis=2) * sp

    def _identify(self, case, q, meas_p, meas_R, tolerance_cov):
        pose = case.measure == "pose"
        return identify_population(self.chain, q, meas_p, measured_rotations=meas_R,
                                   targets=case.targets, noise_position=case.noise_position,
                                   noise_orientation=case.noise_orientation if pose else None,
                                   tolerance_cov=self.identify_cov(tolerance_cov),
                                   T_instrument_base=self.cal.T_instrument_base,
                                   **self.compliance_arguments(case, q))


def robot_spans(start: int, stop: int, block: Optional[int] = None) -> list:
    """The blocks (a, b) robots start … stop−1 are simulated in: `block`
    robots each when given; else ROBOT_BLOCK, or, for a run of fewer, one
    block per thread of the kernels' pool (at least MIN_BLOCK robots), so
    that a small population keeps both cores busy. A robot's figures do not
    depend on its block; the rule only has to be the same for the runs that
    share kept deflections (`run`, `true_state`).

    >>> robot_spans(0, 600), robot_spans(200, 300, 64)
    ([(0, 256), (256, 512), (512, 600)], [(200, 264), (264, 300)])
    """
    n = stop - start
    if block is None:
        block = ROBOT_BLOCK if n > ROBOT_BLOCK else max(MIN_BLOCK, -(-n // threads()))
    return [(a, min(stop, a + block)) for a in range(start, stop, int(block))]


def target_noise(seed, a, b, k, m) -> np.ndarray:
    """Unit normal draws (b − a, m, 3) of target k ≥ 2's noise for robots
    a … b−1 (one generator per robot and target)."""
    return np.array([np.random.Generator(np.random.SFC64(np.random.SeedSequence(
        [r, int(Stream.NOISE), seed, k]))).standard_normal((m, 3)) for r in range(a, b)])


def _run_block(sim, case, q, validation, scale, tolerance_cov, a, b) -> dict:
    """Robots a … b−1 of `Simulator.run`: measured, identified, validated."""
    deltas = sim._deltas(a, b, scale)
    meas_p, meas_R, truth = sim._measure(case, q, sim.measured_deltas(deltas, a, b), a, b,
                                         validation=validation)
    pop = sim._identify(case, q, meas_p, meas_R, tolerance_cov)
    before, residual = sim._validate(case, validation, truth, pop)
    return {"before": before, "after": np.linalg.norm(residual, axis=-1),
            "converged": pop.converged, "deltas": deltas, "delta_hat": sim.chain_deltas(pop.delta),
            "compliance": pop.compliance, "residual": residual}


def _rerun_block(sim, case, q, validation, scale, tolerance_cov, gain, a, b, deltas0, hat0,
                 compliance0, residual0, converged0) -> dict:
    """Robots a … b−1 of `Simulator.rerun` (their base rows given)."""
    deltas = sim._deltas(a, b, scale)
    d_u = sim.measured_deltas(deltas, a, b)
    if sim.measured is not None:     # the change on the measured chain, where J_v is
        deltas0, hat0 = sim.measured_deltas(deltas0, a, b), tool_deltas(hat0, sim.measured)
    if gain is None:
        meas_p, meas_R, _ = sim._measure(case, q, d_u, a, b, validation=None)
        pop = sim._identify(case, q, meas_p, meas_R, tolerance_cov)
        delta_hat, compliance, converged = pop.delta, pop.compliance, pop.converged
    else:
        k = d_u.shape[1]
        step = (d_u - deltas0) @ gain.T                              # Δθ̂ (b − a, n_unknowns)
        delta_hat, converged = hat0 + step[:, :k], converged0
        compliance = None if compliance0 is None else compliance0 + step[:, k:]
    dc = None if compliance is None else compliance - compliance0
    residual = residual0 + sim._first_order(case, validation, (d_u - deltas0)
                                            - (delta_hat - hat0), dc)
    return {"converged": converged, "deltas": deltas, "delta_hat": sim.chain_deltas(delta_hat),
            "compliance": compliance, "residual": residual}


def _on_worker(fn, sim, shared, a, b, extra):
    """One block on a Dask worker, on a copy of the shipped simulator (tasks
    running side by side on one worker share nothing)."""
    return fn(sim.for_worker(), *shared, a, b, *extra)


# -- the report's numbers ---------------------------------------------------------------
def identification_report(sim: Simulator, case: Case, q) -> dict:
    """Identifiability of the measured set on robot 0 (counts, words, indices)."""
    delta, cm = sim.robot(0)
    delta = sim.measured_deltas(delta[None], 0, 1)[0]      # the measured chain's
    pose = case.measure == "pose"
    m = simulate_measurements(sim.chain, delta, q, encoder_resolution=sim.resolution,
                              compliance=cm, measure=case.measure,
                              noise_position=case.noise_position,
                              noise_orientation=case.noise_orientation if pose else 0.0,
                              T_instrument_base=sim.cal.T_instrument_base,
                              rng=block_rng(sim.seed, Stream.NOISE, 0))
    kw = sim.compliance_arguments(case, q)
    res = identify(sim.chain, q, m.positions, measured_rotations=m.rotations if pose else None,
                   noise_position=case.noise_position,
                   noise_orientation=case.noise_orientation if pose else None,
                   tolerance_cov=sim.identify_cov(),
                   T_instrument_base=sim.cal.T_instrument_base, **kw)
    obs = res.observability()
    table = res.table()
    rms = lambda d: {k: (float(v) * (1e3 if k == "position" else 180 / np.pi))
                     for k, v in d.items() if v is not None}
    return {
        "parameters": [{"name": name, "unit": unit, "estimate": float(est), "std": float(std),
                        "true": None if true_value is None else float(true_value)}
                       for name, unit, est, std, true_value in zip(
                           res.names, table["unit"], table["estimate"], table["std"],
                           _true_of(sim, delta, res.names, table["unit"]))],
        "residual_rms_before": rms(res.residual_rms_before),
        "residual_rms_after": rms(res.residual_rms_after),
        "residual_units": {"position": "mm", "orientation": "deg"},
        "parameters_total": int(res.n_params_total),
        "parameters_identifiable": int(res.n_identifiable),
        "parameters_fitted": int(res.n_fitted),
        "literature_count": int(res.generic_count),
        "unidentifiable": list(res.unidentifiable),
        "weak_directions": [str(w) for w in res.weak_directions],
        "condition_number": float(res.condition_number),
        "observability": {k: float(obs[k]) for k in ("O1", "O2", "O3", "O4", "O5")},
        "singular_values": [float(s) for s in res.singular_values],
        "converged": bool(res.success),
        "iterations": int(res.iterations),
        "notes": list(res.notes),
        "column_scaling": f"angles × L = {res.scale_length * 1e3:.1f} mm (sum of link "
                          f"translations); rows whitened by the instrument σ",
    }


def _true_of(sim, delta, names, units):
    """The simulated robot's true value of each unknown, in its unit."""
    conv = {"mm": 1e3, "deg": 180.0 / np.pi}
    index = {p: i for i, p in enumerate(sim.model.param_names)}
    return [delta[index[name]] * conv.get(unit, 1.0) if name in index else None
            for name, unit in zip(names, units)]


def _run_points(sim, points, robots, validation):
    """CaseResults of a study's points [(case, q or None)]. On a cluster the
    points go out together in as many tasks as the cluster has threads, each
    a run of consecutive points on one copy of the simulator (points at the
    same measured poses share its deflections and draws, as here); a point's
    numbers are those of `Simulator.run` here, bit for bit."""
    if sim.client is None:
        return [sim.run(case, robots, validation, q_measured=q) for case, q in points]
    slots = max(1, min(len(points), sum(sim.client.nthreads().values())))
    cut = np.linspace(0, len(points), slots + 1).round().astype(int)
    light = sim.for_worker()
    futures = [sim.client.submit(_points_on_worker, light, points[a:b], robots, validation,
                                 pure=False) for a, b in zip(cut[:-1], cut[1:])]
    return [r for f in futures for r in f.result()]


def _points_on_worker(sim, points, robots, validation):
    sim = sim.for_worker()
    return [sim.run(case, robots, validation, q_measured=q) for case, q in points]


def _poses_of(sim, cases):
    """The measurement configurations of several cases, kept: on a cluster
    the selections not yet kept run as tasks side by side (each the one
    `measurement_poses` makes here, bit for bit)."""
    if sim.client is None:
        return [sim.measurement_poses(c) for c in cases]
    keys = [sim._poses_key(c) for c in cases]
    todo = {k: c for k, c in zip(keys, cases) if k not in sim._poses}
    light = sim.for_worker()
    futures = {k: sim.client.submit(_poses_on_worker, light, c, pure=False)
               for k, c in todo.items()}
    for k, f in futures.items():
        sim._poses[k] = f.result()
    return [sim._poses[k] for k in keys]


def _poses_on_worker(sim, case):
    return sim.for_worker().measurement_poses(case)


def study_measurements(sim, validation, counts=(10, 20, 40, 80, 160), robots=STUDY_ROBOTS):
    cases = [dataclasses.replace(sim.base_case(), measurements=int(m), select="random")
             for m in counts]
    results = _run_points(sim, [(c, None) for c in cases], robots, validation)
    return [{"measurements": int(m), **_after_figures(r)} for m, r in zip(counts, results)]


def study_noise(sim, validation, levels=(0.005e-3, 0.01e-3, 0.02e-3, 0.05e-3, 0.1e-3, 0.2e-3),
                robots=STUDY_ROBOTS):
    base = sim.base_case()
    q = sim.measurement_poses(base)
    results = _run_points(sim, [(dataclasses.replace(base, noise_position=float(s)), q)
                                for s in levels], robots, validation)
    return [{"noise_mm": s * 1e3, **_after_figures(r)} for s, r in zip(levels, results)]


def study_compliance(sim, validation, robots=STUDY_ROBOTS):
    """The seed's Table 1: compliance off / on / on and identified."""
    base = sim.base_case()
    q = sim.measurement_poses(base)
    variants = [("no compliance", dict(compliance=False, identify_compliance=False)),
                ("compliance, geometric calibration", dict(compliance=True, identify_compliance=False))]
    if sim.drive_joints:
        variants.append(("compliance, compliances identified",
                         dict(compliance=True, identify_compliance=True)))
    results = _run_points(sim, [(dataclasses.replace(base, **kw), q) for _, kw in variants],
                          robots, validation)
    return [{"case": label, **_after_figures(r), **_before_figures(r)}
            for (label, _), r in zip(variants, results)]


REGION_SHARES = (0.25, 0.5, 0.75)    # boxes of the region study: a share of each joint's range


def study_region(sim, validation, robots=STUDY_ROBOTS, shares=REGION_SHARES):
    """Calibrate in boxes of growing size and validate over the whole
    workspace: boxes of each joint's range × share about the measured
    region's centre (kept within the limits), the measured region itself (or
    the middle half of every joint range when the design names none), and the
    whole workspace. Each row says the box's share of the joint ranges (mean
    over the joints), so the study is a curve."""
    base = sim.base_case()
    full = sim.design.workspace.limits
    span = full[:, 1] - full[:, 0]
    region = base.region
    if np.allclose(region, full):
        mid, half = full.mean(axis=1), 0.25 * span
        region = np.stack([mid - half, mid + half], axis=1)
    centre = region.mean(axis=1)
    boxes = []
    for s in shares:
        lo = np.clip(centre - 0.5 * s * span, full[:, 0], full[:, 1] - s * span)
        boxes.append((f"{100 * s:g} % of each joint range", np.stack([lo, lo + s * span], axis=1)))
    boxes = [(label, box) for label, box in boxes
             if not np.allclose(box, region) and not np.allclose(box, full)]
    boxes += [("limited region", region), ("whole workspace", full)]
    share = lambda box: float(np.mean((box[:, 1] - box[:, 0]) / np.where(span > 0, span, 1.0)))
    boxes.sort(key=lambda b: share(b[1]))
    cases = [dataclasses.replace(base, region=box) for _, box in boxes]
    results = _run_points(sim, list(zip(cases, _poses_of(sim, cases))), robots, validation)
    return [{"calibrated_in": label, "range_share": share(box), **_after_figures(r)}
            for (label, box), r in zip(boxes, results)]


def study_observability(sim, validation, sets=12, robots=10):
    """Index of random pose sets (same size, same region) vs achieved accuracy."""
    base = dataclasses.replace(sim.base_case(), select="random")
    points = [(base, sim.measurement_poses(base, variant=k)) for k in range(1, sets + 1)]
    rows = [{"set": k, **{i: float(r.observability[i]) for i in ("O1", "O2", "O3", "O4", "O5")},
             "after_rms_mm": float(np.sqrt(np.mean(r.error_after**2)) * 1e3)}
            for k, r in enumerate(_run_points(sim, points, robots, validation), start=1)]
    corr = {}
    acc = np.array([row["after_rms_mm"] for row in rows])
    for i in ("O1", "O2", "O3", "O4", "O5"):
        vals = np.array([row[i] for row in rows])
        rho = spearmanr(vals, acc).statistic if np.ptp(vals) > 0 else np.nan
        corr[i] = None if not np.isfinite(rho) else float(rho)
    return {"sets": rows, "spearman_vs_after_rms": corr,
            "reading": "a good predictor has a strongly negative correlation "
                       "(larger index, smaller error)"}


def _after_figures(r: CaseResult):
    e = r.error_after
    return {"after_mean_mm": float(e.mean() * 1e3), "after_rms_mm": float(np.sqrt(np.mean(e**2)) * 1e3),
            "after_max_mm": float(e.max() * 1e3)}


def _before_figures(r: CaseResult):
    e = r.error_before
    return {"before_mean_mm": float(e.mean() * 1e3), "before_rms_mm": float(np.sqrt(np.mean(e**2)) * 1e3),
            "before_max_mm": float(e.max() * 1e3)}


def study_selection(sim, validation, robots=STUDY_ROBOTS):
    """Optimised pose selection against random sets of the same size and region."""
    base = sim.base_case()
    labelled = (("optimised (" + base.index + ")", dataclasses.replace(base, select="optimised")),
                ("random", dataclasses.replace(base, select="random")))
    cases = [c for _, c in labelled]
    results = _run_points(sim, list(zip(cases, _poses_of(sim, cases))), robots, validation)
    return [{"selection": label, base.index: float(r.observability[base.index]),
             **_after_figures(r)} for (label, _), r in zip(labelled, results)]


STUDIES = {
    "selection": study_selection,
    "measurements": study_measurements,
    "noise": study_noise,
    "compliance": study_compliance,
    "region": study_region,
    "observability": study_observability,
}


@dataclass(frozen=True, eq=False)
class Prepared:
    """The design's calibration case run once on its robots: what the
    calibration block and the inverse mode both start from."""
    sim: Simulator
    case: Case
    q: np.ndarray                      # measurement configurations (m, n)
    validation: np.ndarray             # (V, n)
    robots: int
    main: CaseResult
    looks: int = 1                     # planned looks of a growing population (its verdict)
    growth: Optional[dict] = None      # how it grew (`tolerance.decisions.grow`)


def prepare_calibration(design, *, seed=None, robots=None, client=None) -> Prepared:
    """The design's calibration case on its robots (`client`: a Dask client
    the blocks of robots run on)."""
    sim = Simulator(design, seed=seed)
    sim.client = client
    base = sim.base_case()
    robots = sim.cal.robots if robots is None else int(robots)
    q = sim.measurement_poses(base)
    validation = sim.validation_poses(sim.cal.validation_poses)
    main = sim.run(base, robots, validation, q_measured=q)
    return Prepared(sim, base, q, validation, robots, main)


def calibrate_design(design, *, seed=None, robots=None, studies=tuple(STUDIES),
                     progress=None, prepared: Optional[Prepared] = None) -> dict:
    """The calibration study the design's `calibration` section describes.

    Returns the JSON-ready `calibration` block (mm) and the population
    accuracy after calibration.
    """
    prep = prepared or prepare_calibration(design, seed=seed, robots=robots)
    sim, base, q, validation, main, robots = (prep.sim, prep.case, prep.q, prep.validation,
                                              prep.main, prep.robots)
    cal = sim.cal
    report = identification_report(sim, base, q)
    spec = design.spec
    metric = spec.metric
    out = dict(report)
    out["settings"] = {
        "measurements": base.measurements, "measure": base.measure,
        "noise_position_mm": base.noise_position * 1e3,
        "noise_orientation_deg": None if base.noise_orientation is None
        else float(np.degrees(base.noise_orientation)),
        "pose_selection": base.select, "index": base.index, "robots": robots,
        "validation_poses": int(validation.shape[0]),
        "encoder_quantisation": sim.resolution is not None,
        "compliance": sim.compliance is not None,
        "identify_compliance": bool(base.identify_compliance and sim.drive_joints),
        "instrument": "known (applied)" if base.instrument_known else
                      "unknown: identified, absorbed by the base errors",
        "true_mass_tolerance": MASS_TOLERANCE, "true_payload_tolerance": PAYLOAD_TOLERANCE,
        "seed": sim.seed,
        "measured_point": "robot.tool" if sim.measured is None else f"tools.{sim.measured.name}",
    }
    out["before"] = accuracy_block(main.error_before, metric, spec.accuracy, spec.yield_required)
    out["after"] = accuracy_block(main.error_after, metric, spec.after_calibration,
                                  spec.yield_required if spec.after_calibration else None,
                                  looks=prep.looks)
    out["converged_share"] = float(np.mean(main.converged))
    if main.compliance_hat is not None:
        out["identified_compliance_rad_per_Nm"] = {
            sim.model.joint_names[j]: float(np.mean(main.compliance_hat[:, k]))
            for k, j in enumerate(sim.drive_joints)}
    val_small = sim.validation_poses(min(STUDY_VALIDATION, cal.validation_poses))
    out["studies"] = {}
    for name in studies:
        if progress:
            progress(name)
        out["studies"][name] = STUDIES[name](sim, val_small)
    return out
