"""Quantities at the edge: the design file's strings → SI floats.

Every quantity in a design file carries its unit (``"0.05 mm"``,
``"30 arcsec"``, ``"6.7e4 N*m/rad"``) or takes it from a ``units:`` block,
which the caller passes as `default_unit`. Values come back in SI
(m, rad, kg, N·m, N·m/rad, m/s², fractions) as plain floats.

Two pint traps are handled here, before pint sees the text (DOMAIN.md §3):

- pint reads ``1 ± 0.05 mm`` as 0.05 mm and ``+0.1/-0.05 mm`` as −2 mm
  without a word, so tolerance forms are parsed by regular expressions and
  only ``<number> <unit>`` ever reaches pint;
- pint treats angles as dimensionless, so ``0.05`` or ``5 %`` would pass as
  an angle. An angle is recognised by its unit's name instead: the power of
  ``radian`` in the unit's root units (deg, arcmin, arcsec, mrad, turn → 1).

A bare 0 is accepted for every dimension: zero is zero in any unit.

Lengths take the units a drawing of a robot arm uses — m, cm, mm, µm (um,
micron), nm, in (inch) and thou (mil) — and no other: pint knows furlongs
and megametres, and ``0.05 Mm`` for ``0.05 mm`` is a typo of a factor 10⁹.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import pint

__all__ = ["ureg", "DIMENSIONS", "parse_quantity", "parse_length", "parse_angle",
           "parse_tolerance", "tolerance_kind", "check_unit", "is_bare_number"]

def _registry() -> pint.UnitRegistry:
    """pint's default registry, its parsed definitions kept in the program's
    cache folder (parsing them is ~0.9 s of every start, reading them back
    ~0.08 s); the same definitions without a usable folder."""
    from .cachedir import cache_root
    try:
        return pint.UnitRegistry(cache_folder=str(cache_root() / "pint"))
    except Exception:       # an unwritable or damaged cache only costs the parse
        return pint.UnitRegistry()


# One registry for the whole program: quantities from two registries cannot mix.
ureg = _registry()

_UNSIGNED = r"(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?"
_NUMBER = rf"[+-]?{_UNSIGNED}"
# A unit starts with a letter (µ included), '%', '°' or '('; never with a digit,
# a sign or '/', so that '1 2 mm' or '+0.1/-0.05 mm' cannot reach pint.
_UNIT = r"(?:[^\W\d_]|[%(°]).*?"
_QUANTITY_RE = re.compile(rf"^\s*(?P<num>{_NUMBER})\s*(?P<unit>{_UNIT})?\s*$")
_PLUS_MINUS_RE = re.compile(rf"^\s*(?:±|\+/-)\s*(?P<num>{_UNSIGNED})\s*(?P<unit>{_UNIT})?\s*$")
_RANGE_RE = re.compile(rf"^\s*(?P<first>[+-]{_UNSIGNED})\s*/\s*(?P<second>[+-]{_UNSIGNED})"
                       rf"\s*(?P<unit>{_UNIT})?\s*$")
_BARE_RE = re.compile(rf"^\s*{_NUMBER}\s*$")


@dataclass(frozen=True)
class _Dimension:
    what: str        # "an angle": the start of error messages
    example: str     # written as the design file would
    si: str          # the SI unit the value is returned in
    bare_ok: bool = False   # a bare number is already the SI value


DIMENSIONS = {
    "length": _Dimension("a length", "'0.05 mm'", "m"),
    "angle": _Dimension("an angle", "'30 arcsec' or '0.01 deg'", "rad"),
    "mass": _Dimension("a mass", "'17.4 kg'", "kg"),
    "torque": _Dimension("a torque", "'29 N*m'", "N*m"),
    "torsional_stiffness": _Dimension("a torsional stiffness", "'6.7e4 N*m/rad'", "N*m/rad"),
    "acceleration": _Dimension("an acceleration", "'9.81 m/s^2'", "m/s^2"),
    "fraction": _Dimension("a fraction", "'5 %' or 0.05", "", bare_ok=True),
    "dimensionless": _Dimension("a plain number", "1.0", "", bare_ok=True),
    "length_per_angle": _Dimension("a length per angle", "'0.3 m/rad'", "m/rad"),
    "angle_per_length": _Dimension("an angle per length", "'2 rad/m' or '0.1 deg/mm'", "rad/m"),
}


def _angle_power(unit: pint.Unit) -> int:
    """Power of radian in `unit`'s root units: 1 for deg or arcsec, −1 for
    N·m/rad, 0 for mm or %. pint's dimensionality cannot tell (angles are
    dimensionless there); the root units keep radian by name."""
    _, root = ureg.get_root_units(unit)
    return int(dict(root._units).get("radian", 0))   # pint has no public accessor


def _signature(unit: pint.Unit) -> tuple:
    return ureg.get_dimensionality(unit), _angle_power(unit)


_SIGNATURES = {name: _signature(ureg.parse_units(d.si)) for name, d in DIMENSIONS.items()}


def _dimension(name: str) -> _Dimension:
    try:
        return DIMENSIONS[name]
    except KeyError:
        raise ValueError(f"dimension must be one of {', '.join(DIMENSIONS)}, "
                         f"got {name!r}") from None


def _shown(value) -> str:
    """The value as the design wrote it, for messages."""
    if isinstance(value, str):
        return f"'{value}'" if value.isprintable() else repr(value)
    return repr(value)


def _expected(dimension: str, value, hint: str = "") -> ValueError:
    d = _dimension(dimension)
    tail = f" ({hint})" if hint else ""
    return ValueError(f"expected {d.what} such as {d.example}, got {_shown(value)}{tail}")


# pint's names of the length units a design may use (see the module docstring)
LENGTH_UNITS = {"meter": "m", "centimeter": "cm", "millimeter": "mm", "micrometer": "µm",
                "micron": "micron", "nanometer": "nm", "inch": "in", "thou": "thou",
                "mil": "mil"}


def _parse_unit(unit_text: str, dimension: str, value) -> pint.Unit:
    try:
        unit = ureg.parse_units(unit_text)
    except Exception:   # pint raises several unrelated types for bad unit text
        raise _expected(dimension, value, f"unknown unit '{unit_text}'") from None
    if _signature(unit) != _SIGNATURES[dimension]:
        raise _expected(dimension, value)
    if dimension == "length" and str(unit) not in LENGTH_UNITS:
        raise _expected(dimension, value, f"'{unit_text}' is not one of the length units "
                                          f"{', '.join(dict.fromkeys(LENGTH_UNITS.values()))}")
    return unit


def _to_si(magnitude: float, unit_text, dimension: str, value) -> float:
    """magnitude × unit in the dimension's SI unit; bare only if allowed."""
    d = _dimension(dimension)
    if unit_text is None:
        if magnitude == 0.0 or d.bare_ok:
            return float(magnitude)
        raise _expected(dimension, value, "a bare number needs a unit here")
    unit = _parse_unit(unit_text, dimension, value)
    si = float(ureg.Quantity(magnitude, unit).to(d.si).magnitude)
    if not math.isfinite(si):
        raise _expected(dimension, value, "not a finite number")
    return si


