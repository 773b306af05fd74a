"""The end-of-line CSV reader: units, layout, and errors that name file and line."""
import numpy as np
import pytest

from helpers import puma
from tolerance.measurements import MeasurementError, read_end_of_line

MODEL = puma()
J = MODEL.joint_names


def _write(tmp_path, header, rows):
    p = tmp_path / "eol.csv"
    p.write_text("\n".join([",".join(header)] + [",".join(map(str, r)) for r in rows]) + "\n")
    return p


def _header(units="deg", pos="mm"):
    return ["robot"] + [f"{j}_{units}" for j in J] + [f"x_{pos}", f"y_{pos}", f"z_{pos}"]


def test_units_and_layout(tmp_path):
    rows = [["A", 10, 20, 30, 40, 50, 60, 1000, 2, 3], ["A", 0, 0, 0, 0, 0, 90, 4, 5, 6],
            ["B", 10, 20, 30, 40, 50, 60, 1001, 2, 3], ["B", 0, 0, 0, 0, 0, 90, 7, 8, 9]]
    e = read_end_of_line(_write(tmp_path, _header(), rows), MODEL)
    assert e.robots == ("A", "B")
    np.testing.assert_allclose(e.q[1, 0], np.radians([10, 20, 30, 40, 50, 60]))
    np.testing.assert_allclose(e.positions[1, 0], [1.001, 0.002, 0.003])
    rows_rad = [[r[0]] + list(np.radians(r[1:7])) + [v / 1000 for v in r[7:]] for r in rows]
    e2 = read_end_of_line(_write(tmp_path, _header("rad", "m"), rows_rad), MODEL)
    np.testing.assert_allclose(e2.q, e.q, atol=1e-15)
    np.testing.assert_allclose(e2.positions, e.positions, atol=1e-15)


def test_readings_a_count_apart_are_the_same_program(tmp_path):
    rows = [["A", 10, 20, 30, 40, 50, 60, 1, 2, 3], ["B", 10.0004, 20, 30, 40, 50, 60, 1, 2, 3]]
    e = read_end_of_line(_write(tmp_path, _header(), rows), MODEL)
    assert e.q.shape == (2, 1, 6)
    assert e.q[1, 0, 0] == pytest.approx(np.radians(10.0004), abs=1e-15)   # its own reading


def test_errors_name_the_line(tmp_path):
    rows = [["A", 10, 20, 30, 40, 50, 60, 1, 2, 3], ["B", 10, 20, 30, 40, 50, "x", 1, 2, 3]]
    with pytest.raises(MeasurementError, match=r"eol.csv:3:7: J6_deg: expected a number, got 'x'"):
        read_end_of_line(_write(tmp_path, _header(), rows), MODEL)
    # robots at their own configurations: accepted, each robot's rows apart
    rows = [["A", 10, 20, 30, 40, 50, 60, 1, 2, 3], ["B", 11, 20, 30, 40, 50, 60, 1, 2, 3],
            ["B", 12, 20, 30, 40, 50, 60, 1, 2, 3]]
    e = read_end_of_line(_write(tmp_path, _header(), rows), MODEL)
    assert not e.same_program and [len(x) for x in e.q] == [1, 2]
    np.testing.assert_allclose(e.q[1][:, 0], np.radians([11, 12]))
    with pytest.raises(MeasurementError, match=r"eol.csv:1: expected one column J2_deg or J2_rad"):
        read_end_of_line(_write(tmp_path, [h for h in _header() if h != "J2_deg"],
                                [["A"] + [0] * 8]), MODEL)
    with pytest.raises(MeasurementError, match=r"needs at least 2"):
        read_end_of_line(_write(tmp_path, _header(), [["A", 10, 20, 30, 40, 50, 60, 1, 2, 3]]),
                         MODEL)


def test_prismatic_joints_read_lengths(tmp_path):
    from pathlib import Path
    from tolerance.kinematics import KinematicModel
    gantry = KinematicModel.from_urdf(Path(__file__).resolve().parents[1] / "data/urdf/gantry.urdf")
    header = ["robot", "px_mm", "py_mm", "pz_m", "rc_deg", "ru_rad", "x_mm", "y_mm", "z_mm"]
    rows = [["A", 100, 200, -0.3, 90, 1.0, 1, 2, 3], ["B", 100, 200, -0.3, 90, 1.0, 4, 5, 6]]
    e = read_end_of_line(_write(tmp_path, header, rows), gantry)
    np.testing.assert_allclose(e.q[0, 0], [0.1, 0.2, -0.3, np.pi / 2, 1.0])
    with pytest.raises(MeasurementError, match=r"eol.csv:1:2: px_deg: expected px_mm or px_m"):
        read_end_of_line(_write(tmp_path, ["robot", "px_deg"] + header[2:], rows), gantry)


