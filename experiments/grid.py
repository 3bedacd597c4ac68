"""Parameter grids of an experiment: any scenario field swept over a list of values, cells as their product.

``--grid trust.eps=0.05,0.1,0.2 --grid robots.count=8,16`` (API: ``grid={"trust.eps": [0.05, 0.1, 0.2],
"robots.count": [8, 16]}``) gives 3 x 2 = 6 cells; every cell runs every strategy and trial. A field is a
dotted scenario path as in the TOML and in ``Scenario.replace`` overrides; a value on the command line is
a TOML value (``0.05``, ``16``, ``true``, ``["r3", "r6"]``, ``"text"``), and a word that is not TOML
(``first``) is a string; a relative ``map.file`` is made absolute against the working folder. Every value and every cell is validated like a TOML override before any run starts
(:func:`make_grid`): a bad field or value is a one-line :class:`ConfigError` naming the field and the problem.

``strategy`` and ``seed`` are not grid fields: ``--strategies`` and ``--seed`` / ``--trials`` sweep them,
paired by seed.
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import msgspec
import msgspec.toml

from trustpatrol.common.model.config import ConfigError, Scenario, override

log = logging.getLogger(__name__)

__all__ = ["RESERVED", "Grid", "parse_grid_arg", "parse_values", "make_grid", "encode_value", "decode_value"]

#: Fields an experiment sweeps by other options, and the option to use instead.
RESERVED = {"strategy": "--strategies (API: strategies=)", "seed": "--seed and --trials (API: seed=, trials=)"}
_FIELD = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


@dataclass(frozen=True)
class Grid:
    """The validated grid: its fields in the order given and each field's values.

    Attributes:
        fields: the dotted scenario fields (the results.csv columns, in this order).
        values: per field, its values (as the scenario holds them: TOML / msgspec builtins).
    """

    fields: tuple[str, ...] = ()
    values: tuple[tuple[Any, ...], ...] = ()

    def cells(self) -> list[dict[str, Any]]:
        """The cartesian product, the first field varying slowest; one empty cell when there is no grid."""
        return [dict(zip(self.fields, combo)) for combo in itertools.product(*self.values)]

    def label(self, cell: Mapping[str, Any]) -> str:
        """``trust.eps=0.05, robots.count=8`` (empty for the empty cell)."""
        return ", ".join(f"{f}={encode_value(cell[f])}" for f in self.fields)


def _split(text: str) -> list[str]:
    """Split at the commas outside brackets and quotes: ``1,["a","b"],2`` -> ``1``, ``["a","b"]``, ``2``."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    parts.append(text[start:])
    return [p.strip() for p in parts]


def _value(text: str) -> Any:
    """One command-line value: a TOML value, or the word itself as a string."""
    try:
        return msgspec.toml.decode(f"v = {text}")["v"]
    except msgspec.DecodeError:
        return text


def parse_values(text: str) -> list[Any]:
    """The comma-separated values of one ``--grid`` argument, each a TOML value or a bare word.

    Raises:
        ConfigError: an empty value.
    """
    items = _split(text)
    if any(not item for item in items):
        raise ConfigError(f"--grid: empty value in {text!r}")
    return [_value(item) for item in items]


def parse_grid_arg(text: str) -> tuple[str, list[Any]]:
    """``"trust.eps=0.05,0.1"`` -> ``("trust.eps", [0.05, 0.1])``.

    Raises:
        ConfigError: no ``=``, an empty field or an empty value.
    """
    field, sep, values = text.partition("=")
    if not sep or not field.strip() or not values.strip():
        raise ConfigError(f"--grid {text!r}: expected FIELD=VALUE1,VALUE2,... (e.g. trust.eps=0.05,0.1)")
    return field.strip(), parse_values(values)


def encode_value(value: Any) -> str:
    """A grid value as a results.csv cell: strings as they are, anything else as JSON (exact floats)."""
    return value if isinstance(value, str) else json.dumps(value)


def decode_value(text: str) -> Any:
    """The inverse of :func:`encode_value` (a cell that is not JSON is a string)."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def make_grid(base: Scenario, grid: Mapping[str, Sequence[Any]] | None, *, source: str = "--grid",
              check_world: bool = True) -> Grid:
    """Validate a grid against the base scenario and return it.

    Every value is applied alone to ``base`` (so the error names its field; a value that is only valid with
    another grid field, ``robots.poor = ["r12"]`` beside ``robots.count = 16``, is tried with the first value
    of every other field), then every cell as a whole (cross-field rules: ``robots.poor`` within
    ``robots.count``, ...), and, with ``check_world``, each cell's map is built (a missing graph file, more
    robots than nodes).

    Args:
        base: the experiment's scenario.
        grid: field -> values; None or empty: no grid (one empty cell).
        source: the name the errors start with.
        check_world: also build each cell's map and partition.

    Raises:
        ConfigError: a reserved, unknown or repeated field, no values, a repeated value, an invalid value,
            or a cell that is invalid as a whole.
    """
    if not grid:
        return Grid()
    raw_items: dict[str, list[Any]] = {}
    for field, raw in grid.items():
        if field in RESERVED:
            raise ConfigError(f"{source}: {field}: not a grid field, use {RESERVED[field]}")
        if not _FIELD.match(field):
            raise ConfigError(f"{source}: {field!r}: not a dotted field name (e.g. trust.eps)")
        items = [raw] if isinstance(raw, (str, bytes)) or not isinstance(raw, Sequence) else list(raw)
        if not items:
            raise ConfigError(f"{source}: {field}: no values")
        if field == "map.file":  # a graph file named on the command line is relative to the working folder
            items = [os.path.abspath(v) if isinstance(v, str) and v else v for v in items]
        raw_items[field] = items
    fields: list[str] = []
    values: list[tuple[Any, ...]] = []
    for field, items in raw_items.items():
        others = {f: v[0] for f, v in raw_items.items() if f != field}
        checked = []
        for value in items:
            label = f"{source} {field}={encode_value(value)}"
            try:
                scenario = override(base, {field: value}, source=label)
            except ConfigError as alone:  # it may need another grid field (robots.poor = r12 with robots.count = 16)
                try:
                    scenario = override(base, {**others, field: value}, source=label)
                except ConfigError:
                    raise alone from None
            checked.append(_at(msgspec.to_builtins(scenario), field))
        if len({encode_value(v) for v in checked}) < len(checked):
            raise ConfigError(f"{source}: {field}: a value is repeated in {[encode_value(v) for v in checked]}")
        fields.append(field)
        values.append(tuple(checked))
    out = Grid(tuple(fields), tuple(values))
    for cell in out.cells():
        scenario = override(base, cell, source=f"{source} cell {out.label(cell)}")
        if check_world:
            _check_world(scenario, f"{source} cell {out.label(cell)}")
    log.debug("grid %s: %d cells", ", ".join(fields), len(out.cells()))
    return out


def _at(raw: Mapping[str, Any], field: str) -> Any:
    """The value of a dotted field in a scenario's builtins (the value as validated: 8 -> 8.0 for a float)."""
    node: Any = raw
    for part in field.split("."):
        node = node[part]
    return node


def _check_world(scenario: Scenario, source: str) -> None:
    from trustpatrol.common.model.world import build_world

    try:
        build_world(scenario)
    except FileNotFoundError:
        raise ConfigError(f"{source}: $.map.file: no such graph file {scenario.map.file!r}") from None
    except (ValueError, OSError) as err:
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(f"{source}: {text}") from None
