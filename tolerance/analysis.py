"""`analyse`: the forward mode of a design, and its result as JSON-ready data."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Optional

import numpy as np

from . import __version__
from .describe import describe_input, short_description
from .propagate import PropagationResult, propagate
from .sampling import Stream, workspace_poses
from .stats import mean_estimate, quantile_estimate, wilson_interval, yield_judgement

SCHEMA_VERSION = 1


def _mm(x):
    return None if x is None or not np.isfinite(x) else float(x) * 1e3


def _mm_list(a, digits=6):
    return np.round(np.asarray(a, dtype=float) * 1e3, digits).tolist()


def _interval_mm(e):
    return [_mm(e.low), _mm(e.high)]


def joint_values_for_humans(model, q):
    """Joint values in deg (revolute) or mm (prismatic), and their unit names."""
    q = np.asarray(q, dtype=float)
    scale = np.where(model.prismatic, 1e3, 180.0 / np.pi)
    units = ["mm" if p else "deg" for p in model.prismatic]
    return q * scale, units


@dataclass(frozen=True)
class AnalysisResult:
    design: object
    accuracy: PropagationResult
    poses: np.ndarray
    timing: dict = field(default_factory=dict)
    sensitivity: Optional[object] = None
    notes: tuple = ()
    effects: Optional[object] = None
    tool_metrics: Optional[dict] = None     # used tool → (samples,) metric, uncalibrated [m]

    @property
    def spec_met(self) -> bool:
        return self.accuracy.spec_met

    def _effects_summary(self) -> dict:
        e = self.effects
        if e is None:
            return {"compliance": False, "bearing_tilt": False, "encoder_quantisation": False}
        defl = np.abs(e.q_actual - self.poses)
        out = {"compliance": bool(np.any(defl > 0)), "bearing_tilt": e.tilt is not None,
               "encoder_quantisation": bool(e.quantised_joints),
               "masses": "nominal (the design's)"}
        if out["compliance"]:
            out["max_joint_deflection_deg"] = np.round(np.degrees(defl.max(axis=0)), 6).tolist()
        if e.quantised_joints:
            out["quantum_deg"] = np.round(np.degrees(np.asarray(e.resolution)), 8).tolist()
        return out

    def to_dict(self, robots: bool = False) -> dict:
        """JSON-ready result; robots: also every robot's metric (`--json-robots`)."""
        d, acc, an = self.design, self.accuracy, self.accuracy.analytic
        model = d.model
        q_h, q_units = joint_values_for_humans(model, self.poses)
        pm = acc.pose_map
        analytic_rms = np.sqrt(an.mean_square)
        mc_rms_all = float(np.sqrt(np.mean(pm.mean_square)))
        an_rms_all = float(np.sqrt(np.mean(an.mean_square)))
        z = (pm.mean_square - an.mean_square) / np.where(pm.mean_square_se > 0, pm.mean_square_se, np.inf)
        order = np.argsort(-an.linear_share, kind="stable")
        contributions = [{
            "name": an.input_names[k],
            "tolerance": d.tolerances.inputs[k].text,
            "distribution": d.tolerances.inputs[k].distribution,
            "linear_share": float(an.linear_share[k]),
            "mean_offset_mm": _mm(an.mean_offset[k]),
        } for k in order]
        out = {
            "schema_version": SCHEMA_VERSION,
            "tool_version": __version__,
            "design": {"name": d.name, "file": str(d.path), "sha256": d.sha256},
            "seed": acc.seed,
            "settings": {
                "samples": acc.n_samples, "poses": int(self.poses.shape[0]),
                "sampling": d.workspace.sampling, "metric": acc.metric,
                "rng": acc.rng, "chunk": acc.chunk,
                "model": "six-parameter error model, float64, "
                         + ("first-order (checked)" if acc.extras.get("method") == "linear" else "exact"),
                "method_check": acc.extras.get("linear_check"),
                "effects": self._effects_summary(),
                "not_modelled": "random repeatability (backlash, friction)",
                "spec_applies_to": d.spec.applies_to,
            },
            "accuracy": {
                "metric": acc.metric,
                "spec_accuracy_mm": _mm(acc.accuracy_spec),
                "mean_mm": _mm(acc.mean.value), "mean_ci_mm": _interval_mm(acc.mean),
                "p95_mm": _mm(acc.p95.value), "p95_ci_mm": _interval_mm(acc.p95),
                "p99_73_mm": _mm(acc.p99_73.value), "p99_73_ci_mm": _interval_mm(acc.p99_73),
                "max_mm": _mm(acc.max),
                "yield": acc.yield_fraction.value,
                "yield_ci": [acc.yield_fraction.low, acc.yield_fraction.high],
                "yield_required": acc.yield_required,
                **yield_judgement(int(np.count_nonzero(acc.metric_per_robot <= acc.accuracy_spec)),
                                  acc.n_samples, acc.yield_required),
                "binding": d.spec.applies_to != "calibrated",
                "per_pose": {
                    "q": np.round(q_h, 6).tolist(), "q_units": q_units,
                    "rms_mm": _mm_list(pm.rms), "max_mm": _mm_list(pm.max),
                    "mean_error_mm": _mm_list(pm.mean_error),
                },
                "analytic": {
                    "method": "first order: mean J·μ, covariance J·Σ·Jᵀ (RSS)",
                    "comparable_with": "per-pose Monte-Carlo mean square error E|dp|²",
                    "rms_over_poses_mm": _mm(an_rms_all),
                    "monte_carlo_rms_over_poses_mm": _mm(mc_rms_all),
                    "max_abs_z_mean_square": float(np.max(np.abs(z))) if z.size else None,
                    "worst_case_max_mm": _mm(float(an.worst_case.max())),
                    "per_pose": {
                        "rms_mm": _mm_list(analytic_rms),
                        "mean_mm": _mm_list(an.mean),
                        "rss_3sigma_mm": _mm_list(3.0 * an.rss_sigma),
                        "cov_mm2": np.round(an.cov * 1e6, 9).tolist(),
                        "worst_case_mm": _mm_list(an.worst_case),
                        "worst_case_axis_mm": _mm_list(an.worst_case_axis),
                    },
                    "contributions": contributions,
                },
            },
            "timing": {k: round(v, 4) for k, v in self.timing.items()},
            "notes": list(self.notes),
        }
        if self.tool_metrics:
            self._per_tool(out["accuracy"])
        if self.sensitivity is not None:
            out["sensitivity"] = self.sensitivity.to_records()
            details = self.sensitivity.to_dict()
            details.pop("inputs")
            details["descriptions"] = {inp.name: describe_input(inp) for inp in d.tolerances.inputs}
            details["short_descriptions"] = {inp.name: short_description(inp)
                                             for inp in d.tolerances.inputs}
            details["linear_share_is"] = ("first-order share of the mean-square error pooled over "
                                          "the workspace poses, not a Sobol index")
            out["sensitivity_details"] = details
        from .resultcontent import add_forward_content
        return add_forward_content(out, self, robots=robots)


    def _per_tool(self, block: dict) -> None:
        """`per_tool` blocks (the parent's population keys) and the parent's
        yield and verdict judged on every used tool."""
        acc = self.accuracy
        block["per_tool"] = {u: population_block(m, acc.metric, acc.accuracy_spec,
                                                 acc.yield_required)
                             for u, m in self.tool_metrics.items()}
        worst = np.max(list(self.tool_metrics.values()), axis=0)
        k = int(np.count_nonzero(worst <= acc.accuracy_spec))
        y = wilson_interval(k, worst.size)
        block.update({"yield": y.value, "yield_ci": [y.low, y.high],
                      **yield_judgement(k, worst.size, acc.yield_required),
                      "judged_on": "every used tool: " + ", ".join(self.tool_metrics),
                      "figures_of": "robot.tool"})


