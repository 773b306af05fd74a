"""The one reader of measurement files (one robot, a held-out file, or a
fleet's end-of-line file). Two layouts, told apart by the header:

FIGAROH's layout (the LAAS/Gepetto calibration toolbox), read as is:

    x1,y1,z1[,phix1,phiy1,phiz1][,x2,y2,z2,…],<joint columns>

one marker per index k (its position xk, yk, zk in metres; optionally its
orientation phixk, phiyk, phizk in radians, roll-pitch-yaw as
`pinocchio.rpy.matrixToRpy` writes it, R = Rz(phiz)·Ry(phiy)·Rx(phix): see
docs/conventions.md), then one column per joint in radians (metres for a
prismatic joint), named after the design's joints or `joint1 … jointN` by
position. Other columns (time stamps, joints off the chain) are ignored.

The project's end-of-line layout:

    robot,J1_deg,J2_deg,J3_deg,J4_deg,J5_deg,J6_deg,x_mm,y_mm,z_mm
    SN1001,0,-45,30,0,60,0,1523.112,-12.034,804.551

`robot` names the robot (any text; `serial`, `robot_id`, `sn` too; optional
for a one-robot file); one column per joint, named by the design's joint
name with its unit (`_deg` or `_rad` for revolute joints, `_mm` or `_m` for
prismatic ones) — the controller's readings; `x`, `y`, `z` the measured tool
point (`_mm` or `_m`); `J1 [deg]`, `J1 (deg)` and `J1/deg` are read too,
lines starting with `#` are comments, and a file separated by `;` is read
with decimal commas.

In both, points are in the instrument frame of the design's `calibration`
section. Every defect of a file is reported at once as
`file:line:column: message` (column 1-based, omitted for a whole line),
with the expected header; joint readings outside the joint limits are
errors that name the line and the joint.
"""
from __future__ import annotations

import csv
import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from .transforms import rpy_matrix

_LENGTH = {"mm": 1e-3, "m": 1.0}
_ANGLE = {"deg": np.pi / 180.0, "rad": 1.0}
SAME_PROGRAM = 0.01       # [rad, m]: readings this close belong to one program configuration
LIMIT_SLACK = 1e-9        # [rad, m]: a reading this far past a limit is still on it
ROBOT_COLUMNS = ("robot", "robot_id", "serial", "serial_number", "sn")
_MARKER_RE = re.compile(r"^(x|y|z|phix|phiy|phiz)(\d+)$", re.IGNORECASE)
_UNIT_RE = re.compile(r"^(?P<name>.*?)\s*(?:_|\[|\(|/|\s)\s*(?P<unit>deg|rad|mm|m)\s*[\])]?$")
_ANY_UNIT_RE = re.compile(r"^(?P<name>.*?)\s*(?:_|\[|\(|/|\s)\s*(?P<unit>[A-Za-zµ°]+)\s*[\])]?$")


class MeasurementError(ValueError):
    """Bad measurement file: every problem as `file:line[:column]: message`.

    problems : list of (line, column or None, message); `expected` : the
    header the reader expects, shown after the problems.
    """

    def __init__(self, path, problems, expected: Optional[str] = None):
        self.path = Path(path)
        self.problems = sorted((p if len(p) == 3 else (p[0], None, p[1]) for p in problems),
                               key=lambda p: (p[0], p[1] or 0))
        self.expected = expected
        lines = [f"{self.path}:{line}:{col}: {msg}" if col else
                 f"{self.path}:{line}: {msg}" if line else f"{self.path}: {msg}"
                 for line, col, msg in self.problems]
        if expected:
            lines.append(f"expected header: {expected}")
        super().__init__("\n".join(lines))


@dataclass(frozen=True, eq=False)
class MeasurementFile:
    """All rows of one measurement file (SI).

    q : (m, n) joint readings [rad, m]; positions : (m, K, 3) the K markers
    [m]; rotations : (m, K, 3, 3) or None; robots : (m,) robot names or None;
    lines : (m,) line numbers of the rows; layout : 'figaroh' | 'end_of_line'.
    """
    path: Path
    layout: str
    q: np.ndarray
    positions: np.ndarray
    rotations: Optional[np.ndarray]
    robots: Optional[tuple]
    lines: np.ndarray
    sha256: str

    @property
    def n_markers(self) -> int:
        return self.positions.shape[1]


@dataclass(frozen=True)
class EndOfLine:
    robots: tuple               # robot names in file order
    q: object                   # (R, m, n) each robot's joint readings [rad, m], or a list
    positions: object           # (R, m, 3) measured tool points [m], or a list of (m_r, 3)
    same_program: bool = True   # False: lists, each robot at its own configurations


