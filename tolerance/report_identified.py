"""The report's section of `analyse --identified`: one calibrated robot over
the design's workspace — its deviation from the nominal model at each pose
(what the nominal model gets wrong on this robot), the prediction std of its
calibrated model, and the identification file it came from."""
from __future__ import annotations

from typing import Optional

import numpy as np

from . import figures
from .report_blocks import Cell, Facts, Figure, Para, Row, Section, Table, Verdict, fmt_mm

K95 = 1.96           # a normal 95 % interval: ± K95 × std


def _c(x, digits=3):
    return Cell(fmt_mm(x, digits), x)


def deviation_interval(cr: dict) -> tuple:
    """(low, high, std) of the robot's metric, ± K95 × the prediction std: at
    the pose of the largest deviation for the max metric, the largest std over
    the poses otherwise. The std is of the position vector (√trace JΣJᵀ), at
    least that of its length: the interval is on the safe side."""
    dev, sd = cr["deviation_from_nominal"], cr["prediction_std"]
    d = np.asarray(dev["per_pose_mm"], dtype=float)
    s = np.asarray(sd["per_pose_mm"], dtype=float)
    std = float(s[int(np.argmax(d))]) if cr.get("metric") == "max" else float(s.max())
    return dev["metric_mm"] - K95 * std, dev["metric_mm"] + K95 * std, std


def verdicts(data: dict) -> list:
    cr = data.get("calibrated_robot")
    if not cr:
        return []
    dev = cr["deviation_from_nominal"]
    out = []
    if dev.get("spec_mm") is not None:
        lo, hi, std = deviation_interval(cr)
        spec = dev["spec_mm"]
        status = dev.get("verdict") or ("met" if hi <= spec else "not_met" if lo > spec
                                        else "not_shown")
        out.append(Verdict("This robot, uncalibrated", status,
                           f"{cr['metric']} deviation of its calibrated model from the nominal one "
                           f"over {cr['poses']} workspace poses {fmt_mm(dev['metric_mm'])} mm against "
                           f"the spec {spec:g} mm (95 % interval {fmt_mm(lo)} … {fmt_mm(hi)} mm, "
                           f"± {K95:g} × the prediction std {fmt_mm(std, 4)} mm)"
                           + (": the identification's noise cannot tell" if status == "not_shown"
                              else "")))
    val = (data.get("identified") or {}).get("validation") or {}
    if val.get("metric_mm") is not None:
        spec = val.get("spec_mm")
        status = val.get("verdict") or "not_shown"
        out.append(Verdict("This robot, calibrated", status,
                           f"{val.get('metric', 'max')} error {fmt_mm(val['metric_mm'])} mm at "
                           f"configurations the identification did not use ({val.get('method', '')}"
                           f", when it was identified)"
                           + (f", against the after-calibration spec {spec:g} mm" if spec is not None
                              else "; the design gives no spec.after_calibration")))
    return out


def key_facts(data: dict) -> list:
    cr = data.get("calibrated_robot")
    if not cr:
        return []
    dev, sd = cr["deviation_from_nominal"], cr["prediction_std"]
    return [("identified parameters from", data["identified"]["file"]),
            ("deviation from the nominal model", f"mean {fmt_mm(dev['mean_mm'])} · max "
                                                 f"{fmt_mm(dev['max_mm'])} mm over {cr['poses']} poses"),
            ("prediction std of the calibrated model", f"mean {fmt_mm(sd['mean_mm'], 4)} · max "
                                                       f"{fmt_mm(sd['max_mm'], 4)} mm")]


def _source_facts(ident: dict) -> Facts:
    pairs = [("identification file", ident["file"])]
    if ident.get("sha256"):
        pairs.append(("its sha256", ident["sha256"]))
    if ident.get("measurements_file"):
        pairs.append(("measured in", ident["measurements_file"]))
    if ident.get("measurements_sha256"):
        pairs.append(("measurements sha256", ident["measurements_sha256"]))
    if ident.get("identified_against"):
        pairs.append(("identified against the design", ident["identified_against"]))
    if ident.get("parameters") is not None:
        comp = ident.get("compliances") or []
        pairs.append(("identified", f"{ident['parameters']} geometric parameters"
                      + (f", compliance of {', '.join(comp)}" if comp else "")))
    if ident.get("residual_rms_mm") is not None:
        pairs.append(("residual RMS when identified", f"{fmt_mm(ident['residual_rms_mm'])} mm"))
    val = ident.get("validation") or {}
    if val.get("rms_mm") is not None:
        pairs.append((f"validation ({val.get('method', '')})",
                      f"RMS {fmt_mm(val['rms_mm'])} mm, {val.get('metric', 'max')} "
                      f"{fmt_mm(val.get('metric_mm'))} mm at {val.get('configurations', '?')} "
                      f"configurations"))
    return Facts(tuple(pairs))