def _split(value, dimension: str):
    """(magnitude, unit text or None) of a number or a '<number> <unit>' string."""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise _expected(dimension, value)
    if not isinstance(value, str):
        if not math.isfinite(value):
            raise _expected(dimension, value, "not a finite number")
        return float(value), None
    if "±" in value or "+/-" in value or _RANGE_RE.match(value):
        raise _expected(dimension, value, "± and +a/-b ranges are tolerances, not values")
    m = _QUANTITY_RE.match(value)
    if m is None:
        raise _expected(dimension, value)
    return float(m["num"]), m["unit"]


def is_bare_number(value) -> bool:
    """True for an int, a float or a string holding only a number (not a bool).

    >>> is_bare_number("431.8"), is_bare_number("431.8 mm"), is_bare_number(True)
    (True, False, False)
    """
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return True
    return isinstance(value, str) and _BARE_RE.match(value) is not None


def parse_quantity(value, dimension: str, *, default_unit: str | None = None) -> float:
    """A quantity in SI units.

    Parameters
    ----------
    value : str or float
        ``"17.4 kg"``, ``"6.7e4 N*m/rad"``; a bare number only with
        `default_unit`, for a dimensionless `dimension`, or when it is 0.
    dimension : str
        A key of `DIMENSIONS`: length, angle, mass, torque,
        torsional_stiffness, acceleration, fraction, dimensionless,
        length_per_angle, angle_per_length.
    default_unit : str, optional
        The unit of a bare number, from the design's ``units:`` block.

    Returns
    -------
    float
        The value in the dimension's SI unit (m, rad, kg, N·m, N·m/rad,
        m/s², 1).

    Raises
    ------
    ValueError
        ``expected an angle such as '30 arcsec' or '0.01 deg', got '0.05 mm'``.

    >>> parse_quantity("2000 N*m/arcmin", "torsional_stiffness")
    6875493.541569879
    """
    magnitude, unit = _split(value, dimension)
    if unit is None and default_unit is not None:
        unit = default_unit
    return _to_si(magnitude, unit, dimension, value)


