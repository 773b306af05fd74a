"""YAML 1.1 traps (DOMAIN.md §3), duplicate keys, and field paths → lines."""
import math

import pytest
import yaml

from tolerance.yamlload import DesignLoader, DuplicateKeyError, line_of, load, path_to


def scalar(text):
    return load(f"x: {text}\n")[0]["x"]


@pytest.mark.parametrize("text, value", [
    ("1e5", 1e5), ("6.7e4", 6.7e4), ("1.0e5", 1.0e5), ("-2E-3", -2e-3), ("5.0e4", 5.0e4),
    ("3.", 3.0), (".5", 0.5), ("0.9973", 0.9973),
])
def test_floats_without_dot_or_sign_in_exponent(text, value):
    v = scalar(text)
    assert isinstance(v, float) and v == value


def test_pyyaml_default_really_has_the_trap():
    assert yaml.safe_load("x: 1e5")["x"] == "1e5"
    assert yaml.safe_load("x: 010")["x"] == 8
    assert yaml.safe_load("x: 90:00")["x"] == 5400


@pytest.mark.parametrize("text, value", [
    ("010", 10), ("0", 0), ("-7", -7), ("+3", 3), ("0o17", 15), ("0x1F", 31), ("2500", 2500),
])
def test_integers_are_decimal(text, value):
    v = scalar(text)
    assert type(v) is int and v == value


@pytest.mark.parametrize("text, value", [
    ("90:00", "90:00"), ("1_000", "1_000"), ("yes", "yes"), ("no", "no"), ("on", "on"),
    ("2024-01-01", "2024-01-01"), ("=", "="), ("0.05 mm", "0.05 mm"), ("±30 arcsec", "±30 arcsec"),
    ("+0.2/-0.1 mm", "+0.2/-0.1 mm"),
])
def test_strings_stay_strings(text, value):
    assert scalar(text) == value


def test_booleans_nulls_and_specials():
    assert scalar("true") is True and scalar("False") is False
    assert scalar("~") is None and scalar("null") is None
    assert scalar(".inf") == math.inf and scalar("-.inf") == -math.inf
    assert math.isnan(scalar(".nan"))


def test_duplicate_key_is_rejected_with_its_line():
    text = "a: 1\nb:\n  c: 1\n  d: 2\n  c: 3\n"
    with pytest.raises(DuplicateKeyError) as e:
        load(text)
    assert e.value.problem_mark.line + 1 == 5
    assert "duplicate key 'c' (first given on line 3)" in e.value.problem
    assert path_to(yaml.compose(text, Loader=DesignLoader), e.value.problem_mark) == ("b", "c")


def test_duplicate_key_in_flow_mapping_and_list_item():
    text = "j:\n  - {d: 1, a: 2}\n  - {d: 1, d: 2}\n"
    with pytest.raises(DuplicateKeyError) as e:
        load(text)
    assert e.value.problem_mark.line + 1 == 3
    assert path_to(yaml.compose(text, Loader=DesignLoader), e.value.problem_mark) == ("j", 1, "d")


def test_merge_keys_may_be_overridden():
    data, _ = load("base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  y: 3\n")
    assert data["other"] == {"x": 1, "y": 3}


def test_empty_document():
    assert load("") == (None, None)
    assert line_of(None, ("a",)) is None


def test_syntax_error_has_a_line():
    with pytest.raises(yaml.MarkedYAMLError) as e:
        load("a: 1\nb: [1, 2\nc: 3\n")
    assert e.value.problem_mark is not None


DOC = """\
schema_version: 1
robot:
  kinematics:
    joints:
      - {name: J1, d: 1, a: 0}
      - name: J2
        d: 2
        a: 431.8
tolerances:
  transforms:
    link1: {dalpha: ±30 arcsec,
            dbeta: ±30 arcsec}
010: ten
"""


@pytest.mark.parametrize("path, line", [
    ((), 1),
    (("schema_version",), 1),
    (("robot", "kinematics", "joints"), 4),
    (("robot", "kinematics", "joints", 0), 5),
    (("robot", "kinematics", "joints", 0, "a"), 5),
    (("robot", "kinematics", "joints", 1), 6),
    (("robot", "kinematics", "joints", 1, "a"), 8),
    (("tolerances", "transforms", "link1", "dalpha"), 11),
    (("tolerances", "transforms", "link1", "dbeta"), 12),
    ((10,), 13),
])
def test_line_of(path, line):
    _, root = load(DOC)
    assert line_of(root, path) == line


@pytest.mark.parametrize("path, line", [
    (("robot", "kinematics", "joints", 1, "alpha"), 6),     # missing field: its item
    (("robot", "kinematics", "joints", 7), 4),              # no such item: the list's key
    (("tolerances", "features", "bore"), 9),                # missing section: the parent key
    (("nowhere", "at", "all"), 1),
])
def test_line_of_falls_back_to_the_nearest_parent(path, line):
    _, root = load(DOC)
    assert line_of(root, path) == line
