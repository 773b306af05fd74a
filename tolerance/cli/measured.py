"""`tolerance calibrate --measurements robot.csv`: one real robot calibrated
from its file (the identification, outliers, validation, exports)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from .. import __version__
from .common import EXIT_MET, EXIT_NOT_MET, InputError, check_outputs, write_outputs


def _read(path, d, what):
    from ..measurements import MeasurementError, read_robot
    try:
        f = read_robot(path, d.model, T_instrument_base=d.calibration.T_instrument_base)
    except MeasurementError as e:
        raise InputError(f"{what}:\n{e}")
    if f.n_markers != 1:
        raise InputError(f"{what}: {path}: {f.n_markers} markers; the design measures one point "
                         f"(its tool): give the file one marker's columns (x1, y1, z1)")
    return f


def calibrate_measured(design: Path, measurements: Path, *, validate: Optional[Path],
                       drop_outliers: bool, json_out, html_out, export_parameters,
                       export_urdf, quiet: bool) -> int:
    from calibration.single import calibrate_robot

    from ..analysis import SCHEMA_VERSION
    from ..schema import load_design
    from .summary import print_measured_robot
    check_outputs(json_out, html_out, export_parameters, export_urdf)
    d = load_design(design)
    if d.calibration is None:
        raise InputError(f"{design}: calibrating a robot needs the design's `calibration` "
                         f"section (instrument frame and noise)")
    f = _read(measurements, d, "--measurements")
    held = _read(validate, d, "--validate") if validate is not None else None
    from threadpoolctl import threadpool_limits
    try:
        with threadpool_limits(limits=1, user_api="blas"):
            robot = calibrate_robot(d, f.q, f.positions[:, 0],
                                    rotations=None if f.rotations is None else f.rotations[:, 0],
                                    lines=f.lines, drop_outliers=drop_outliers,
                                    validation=None if held is None
                                    else (held.q, held.positions[:, 0]))
    except ValueError as e:
        raise InputError(f"{measurements}: {e}")
    data = {"schema_version": SCHEMA_VERSION, "tool_version": __version__,
            "design": {"name": d.name, "file": str(d.path), "sha256": d.sha256},
            "measurements": {"file": str(measurements), "sha256": f.sha256, "layout": f.layout,
                             "rows": int(len(f.q))},
            "calibration": robot.to_dict(d.spec)}
    if held is not None:
        data["validation_file"] = {"file": str(validate), "sha256": held.sha256,
                                   "layout": held.layout, "rows": int(len(held.q))}
    texts = {}
    if html_out is not None:
        from datetime import datetime, timezone

        from ..report import render_html
        texts[html_out] = render_html(_view(data, datetime.now(timezone.utc)
                                            .strftime("%Y-%m-%d %H:%M UTC")))
    if export_parameters is not None or export_urdf is not None:
        from calibration.export import calibrated_urdf, identified_yaml
        if export_parameters is not None:
            texts[export_parameters] = identified_yaml(d, robot, measurement_sha256=f.sha256,
                                                       measurement_file=str(measurements))
        if export_urdf is not None:
            texts[export_urdf] = calibrated_urdf(d.model, robot.delta, name=d.name)
        data["exports"] = {k: str(p) for k, p in (("parameters", export_parameters),
                                                  ("urdf", export_urdf)) if p is not None}
    if json_out is not None:
        import json
        texts[json_out] = json.dumps(data, indent=1, allow_nan=False)
    write_outputs(texts)              # all or none
    if not quiet:
        print_measured_robot(data)
    met = data["calibration"]["validation"].get("spec_met")
    return EXIT_NOT_MET if met is False else EXIT_MET


def _view(data, generated_at):
    """A report of one calibrated robot, from the report's public pieces."""
    from ..report import ReportView, Row, Table, fmt_mm
    c = data["calibration"]
    v = c["validation"]
    met = v.get("spec_met")
    verdict = (f"validated {v['metric']} {fmt_mm(v['metric_mm'])} mm ({v['method']})"
               + ("" if met is None else
                  f" — {'meets' if met else 'does not meet'} the {v['spec_mm']:g} mm after "
                  f"calibration"))
    facts = (("measurements", f"{data['measurements']['file']} ({data['measurements']['layout']}, "
                              f"{data['measurements']['rows']} rows)"),
             ("identifiable / total", f"{c['parameters_identifiable']} / {c['parameters_total']}"),
             ("residual RMS", f"{fmt_mm(c['residual_rms_mm'])} mm (before "
                              f"{fmt_mm(c['residual_rms_before_mm'])} mm)"),
             ("outliers", ", ".join(f"line {o['line']}" for o in c["outliers"]) or "none"))
    rows = tuple(Row((p["name"], f"{p['value']:+.4g}", f"{p['std']:.2g}", p["unit"], p["status"]))
                 for p in c["identified"] if p["status"] != "not_identified")
    tables = [Table("Identified parameters", ("parameter", "value", "std", "unit", "status"), rows,
                    left=1, trailing=2)]
    if c["identified_compliance"]:
        tables.append(Table("Identified compliances", ("joint", "rad/(N·m)", "std", "N·m/rad"),
                            tuple(Row((x["joint"], f"{x['value']:.4g}", f"{x['std']:.2g}",
                                       "" if x["stiffness_N_m_per_rad"] is None
                                       else f"{x['stiffness_N_m_per_rad']:.4g}"))
                                  for x in c["identified_compliance"]), left=1))
    return ReportView(title=f"{data['design']['name']} — one measured robot",
                      design_file=data["design"]["file"], sha256=data["design"]["sha256"],
                      generated_at=generated_at, tool_version=data["tool_version"],
                      verdict=verdict, verdict_ok=met is not False, facts=facts,
                      tables=tuple(tables), plot_svg="", notes=tuple(c["notes"]))