def expected_headers(model, *, markers: int = 1) -> str:
    """The two accepted headers for `model`, in words."""
    j = list(model.joint_names)
    fig = ",".join(f"{a}{k}" for k in range(1, markers + 1) for a in "xyz")
    eol_u = ["mm" if p else "deg" for p in model.prismatic]
    eol = ",".join(["robot"] + [f"{n}_{u}" for n, u in zip(j, eol_u)] + ["x_mm", "y_mm", "z_mm"])
    return (f"{fig}[,phix1,phiy1,phiz1],{','.join(j)} (FIGAROH: metres, radians; or "
            f"joint1…joint{len(j)} by position) | {eol} (end of line)")


# -- reading ----------------------------------------------------------------------------
def _text(path):
    from .limits import DATA, FileTooLarge, read_limited
    try:
        raw = read_limited(path, DATA, "a measurement file")
    except FileTooLarge as e:
        raise MeasurementError(path, [(0, None, str(e))]) from None
    except OSError as e:
        raise MeasurementError(path, [(0, None, f"cannot read: {e.strerror or e}")]) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        start = e.start
        line = raw[:start].count(b"\n") + 1
        col = start - (raw.rfind(b"\n", 0, start) + 1) + 1
        raise MeasurementError(path, [(line, col, f"not UTF-8 (byte 0x{raw[start]:02x}): save "
                                                  f"the file as UTF-8")]) from None
    return text, hashlib.sha256(raw).hexdigest()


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


@dataclass
class _Layout:
    name: str
    joints: list            # (column index, scale) per joint
    markers: list           # per marker: [(col, scale) × 3] position, then 3 angle cols or []
    robot: Optional[int]


def _figaroh_layout(header, model, head_line, problems):
    found = {}
    for i, h in enumerate(header):
        m = _MARKER_RE.match(h)
        if m:
            found[(m.group(1).lower(), int(m.group(2)))] = i
    K = max(k for _, k in found)
    markers = []
    orient = any(a.startswith("phi") for a, _ in found)
    for k in range(1, K + 1):
        pos = []
        for a in "xyz":
            if (a, k) not in found:
                problems.append((head_line, None, f"missing column {a}{k} (marker {k})"))
            pos.append((found.get((a, k)), 1.0))
        ang = []
        if orient:
            for a in ("phix", "phiy", "phiz"):
                if (a, k) not in found:
                    problems.append((head_line, None, f"missing column {a}{k}: orientation "
                                                      f"columns are all or none, every marker"))
                ang.append((found.get((a, k)), 1.0))
        markers.append(pos + ang)
    lower = {h.lower(): i for i, h in enumerate(header)}
    names = list(model.joint_names)
    by_name = [header.index(n) if n in header else lower.get(n.lower()) for n in names]
    by_pos = [lower.get(f"joint{i + 1}") for i in range(len(names))]
    if all(c is not None for c in by_name):
        cols = by_name
    elif all(c is not None for c in by_pos):
        cols = by_pos
    else:
        use_pos = sum(c is not None for c in by_pos) > sum(c is not None for c in by_name)
        cols = by_pos if use_pos else by_name
        want = [f"joint{i + 1}" for i in range(len(names))] if use_pos else names
        missing = [w for w, c in zip(want, cols) if c is None]
        problems.append((head_line, None, f"missing joint column(s) {', '.join(missing)} "
                                          f"(one column per joint, named after the design's "
                                          f"joints or joint1…joint{len(names)} by position)"))
    robot = next((i for i, h in enumerate(header) if h.lower() in ROBOT_COLUMNS), None)
    return _Layout("figaroh", [(c, 1.0) for c in cols], markers, robot)


def _eol_column(header, name, units, head_line, problems):
    """Column of `name` with one of `units`, or None (the problem recorded)."""
    found, wrong = [], []
    for i, h in enumerate(header):
        m = _UNIT_RE.match(h)
        if m and m.group("name") == name:
            found.append((i, units.get(m.group("unit"))))
            continue
        m = _ANY_UNIT_RE.match(h)
        if h == name or (m and m.group("name") == name):
            wrong.append((i, h))
    want = " or ".join(f"{name}_{u}" for u in units)
    ok = [(i, s) for i, s in found if s is not None]
    if len(ok) == 1:
        return ok[0]
    if len(ok) > 1:
        problems.append((head_line, ok[1][0] + 1, f"column {name} given twice "
                                                  f"({', '.join(header[i] for i, _ in ok)})"))
    elif found or wrong:
        i, h = (found[0][0], header[found[0][0]]) if found else wrong[0]
        problems.append((head_line, i + 1, f"{h}: expected {want} (a {('length' if 'mm' in units else 'angle')} "
                                           f"unit: {', '.join(units)})"))
    else:
        problems.append((head_line, None, f"expected one column {want} (or `{name} [unit]`), "
                                          f"found none"))
    return None


