"""Result rows grouped by (strategy, noise) and their mean ± sample std: shared by ``stats`` and ``report``."""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterable, Mapping
from typing import Any

from trustpatrol.common.model.strategy import STRATEGY_NAMES

__all__ = ["ok", "mean_std", "strategy_key", "groups"]


def ok(rows: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """The rows of runs that did not fail."""
    return [r for r in rows if not r.get("error")]


def mean_std(values: Iterable[float | None]) -> tuple[float, float, int]:
    """Mean and sample std (n - 1) of the values that are not None: ``(mean, std, n)``; NaN where undefined."""
    xs = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not xs:
        return math.nan, math.nan, 0
    return statistics.fmean(xs), statistics.stdev(xs) if len(xs) > 1 else math.nan, len(xs)


def strategy_key(name: str) -> tuple[int, str]:
    """Sort key: the policy table's order, unknown names last."""
    return (STRATEGY_NAMES.index(name) if name in STRATEGY_NAMES else len(STRATEGY_NAMES), name)


def groups(rows: Iterable[Mapping[str, Any]]) -> dict[tuple[str, bool], list[Mapping[str, Any]]]:
    """The runs that did not fail by (strategy, noise), in the paper's strategy order, no-noise first."""
    out: dict[tuple[str, bool], list[Mapping[str, Any]]] = {}
    for row in ok(rows):
        out.setdefault((row["strategy"], bool(row["noise"])), []).append(row)
    return dict(sorted(out.items(), key=lambda kv: (kv[0][1], strategy_key(kv[0][0]))))
