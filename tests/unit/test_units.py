"""Quantity parsing at the edge: every unit form of the design file, and pint's traps."""
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from tolerance.units import (check_unit, is_bare_number, parse_angle, parse_length,
                             parse_quantity, parse_tolerance, tolerance_kind)

DEG = math.pi / 180.0
ARCSEC = DEG / 3600.0
ANGLE_MSG = r"expected an angle such as '30 arcsec' or '0\.01 deg', got"


@pytest.mark.parametrize("text, metres", [
    ("0.05 mm", 5e-5), ("431.8 mm", 0.4318), ("1 m", 1.0), ("2.5 um", 2.5e-6),
    ("1e3 mm", 1.0), ("-20.3 mm", -0.0203), ("0.05mm", 5e-5),
])
def test_lengths(text, metres):
    assert parse_length(text) == pytest.approx(metres, rel=1e-15)


@pytest.mark.parametrize("text, radians", [
    ("0.01 deg", 0.01 * DEG), ("30 arcsec", 30 * ARCSEC), ("2 arcmin", 2 / 60 * DEG),
    ("1 mrad", 1e-3), ("90 deg", math.pi / 2), ("-90 deg", -math.pi / 2), ("1 rad", 1.0),
])
def test_angles(text, radians):
    assert parse_angle(text) == pytest.approx(radians, rel=1e-15)


@pytest.mark.parametrize("text, dimension, si", [
    ("6.7e4 N*m/rad", "torsional_stiffness", 6.7e4),
    ("2000 N*m/arcmin", "torsional_stiffness", 2000 / (DEG / 60)),
    ("29 N*m", "torque", 29.0),
    ("17.4 kg", "mass", 17.4),
    ("9.81 m/s^2", "acceleration", 9.81),
    ("5 %", "fraction", 0.05),
    (0.05, "fraction", 0.05),
    ("0.3 m/rad", "length_per_angle", 0.3),
    ("0.1 mm/deg", "length_per_angle", 1e-4 / DEG),
    ("2 rad/m", "angle_per_length", 2.0),
    (1.0, "dimensionless", 1.0),
])
def test_other_quantities(text, dimension, si):
    assert parse_quantity(text, dimension) == pytest.approx(si, rel=1e-12)


def test_bare_numbers_take_the_units_block_unit():
    assert parse_length(431.8, default_unit="mm") == pytest.approx(0.4318)
    assert parse_length("431.8", default_unit="mm") == pytest.approx(0.4318)
    assert parse_angle(90, default_unit="deg") == pytest.approx(math.pi / 2)
    # a unit written on the value wins over the block's
    assert parse_length("1 m", default_unit="mm") == 1.0


def test_bare_number_without_unit_is_rejected():
    with pytest.raises(ValueError, match="a bare number needs a unit"):
        parse_length(431.8)
    with pytest.raises(ValueError, match="a bare number needs a unit"):
        parse_quantity("17.4", "mass")


def test_zero_needs_no_unit():
    assert parse_length(0) == 0.0
    assert parse_angle("0") == 0.0


def test_angle_is_checked_by_unit_name_not_dimension():
    # pint treats angles as dimensionless: none of these may pass as an angle
    for text in ("0.05 mm", "5 %", "0.05", "3", "1 mm/mm"):
        with pytest.raises(ValueError, match=ANGLE_MSG):
            parse_angle(text)
    with pytest.raises(ValueError, match=ANGLE_MSG):
        parse_angle(3)
    # and an angle is not a fraction or a plain number
    with pytest.raises(ValueError, match="expected a fraction"):
        parse_quantity("5 deg", "fraction")
    with pytest.raises(ValueError, match="expected a plain number"):
        parse_quantity("1 rad", "dimensionless")


def test_angle_message_quotes_what_was_written():
    with pytest.raises(ValueError) as e:
        parse_angle("0.05 mm")
    assert str(e.value) == "expected an angle such as '30 arcsec' or '0.01 deg', got '0.05 mm'"


def test_length_is_not_an_angle_and_stiffness_needs_the_angle():
    with pytest.raises(ValueError, match="expected a length"):
        parse_length("30 arcsec")
    with pytest.raises(ValueError, match="expected a torsional stiffness"):
        parse_quantity("5 N*m", "torsional_stiffness")
    with pytest.raises(ValueError, match="expected a length per angle"):
        parse_quantity("0.3 m", "length_per_angle")


@pytest.mark.parametrize("text", ["1 ± 0.05 mm", "±0.05 mm", "+/-0.05 mm", "+0.1/-0.05 mm"])
def test_pint_traps_are_not_values(text):
    # pint reads '1 ± 0.05 mm' as 0.05 mm and '+0.1/-0.05 mm' as -2 mm
    with pytest.raises(ValueError, match="tolerances, not values"):
        parse_length(text)


@pytest.mark.parametrize("text", ["1 2 mm", "mm", "", "1 furlongs_per_fortnight", "inf mm",
                                  "nan mm", "1 mm extra stuff"])
def test_garbage_is_rejected(text):
    with pytest.raises(ValueError, match="expected a length"):
        parse_length(text)


@pytest.mark.parametrize("value", [True, None, [1, "mm"], {"a": 1}])
def test_non_scalars_are_rejected(value):
    with pytest.raises(ValueError, match="expected a length"):
        parse_length(value)