def test_spreadsheet_exports_are_read(tmp_path):
    # units in brackets, a `serial` column, `;` with decimal commas, comments
    # and blank lines — and error lines still count every line of the file
    p = tmp_path / "export.csv"
    p.write_text("# end-of-line export\n"
                 "serial;" + ";".join(f"{j} [deg]" for j in J) + ";x (mm);y (mm);z (mm)\n"
                 "A;10;20;30;40;50;60;1000,5;2;3\n\n"
                 "B;10;20;30;40;50;60;1001,25;2;3\n")
    e = read_end_of_line(p, MODEL)
    assert e.robots == ("A", "B")
    np.testing.assert_allclose(e.positions[:, 0, 0], [1.0005, 1.00125])
    np.testing.assert_allclose(e.q[0, 0, 5], np.radians(60))
    p.write_text(p.read_text().replace("1001,25", "1001,x"))
    with pytest.raises(MeasurementError, match=r"export.csv:5:8: x \(mm\): expected a number"):
        read_end_of_line(p, MODEL)


# -- FIGAROH's layout ------------------------------------------------------------------
def _figaroh(tmp_path, header, rows, name="figaroh.csv"):
    p = tmp_path / name
    p.write_text("\n".join([",".join(header)] + [",".join(repr(float(v)) if isinstance(v, float)
                                                           else str(v) for v in r)
                                                  for r in rows]) + "\n")
    return p


Q = np.radians([[10, 20, 30, 40, 50, 60], [0, 0, 0, 0, 0, 90], [-5, 100, -20, 3, 7, -9]])
P = np.array([[1.0, 0.002, 0.003], [0.4, 0.5, 0.6], [0.7, -0.8, 0.9]])


@pytest.mark.parametrize("joints", [list(J), [f"joint{i + 1}" for i in range(6)]])
def test_figaroh_layout_read_as_is(tmp_path, joints):
    from tolerance.measurements import read_measurements
    header = ["x1", "y1", "z1"] + joints + ["timestamp"]          # extra columns ignored
    rows = [list(p) + list(q) + [i] for i, (p, q) in enumerate(zip(P, Q))]
    f = read_measurements(_figaroh(tmp_path, header, rows), MODEL)
    assert f.layout == "figaroh" and f.n_markers == 1 and f.rotations is None
    np.testing.assert_array_equal(f.q, Q)
    np.testing.assert_array_equal(f.positions[:, 0], P)
    np.testing.assert_array_equal(f.lines, [2, 3, 4])


def test_figaroh_two_markers_with_orientation(tmp_path):
    from scipy.spatial.transform import Rotation
    from tolerance.measurements import read_measurements
    rpy = np.array([[0.1, -0.2, 0.3], [2.0, 0.4, -1.0], [-3.0, 1.2, 0.5]])
    header = (["x1", "y1", "z1", "phix1", "phiy1", "phiz1", "x2", "y2", "z2", "phix2",
               "phiy2", "phiz2"] + list(J))
    rows = [list(p) + list(a) + list(p + 0.1) + list(-a) + list(q) for p, a, q in zip(P, rpy, Q)]
    f = read_measurements(_figaroh(tmp_path, header, rows), MODEL)
    assert f.n_markers == 2
    np.testing.assert_array_equal(f.positions[:, 1], P + 0.1)
    # independent route: scipy's extrinsic xyz = Rz(yaw)·Ry(pitch)·Rx(roll), the URDF rpy
    np.testing.assert_allclose(f.rotations[:, 0], Rotation.from_euler("xyz", rpy).as_matrix(),
                               atol=1e-15)
    np.testing.assert_allclose(f.rotations[:, 1], Rotation.from_euler("xyz", -rpy).as_matrix(),
                               atol=1e-15)


def test_figaroh_header_defects_all_at_once(tmp_path):
    from tolerance.measurements import read_measurements
    header = ["x1", "y1", "phix1", "x2", "y2", "z2"] + list(J[:4]) + ["J 5"]
    with pytest.raises(MeasurementError) as e:
        read_measurements(_figaroh(tmp_path, header, [[0] * len(header)]), MODEL)
    msg = str(e.value)
    for part in ("figaroh.csv:1: missing column z1", "missing column phiy1",
                 "missing column phix2", "missing joint column(s) J5, J6",
                 "expected header: x1,y1,z1", "figaroh.csv:1:11: column 'J 5' is not one"):
        assert part in msg