def population_block(per_robot, metric, accuracy, yield_required) -> dict:
    """Population figures of one robot-level metric (samples,) [m] in mm,
    with intervals, the yield within `accuracy` and its verdict."""
    m = np.sort(np.asarray(per_robot, dtype=float))
    mean, p95, p997 = mean_estimate(m), quantile_estimate(m, 0.95, assume_sorted=True), \
        quantile_estimate(m, 0.9973, assume_sorted=True)
    k = int(np.count_nonzero(m <= accuracy))
    y = wilson_interval(k, m.size)
    return {"metric": metric, "spec_accuracy_mm": _mm(accuracy),
            "mean_mm": _mm(mean.value), "mean_ci_mm": _interval_mm(mean),
            "p95_mm": _mm(p95.value), "p95_ci_mm": _interval_mm(p95),
            "p99_73_mm": _mm(p997.value), "p99_73_ci_mm": _interval_mm(p997),
            "max_mm": _mm(float(m[-1])), "yield": y.value, "yield_ci": [y.low, y.high],
            "yield_required": yield_required, **yield_judgement(k, m.size, yield_required)}


def design_poses(design, seed: int) -> np.ndarray:
    ws = design.workspace
    return workspace_poses(ws.limits, ws.n_poses, ws.sampling, seed=seed, stream=Stream.POSES)


