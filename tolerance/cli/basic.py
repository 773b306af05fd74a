"""`tolerance validate` and `tolerance init`."""
from __future__ import annotations

from importlib import resources
from pathlib import Path

import typer

from .common import (
    EXIT_MET,
    InputError,
    _run,
    app,
    write_atomic,
)
from .summary import out


def _rpy(R):
    """URDF roll, pitch, yaw [rad] of a rotation (R = Rz·Ry·Rx)."""
    import math
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(R[2, 0]) < 1 - 1e-12:
        return math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])
    return 0.0, pitch, math.atan2(-R[0, 1], R[1, 1])     # gimbal lock: roll folded into yaw


def transform_rows(model) -> list:
    """One row per transform: (name, from → to, the joint at its end, nominal
    offset 'x, y, z mm / r, p, y deg', the URDF link names that are its aliases)."""
    import math
    n = model.n_joints
    groups = getattr(model, "link_groups", None)
    rows = []
    for k, name in enumerate(model.transform_names):
        if groups is not None:
            start = groups[k][0]
            end = groups[k + 1][0] if k < n else "tool point"
            also = ", ".join(groups[k])
        else:
            start = "mounting frame" if k == 0 else f"{model.joint_names[k - 1]} frame"
            end = f"{model.joint_names[k]} frame" if k < n else "tool point"
            also = ""
        T = model.shapes[k]
        # rounded to 1 nm and 1e-6 deg: no -0 or 5e-15 from the rotations
        xyz = ", ".join(f"{round(1e3 * v, 6) + 0.0:g}" for v in T[:3, 3])
        rpy = ", ".join(f"{round(math.degrees(v), 6) + 0.0:g}" for v in _rpy(T[:3, :3]))
        rows.append((name, f"{start} → {end}", model.joint_names[k] if k < n else "—",
                     f"{xyz} / {rpy}", also))
    return rows


@app.command()
def validate(design: Path = typer.Argument(..., help="design.yaml"),
             debug: bool = typer.Option(False, "--debug", help="show tracebacks of internal errors")):
    """Load and check a design file, and list its transform names."""
    def job():
        from rich.table import Table

        from ..schema import load_design
        d = load_design(design)
        m = d.model
        out.print(f"{design}: valid — {m.n_joints} joints ({m.convention}), {m.n_params} error "
                  f"parameters, {d.tolerances.n_inputs} toleranced inputs.", markup=False)
        rows = transform_rows(m)
        urdf = m.convention == "urdf"
        t = Table(title="Transforms (the names tolerances use; each one's error acts in the "
                        "frame at its end, the next joint's)", title_justify="left")
        for c in ("transform", "from → to", "joint at its end", "nominal xyz (mm) / rpy (deg)") \
                + (("URDF links (aliases)",) if urdf else ()):
            t.add_column(c)
        for r in rows:
            t.add_row(*(r if urdf else r[:4]))
        out.print(t)
        return EXIT_MET
    _run(job, debug)


@app.command()
def init(path: Path = typer.Argument(Path("design.yaml"), help="where to write the starter design"),
         force: bool = typer.Option(False, "--force", help="overwrite an existing file")):
    """Write an annotated starter design (a PUMA-560-type arm)."""
    def job():
        if path.exists() and not force:
            raise InputError(f"{path} exists; use --force to overwrite it")
        text = resources.files("tolerance").joinpath("starter.yaml").read_text(encoding="utf-8")
        write_atomic(path, text)
        out.print(f"wrote {path}: edit it, then run `tolerance analyse {path}`")
        return EXIT_MET
    _run(job, False)
