"""`tolerance calibrate --measurements robot.csv`: one real robot calibrated
from its file (the identification, outliers, validation, exports)."""
from __future__ import annotations

from pathlib import Path
from typing import Optional

from .. import __version__
from .common import EXIT_MET, EXIT_NOT_MET, InputError, _write_results, check_outputs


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
    data = {"schema_version": SCHEMA_VERSION, "tool_version": __version__, "kind": "measured-robot",
            "design": {"name": d.name, "file": str(d.path), "sha256": d.sha256},
            "measurements": {"file": str(measurements), "sha256": f.sha256, "layout": f.layout,
                             "rows": int(len(f.q))},
            "calibration": robot.to_dict(d.spec)}
    if held is not None:
        data["validation_file"] = {"file": str(validate), "sha256": held.sha256,
                                   "layout": held.layout, "rows": int(len(held.q))}
    texts = {}
    if export_parameters is not None or export_urdf is not None:
        from calibration.export import calibrated_urdf, identified_yaml
        if export_parameters is not None:
            texts[export_parameters] = identified_yaml(d, robot, measurement_sha256=f.sha256,
                                                       measurement_file=str(measurements))
        if export_urdf is not None:
            texts[export_urdf] = calibrated_urdf(d.model, robot.delta, name=d.name)
        data["exports"] = {k: str(p) for k, p in (("parameters", export_parameters),
                                                  ("urdf", export_urdf)) if p is not None}
    _write_results(data, json_out, html_out, extra=texts)     # all or none
    if not quiet:
        print_measured_robot(data)
    verdict = data["calibration"]["validation"].get("verdict")
    return EXIT_NOT_MET if verdict not in (None, "met") else EXIT_MET


def analyse_identified(design: Path, identified: Path, *, json_out, html_out=None,
                       quiet: bool) -> int:
    """`analyse --identified`: one calibrated robot over the design's workspace."""
    from calibration.identified import IdentifiedError, calibrated_workspace, load_identified

    import numpy as np

    from ..analysis import SCHEMA_VERSION, design_poses, joint_values_for_humans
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
            "kind": "calibrated-robot",
            "design": {"name": d.name, "file": str(d.path), "sha256": d.sha256},
            "identified": {"file": str(identified), "measurements_sha256": ident.measurements_sha256,
                           **(ident.source or {})},
            "calibrated_robot": res.to_dict(d.spec)}
    # where each pose is, for the report's workspace figures (mm, deg)
    q_h, q_units = joint_values_for_humans(d.model, poses)
    data["calibrated_robot"]["per_pose"] = {
        "q": np.round(q_h, 6).tolist(), "q_units": q_units,
        "tool_mm": np.round(d.model.tool_position(poses) * 1e3, 6).tolist()}
    # the report renders what it knows of this kind (its own sections are the report's)
    _write_results(data, json_out, html_out)
    if not quiet:
        print_calibrated_robot(data)
    met = data["calibrated_robot"]["deviation_from_nominal"]["spec_met"]
    return EXIT_MET if met else EXIT_NOT_MET