def calibrated_robot_section(data: dict, worst: int = 10) -> Optional[Section]:
    cr = data.get("calibrated_robot")
    if not cr:
        return None
    dev, sd = cr["deviation_from_nominal"], cr["prediction_std"]
    d = dev["per_pose_mm"]
    s = sd["per_pose_mm"]
    blocks = [_source_facts(data.get("identified") or {"file": "?"})]
    lo, hi, std = deviation_interval(cr)
    blocks.append(Table("This robot over the workspace (mm)", ("figure", "deviation from the nominal "
                                                                "model", "prediction std"),
                        (Row(("mean over the poses", _c(dev["mean_mm"]), _c(sd["mean_mm"], 4))),
                         Row(("largest over the poses", _c(dev["max_mm"]), _c(sd["max_mm"], 4))),
                         Row((f"robot metric ({cr['metric']})", _c(dev["metric_mm"]),
                              _c(std, 4)))),
                        note=f"Robot metric's 95 % interval {fmt_mm(lo)} … {fmt_mm(hi)} mm "
                             f"(± {K95:g} × the prediction std"
                             + (" at the pose of the largest deviation)" if cr["metric"] == "max"
                                else ", the largest over the poses)")
                             + (f"; spec {dev['spec_mm']:g} mm." if dev.get("spec_mm") is not None
                                else ".")))
    pp = cr.get("per_pose") or {}
    if pp.get("tool_mm"):
        blocks.append(Figure("fig-cr-map", figures.workspace_map(
            pp["tool_mm"], d, "fig-cr-map", "deviation [mm]"),
            alt="Map of this robot's deviation from the nominal model at each workspace pose, by "
                "the pose's reach and height.",
            caption="Where the nominal model is most wrong on this robot: each workspace pose at "
                    "its nominal tool point's reach and height, coloured by |calibrated − nominal| "
                    "tool position."))
        blocks.append(Figure("fig-cr-std", figures.workspace_map(
            pp["tool_mm"], s, "fig-cr-std", "prediction std [mm]"),
            alt="Map of the calibrated model's prediction std at each workspace pose, by the pose's "
                "reach and height.",
            caption="Where the calibrated model is least sure: the std of its predicted tool point "
                    "under the calibration's instrument noise, √trace(JΣJᵀ), at each pose."))
    blocks.append(Figure("fig-cr-band", figures.error_with_band(
        d, s, "fig-cr-band", dev.get("spec_mm"), K95, "deviation from the nominal model [mm]"),
        alt="This robot's deviation from the nominal model at each pose, sorted, with its 95 % "
            "band from the prediction std and the spec line.",
        caption=f"Deviation from the nominal model at each of the {cr['poses']} poses, sorted, "
                f"with ± {K95:g} × the prediction std (shaded); dashed: the spec."))
    if pp.get("q"):
        order = sorted(range(len(d)), key=lambda i: -d[i])[:worst]
        units = pp.get("q_units", [])
        names = [f["name"] for f in data.get("design", {}).get("nominal", {}).get("frames", [])[1:-1]] \
            or [f"q{i + 1}" for i in range(len(units))]
        header = (("pose",) + tuple(f"{n} ({u})" for n, u in zip(names, units))
                  + ("deviation (mm)", "prediction std (mm)"))
        rows = tuple(Row((str(i),) + tuple(Cell(f"{v:.1f}", v) for v in pp["q"][i])
                         + (_c(d[i]), _c(s[i], 4))) for i in order)
        blocks.append(Table(f"The {len(order)} poses where the nominal model is most wrong", header,
                            rows, sortable=True))
    if cr.get("reading"):
        blocks.append(Para(f"Reading: {cr['reading']}.", "note"))
    return Section("calibrated-robot", "One calibrated robot over the workspace", tuple(blocks))