def analyse_identified(design: Path, identified: Path, *, json_out, html_out=None,
                       quiet: bool) -> int:
    """`analyse --identified`: one calibrated robot over the design's workspace."""
    from calibration.identified import IdentifiedError, calibrated_workspace, load_identified

    from ..analysis import SCHEMA_VERSION, design_poses
    from ..schema import load_design
    from .summary import print_calibrated_robot
    check_outputs(json_out, html_out)
    d = load_design(design)
    try:
        ident = load_identified(identified, d)
    except IdentifiedError as e:
        raise InputError(str(e))
    poses = design_poses(d, d.analysis.seed)
    res = calibrated_workspace(d, ident, poses)
    data = {"schema_version": SCHEMA_VERSION, "tool_version": __version__,
            "design": {"name": d.name, "file": str(d.path), "sha256": d.sha256},
            "identified": {"file": str(identified), "measurements_sha256": ident.measurements_sha256},
            "calibrated_robot": res.to_dict(d.spec)}
    files = {}
    if html_out is not None:
        from datetime import datetime, timezone

        from ..report import render_html
        files[html_out] = render_html(_calibrated_view(data, datetime.now(timezone.utc)
                                                       .strftime("%Y-%m-%d %H:%M UTC")))
    if json_out is not None:
        import json
        files[json_out] = json.dumps(data, indent=1, allow_nan=False)
    write_outputs(files)
    if not quiet:
        print_calibrated_robot(data)
    met = data["calibrated_robot"]["deviation_from_nominal"]["spec_met"]
    return EXIT_MET if met else EXIT_NOT_MET


def _calibrated_view(data, generated_at):
    """One calibrated robot over the workspace, from the report's public pieces."""
    from ..report import ReportView, Row, Table, fmt_mm
    c = data["calibrated_robot"]
    dev, sd = c["deviation_from_nominal"], c["prediction_std"]
    verdict = (f"deviation from the nominal model {c['metric']} {fmt_mm(dev['metric_mm'])} mm "
               f"against the {dev['spec_mm']:g} mm spec (uncalibrated): "
               f"{'met' if dev['spec_met'] else 'not met'}")
    table = Table("Over the workspace poses (mm)", ("figure", "mean", "max"),
                  (Row(("deviation from nominal", fmt_mm(dev["mean_mm"]), fmt_mm(dev["max_mm"]))),
                   Row(("prediction std of the calibrated model", fmt_mm(sd["mean_mm"], 4),
                        fmt_mm(sd["max_mm"], 4)))), note=c["reading"])
    return ReportView(title=f"{data['design']['name']} — one calibrated robot",
                      design_file=data["design"]["file"], sha256=data["design"]["sha256"],
                      generated_at=generated_at, tool_version=data["tool_version"],
                      verdict=verdict, verdict_ok=bool(dev["spec_met"]),
                      facts=(("identified parameters", data["identified"]["file"]),
                             ("workspace poses", str(c["poses"]))),
                      tables=(table,), plot_svg="", notes=())
