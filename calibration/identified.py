"""A robot's identified parameters (`identified.yaml`, `calibration.export`)
read back, and that calibrated robot over the design's workspace: at each
pose its deviation from the nominal model, |p(q; δ̂, ĉ) − p_nominal(q)|,
and the prediction std of its calibrated model, √trace(J Σ Jᵀ) with J the
Jacobian of the tool point in the identified unknowns (geometry at δ̂, and
compliances) and Σ their covariance under the instrument noise — one
robot, not a population. Refused when the design's kinematics or
tolerances are not those the parameters were identified with. SI inside.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from tolerance.propagate import robot_metric

from .export import FORMAT, design_fingerprint


class IdentifiedError(ValueError):
    """A bad or mismatched identified.yaml (the message names the file)."""


@dataclass(frozen=True, eq=False)
class Identified:
    path: Path
    delta: np.ndarray                 # (n_params,) [rad, m]
    compliance: np.ndarray            # (k,) [rad/(N·m)]
    compliance_joints: tuple          # joint names
    covariance: np.ndarray            # (N, N) over [δ, c] [SI]
    measurements_sha256: str
    source: dict = None               # where it came from: the file's sha256, the
                                      # measurements, their residual and validation (mm)


def load_identified(path, design) -> Identified:
    """Read `path` and check it against `design` (kinematics, tolerances)."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as e:
        raise IdentifiedError(f"{path}: cannot read: {e.strerror or e}") from None
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise IdentifiedError(f"{path}: not a YAML file: {e}") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise IdentifiedError(f"{path}: not an identified-parameters file (format: {FORMAT}; "
                              f"written by `tolerance calibrate --export-parameters`)")
    try:
        si, dd = doc["si"], doc["design"]
        delta = np.array(si["delta"], dtype=float)
        comp = np.array(si["compliance"], dtype=float)
        joints = tuple(si["compliance_joints"])
        cov = np.array(si["covariance"], dtype=float)
        prints = {k: dd[k] for k in ("kinematics_sha256", "tolerances_sha256")}
    except (KeyError, TypeError, ValueError) as e:
        raise IdentifiedError(f"{path}: incomplete identified-parameters file ({e})") from None
    now = design_fingerprint(design)
    differ = [what for what, key in (("kinematics", "kinematics_sha256"),
                                     ("tolerances", "tolerances_sha256"))
              if prints[key] != now[key]]
    if differ:
        raise IdentifiedError(f"{path}: identified with other {' and '.join(differ)} than "
                              f"{design.path} has now (sha256 {prints[differ[0] + '_sha256'][:12]}… "
                              f"in the file, {now[differ[0] + '_sha256'][:12]}… in the design): "
                              f"calibrate again against this design")
    n = design.model.n_params
    if delta.shape != (n,) or cov.shape != (n + comp.size,) * 2 or len(joints) != comp.size:
        raise IdentifiedError(f"{path}: {delta.size} parameters and a {cov.shape} covariance "
                              f"do not fit the design's {n} parameters")
    bad = [j for j in joints if j not in design.model.joint_names]
    if bad:
        raise IdentifiedError(f"{path}: compliance of unknown joint(s) {', '.join(bad)}")
    import hashlib
    meas = doc.get("measurements") or {}
    val = doc.get("validation") or {}
    source = {"sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
              "measurements_file": str(meas.get("file", "")),
              "identified_against": str(dd.get("file", "")),
              "residual_rms_mm": doc.get("residual_rms_mm"),
              "validation": {k: val[k] for k in ("method", "configurations", "rms_mm", "metric",
                                                 "metric_mm", "spec_mm", "verdict") if k in val},
              "parameters": len(doc.get("parameters") or {}),
              "compliances": list(joints)}
    return Identified(path, delta, comp, joints, cov, str(meas.get("sha256", "")), source)


def calibrated_positions(design, ident: Identified, q, *, gravity=None):
    """Tool points of the calibrated robot at readings q (m, n), mounting frame,
    and the Jacobian (m, 3, N) in its unknowns [δ, c]."""
    from tolerance.drives import gravity_model
    model = design.model
    q = np.asarray(q, dtype=float)
    jidx = [model.joint_names.index(j) for j in ident.compliance_joints]
    q_eff = q.copy()
    tau = None
    if jidx:
        g = gravity if gravity is not None else gravity_model(design)
        tau = g.torques(q)[:, jidx]
        q_eff[:, jidx] -= ident.compliance * tau
    p = model.tool_position(q_eff, ident.delta)
    J = model.error_jacobian(q_eff, ident.delta)
    if jidx:
        Jq = model.joint_jacobian(q_eff, ident.delta)[..., jidx]          # (m, 3, k)
        J = np.concatenate([J, -Jq * tau[:, None, :]], axis=-1)
    return p, J


@dataclass(frozen=True, eq=False)
class CalibratedRobot:
    deviation: np.ndarray            # (P,) |p_calibrated − p_nominal| [m]
    std: np.ndarray                  # (P,) √trace(J Σ Jᵀ) [m]
    metric: str

    def to_dict(self, spec=None) -> dict:
        dev = robot_metric(self.deviation[None], self.metric)[0]
        out = {"kind": "calibrated-robot", "metric": self.metric, "poses": int(self.deviation.size),
               "deviation_from_nominal": {
                   "mean_mm": float(self.deviation.mean() * 1e3),
                   "max_mm": float(self.deviation.max() * 1e3),
                   "metric_mm": float(dev * 1e3),
                   "per_pose_mm": (self.deviation * 1e3).tolist()},
               "prediction_std": {
                   "mean_mm": float(self.std.mean() * 1e3), "max_mm": float(self.std.max() * 1e3),
                   "per_pose_mm": (self.std * 1e3).tolist()},
               "reading": "this robot's calibrated model against the nominal one over the "
                          "workspace (what the nominal model would get wrong), and the std of "
                          "the calibrated model's prediction under the calibration's instrument "
                          "noise, √trace(JΣJᵀ), per pose"}
        if spec is not None:
            out["deviation_from_nominal"]["spec_mm"] = spec.accuracy * 1e3
            out["deviation_from_nominal"]["spec_met"] = bool(dev <= spec.accuracy)
        return out


def calibrated_workspace(design, ident: Identified, poses) -> CalibratedRobot:
    p, J = calibrated_positions(design, ident, poses)
    dev = np.linalg.norm(p - design.model.tool_position(poses), axis=-1)
    var = np.einsum("pik,kl,pil->p", J, ident.covariance, J)
    return CalibratedRobot(dev, np.sqrt(np.maximum(var, 0.0)), design.spec.metric)
