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

import dataclasses
from dataclasses import dataclass
from typing import Optional

import numpy as np
from scipy.stats import spearmanr

from tolerance.distribution import distribution_summary
from tolerance.propagate import robot_metric
from tolerance.sampling import Stream, block_rng, draw_inputs, workspace_poses
from tolerance.stats import quantile_estimate, wilson_interval, yield_judgement

from .identify import identify, identify_population, tool_poses
from .physical import compliance_model, encoder_resolutions, gravity_model
from .poses import select_poses
from .simulate import simulate_measurements, true_positions

MASS_TOLERANCE = 0.05      # true link masses differ from the model's by ±5 % (uniform)
PAYLOAD_TOLERANCE = 0.10   # and the payload by ±10 %
STUDY_ROBOTS = 40          # robots per point of a study (a study has many points)
STUDY_VALIDATION = 200     # validation configurations per study point
INSTRUMENT_ERROR = (1e-3, np.radians(0.05))   # σ of an unknown instrument pose [m, rad]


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
        return self.gravity.torques(q)[:, self.drive_joints]

    # -- measurement configurations ------------------------------------------------
    def measurement_poses(self, case: Case, *, variant: int = 0) -> np.ndarray:
        """The case's measurement configurations (selections are cached: the
        studies ask for the same ones many times)."""
        key = (case.measurements, case.measure, case.noise_position, case.noise_orientation,
               case.region.tobytes(), case.select, case.index, case.candidates,
               case.identify_compliance, variant)
        if key not in self._poses:
            self._poses[key] = self._measurement_poses(case, variant)
        return self._poses[key]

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
        sel = select_poses(self.model, cands, case.measurements, index=case.index,
                           measure=case.measure, noise_position=case.noise_position,
                           noise_orientation=case.noise_orientation,
                           max_sweeps=10 if case.index == "O1" else 2,
                           rng=block_rng(self.seed, Stream.CALIBRATION_POSES, 0), **kw)
        return cands[sel.indices]

    def _random_set(self, case, variant):
        rng = block_rng(self.seed, Stream.CALIBRATION_POSES, variant)
        lo, hi = case.region[:, 0], case.region[:, 1]
        return lo + rng.random((case.measurements, lo.size)) * (hi - lo)

    def observability(self, case: Case, q) -> dict:
        res = identify(self.model, q, self.model.tool_position(q), noise_position=case.noise_position,
                       noise_orientation=case.noise_orientation,
                       measured_rotations=self.model.tool_pose(q)[..., :3, :3]
                       if case.measure == "pose" else None, max_iter=1)
        return res.observability()

    # -- one case --------------------------------------------------------------------
    def run(self, case: Case, robots: int, validation: np.ndarray, *, q_measured=None,
            scale=None, tolerance_cov=None) -> CaseResult:
        """Calibrate robots 0 … robots−1 and validate them.

        scale : (n_inputs,) factors on the tolerance bands — robot r then has
            inputs scale·x_r (a band ±t becomes ±scale·t; the same robots,
            masses, noise and encoder errors: common random numbers).
        tolerance_cov : Σ_δ the identification assumes (weak directions);
            default the design's.
        """
        model = self.model
        if scale is not None:
            scale = np.asarray(scale, dtype=float)
            if scale.shape != (self.tolerances.n_inputs,) or np.any(~(scale > 0)):
                raise ValueError(f"scale must hold {self.tolerances.n_inputs} positive factors")
        q = self.measurement_poses(case) if q_measured is None else q_measured
        T_ib = self.cal.T_instrument_base
        # An unknown instrument pose: the robot really stands at T_true; the
        # identification uses the nominal one and the base errors absorb the
        # difference (As_0·E(δ_0) spans any left-hand error). Accuracy is then
        # judged in the instrument's frame, where the calibrated model is right.
        T_true = T_ib if case.instrument_known else self.instrument_true()
        meas_p, meas_R, truth_val, deltas = [], [], [], []
        pose = case.measure == "pose"
        for r in range(robots):
            delta, cm = self.robot(r)
            if scale is not None:
                delta = self.tolerances.to_deltas((scale * self.robot_inputs(r))[None])[0]
            cm = cm if case.compliance else None
            res = self.resolution if case.encoder else None
            m = simulate_measurements(model, delta, q, encoder_resolution=res, compliance=cm,
                                      measure=case.measure, noise_position=case.noise_position,
                                      noise_orientation=case.noise_orientation if pose else 0.0,
                                      T_instrument_base=T_true,
                                      rng=block_rng(self.seed, Stream.NOISE, r))
            meas_p.append(m.positions)
            if pose:
                meas_R.append(m.rotations)
            truth_val.append(true_positions(model, delta, validation, compliance=cm,
                                            encoder_resolution=res,
                                            rng=block_rng(self.seed, Stream.ENCODER, r)))
            deltas.append(delta)
        kw = self.compliance_arguments(case, q)
        pop = identify_population(model, q, np.array(meas_p),
                                  measured_rotations=np.array(meas_R) if pose else None,
                                  noise_position=case.noise_position,
                                  noise_orientation=case.noise_orientation if pose else None,
                                  tolerance_cov=self.tolerances.delta_cov
                                  if tolerance_cov is None else tolerance_cov,
                                  T_instrument_base=T_ib, **kw)
        truth = np.array(truth_val)                                   # (R, V, 3)
        if not case.instrument_known:
            # both sides in the instrument frame, then back through the nominal pose
            D = np.linalg.solve(T_ib, T_true)
            truth = truth @ D[:3, :3].T + D[:3, 3]
        nominal = model.tool_position(validation)
        before = np.linalg.norm(truth - nominal, axis=-1)
        q_val = np.broadcast_to(validation, (robots,) + validation.shape).copy()
        if pop.compliance is not None:
            tau = self._torques(validation)                           # (V, k)
            q_val[..., self.drive_joints] -= pop.compliance[:, None, :] * tau[None]
        pred = tool_poses(model, q_val, pop.delta)[1]
        after = np.linalg.norm(truth - pred, axis=-1)
        return CaseResult(case, q, self.observability(case, q), before, after, pop.converged,
                          np.array(deltas), pop.delta, pop.compliance)


