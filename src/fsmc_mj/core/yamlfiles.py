"""The YAML toolkit of every fsmc-mj file (scenarios, sweeps, profiles, expected values)
and of ``--set``: one loader (YAML 1.2 floats and booleans), a line index of every key
path (duplicate keys refused), located messages for bad YAML, and ``KEY=VALUE``
overrides. Validation against a schema, with the messages that name key and line, is
`fsmc_mj.core.scenario`'s (`fsmc_mj.core.scenario.validated`).
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from fsmc_mj.core.errors import UserError
from fsmc_mj.core.io import open_for_reading

_MAX_NODES = 100_000


class YamlLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that reads floats and booleans as YAML 1.2 does.

    PyYAML follows YAML 1.1, whose float needs a dot (``1.0e-3``): ``timestep: 1e-3``
    would be the string ``"1e-3"``; and whose booleans include yes, no, on and off:
    ``gravity: off`` would be ``False``. Here ``1e-3`` and ``2E6`` are floats and only
    true and false (also True, TRUE, False, FALSE) are booleans. Every YAML file and
    ``--set`` value of fsmc-mj is read with this loader.
    """


_BOOL = "tag:yaml.org,2002:bool"
# YAML 1.1's boolean rules out, YAML 1.2's in.
YamlLoader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != _BOOL]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}
YamlLoader.add_implicit_resolver(
    _BOOL, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))

# YAML 1.1's float pattern with the dot made optional before an exponent.
YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?(?:[0-9][0-9_]*)[eE][-+]?[0-9]+
                    |\.[0-9][0-9_]*(?:[eE][-+]?[0-9]+)?
                    |[-+]?[0-9][0-9_]*(?::[0-5]?[0-9])+\.[0-9_]*
                    |[-+]?\.(?:inf|Inf|INF)
                    |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."),
)


def load_yaml(text: str) -> Any:
    """Parse one YAML document with `YamlLoader`."""
    return yaml.load(text, Loader=YamlLoader)


# Far deeper than any scenario key; bounds the key paths of a self-referencing alias.
_MAX_DEPTH = 64


def line_index(text: str, file: str) -> dict[tuple[Any, ...], int]:
    """Map each key path of the YAML document to its 1-based line; reject duplicate keys."""
    try:
        root = yaml.compose(text, Loader=YamlLoader)
    except RecursionError:
        raise UserError("YAML nesting is too deep", file=file) from None
    except yaml.YAMLError as exc:
        raise _yaml_error(exc, file) from None
    index: dict[tuple[Any, ...], int] = {}
    stack: list[tuple[tuple[Any, ...], yaml.Node]] = [((), root)] if root is not None else []
    visited = 0
    while stack:
        path, node = stack.pop()
        visited += 1
        if visited > _MAX_NODES:
            raise UserError(f"document has more than {_MAX_NODES} nodes", file=file)
        if len(path) > _MAX_DEPTH:
            raise UserError("YAML nesting is too deep", file=file)
        if isinstance(node, yaml.MappingNode):
            seen: set[Any] = set()
            for key_node, value_node in node.value:
                if not isinstance(key_node, yaml.ScalarNode):
                    raise UserError("a key must be a plain name, not a list or mapping",
                                    file=file, line=key_node.start_mark.line + 1)
                key = key_node.value
                if key in seen:
                    raise UserError(
                        "duplicate key",
                        file=file,
                        key=dotted((*path, key)),
                        line=key_node.start_mark.line + 1,
                    )
                seen.add(key)
                index[(*path, key)] = key_node.start_mark.line + 1
                stack.append(((*path, key), value_node))
        elif isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                index[(*path, i)] = item.start_mark.line + 1
                stack.append(((*path, i), item))
    return index


def _yaml_error(exc: yaml.YAMLError, file: str) -> UserError:
    mark = getattr(exc, "problem_mark", None)
    line = mark.line + 1 if mark is not None else None
    problem = getattr(exc, "problem", None) or str(exc)
    return UserError(f"invalid YAML: {problem}", file=file, line=line)


def dotted(path: Iterable[Any]) -> str:
    """A key path as written in messages and ``--set``: ``faults.0.value``."""
    return ".".join(str(p) for p in path)


def parse_yaml(text: str, file: str) -> tuple[Any, dict[tuple[Any, ...], int]]:
    """The document in ``text`` and its `line_index`; bad YAML is a `UserError` in
    ``file``. Sweep and profile files are read the same way."""
    index = line_index(text, file)
    try:
        data = load_yaml(text)
    except RecursionError:
        raise UserError("YAML nesting is too deep", file=file) from None
    except yaml.YAMLError as exc:
        raise _yaml_error(exc, file) from None
    except (ValueError, LookupError, AttributeError, TypeError) as exc:
        # PyYAML's scalar constructors raise these for e.g. `!!int 1.5`, an int of more
        # than 4300 digits, `!!bool maybe` or an impossible date `2001-02-30 00:00:00`.
        raise UserError(f"invalid YAML value: {exc}", file=file) from None
    return data, index


def read_text(path: Path) -> str:
    """A YAML file's UTF-8 text (scenario, sweep, profile, expected values); a file that
    cannot be read or is not UTF-8 is a `UserError` naming it."""
    with open_for_reading(path) as f:
        raw = f.read()
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise UserError(f"not UTF-8 text (byte {exc.start})", file=str(path)) from None


def parse_override(text: str) -> tuple[list[Any], Any]:
    """Split ``controller.alpha=0.7`` into a key path and a YAML scalar value."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise UserError(f"--set {text!r}: expected KEY=VALUE, e.g. controller.alpha=0.7")
    try:
        value = load_yaml(raw) if raw.strip() else None
    except (yaml.YAMLError, ValueError, LookupError, AttributeError, TypeError, RecursionError):
        # Not only YAMLError: see parse_yaml (`!!int x`, huge ints, deep nesting).
        raise UserError(f"--set {key}: value {raw[:80]!r} is not valid YAML") from None
    # ASCII digits only: `"²".isdigit()` is true, but it is no list index.
    path: list[Any] = [int(p) if p.isascii() and p.isdigit() else p
                       for p in key.strip().split(".")]
    return path, value


def has_part(node: Any, part: Any) -> bool:
    """Whether ``node[part]`` exists in parsed YAML (a mapping key or a list index)."""
    if isinstance(node, dict):
        return part in node
    return isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node)


def apply_override(data: dict[str, Any], text: str) -> tuple[Any, ...]:
    """Set one ``KEY=VALUE`` in ``data``; returns the key path it set."""
    path, value = parse_override(text)
    node: Any = data
    for depth, part in enumerate(path[:-1]):
        where = dotted(path[: depth + 1])
        if isinstance(node, dict):
            node = node.setdefault(part, {})
        elif has_part(node, part):
            node = node[part]
        else:
            raise UserError(f"--set {dotted(path)}: {where} does not exist")
    last = path[-1]
    if isinstance(node, dict) or has_part(node, last):
        node[last] = value
    else:
        raise UserError(f"--set {dotted(path)}: cannot set {dotted(path)}")
    return tuple(path)