def _eol_layout(header, model, head_line, problems):
    robot = next((i for i, h in enumerate(header) if h.lower() in ROBOT_COLUMNS), None)
    joints = [_eol_column(header, name, _LENGTH if p else _ANGLE, head_line, problems)
              for name, p in zip(model.joint_names, model.prismatic)]
    pos = [_eol_column(header, a, _LENGTH, head_line, problems) for a in "xyz"]
    return _Layout("end_of_line", joints, [pos], robot)


def read_measurements(path, model, *, T_instrument_base=None) -> MeasurementFile:
    """Read every row of `path` for the joints of `model` (a KinematicModel).

    T_instrument_base : (4, 4) the mounting frame in the instrument frame
        (for the plausibility check of the positions' unit; identity if None).
    Raises MeasurementError with every defect at once.
    """
    path = Path(path)
    text, sha = _text(path)
    rows, decimal_comma = _rows(text)
    if not rows:
        raise MeasurementError(path, [(1, None, "empty file")], expected_headers(model))
    head_line, header = rows[0]
    header = [h.strip() for h in header]
    problems = []
    seen = {}
    for i, h in enumerate(header):
        if h and h in seen:
            problems.append((head_line, i + 1, f"column {h} given twice (columns {seen[h] + 1} "
                                               f"and {i + 1})"))
        seen.setdefault(h, i)
    figaroh = any(_MARKER_RE.match(h) and h[0].lower() in "xyz" for h in header)
    layout = (_figaroh_layout if figaroh else _eol_layout)(header, model, head_line, problems)
    K = len(layout.markers)
    expected = expected_headers(model, markers=max(K, 1))
    if problems:
        # point at the columns that were not read: a misspelt name is among them
        cells = [x for x in layout.joints] + [x for mk in layout.markers for x in mk]
        used = {x[0] for x in cells if x is not None and x[0] is not None} | {layout.robot}
        located = {col for _, col, _ in problems if col}
        problems += [(head_line, i + 1, f"column {h!r} is not one this layout reads")
                     for i, h in enumerate(header) if i not in used and h and i + 1 not in located]
        raise MeasurementError(path, problems, expected)
    n = model.n_joints
    cols = [c for c, _ in layout.joints] + [c for mk in layout.markers for c, _ in mk]
    scales = [s for _, s in layout.joints] + [s for mk in layout.markers for _, s in mk]
    data, lines, robots = [], [], []
    for lineno, row in rows[1:]:
        if len(row) != len(header):
            problems.append((lineno, None, f"{len(row)} fields, the header has {len(header)}"))
            continue
        vals, bad = [], False
        for c, s in zip(cols, scales):
            raw = row[c].strip()
            field = raw.replace(",", ".") if decimal_comma else raw
            try:
                v = float(field)
            except ValueError:
                problems.append((lineno, c + 1, f"{header[c]}: expected a number, got {raw!r}"))
                bad = True
                continue
            if not np.isfinite(v):
                problems.append((lineno, c + 1, f"{header[c]}: not a finite number ({raw!r})"))
                bad = True
                continue
            vals.append(v * s)
        if bad:
            continue
        data.append(vals)
        lines.append(lineno)
        robots.append(row[layout.robot].strip() if layout.robot is not None else None)
    if not data:
        if not problems:
            problems.append((head_line, None, "no data rows after the header"))
        raise MeasurementError(path, problems, expected)
    # the rows that parsed are checked too: every defect of the file at once
    vals = np.array(data, dtype=float)
    q = vals[:, :n]
    _check_limits(model, q, lines, layout, header, figaroh, problems)
    mk = vals[:, n:].reshape(len(vals), K, -1)
    positions = mk[..., :3]
    if figaroh:
        _check_length_unit(model, positions, lines, layout, header, T_instrument_base, problems)
    if problems:
        raise MeasurementError(path, problems, expected)
    rotations = rpy_matrix(mk[..., 3:6]) if mk.shape[-1] == 6 else None
    return MeasurementFile(path, layout.name, q, positions.copy(), rotations,
                           tuple(robots) if layout.robot is not None else None,
                           np.array(lines), sha)


