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
    with pytest.raises(MeasurementError, match=r"eol.csv:3: J6_deg: expected a number, got 'x'"):
        read_end_of_line(_write(tmp_path, _header(), rows), MODEL)
    rows = [["A", 10, 20, 30, 40, 50, 60, 1, 2, 3], ["B", 11, 20, 30, 40, 50, 60, 1, 2, 3]]
    with pytest.raises(MeasurementError, match=r"eol.csv:3: robot 'B': configuration 1 is 0.0175"):
        read_end_of_line(_write(tmp_path, _header(), rows), MODEL)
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
    rows = [["A", 100, 200, 0.3, 90, 1.0, 1, 2, 3], ["B", 100, 200, 0.3, 90, 1.0, 4, 5, 6]]
    e = read_end_of_line(_write(tmp_path, header, rows), gantry)
    np.testing.assert_allclose(e.q[0, 0], [0.1, 0.2, 0.3, np.pi / 2, 1.0])
    with pytest.raises(MeasurementError, match="expected one column px_mm or px_m"):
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
    with pytest.raises(MeasurementError, match=r"export.csv:5: x \(mm\): expected a number"):
        read_end_of_line(p, MODEL)