# -- the report's numbers ---------------------------------------------------------------
def identification_report(sim: Simulator, case: Case, q) -> dict:
    """Identifiability of the measured set on robot 0 (counts, words, indices)."""
    delta, cm = sim.robot(0)
    pose = case.measure == "pose"
    m = simulate_measurements(sim.model, delta, q, encoder_resolution=sim.resolution,
                              compliance=cm, measure=case.measure,
                              noise_position=case.noise_position,
                              noise_orientation=case.noise_orientation if pose else 0.0,
                              T_instrument_base=sim.cal.T_instrument_base,
                              rng=block_rng(sim.seed, Stream.NOISE, 0))
    kw = sim.compliance_arguments(case, q)
    res = identify(sim.model, q, m.positions, measured_rotations=m.rotations if pose else None,
                   noise_position=case.noise_position,
                   noise_orientation=case.noise_orientation if pose else None,
                   tolerance_cov=sim.tolerances.delta_cov,
                   T_instrument_base=sim.cal.T_instrument_base, **kw)
    obs = res.observability()
    frame = res.to_frame()
    rms = lambda d: {k: (float(v) * (1e3 if k == "position" else 180 / np.pi))
                     for k, v in d.items() if v is not None}
    return {
        "parameters": [{"name": name, "unit": row["unit"], "estimate": float(row["estimate"]),
                        "std": float(row["std"]),
                        "true": None if true_value is None else float(true_value)}
                       for (name, row), true_value in zip(frame.iterrows(), _true_of(sim, delta, frame))],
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


def _true_of(sim, delta, frame):
    """The simulated robot's true value of each unknown, in the frame's units."""
    conv = {"mm": 1e3, "deg": 180.0 / np.pi}
    index = {p: i for i, p in enumerate(sim.model.param_names)}
    return [delta[index[name]] * conv.get(unit, 1.0) if name in index else None
            for name, unit in zip(frame.index, frame["unit"])]


def study_measurements(sim, validation, counts=(10, 20, 40, 80, 160), robots=STUDY_ROBOTS):
    rows = []
    for m in counts:
        case = dataclasses.replace(sim.base_case(), measurements=int(m), select="random")
        r = sim.run(case, robots, validation)
        rows.append({"measurements": int(m), **_after_figures(r)})
    return rows


def study_noise(sim, validation, levels=(0.005e-3, 0.01e-3, 0.02e-3, 0.05e-3, 0.1e-3, 0.2e-3),
                robots=STUDY_ROBOTS):
    rows = []
    base = sim.base_case()
    q = sim.measurement_poses(base)
    for s in levels:
        case = dataclasses.replace(base, noise_position=float(s))
        r = sim.run(case, robots, validation, q_measured=q)
        rows.append({"noise_mm": s * 1e3, **_after_figures(r)})
    return rows


def study_compliance(sim, validation, robots=STUDY_ROBOTS):
    """The seed's Table 1: compliance off / on / on and identified."""
    base = sim.base_case()
    q = sim.measurement_poses(base)
    rows = []
    variants = [("no compliance", dict(compliance=False, identify_compliance=False)),
                ("compliance, geometric calibration", dict(compliance=True, identify_compliance=False))]
    if sim.drive_joints:
        variants.append(("compliance, compliances identified",
                         dict(compliance=True, identify_compliance=True)))
    for label, kw in variants:
        case = dataclasses.replace(base, **kw)
        r = sim.run(case, robots, validation, q_measured=q)
        rows.append({"case": label, **_after_figures(r), **_before_figures(r)})
    return rows


def study_region(sim, validation, robots=STUDY_ROBOTS):
    """Calibrate in the measured region (or the middle half of every joint
    range when the design names none) and validate over the whole workspace."""
    base = sim.base_case()
    full = sim.design.workspace.limits
    region = base.region
    if np.allclose(region, full):
        mid, half = full.mean(axis=1), 0.25 * (full[:, 1] - full[:, 0])
        region = np.stack([mid - half, mid + half], axis=1)
    rows = []
    for label, box in (("whole workspace", full), ("limited region", region)):
        case = dataclasses.replace(base, region=box)
        r = sim.run(case, robots, validation)
        rows.append({"calibrated_in": label, **_after_figures(r)})
    return rows


def study_observability(sim, validation, sets=12, robots=10):
    """Index of random pose sets (same size, same region) vs achieved accuracy."""
    base = dataclasses.replace(sim.base_case(), select="random")
    rows = []
    for k in range(1, sets + 1):
        q = sim.measurement_poses(base, variant=k)
        r = sim.run(base, robots, validation, q_measured=q)
        rows.append({"set": k, **{i: float(r.observability[i]) for i in ("O1", "O2", "O3", "O4", "O5")},
                     "after_rms_mm": float(np.sqrt(np.mean(r.error_after**2)) * 1e3)})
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
    rows = []
    for label, case in (("optimised (" + base.index + ")", dataclasses.replace(base, select="optimised")),
                        ("random", dataclasses.replace(base, select="random"))):
        r = sim.run(case, robots, validation)
        rows.append({"selection": label, base.index: float(r.observability[base.index]),
                     **_after_figures(r)})
    return rows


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


def prepare_calibration(design, *, seed=None, robots=None) -> Prepared:
    sim = Simulator(design, seed=seed)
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
    }
    out["before"] = accuracy_block(main.error_before, metric, spec.accuracy, spec.yield_required)
    out["after"] = accuracy_block(main.error_after, metric, spec.after_calibration,
                                  spec.yield_required if spec.after_calibration else None)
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