BAD = {   # name → (file text, the located message expected)
    "nan": ("x1,y1,z1,J1,J2,J3,J4,J5,J6\n1,2,3,0,0,0,0,0,0\n1,nan,3,0,0,0,0,0,0\n",
            r"bad.csv:3:2: y1: not a finite number \('nan'\)"),
    "text": ("x1,y1,z1,J1,J2,J3,J4,J5,J6\n1,2,3,0,0,0,0,0,0\n1,2,3,0,0,zero,0,0,0\n",
             r"bad.csv:3:6: J3: expected a number, got 'zero'"),
    "fields": ("x1,y1,z1,J1,J2,J3,J4,J5,J6\n1,2,3,0,0,0,0,0,0\n1,2,3,0,0,0\n",
               r"bad.csv:3: 6 fields, the header has 9"),
    "degrees": ("x1,y1,z1,J1,J2,J3,J4,J5,J6\n1,2,3,0,0,0,0,0,0\n1,2,3,0,0,0,100,0,0\n",
                r"bad.csv:3:7: row 2: joint J4 \(J4\) reads 100 rad.*outside the limits "
                r"\(degrees\? FIGAROH's layout is in radians\)"),
    "millimetres": ("x1,y1,z1,J1,J2,J3,J4,J5,J6\n1000,2,3,0,0,0,0,0,0\n1000,2,3,0,0,0,0,0,0\n",
                    r"bad.csv:2:1: marker 1 at 1000 m.*2 row\(s\) so: millimetres\?"),
    "unit": ("robot,J1_deg,J2_deg,J3_deg,J4_deg,J5_deg,J6_deg,x_in,y_mm,z_mm\nA,0,0,0,0,0,0,1,2,3\n",
             r"bad.csv:1:8: x_in: expected x_mm or x_m"),
    "empty": ("# nothing\n\n", r"bad.csv:1: empty file"),
    "twice": ("x1,y1,z1,J1,J2,J3,J4,J5,J6,J3\n1,2,3,0,0,0,0,0,0,0\n",
              r"bad.csv:1:10: column J3 given twice \(columns 6 and 10\)"),
    "header only": ("x1,y1,z1,J1,J2,J3,J4,J5,J6\n", r"bad.csv:1: no data rows"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_files_are_located(tmp_path, case):
    from tolerance.measurements import read_measurements
    text, match = BAD[case]
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(MeasurementError, match=match) as e:
        read_measurements(p, MODEL)
    assert "expected header:" in str(e.value)


def test_not_utf8_names_line_and_column(tmp_path):
    from tolerance.measurements import read_measurements
    p = tmp_path / "bad.csv"
    p.write_bytes(b"x1,y1,z1,J1,J2,J3,J4,J5,J6\n1,2,3,0,0,0,0,0,0\n1,2,3,\xb00,0,0,0,0,0\n")
    with pytest.raises(MeasurementError, match=r"bad.csv:3:7: not UTF-8 \(byte 0xb0\)"):
        read_measurements(p, MODEL)


def test_one_robot_file_needs_rows_and_one_robot(tmp_path):
    from tolerance.measurements import read_robot
    one = _figaroh(tmp_path, ["x1", "y1", "z1"] + list(J), [list(P[0]) + list(Q[0])])
    with pytest.raises(MeasurementError, match=r"1 measurement row\(s\): a calibration needs"):
        read_robot(one, MODEL)
    rows = [["A", 10, 20, 30, 40, 50, 60, 1000, 2, 3], ["B", 10, 20, 30, 40, 50, 60, 1000, 2, 3]]
    with pytest.raises(MeasurementError, match=r"eol.csv:3: 2 robots in the file"):
        read_robot(_write(tmp_path, _header(), rows), MODEL)


def test_missing_file_is_named(tmp_path):
    from tolerance.measurements import read_measurements
    with pytest.raises(MeasurementError, match=r"nope.csv: cannot read"):
        read_measurements(tmp_path / "nope.csv", MODEL)


def test_value_and_limit_defects_together(tmp_path):
    from tolerance.measurements import read_measurements
    p = tmp_path / "bad.csv"
    p.write_text("x1,y1,z1,J1,J2,J3,J4,J5,J6\n1,2,3,0,0,0,0,0,0\n1,nan,3,0,0,0,0,0,0\n"
                 "1,2,3,0,0,0,0,9,0\n")
    with pytest.raises(MeasurementError) as e:
        read_measurements(p, MODEL)
    assert [(line, col) for line, col, _ in e.value.problems] == [(3, 2), (4, 8)]
