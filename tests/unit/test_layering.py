"""The layering of DEVELOPERS.md, read from the source (ast), imports inside
functions included: the model, kernels, propagation, analysis and drive model
in `tolerance/` import nothing from `calibration/` (nor from the decision
layer, reports or CLI that may); `calibration/` imports no decision-layer,
report or CLI module; and no two modules import each other, however
indirectly."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("tolerance", "calibration")
# the decision layer: the only modules of tolerance/ that may use calibration/
DECISION = {"tolerance.decisions", "tolerance.allocation", "tolerance.checks",
            "tolerance.factors", "tolerance.sensitivity_calibrated"}


def _is_presentation(mod: str) -> bool:
    last = mod.split(".")[1] if mod.count(".") else ""
    return last == "cli" or last == "report" or last.startswith("report_") \
        or last == "figures"


def _modules() -> dict:
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            mods[".".join(parts)] = path
    return mods


MODULES = _modules()


def _is_package(mod: str) -> bool:
    return MODULES[mod].name == "__init__.py"


def _imports(mod: str) -> dict:
    """Every module of the two packages that `mod` imports anywhere in its
    source (top level, functions, branches) → the first line that does."""
    path = MODULES[mod]
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    here = mod.split(".") if _is_package(mod) else mod.split(".")[:-1]
    found: dict = {}

    def add(name, line):
        # `import a.b.c` runs a, a.b and a.b.c
        parts = name.split(".")
        for k in range(1, len(parts) + 1):
            found.setdefault(".".join(parts[:k]), line)

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                add(alias.name, node.lineno)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            add(name, node.lineno)
            for alias in node.names:           # `from pkg import submodule`
                if f"{name}.{alias.name}" in MODULES:
                    add(f"{name}.{alias.name}", node.lineno)
        elif isinstance(node, ast.Call) and node.args \
                and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str) \
                and getattr(node.func, "attr", getattr(node.func, "id", None)) \
                in ("import_module", "__import__"):
            add(node.args[0].value, node.lineno)
    return {m: line for m, line in found.items() if m in MODULES and m != mod}


GRAPH = {m: _imports(m) for m in MODULES}


def _layer(mod: str) -> str:
    if mod.startswith("calibration"):
        return "calibration"
    if mod in DECISION:
        return "decision"
    if _is_presentation(mod):
        return "presentation"
    return "model"


def _where(mod, dep):
    return f"{MODULES[mod].relative_to(ROOT)}:{GRAPH[mod][dep]} imports {dep}"


def test_the_scanner_sees_imports_inside_functions():
    # decisions.py imports calibration only inside functions (run time): a
    # scanner that read only the top level would find nothing to forbid
    top = {n.module for n in ast.parse(MODULES["tolerance.decisions"].read_text()).body
           if isinstance(n, ast.ImportFrom) and n.module}
    assert not any(m.startswith("calibration") for m in top)
    assert "calibration.studies" in GRAPH["tolerance.decisions"]
    assert "tolerance.drives" in GRAPH["tolerance.analysis"]     # `from .drives import` in a function
    assert "tolerance.gravity" in GRAPH["tolerance.compliance"]


@pytest.mark.parametrize("mod", sorted(m for m in MODULES if _layer(m) == "model"))
def test_the_model_layer_imports_nothing_above_it(mod):
    bad = [_where(mod, d) for d in GRAPH[mod] if _layer(d) != "model"]
    assert not bad, "the model layer must not import calibration/, decisions, reports " \
                    "or the CLI: " + "; ".join(bad)


@pytest.mark.parametrize("mod", sorted(m for m in MODULES if _layer(m) == "calibration"))
def test_calibration_imports_no_decision_report_or_cli(mod):
    bad = [_where(mod, d) for d in GRAPH[mod] if _layer(d) in ("decision", "presentation")]
    assert not bad, "; ".join(bad)


def test_no_import_circles():
    # A package's __init__ runs before any of its modules anyway, so an import
    # of the package itself (`from . import __version__`) closes no circle.
    edges = {m: [d for d in deps if not _is_package(d)] for m, deps in GRAPH.items()}
    index, low, stack, on, circles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                circles.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert not circles, "modules importing each other: " + "; ".join(
        " ↔ ".join(c) for c in circles)
