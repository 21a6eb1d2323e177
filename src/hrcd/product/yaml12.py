"""Reading YAML 1.2 files, bounded: product and sweep files. PyYAML reads YAML 1.1, where
``yes``, ``on`` and ``1:30`` are a boolean and a sexagesimal number; here they are text, as
YAML 1.2 reads them, and a key given twice is an error rather than the last one taken."""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import yaml

from hrcd.basics.files import read_bounded

__all__ = ["dump_yaml", "printable", "read_yaml"]


class _Yaml12Loader(yaml.SafeLoader):
    """PyYAML's safe loader with YAML 1.2's core schema for scalars, and strict mappings.

    YAML 1.1 (PyYAML's default) reads ``1:30`` as 90, ``012`` as 10 and ``yes``/``on`` as
    true; 1.2 reads them as text, and only ``true``/``false`` are booleans. A key given twice
    is an error, not the last value silently winning.
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> dict[Any, Any]:
        self.flatten_mapping(node)
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:
                continue  # an unhashable key: the base class reports it
            if duplicate:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key '{key}'", key_node.start_mark
                )
            seen.add(key)
        return super().construct_mapping(node, deep)


def _yaml12_int(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> int:
    text = str(loader.construct_scalar(node))
    digits = text.lstrip("+-")
    if len(digits) > 40:
        raise yaml.constructor.ConstructorError(
            None, None, f"a number with {len(digits)} digits", node.start_mark
        )
    sign = -1 if text.startswith("-") else 1
    if digits.startswith("0o"):
        return sign * int(digits[2:], 8)
    if digits.startswith("0x"):
        return sign * int(digits[2:], 16)
    return sign * int(digits, 10)


def _yaml12_float(loader: yaml.SafeLoader, node: yaml.ScalarNode) -> float:
    text = str(loader.construct_scalar(node)).lower()
    if text.lstrip("+-") == ".inf":
        return -math.inf if text.startswith("-") else math.inf
    if text == ".nan":
        return math.nan
    return float(text)


_BOOL, _INT, _FLOAT = "tag:yaml.org,2002:bool", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float"
_Yaml12Loader.yaml_implicit_resolvers = {
    first: [(tag, rx) for tag, rx in resolvers if tag not in (_BOOL, _INT, _FLOAT)]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_Yaml12Loader.add_implicit_resolver(
    _BOOL, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF")
)
_Yaml12Loader.add_implicit_resolver(
    _INT, re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$"), list("-+0123456789")
)
_Yaml12Loader.add_implicit_resolver(
    _FLOAT,
    re.compile(
        r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
        r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
    ),
    list("-+.0123456789"),
)
_Yaml12Loader.add_constructor(_INT, _yaml12_int)
_Yaml12Loader.add_constructor(_FLOAT, _yaml12_float)


class _QuotingDumper(yaml.SafeDumper):
    """PyYAML's safe dumper, quoting every string that YAML 1.1 *or* 1.2 would read as
    something else ('0o7', '1e3', 'yes'), so a file it writes reads back the same in both."""


for _tag, _rx in (
    (tag, rx)
    for resolvers in _Yaml12Loader.yaml_implicit_resolvers.values()
    for tag, rx in resolvers
):
    _QuotingDumper.add_implicit_resolver(_tag, _rx, None)


def dump_yaml(data: object) -> str:
    """``data`` as YAML text, keys in the given order, readable by :func:`read_yaml`."""
    return yaml.dump(data, Dumper=_QuotingDumper, sort_keys=False, allow_unicode=True)


def read_yaml(path: Path, limit: int, what: str) -> object:
    """A YAML 1.2 file of at most ``limit`` bytes as plain data (duplicate keys refused);
    a ``ValueError`` of one line naming the file otherwise. ``what`` says what the file
    should have been ("a product file"). Product and sweep files are read with it."""
    raw = read_bounded(path, limit, what)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not UTF-8 text (byte {exc.start})") from None
    try:
        return yaml.load(text, Loader=_Yaml12Loader)  # a SafeLoader: builds plain data only
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}:" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ValueError(f"{path}:{where} YAML syntax error: {printable(problem)}") from None
    except RecursionError:
        raise ValueError(f"{path}: nested too deeply (not {what})") from None
    except ValueError as exc:  # a scalar YAML accepts but Python cannot hold
        raise ValueError(f"{path}: unreadable value ({printable(str(exc))})") from None


def printable(s: str) -> str:
    """Escape control characters so a message stays on one line."""
    return s.encode("unicode_escape").decode("ascii") if not s.isprintable() else s
