"""YAML loading for design files: YAML 1.2 scalars, no duplicate keys, lines.

PyYAML follows YAML 1.1, which has traps for a file of engineering numbers
(DOMAIN.md §3): ``1e5`` and ``6.7e4`` are strings there, ``010`` is octal 8,
``90:00`` is the sexagesimal 5400, ``no`` is False, dates become `date`
objects, and a duplicate key silently overwrites the first. `DesignLoader`
resolves plain scalars by the YAML 1.2 core schema instead (ints are decimal,
``0o``/``0x`` prefixed; floats need no dot; booleans are true/false only;
everything else is a string) and rejects duplicate keys.

Nesting is limited to `MAX_DEPTH` levels (a design needs about ten): the
composer is recursive, and a file nested 1,000 deep would otherwise end in a
RecursionError instead of a message with its line.

`line_of` maps a field path (keys and list indices) to the 1-based line in
the composed node tree, for error messages.
"""
from __future__ import annotations

import re

import yaml
from yaml.composer import ComposerError
from yaml.constructor import ConstructorError

__all__ = ["DesignLoader", "DuplicateKeyError", "TooDeepError", "MAX_DEPTH", "load",
           "line_of", "path_to"]

MAX_DEPTH = 64

_BOOL = "tag:yaml.org,2002:bool"
_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"
_STR = "tag:yaml.org,2002:str"
_MERGE = "tag:yaml.org,2002:merge"
# YAML 1.1 resolvers replaced by 1.2 ones; timestamp and value are dropped
# so that dates and '=' stay strings.
_REPLACED = {_BOOL, _INT, _FLOAT, "tag:yaml.org,2002:timestamp", "tag:yaml.org,2002:value"}

_BOOL_RE = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
_INT_RE = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
_FLOAT_RE = re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
                       r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")


class DuplicateKeyError(ConstructorError):
    """A mapping names the same key twice; `problem_mark` is the second one."""


class TooDeepError(ComposerError):
    """Mappings and lists nested deeper than MAX_DEPTH; `problem_mark` is where."""


class DesignLoader(yaml.SafeLoader):
    """SafeLoader with YAML 1.2 core-schema scalars, no duplicate keys and at
    most MAX_DEPTH levels of nesting.

    >>> yaml.load("a: 1e5\\nb: 010\\nc: 90:00", Loader=DesignLoader)
    {'a': 100000.0, 'b': 10, 'c': '90:00'}
    """
    _depth = 0

    def compose_node(self, parent, index):
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise TooDeepError(None, None, f"nested deeper than {MAX_DEPTH} levels",
                                   self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            self._reject_duplicates(node)
        return super().construct_mapping(node, deep=deep)

    def _reject_duplicates(self, node):
        first_line = {}
        for key_node, _ in node.value:
            if key_node.tag == _MERGE:
                continue   # merged keys may be overridden: that is what '<<' is for
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                continue   # SafeConstructor reports unhashable keys itself
            if key in first_line:
                raise DuplicateKeyError(
                    "while constructing a mapping", node.start_mark,
                    f"found duplicate key {key!r} (first given on line {first_line[key]})",
                    key_node.start_mark)
            first_line[key] = key_node.start_mark.line + 1


def _construct_int(loader, node):
    text = loader.construct_scalar(node)
    sign = -1 if text.startswith("-") else 1
    digits = text.lstrip("+-")
    try:
        if digits.startswith("0o"):
            return sign * int(digits[2:], 8)
        if digits.startswith("0x"):
            return sign * int(digits[2:], 16)
        return sign * int(digits, 10)   # '010' is ten, not octal eight
    except ValueError:
        raise ConstructorError(None, None, f"not an integer: {text!r}", node.start_mark) from None


def _construct_float(loader, node):
    text = loader.construct_scalar(node)
    lower = text.lower()
    if lower.lstrip("+-") == ".inf":
        return float("-inf") if lower.startswith("-") else float("inf")
    if lower == ".nan":
        return float("nan")
    try:
        return float(text)
    except ValueError:
        raise ConstructorError(None, None, f"not a number: {text!r}", node.start_mark) from None


DesignLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag not in _REPLACED]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
# Order matters within one first character: the float pattern also matches
# integers, so the int resolver is registered first.
DesignLoader.add_implicit_resolver(_BOOL, _BOOL_RE, list("tTfF"))
DesignLoader.add_implicit_resolver(_INT, _INT_RE, list("-+0123456789"))
DesignLoader.add_implicit_resolver(_FLOAT, _FLOAT_RE, list("-+.0123456789"))
DesignLoader.add_constructor(_INT, _construct_int)
DesignLoader.add_constructor(_FLOAT, _construct_float)


