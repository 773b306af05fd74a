"""Words for parameters and inputs, as they appear on a drawing."""
from __future__ import annotations

_PARAM_WORDS = {
    "dalpha": "rotation about x of the frame at its end (perpendicularity / parallelism of the next axis)",
    "dbeta": "rotation about y of the frame at its end (tilt of the next axis)",
    "dgamma": "rotation about z of the frame at its end (zero offset when the next axis is z)",
    "da": "offset along x of the frame at its end (length along the common normal)",
    "db": "offset along y of the frame at its end",
    "dc": "offset along z of the frame at its end (offset along the next axis)",
}
_PARAM_SHORT = {"dalpha": "rot x", "dbeta": "rot y", "dgamma": "rot z", "da": "shift x",
                "db": "shift y", "dc": "shift z"}
_TRANSFORM_WORDS = {"base": "base (mounting face → joint 1)", "tool": "tool (last joint → tool point)"}


def transform_words(name: str, n_joints: int | None = None) -> str:
    if name in _TRANSFORM_WORDS:
        return _TRANSFORM_WORDS[name]
    if name.startswith("link") and name[4:].isdigit():
        i = int(name[4:])
        return f"{name} (joint {i} → joint {i + 1})"
    return name


def describe_input(inp) -> str:
    """What a tolerance input is on the drawing.

    >>> from tolerance.tolerances import ToleranceInput
    >>> describe_input(ToleranceInput("link2.da", "length", "normal", -1e-4, 1e-4,
    ...                               coefficients={"link2.da": 1.0}))
    'link2 (joint 2 → joint 3): offset along x of the frame at its end (length along the common normal)'
    """
    if inp.feature:
        moves = ", ".join(f"{p} ×{c:+g}" for p, c in inp.coefficients.items())
        return f"drawing feature moving {moves}"
    transform, _, param = inp.name.partition(".")
    return f"{transform_words(transform)}: {_PARAM_WORDS.get(param, param)}"


def short_description(inp) -> str:
    """A few words for a table cell.

    >>> from tolerance.tolerances import ToleranceInput
    >>> short_description(ToleranceInput("link2.dgamma", "angle", "normal", -1e-4, 1e-4,
    ...                                  coefficients={"link2.dgamma": 1.0}))
    'J2→J3 rot z'
    """
    if inp.feature:
        return "feature: " + ", ".join(inp.coefficients)
    transform, _, param = inp.name.partition(".")
    where = {"base": "mount→J1", "tool": "tool"}.get(transform)
    if where is None and transform.startswith("link") and transform[4:].isdigit():
        i = int(transform[4:])
        where = f"J{i}→J{i + 1}"
    return f"{where or transform} {_PARAM_SHORT.get(param, param)}"