@pytest.mark.parametrize("text, kind, low, high", [
    ("±0.05 mm", "length", -5e-5, 5e-5),
    ("± 0.05 mm", "length", -5e-5, 5e-5),
    ("+/-30 arcsec", "angle", -30 * ARCSEC, 30 * ARCSEC),
    ("±30 arcsec", "angle", -30 * ARCSEC, 30 * ARCSEC),
    ("±0.01 deg", "angle", -0.01 * DEG, 0.01 * DEG),
    ("+0.2/-0.1 mm", "length", -1e-4, 2e-4),
    ("-0.1/+0.2 mm", "length", -1e-4, 2e-4),
    ("+0.1/-0.05 mm", "length", -5e-5, 1e-4),     # pint alone: -2 mm
    ("+0/-0.1 mm", "length", -1e-4, 0.0),          # one-sided
    ("+0.3/+0.1 mm", "length", 1e-4, 3e-4),        # offset range
    ("0.05 mm", "length", -5e-5, 5e-5),            # plain value: symmetric
    ("0", "length", 0.0, 0.0),
    (0, "angle", 0.0, 0.0),
    ("±0 deg", "angle", 0.0, 0.0),
])
def test_tolerance_forms(text, kind, low, high):
    lo, hi = parse_tolerance(text, kind)
    assert lo == pytest.approx(low, rel=1e-12, abs=0)
    assert hi == pytest.approx(high, rel=1e-12, abs=0)


def test_symmetric_tolerance_is_exactly_minus_plus():
    lo, hi = parse_tolerance("±30 arcsec", "angle")
    assert hi == pytest.approx(30 / 3600 * math.pi / 180, rel=1e-15)
    assert lo == -hi


def test_tolerance_of_the_wrong_kind():
    with pytest.raises(ValueError, match=ANGLE_MSG + " '±0.05 mm'"):
        parse_tolerance("±0.05 mm", "angle")
    with pytest.raises(ValueError, match="expected a length"):
        parse_tolerance("+0.02/-0.01 deg", "length")


@pytest.mark.parametrize("text, match", [
    ("1 ± 0.05 mm", "deviation alone"),
    ("1 +/- 0.05 mm", "deviation alone"),
    ("-0.05 mm", "must not be negative"),
    ("+0.1/+0.1 mm", "two different limits"),
    ("±0.05", "a bare number needs a unit"),
    ("0.1/0.2 mm", "expected a tolerance"),
    ("about 0.1 mm", "expected a tolerance"),
])
def test_bad_tolerances(text, match):
    with pytest.raises(ValueError, match=match):
        parse_tolerance(text, "length")


def test_bare_number_tolerances():
    assert parse_tolerance(0.05, "length", default_unit="mm") == (-5e-5, 5e-5)
    with pytest.raises(ValueError, match="must not be negative"):
        parse_tolerance(-0.05, "length", default_unit="mm")
    with pytest.raises(ValueError, match="a bare number needs a unit"):
        parse_tolerance(0.05, "length")


def test_tolerance_kind():
    assert tolerance_kind("±20 arcsec") == "angle"
    assert tolerance_kind("+0.1/-0.05 mm") == "length"
    with pytest.raises(ValueError, match="a length or an angle"):
        tolerance_kind("±2 kg")
    with pytest.raises(ValueError, match="a length or an angle"):
        tolerance_kind(0.1)


def test_check_unit():
    assert check_unit("mm", "length") == "mm"
    assert check_unit("deg", "angle") == "deg"
    assert check_unit("arcsec", "angle") == "arcsec"
    with pytest.raises(ValueError, match="expected a length unit such as 'mm', got 'deg'"):
        check_unit("deg", "length")
    with pytest.raises(ValueError, match="expected an angle unit such as 'deg', got 'mm'"):
        check_unit("mm", "angle")
    with pytest.raises(ValueError, match="expected a length unit"):
        check_unit("1 mm", "length")


def test_is_bare_number():
    assert is_bare_number(3) and is_bare_number(-1.5) and is_bare_number(" 1e5 ")
    assert not is_bare_number("3 mm") and not is_bare_number(True) and not is_bare_number(None)


@given(st.floats(min_value=1e-9, max_value=1e6, allow_nan=False))
def test_symmetric_tolerance_round_trip(t):
    lo, hi = parse_tolerance(f"±{t!r} mm", "length")
    assert hi == pytest.approx(t * 1e-3, rel=1e-12) and lo == -hi


def test_the_kept_unit_definitions_are_pints_own(tmp_path, monkeypatch):
    """pint's parsed definitions are kept in the cache folder: read back they
    convert as a fresh parse does, and an unusable folder (a file in its
    place) still gives pint's registry."""
    import pint
    from tolerance.units import _registry
    fresh = pint.UnitRegistry()
    monkeypatch.setenv("TOLERANCE_CACHE_DIR", str(tmp_path / "c"))
    first, again = _registry(), _registry()
    assert any((tmp_path / "c" / "pint").iterdir())
    (tmp_path / "f").write_text("not a folder")
    monkeypatch.setenv("TOLERANCE_CACHE_DIR", str(tmp_path / "f"))
    broken = _registry()
    for text, to in (("1 arcsec", "rad"), ("1 thou", "m"), ("1 N*m/deg", "N*m/rad"),
                     ("1 inch", "m"), ("1 turn", "rad"), ("1 lbf*ft", "N*m")):
        ref = fresh(text).to(to).magnitude
        for reg in (first, again, broken):
            assert reg(text).to(to).magnitude == ref, (text, reg)
