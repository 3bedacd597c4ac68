"""The rows of an experiment: one run per row, built from its ``summary.json``, written to and read back from
``results.csv`` (and ``twins.csv``).

A *row* is a dict with the keys of :data:`COLUMNS` (the definitions of the columns: ``experiments/stats.py``'s
docstring); with a grid (``experiments/grid.py``) it also has a column per grid field, first in the file.
``row_from_summary`` builds it from a run's summary; ``read_rows`` reads a CSV back into the same typed dicts.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from trustpatrol.experiments.grid import decode_value, encode_value

__all__ = ["COLUMNS", "IDLENESS_COLUMNS", "grid_fields_of", "read_rows", "row_from_summary", "write_rows"]

COLUMNS = (
    "strategy", "noise", "trial", "seed", "driver", "running_max_mean_s", "running_max_std_s", "max_refresh_s",
    "poor_untrusted_s", "detection_periods", "reassignments", "returns", "false_untrusted",
    "worst_avg_idleness_s", "graph_avg_idleness_s", "graph_median_idleness_s", "graph_std_idleness_s",
    "global_min_idleness_s", "global_avg_idleness_s", "global_std_idleness_s", "global_max_idleness_s",
    "complete_patrol_cycles", "wall_s", "faithful", "reruns", "folder", "error",
)
#: results.csv idleness column -> its key in ``summary.json`` ``idleness``.
IDLENESS_COLUMNS = {f"{key}_idleness_s": key for key in (
    "worst_avg", "graph_avg", "graph_median", "graph_std", "global_min", "global_avg", "global_std", "global_max")}
_FLOATS = {"running_max_mean_s", "running_max_std_s", "max_refresh_s", "poor_untrusted_s", "detection_periods",
           "wall_s", *IDLENESS_COLUMNS}
_INTS = {"trial", "seed", "reassignments", "returns", "false_untrusted", "complete_patrol_cycles", "reruns"}
_RETURN_REASONS = frozenset({"returned", "return"})


def row_from_summary(summary: Mapping[str, Any], *, noise: bool, trial: int, folder: str = "",
                     onset_s: float = 0.0) -> dict[str, Any]:
    """One results row from a run's summary (see the module docstring for the definitions).

    ``onset_s``: when the poor performers start performing poorly (``robots.poor_onset_s``): the detection
    delay ``detection_periods`` is (``poor_untrusted_s`` - onset) / P.
    """
    robots = summary.get("robots", {})
    poor = {r for r, info in robots.items() if info.get("poor_performer")}
    transitions = summary.get("transitions", [])
    poor_times = [t["t"] for t in transitions if not t["to_trusted"] and t["robot"] in poor]
    moves = summary.get("reassignments", [])
    idleness = summary.get("idleness") or {}
    period = summary.get("patrol_period_s")
    detected = min(poor_times) if poor_times else None
    return {
        "strategy": summary["strategy"],
        "noise": bool(noise),
        "trial": int(trial),
        "seed": summary.get("seed"),
        "driver": summary.get("driver") or "",
        "running_max_mean_s": summary.get("running_max_mean_s"),
        "running_max_std_s": summary.get("running_max_std_s"),
        "max_refresh_s": summary.get("max_refresh_s"),
        "poor_untrusted_s": detected,
        "detection_periods": (detected - onset_s) / period if detected is not None and period else None,
        "reassignments": sum(1 for m in moves if m.get("reason") not in _RETURN_REASONS),
        "returns": sum(1 for m in moves if m.get("reason") in _RETURN_REASONS),
        "false_untrusted": sum(1 for t in transitions if not t["to_trusted"] and t["robot"] not in poor),
        **{column: idleness.get(key) for column, key in IDLENESS_COLUMNS.items()},
        "complete_patrol_cycles": idleness.get("complete_patrol_cycles"),
        "wall_s": summary.get("wall_s"),
        "faithful": summary.get("faithful"),
        "folder": folder,
        "error": "",
    }


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.3f}" if math.isfinite(value) else ""
    return value


def write_rows(path: Path, rows: Iterable[Mapping[str, Any]], grid_fields: Sequence[str] = ()) -> None:
    """Write rows as CSV: the grid fields' columns, then :data:`COLUMNS` (None -> empty cell, bools as
    true/false; a grid value exactly, as ``experiments.grid.encode_value`` writes it)."""
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([*grid_fields, *COLUMNS])
        for row in rows:
            writer.writerow([encode_value(row[f]) for f in grid_fields] + [_cell(row.get(c)) for c in COLUMNS])


def _parse(column: str, text: str) -> Any:
    if column == "noise":
        return text.strip().lower() == "true"
    if column == "faithful":
        return {"true": True, "false": False}.get(text.strip().lower())
    if text == "":
        return None if column in _FLOATS | _INTS else ""
    if column in _FLOATS:
        return float(text)
    if column in _INTS:
        return int(text)
    return text


def grid_fields_of(path: Path) -> tuple[str, ...]:
    """The grid fields of a ``results.csv``: its columns that are not :data:`COLUMNS`, in file order."""
    with path.open(newline="") as handle:
        header = next(csv.reader(handle), [])
    return tuple(c for c in header if c not in COLUMNS)


def read_rows(path: Path) -> list[dict[str, Any]]:
    """Read ``results.csv`` back into typed rows (the inverse of :func:`write_rows`, grid columns included)."""
    grid = grid_fields_of(path)
    with path.open(newline="") as handle:
        return [{**{f: decode_value(rec[f]) for f in grid}, **{c: _parse(c, rec.get(c, "") or "") for c in COLUMNS}}
                for rec in csv.DictReader(handle)]
