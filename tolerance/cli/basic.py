"""`tolerance validate`, `tolerance init` and `tolerance schema`."""
from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Optional

import typer

from .common import (
    EXIT_MET,
    InputError,
    _run,
    app,
    write_outputs,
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


def _starter() -> str:
    return resources.files("tolerance").joinpath("starter.yaml").read_text(encoding="utf-8")


def urdf_starter(urdf: Path, design_dir: Path, base=None, tip=None) -> str:
    """A starter design for the chain of a URDF file: its transforms listed with
    the URDF links they are, default tolerances, a spec and the starter's
    calibration section (the instrument at twice the arm's reach)."""
    import os

    import numpy as np

    from ..kinematics import KinematicModel
    from ..urdf import read_urdf_chain
    chain = read_urdf_chain(urdf, base=base, tip=tip)
    model = KinematicModel.from_urdf(urdf, base=chain.base, tip=chain.tip)
    rows = transform_rows(model)
    reach_mm = 1e3 * float(sum(np.linalg.norm(T[:3, 3]) for T in model.shapes))
    starter = _starter()
    header = starter[:starter.index("#\n# The seed's PUMA")]
    header = header.replace("Starter design written by `tolerance init`: a PUMA-560-type arm.",
                            f"Starter design written by `tolerance init --urdf` for the chain "
                            f"{chain.base} → {chain.tip} of {urdf.name}.")
    header = header.replace(
        "# Transforms: base (mounting frame → joint 1), link1 … link5 (between joints),\n"
        "#   tool (joint 6 → tool point). dgamma of link i is the zero offset of joint i+1.\n",
        f"# Transforms: base (mounting frame → {model.joint_names[0]}), link1 … link"
        f"{model.n_joints - 1} (between joints),\n#   tool ({model.joint_names[-1]} → tool "
        f"point); each one's error acts in the frame at its end, the URDF\n#   joint's origin "
        f"frame. The URDF's link names are aliases (listed below).\n")
    calibration = starter[starter.index("\n# Simulated end-of-line calibration"):]
    calibration = calibration.replace("xyz: [2000, 0, 0]", f"xyz: [{2 * reach_mm:.0f}, 0, 0]")
    file = os.path.relpath(urdf.resolve(), design_dir.resolve())
    if os.path.commonpath([urdf.resolve(), design_dir.resolve()]) == os.sep:
        file = str(urdf.resolve())      # nothing in common: the URDF where it is
    name = chain.robot_name or urdf.stem
    width = max(len(r[0]) for r in rows)
    transforms = []
    for tname, frames, joint, _, links in rows:
        band = {"base": "{da: ±0.2 mm, db: ±0.2 mm, dc: ±0.2 mm}",
                "tool": "{da: ±0.1 mm, db: ±0.1 mm, dc: ±0.1 mm}"}.get(tname)
        entry = f"    {tname}: {band}" if band else f"    # {tname}: {{dgamma: ±0.03 deg}}"
        where = f"{frames}" + (f", ends at {joint}" if joint != "—" else "")
        transforms.append(f"{entry:<{width + 50}}# {where}; URDF links: {links}")
    drives = "\n".join(f"#   {j}: {{encoder: {{counts_per_rev: 2500, reduction: 100}}}}"
                       for j in chain.joint_names)
    return f"""{header}schema_version: 1
name: {name} — starter tolerances ±0.05 mm / ±0.01°

robot:
  kinematics:
    convention: urdf
    file: {file}            # relative to this design file
    base: {chain.base}
    tip: {chain.tip}
  tool: {{xyz: [0, 0, 0], units: {{length: mm}}}}   # tool point in {chain.tip}'s frame

# drives:                   # encoders and stiffness, by the URDF's joint names
{drives}

tolerances:
  default: {{length: ±0.05 mm, angle: ±0.01 deg, distribution: normal, k: 3}}
  transforms:               # by transform name or by any URDF link name listed beside it
{chr(10).join(transforms)}

workspace:
  poses: 256
  sampling: sobol

spec:
  accuracy: 1.0 mm
  metric: max
  yield: 0.9973
  after_calibration: 0.2 mm

analysis:
  samples: 10000
  seed: 1
{calibration}"""


@app.command()
def init(path: Path = typer.Argument(Path("design.yaml"), help="where to write the starter design"),
         urdf: Optional[Path] = typer.Option(
             None, "--urdf", help="a URDF file: a starter for its arm instead of the PUMA 560"),
         base: Optional[str] = typer.Option(None, "--base", help="with --urdf: the chain's base "
                                                                 "link (default: the root)"),
         tip: Optional[str] = typer.Option(None, "--tip", help="with --urdf: the chain's tip "
                                                               "link (default: the only leaf)"),
         force: bool = typer.Option(False, "--force", help="overwrite an existing file")):
    """Write an annotated starter design, for a PUMA-560-type arm or a URDF's."""
    def job():
        if path.exists() and not force:
            raise InputError(f"{path} exists; use --force to overwrite it")
        if urdf is None:
            if base is not None or tip is not None:
                raise InputError("--base and --tip go with --urdf")
            text = _starter()
        else:
            try:
                text = urdf_starter(urdf, path.parent, base=base, tip=tip)
            except ValueError as e:
                raise InputError(f"--urdf: {e}")
        write_outputs({path: text})
        out.print(f"wrote {path}: edit it, then run `tolerance validate {path}` and "
                  f"`tolerance analyse {path}`", markup=False, soft_wrap=True)
        return EXIT_MET
    _run(job, False)


@app.command()
def schema():
    """Print the JSON Schema of design.yaml, for editors that complete and check it."""
    def job():
        import json

        from ..schema import design_json_schema
        typer.echo(json.dumps(design_json_schema(), indent=1, ensure_ascii=False))
        return EXIT_MET
    _run(job, False)