def _check_limits(model, q, lines, layout, header, figaroh, problems):
    lo, hi = model.limits[:, 0], model.limits[:, 1]
    out = (q < lo - LIMIT_SLACK) | (q > hi + LIMIT_SLACK)
    for r, j in zip(*np.nonzero(out)):
        c = layout.joints[j][0]
        pris = model.prismatic[j]
        unit, conv = ("m", 1.0) if pris else ("rad", 1.0)
        shown = (f"{q[r, j]:.6g} {unit}, limits [{lo[j]:.6g}, {hi[j]:.6g}] {unit}"
                 if figaroh else
                 f"{q[r, j] * (1e3 if pris else 180 / np.pi):.6g} "
                 f"{'mm' if pris else 'deg'}, limits [{lo[j] * (1e3 if pris else 180 / np.pi):.6g}, "
                 f"{hi[j] * (1e3 if pris else 180 / np.pi):.6g}] {'mm' if pris else 'deg'}")
        hint = ""
        if figaroh and not pris and abs(q[r, j]) > 2 * np.pi:
            hint = " (degrees? FIGAROH's layout is in radians)"
        elif figaroh and pris and abs(q[r, j]) > 10 * max(abs(lo[j]), abs(hi[j]), 1e-3):
            hint = " (millimetres? FIGAROH's layout is in metres)"
        problems.append((lines[r], c + 1, f"row {r + 1}: joint {model.joint_names[j]} "
                                          f"({header[c]}) reads {shown}: outside the "
                                          f"limits{hint}"))


def _check_length_unit(model, positions, lines, layout, header, T_instrument_base, problems):
    """Positions in millimetres where metres are expected put the robot
    kilometres away: one error per marker, at its first such row."""
    T = np.eye(4) if T_instrument_base is None else np.asarray(T_instrument_base, float)
    reach = model.characteristic_length()
    far = np.linalg.norm(positions - T[:3, 3], axis=-1) > 10.0 * reach + 1.0   # (m, K)
    for k in range(positions.shape[1]):
        rows = np.nonzero(far[:, k])[0]
        if rows.size:
            c = layout.markers[k][0][0]
            r = rows[0]
            problems.append((lines[r], c + 1, f"marker {k + 1} at "
                                              f"{np.linalg.norm(positions[r, k]):.4g} m from "
                                              f"the instrument's origin, {rows.size} row(s) "
                                              f"so: millimetres? FIGAROH's layout is in metres "
                                              f"(the arm reaches about {reach:.3g} m)"))


# -- one robot, a fleet ---------------------------------------------------------------
def read_robot(path, model, *, T_instrument_base=None, min_rows: int = 2) -> MeasurementFile:
    """One robot's file (any layout): at most one robot named, at least
    `min_rows` rows."""
    f = read_measurements(path, model, T_instrument_base=T_instrument_base)
    problems = []
    if f.robots is not None and len(set(f.robots)) > 1:
        names = list(dict.fromkeys(f.robots))
        second = f.robots.index(names[1])
        problems.append((int(f.lines[second]), None, f"{len(names)} robots in the file "
                                                     f"({', '.join(names[:4])}"
                                                     f"{' …' if len(names) > 4 else ''}): "
                                                     f"calibrate one robot per file, or use "
                                                     f"`tolerance asbuilt` for a fleet"))
    if len(f.q) < min_rows:
        problems.append((int(f.lines[-1]), None, f"{len(f.q)} measurement row(s): a "
                                                 f"calibration needs at least {min_rows}"))
    if problems:
        raise MeasurementError(path, problems)
    return f


def read_end_of_line(path, model) -> EndOfLine:
    """A fleet's end-of-line file: rows grouped by robot. Robots running the
    same program (same configurations in the same order, readings within
    SAME_PROGRAM of the first robot's: encoders read a count or two apart)
    come as arrays (R, m, n); robots measured at their own configurations
    (other counts or configurations) as lists of per-robot arrays."""
    f = read_measurements(path, model)
    if f.robots is None:
        raise MeasurementError(path, [(1, None, f"no robot column (one of "
                                                f"{', '.join(ROBOT_COLUMNS)})")],
                               expected_headers(model))
    if f.n_markers != 1:
        raise MeasurementError(path, [(1, None, f"{f.n_markers} markers: the as-built check "
                                                f"reads one measured point per row")])
    per_robot = {}
    for k, name in enumerate(f.robots):
        per_robot.setdefault(name, []).append(k)
    if len(per_robot) < 2:
        raise MeasurementError(path, [(int(f.lines[0]), None, f"{len(per_robot)} robot(s): the "
                                                              f"as-built check needs at least 2")])
    names = list(per_robot)
    rows = [per_robot[n] for n in names]
    same = all(len(r) == len(rows[0]) for r in rows) and all(
        np.max(np.abs(f.q[r] - f.q[rows[0]]), initial=0.0) <= SAME_PROGRAM for r in rows)
    if same:
        idx = np.array(rows)
        return EndOfLine(tuple(names), f.q[idx], f.positions[idx, 0], True)
    return EndOfLine(tuple(names), [f.q[r] for r in rows], [f.positions[r, 0] for r in rows],
                     False)
