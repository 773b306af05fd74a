"""End-of-line measurements from a CSV file, for the as-built check.

One row per measured configuration:

    robot,J1_deg,J2_deg,J3_deg,J4_deg,J5_deg,J6_deg,x_mm,y_mm,z_mm
    SN1001,0,-45,30,0,60,0,1523.112,-12.034,804.551
    ...

`robot` names the robot (any text); one column per joint, named by the
design's joint name with its unit (`_deg` or `_rad` for revolute joints, `_mm`
or `_m` for prismatic ones) — the controller's readings; `x`, `y`, `z` the
measured tool point in the instrument frame of the design's `calibration`
section (`_mm` or `_m`); `J1 [deg]`, `J1 (deg)` and `J1/deg` are read too, a
`serial` (or `robot_id`, `sn`) column names the robot, lines starting with `#`
are comments, and a file separated by `;` is read with decimal commas. Every
robot runs the same end-of-line program: the
same configurations in the same order, its readings within SAME_PROGRAM of
the first robot's (encoders of real robots read a count or two apart; each
robot is identified at its own readings). Errors name the file, the line
and the column.
"""
from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

_LENGTH = {"mm": 1e-3, "m": 1.0}
_ANGLE = {"deg": np.pi / 180.0, "rad": 1.0}
SAME_PROGRAM = 0.01       # [rad, m]: readings this close belong to one program configuration


class MeasurementError(ValueError):
    """Bad measurement file: every problem as `file:line: message`."""

    def __init__(self, path, problems):
        self.path, self.problems = Path(path), list(problems)
        super().__init__("\n".join(f"{self.path}:{line}: {msg}" for line, msg in self.problems))


@dataclass(frozen=True)
class EndOfLine:
    robots: tuple               # robot names in file order
    q: np.ndarray               # (R, m, n) each robot's joint readings [rad, m]
    positions: np.ndarray       # (R, m, 3) measured tool points [m]


_UNIT_RE = re.compile(r"^(?P<name>.*?)\s*(?:_|\[|\(|/|\s)\s*(?P<unit>deg|rad|mm|m)\s*[\])]?$")
ROBOT_COLUMNS = ("robot", "robot_id", "serial", "serial_number", "sn")


def _split(h):
    """'J1_deg', 'J1 [deg]', 'J1 (deg)', 'J1/deg' → ('J1', 'deg'); else (h, None)."""
    m = _UNIT_RE.match(h)
    return (m.group("name"), m.group("unit")) if m else (h, None)


def _column(header, name, units, path):
    found = [(h, units[u]) for h in header for nm, u in [_split(h)] if nm == name and u in units]
    if len(found) != 1:
        want = " or ".join(f"{name}_{u}" for u in units)
        raise MeasurementError(path, [(1, f"expected one column {want} (or `{name} [unit]`), "
                                          f"found {[h for h, _ in found] or 'none'}")])
    h, scale = found[0]
    return header.index(h), scale


def _rows(text):
    """(line number, fields) of the non-blank, non-comment lines; `;` as the
    separator (with decimal commas) when the header has no comma — the way
    spreadsheets export in much of Europe."""
    numbered = [(i + 1, line) for i, line in enumerate(text.splitlines())
                if line.strip() and not line.lstrip().startswith("#")]
    if not numbered:
        return [], False
    semicolon = ";" in numbered[0][1] and "," not in numbered[0][1]
    delim = ";" if semicolon else ","
    return [(no, next(csv.reader([line], delimiter=delim))) for no, line in numbered], semicolon


def read_end_of_line(path, model) -> EndOfLine:
    """Read `path` for the joints of `model` (a KinematicModel)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as e:
        raise MeasurementError(path, [(0, f"cannot read: {e.strerror or e}")]) from None
    rows, decimal_comma = _rows(text)
    if not rows:
        raise MeasurementError(path, [(1, "empty file")])
    head_line, header = rows[0]
    header = [h.strip() for h in header]
    ir = next((i for i, h in enumerate(header) if h.lower() in ROBOT_COLUMNS), None)
    if ir is None:
        raise MeasurementError(path, [(head_line, f"no robot column (one of "
                                                   f"{', '.join(ROBOT_COLUMNS)})")])
    cols = [_column(header, name, _LENGTH if p else _ANGLE, path)
            for name, p in zip(model.joint_names, model.prismatic)]
    cols += [_column(header, axis, _LENGTH, path) for axis in ("x", "y", "z")]
    problems, per_robot = [], {}
    for lineno, row in rows[1:]:
        if len(row) != len(header):
            problems.append((lineno, f"{len(row)} fields, the header has {len(header)}"))
            continue
        vals = []
        for (i, scale), name in zip(cols, list(model.joint_names) + ["x", "y", "z"]):
            field = row[i].strip().replace(",", ".") if decimal_comma else row[i].strip()
            try:
                v = float(field)
            except ValueError:
                problems.append((lineno, f"{header[i]}: expected a number, got {row[i]!r}"))
                break
            if not np.isfinite(v):
                problems.append((lineno, f"{header[i]}: not finite ({row[i]!r})"))
                break
            vals.append(v * scale)
        else:
            per_robot.setdefault(row[ir].strip(), []).append((lineno, vals))
    if problems:
        raise MeasurementError(path, problems)
    if len(per_robot) < 2:
        raise MeasurementError(path, [(2, f"{len(per_robot)} robot(s): the as-built check "
                                          f"needs at least 2")])
    names = list(per_robot)
    n = model.n_joints
    q0 = np.array([v[:n] for _, v in per_robot[names[0]]])
    for name in names[1:]:
        rows_r = per_robot[name]
        if len(rows_r) != len(q0):
            problems.append((rows_r[0][0], f"robot {name!r}: {len(rows_r)} measurements, "
                                           f"robot {names[0]!r} has {len(q0)}"))
            continue
        for k, (lineno, v) in enumerate(rows_r):
            gap = np.max(np.abs(np.array(v[:n]) - q0[k]))
            if gap > SAME_PROGRAM:
                problems.append((lineno, f"robot {name!r}: configuration {k + 1} is "
                                         f"{gap:.3g} rad/m from robot {names[0]!r}'s (every "
                                         f"robot runs the same end-of-line program)"))
                break
    if problems:
        raise MeasurementError(path, problems)
    vals = np.array([[v for _, v in per_robot[name]] for name in names])
    return EndOfLine(tuple(names), vals[..., :n], vals[..., n:])