def run_sensitivity(design, poses, seed: int, *, n: Optional[int] = None,
                    method: Optional[str] = None, progress=None, effects=None):
    """Sensitivity as the design's `analysis.sensitivity` asks (n, method overridable)."""
    from .sensitivity import Convergence, rbd_fast_indices, sobol_indices
    st = design.analysis.sensitivity
    method = method or (st.method if st else "sobol")
    output, pose, coordinate = "metric", None, None
    if st is not None and st.output == "rms":
        output = "rms"
    elif st is not None and st.output == "pose":
        pose = st.pose
        output, coordinate = ("norm", None) if st.coordinate == "norm" else ("coordinate", st.coordinate)
    kw = dict(output=output, metric=design.spec.metric, pose=pose, coordinate=coordinate,
              seed=seed, progress=progress, effects=effects)
    if method == "rbd_fast":
        return rbd_fast_indices(design.model, design.tolerances, poses,
                                samples=design.analysis.samples, **kw)
    converge = None
    if n is None and st is not None and st.converge is not None:
        c = st.converge
        converge = Convergence(threshold=c.ci, max_n=c.max_n, top=c.top)
    n = n or (st.n if st is not None and st.n else 1024)
    groupings = tuple(st.groups) if st is not None else ()
    return sobol_indices(design.model, design.tolerances, poses, n=n, groupings=groupings,
                         converge=converge, **kw)


def analyse(design, samples: Optional[int] = None, seed: Optional[int] = None, *,
            chunk: Optional[int] = None, sensitivity: Optional[bool] = None,
            sobol_n: Optional[int] = None, sensitivity_method: Optional[str] = None,
            method: str = "exact", physical: bool = True, client=None,
            progress: Optional[Callable[[int, int], None]] = None) -> AnalysisResult:
    """Forward mode: tolerances → Monte-Carlo accuracy over the workspace.

    samples, seed : override the design's `analysis` settings.
    sensitivity : run the sensitivity analysis (default: when the design has
        `analysis.sensitivity`, or when sobol_n / sensitivity_method is given).
    method : "exact" or "linear" (checked against the exact model, see `propagate`).
    physical : include what the design's drives add — compliance under gravity
        and payload, base-bearing tilt, encoder quantisation (default True).
    client : a `dask.distributed.Client` to run the Monte-Carlo chunks on (same
        numbers as a local run).
    progress : called as progress(done, total) while robots are evaluated.
    """
    samples = design.analysis.samples if samples is None else int(samples)
    seed = design.analysis.seed if seed is None else int(seed)
    timing = {}
    t0 = time.perf_counter()
    poses = design_poses(design, seed)
    effects = None
    if physical:
        from tolerance.drives import forward_effects
        effects = forward_effects(design, poses, seed=seed)
    acc = propagate(design.model, design.tolerances, poses, samples=samples, seed=seed,
                    metric=design.spec.metric, accuracy=design.spec.accuracy,
                    yield_required=design.spec.yield_required, chunk=chunk, progress=progress,
                    method=method, effects=effects, client=client)
    timing["propagation_s"] = time.perf_counter() - t0
    tool_metrics = None
    if getattr(design, "tools", ()):
        from .tools import forward_tool_metrics
        t0 = time.perf_counter()
        tool_metrics = forward_tool_metrics(design, poses, samples=samples, seed=seed,
                                            metric=design.spec.metric, effects=effects)
        timing["tools_s"] = time.perf_counter() - t0
    if sensitivity is None:
        sensitivity = (design.analysis.sensitivity is not None or sobol_n is not None
                       or sensitivity_method is not None)
    sens = None
    note = None
    if sensitivity and design.tolerances.n_inputs == 0:
        note = "no sensitivity: every tolerance is zero"
    elif sensitivity:
        t0 = time.perf_counter()
        from .sensitivity import ConstantOutputError   # SALib only when it is needed
        try:
            sens = run_sensitivity(design, poses, seed, n=sobol_n, method=sensitivity_method,
                                   effects=effects)
        except ConstantOutputError as e:
            note = f"no sensitivity: {e}"
        timing["sensitivity_s"] = time.perf_counter() - t0
    return AnalysisResult(design=design, accuracy=acc, poses=poses, timing=timing,
                          sensitivity=sens, notes=(note,) if note else (), effects=effects,
                          tool_metrics=tool_metrics)