def load(stream):
    """Parse one YAML document; return (data, root node).

    Parameters
    ----------
    stream : str, bytes or file
        The document.

    Returns
    -------
    data : object
        The constructed document, None for an empty one.
    root : yaml.Node or None
        The composed node tree, for `line_of`.

    Raises
    ------
    yaml.MarkedYAMLError
        Syntax errors, and `DuplicateKeyError`; ``problem_mark.line`` is 0-based.

    >>> data, root = load("a:\\n  b: 2\\n")
    >>> data, line_of(root, ("a", "b"))
    ({'a': {'b': 2}}, 2)
    """
    loader = DesignLoader(stream)
    try:
        root = loader.get_single_node()
        data = None if root is None else loader.construct_document(root)
    finally:
        loader.dispose()
    return data, root


def _line(node) -> int:
    return node.start_mark.line + 1


def _key_matches(key_node, element) -> bool:
    if not isinstance(key_node, yaml.ScalarNode):
        return False
    if key_node.tag == _STR:
        return key_node.value == element
    # A key such as 010 or true: compare the value it constructs to.
    value = DesignLoader("").construct_object(key_node)
    return value == element and type(value) is type(element)


def _child(node, element):
    """(key node or None, value node) of `element` in `node`, or None."""
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            if key_node.tag != _MERGE and _key_matches(key_node, element):
                return key_node, value_node
        for key_node, value_node in node.value:   # keys merged in with '<<'
            if key_node.tag == _MERGE:
                merged = value_node.value if isinstance(value_node, yaml.SequenceNode) \
                    else [value_node]
                for m in merged:
                    found = _child(m, element)
                    if found is not None:
                        return found
    elif isinstance(node, yaml.SequenceNode) and isinstance(element, int) \
            and not isinstance(element, bool) and 0 <= element < len(node.value):
        return None, node.value[element]
    return None


def line_of(root, path) -> int | None:
    """1-based line of a field path in the composed tree.

    Parameters
    ----------
    root : yaml.Node or None
        From `load` or ``yaml.compose``.
    path : sequence of str or int
        Mapping keys and list indices, e.g. ``("robot", "kinematics",
        "joints", 1, "a")``.

    Returns
    -------
    int or None
        The line of the key that names the last element found (of the list
        item, for an index). A path that leaves the tree — a missing field —
        falls back to the nearest existing parent. None without a tree.
    """
    if root is None:
        return None
    node, line = root, _line(root)
    for element in path:
        found = _child(node, element)
        if found is None:
            break
        key_node, node = found
        line = _line(key_node if key_node is not None else node)
    return line


def path_to(root, mark) -> tuple | None:
    """Field path of the mapping key that starts at `mark` (as a
    `DuplicateKeyError.problem_mark`), or None if no key starts there.

    >>> text = "a:\\n  b: 1\\n  b: 2\\n"
    >>> try:
    ...     load(text)
    ... except DuplicateKeyError as e:
    ...     path_to(yaml.compose(text, Loader=DesignLoader), e.problem_mark)
    ('a', 'b')
    """
    if isinstance(root, yaml.MappingNode):
        for key_node, value_node in root.value:
            key = key_node.value if isinstance(key_node, yaml.ScalarNode) else None
            if key_node.start_mark.index == mark.index:
                return (key,)
            below = path_to(value_node, mark)
            if below is not None:
                return (key,) + below
    elif isinstance(root, yaml.SequenceNode):
        for i, item in enumerate(root.value):
            below = path_to(item, mark)
            if below is not None:
                return (i,) + below
    return None
