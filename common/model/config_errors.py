"""One-line validation messages for the scenario config: msgspec's wording rewritten as ``$.path: problem``.

``unknown field 'x' in $.robots``, ``$.robots.count: expected an integer >= 1, got 0``, ``$.strategy:
expected one of 'naive', ..., got 'nonsense'``: the path in the TOML's own terms and the offending value.
"""

from __future__ import annotations

import re
from typing import Any

import msgspec
import msgspec.inspect as mi

_AT = re.compile(r"^(?P<body>.*?)(?: - at `(?P<path>\$[^`]*)`)?$", re.DOTALL)
_UNKNOWN = re.compile(r"^Object contains unknown field `(?P<field>[^`]*)`$")
_EXPECTED = re.compile(r"^Expected `(?P<type>[^`]*)`(?P<rest>.*?)(?:, got `(?P<got>[^`]*)`)?$", re.DOTALL)
_ENUM = re.compile(r"^Invalid enum value (?P<value>.*)$")
_TOKEN = re.compile(r"\.([^.\[]+)|\[(\d+)\]")
_NOUNS = {
    "float": "a number",
    "float | null": "a number",
    "int": "an integer",
    "str": "a string",
    "bool": "a boolean",
    "object": "a table",
    "array": "an array",
    "null": "nothing",
}
_MISSING = object()


def _tokens(path: str) -> list[str | int]:
    return [name if name is not None and name != "" else int(index) for name, index in _TOKEN.findall(path)]


def _value_at(raw: Any, path: str) -> Any:
    node = raw
    for tok in _tokens(path):
        try:
            node = node[tok]
        except (KeyError, IndexError, TypeError):
            return _MISSING
    return node


def _choices_at(root: type, path: str) -> tuple[Any, ...]:
    info: Any = mi.type_info(root)
    for tok in _tokens(path):
        while isinstance(info, mi.UnionType):
            info = next((t for t in info.types if not isinstance(t, mi.NoneType)), info.types[0])
        if isinstance(info, mi.StructType) and isinstance(tok, str):
            info = next((f.type for f in info.fields if f.encode_name == tok), None)
        elif isinstance(info, (mi.ListType, mi.TupleType)) and isinstance(tok, int):
            info = info.item_type if isinstance(info, mi.ListType) else info.item_types[tok]
        else:
            return ()
    return tuple(info.values) if isinstance(info, mi.LiteralType) else ()


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "a table"
    return repr(value)


def describe(err: msgspec.ValidationError, raw: Any, root: type) -> str:
    """Rewrite msgspec's validation message about ``raw`` (converted to ``root``) as ``$.path: problem``."""
    m = _AT.match(str(err))
    body, path = (m.group("body"), m.group("path") or "$") if m else (str(err), "$")
    if unknown := _UNKNOWN.match(body):
        return f"unknown field {unknown.group('field')!r} in {path}"
    value = _value_at(raw, path)
    if enum := _ENUM.match(body):
        choices = ", ".join(repr(c) for c in _choices_at(root, path))
        return f"{path}: expected one of {choices}, got {enum.group('value')}"
    if expected := _EXPECTED.match(body):
        noun = _NOUNS.get(expected.group("type"), f"`{expected.group('type')}`")
        rest = expected.group("rest")
        if "e+308" in rest:  # the finiteness bound stands for "finite", not for a number to quote
            rest = re.sub(r",? ?[<>]= -?1\.7976931348623157e\+308", "", rest)
            noun = f"a finite {noun.removeprefix('a ').removeprefix('an ')}"
        rest = re.sub(r"(?<![\d.])(\d+)\.0(?![\d])", r"\1", rest)
        if value is not _MISSING:
            got = _show(value)
        else:
            got_type = expected.group("got")
            got = _NOUNS.get(got_type, got_type) if got_type else "an invalid value"
        return f"{path}: expected {noun}{rest}, got {got}"
    return f"{path}: {body[:1].lower()}{body[1:]}"
