"""The loader under random hostile trees: either a Design or a DesignError
whose every line names the file — never another exception, never a hang.

Two generators: random trees built from the schema's own keys (DesignFile's
fields, recursively) with values of every wrong type, and mutations of the
shipped designs (one subtree replaced by a hostile value, or a key added)."""
import copy
import math
import shutil
import types as pytypes
from pathlib import Path
from typing import Annotated, Literal, Union, get_args, get_origin

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import BaseModel

from tolerance.schema import Design, DesignError, DesignFile, load_design
from tolerance.yamlload import DesignLoader

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = [ROOT / "tests" / "data" / "full_design.yaml", ROOT / "examples" / "puma560.yaml",
           ROOT / "tests" / "data" / "urdf_design.yaml"]

HOSTILE = st.one_of(
    st.none(), st.booleans(), st.integers(-2 ** 70, 2 ** 70),
    st.sampled_from([0, 1, -1, 2 ** 62, 2 ** 63, 10 ** 12, 1e12, 1e9, 1e308]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["", "±", "±0.05 mm", "+0.2/-0.1 mm", "1 ± 0.05 mm", "0.05 Mm", "1 furlong",
                     "30 arcsec", "9.81 m/s^2", "nan mm", "inf deg", "-1 mm", "1e400 mm",
                     "tool0", "link9", "J9", "dh", "urdf", "shape", "pose", "%", "99.73 %",
                     "x" * 300, "0x10", "0o7", ".nan", "~", "[1, 2]", "{a: 1}"]),
    st.text(max_size=12),
    st.lists(st.integers(-5, 5), max_size=4),
    st.dictionaries(st.sampled_from(["a", "b", "units", "length", "xyz"]),
                    st.integers(), max_size=3),
)


def _fields(tp):
    """(mapping of key → annotation) of a model type after unwrapping, or None."""
    while True:
        origin = get_origin(tp)
        if origin is Annotated:
            tp = get_args(tp)[0]
        elif origin in (Union, pytypes.UnionType):
            members = [a for a in get_args(tp) if isinstance(a, type) and issubclass(a, BaseModel)]
            if not members:
                return None
            tp = members[0] if len(members) == 1 else members
            if isinstance(tp, list):
                return tp
        else:
            break
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return {f.alias or n: f.annotation for n, f in tp.model_fields.items()}
    return None


def _literal_values(tp):
    while get_origin(tp) in (Annotated, Union, pytypes.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        tp = args[0]
    return list(get_args(tp)) if get_origin(tp) is Literal else None


@st.composite
def schema_tree(draw, tp=DesignFile, depth=0):
    """A mapping with keys from model `tp`, values random or (for sub-models)
    trees of their own; a Literal field mostly gets one of its values."""
    fields = _fields(tp)
    if isinstance(fields, list):          # a union of models: pick one
        fields = _fields(draw(st.sampled_from(fields)))
    if fields is None or depth > 5:
        return draw(HOSTILE)
    keys = draw(st.lists(st.sampled_from(sorted(fields)), unique=True, max_size=len(fields)))
    out = {}
    for k in keys:
        ann = fields[k]
        literals = _literal_values(ann)
        if literals and draw(st.booleans()):
            out[k] = draw(st.sampled_from(literals))
        elif _fields(ann) is not None and draw(st.integers(0, 3)) > 0:
            out[k] = draw(schema_tree(ann, depth + 1))
        elif get_origin(ann) is list or "list" in str(ann):
            inner = get_args(ann)[0] if get_args(ann) else None
            out[k] = draw(st.lists(schema_tree(inner, depth + 1) if inner is not None
                                   and _fields(inner) is not None else HOSTILE, max_size=3))
        else:
            out[k] = draw(HOSTILE)
    if draw(st.integers(0, 9)) == 0:
        out[draw(st.text(min_size=1, max_size=6))] = draw(HOSTILE)
    return out


def _paths(tree, prefix=()):
    yield prefix
    if isinstance(tree, dict):
        for k, v in tree.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            yield from _paths(v, prefix + (i,))


_SHIPPED_DATA = [yaml.load(p.read_text(), Loader=DesignLoader) for p in SHIPPED]


@st.composite
def mutated(draw):
    i = draw(st.integers(0, len(SHIPPED) - 1))
    data = copy.deepcopy(_SHIPPED_DATA[i])
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in _paths(data) if p]
        path = draw(st.sampled_from(paths))
        parent = data
        for e in path[:-1]:
            parent = parent[e]
        if isinstance(parent, dict) and draw(st.integers(0, 4)) == 0:
            parent[draw(st.text(min_size=1, max_size=8))] = draw(HOSTILE)
        else:
            parent[path[-1]] = draw(HOSTILE)
    return i, data


def _dump(data) -> str:
    return yaml.safe_dump(data, allow_unicode=True, sort_keys=False)


def _check(path: Path):
    try:
        d = load_design(path)
    except DesignError as e:
        lines = str(e).splitlines()     # one line per error: control characters escaped
        assert lines and all(l.startswith(str(path)) for l in lines), str(e)
        for _, line, message in e.errors:
            assert line is None or (isinstance(line, int) and line >= 1)
            assert message and "Traceback" not in message
        return
    assert isinstance(d, Design)
    assert all(math.isfinite(v) for v in d.model.shapes.ravel())


SETTINGS = settings(max_examples=30, deadline=5000, derandomize=True,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


@SETTINGS
@given(tree=schema_tree())
def test_random_trees_from_the_schema_keys(tmp_path, tree):
    path = tmp_path / "d.yaml"
    path.write_text(_dump(tree))
    _check(path)


@SETTINGS
@given(case=mutated())
def test_mutated_shipped_designs(tmp_path, case):
    i, data = case
    src = SHIPPED[i]
    if (src.parent / "urdf").is_dir() and not (tmp_path / "urdf").exists():
        shutil.copytree(src.parent / "urdf", tmp_path / "urdf")
    path = tmp_path / "d.yaml"
    path.write_text(_dump(data))
    _check(path)


@settings(max_examples=25, deadline=5000, derandomize=True)
@given(text=st.text(alphabet=st.sampled_from(list("ab:-[]{}&*!|>'\"#\n\t %@`,?0±µ\0\x07")),
                    max_size=80))
def test_random_yaml_text(tmp_path_factory, text):
    path = tmp_path_factory.mktemp("y") / "d.yaml"
    path.write_text("schema_version: 1\n" + text)
    _check(path)