def parse_length(value, *, default_unit: str | None = None) -> float:
    """A length in metres.

    >>> parse_length("0.05 mm")
    5e-05
    """
    return parse_quantity(value, "length", default_unit=default_unit)


def parse_angle(value, *, default_unit: str | None = None) -> float:
    """An angle in radians; only angle units pass (deg, arcmin, arcsec, rad, mrad, …).

    >>> round(parse_angle("30 arcsec") * 3600 * 180 / math.pi, 12)
    30.0
    """
    return parse_quantity(value, "angle", default_unit=default_unit)


def _tolerance_parts(value, kind: str):
    """(low magnitude, high magnitude, unit text or None) of a tolerance."""
    example = "'±0.05 mm' or '+0.2/-0.1 mm'" if kind == "length" else \
        "'±30 arcsec' or '+0.02/-0.01 deg'"
    bad = ValueError(f"expected a tolerance such as {example}, got {_shown(value)}")
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise bad
    negative = ValueError(f"a symmetric tolerance must not be negative, got {_shown(value)}; "
                          f"write a range such as '+0/-0.1 mm' for a one-sided one")
    if not isinstance(value, str):
        if value < 0:
            raise negative
        return -float(value), float(value), None
    m = _PLUS_MINUS_RE.match(value)
    if m:
        t = float(m["num"])
        return -t, t, m["unit"]
    m = _RANGE_RE.match(value)
    if m:
        a, b = float(m["first"]), float(m["second"])
        if a == b and a != 0.0:
            raise ValueError(f"a tolerance range needs two different limits, got {_shown(value)}")
        return min(a, b), max(a, b), m["unit"]
    if re.match(rf"^\s*{_NUMBER}\s*(?:±|\+/-)", value):
        raise ValueError(f"{bad} (a tolerance is the deviation alone, without the nominal value)")
    m = _QUANTITY_RE.match(value)
    if m:
        t = float(m["num"])
        if t < 0:
            raise negative
        return -t, t, m["unit"]
    raise bad


def parse_tolerance(value, kind: str, *, default_unit: str | None = None) -> tuple:
    """Tolerance limits in SI, as deviations from nominal.

    Accepted forms: ``±t``, ``+/-t``, ``t`` (all symmetric, (−t, +t)),
    ``+a/-b`` and ``-b/+a`` (one-sided or offset ranges, any signs), and 0.

    Parameters
    ----------
    value : str or float
    kind : {'length', 'angle'}
    default_unit : str, optional
        The unit of a bare number.

    Returns
    -------
    (low, high) : tuple of float  [m or rad]
        ``(0.0, 0.0)`` for a zero tolerance.

    >>> parse_tolerance("+0.2/-0.1 mm", "length")
    (-0.0001, 0.0002)
    """
    if kind not in ("length", "angle"):
        raise ValueError(f"kind must be 'length' or 'angle', got {kind!r}")
    low, high, unit = _tolerance_parts(value, kind)
    if unit is None and default_unit is not None:
        unit = default_unit
    if unit is None and (low, high) != (0.0, 0.0):
        raise _expected(kind, value, "a bare number needs a unit here")
    if (low, high) == (0.0, 0.0) and unit is None:
        return 0.0, 0.0
    return _to_si(low, unit, kind, value), _to_si(high, unit, kind, value)


def tolerance_kind(value) -> str:
    """'length' or 'angle', from the tolerance's unit.

    >>> tolerance_kind("±20 arcsec")
    'angle'
    """
    _, _, unit = _tolerance_parts(value, "length")
    if unit is not None:
        for kind in ("length", "angle"):
            try:
                _parse_unit(unit, kind, value)
                return kind
            except ValueError:
                pass
    raise ValueError(f"expected a length or an angle tolerance such as '±0.05 mm' or "
                     f"'±20 arcsec', got {_shown(value)}")


def check_unit(name, dimension: str) -> str:
    """Validate a unit name for a ``units:`` block; return it unchanged.

    >>> check_unit("mm", "length")
    'mm'
    """
    d = _dimension(dimension)
    if isinstance(name, str) and _QUANTITY_RE.match(f"1 {name}"):
        try:
            _parse_unit(name, dimension, name)
            return name
        except ValueError:
            pass
    example = {"length": "mm", "angle": "deg"}.get(dimension, d.si)
    raise ValueError(f"expected {d.what} unit such as '{example}', got {_shown(name)}")
