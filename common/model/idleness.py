"""Node idleness metrics in the convention of patrolling_sim's monitor, so results compare with the literature.

patrolling_sim (``src/monitor.cpp``) measures the idleness of a vertex as the time between two successive
visits; the first visit of a vertex only starts its measurement (the time from the start to the first visit
is not an interval). From those intervals:

- per vertex: the average and the (population) standard deviation of its intervals, and its visits
  (every visit: patrolling_sim's ``#Visits`` column starts its counter at -1, so it prints ``visits - 1``,
  the number of intervals);
- graph: the worst average (max over vertices of the per-vertex average), the average, median and
  (population) standard deviation of the per-vertex averages, and the average of the per-vertex deviations;
- global: min, average, (population) standard deviation and max over every interval of every vertex;
- complete patrol cycles: the number of times every vertex has been visited again, i.e. the minimum over
  vertices of (visits - 1), the monitor's counter that starts at -1.

Checked against ``monitor.cpp`` (davidbsp/patrolling_sim): its per-vertex deviation
``1/n * sqrt(n * S2 - S1^2)`` and its global one are population deviations, its "Worst Idl" is the global
max, its graph statistics run over every vertex.

A vertex never visited twice has no interval: its average is reported as NaN and it is left out of the graph
statistics (patrolling_sim would report 0 and count it, which hides a vertex nobody patrols; this module says
so instead with ``unmeasured_vertices``). These metrics deliberately ignore open gaps at the end of a run: the
project's own ``max_refresh_s`` counts those.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np


def idleness_metrics(visits: Iterable[tuple[float, int]], vertices: Sequence[int]) -> dict[str, Any]:
    """The patrolling_sim metrics of a visit log.

    Args:
        visits: ``(t, vertex)`` of every visit, any order (sorted here by time).
        vertices: every vertex of the graph (a vertex without visits still counts).

    Returns:
        ``{"per_vertex": {v: {"avg", "std", "visits"}}, "worst_avg", "graph_avg", "graph_median",
        "graph_std", "graph_avg_std", "global_min", "global_avg", "global_std", "global_max",
        "complete_patrol_cycles", "intervals", "unmeasured_vertices"}`` (NaN where nothing was measured).
    """
    times: dict[int, list[float]] = {int(v): [] for v in vertices}
    for t, v in sorted(visits, key=lambda item: item[0]):
        if int(v) in times:
            times[int(v)].append(float(t))
    per_vertex: dict[int, dict[str, float | int]] = {}
    all_intervals: list[np.ndarray] = []
    for v, ts in times.items():
        gaps = np.diff(np.asarray(ts, dtype=float))
        all_intervals.append(gaps)
        per_vertex[v] = {"avg": float(gaps.mean()) if gaps.size else math.nan,
                         "std": float(gaps.std()) if gaps.size else math.nan, "visits": len(ts)}
    measured = [m for m in per_vertex.values() if m["visits"] >= 2]
    avgs = np.array([m["avg"] for m in measured], dtype=float)
    stds = np.array([m["std"] for m in measured], dtype=float)
    flat = np.concatenate(all_intervals) if all_intervals else np.array([], dtype=float)

    def stat(values: np.ndarray, fn: Any) -> float:
        return float(fn(values)) if values.size else math.nan

    return {
        "per_vertex": per_vertex,
        "worst_avg": stat(avgs, np.max),
        "graph_avg": stat(avgs, np.mean),
        "graph_median": stat(avgs, np.median),
        "graph_std": stat(avgs, np.std),
        "graph_avg_std": stat(stds, np.mean),
        "global_min": stat(flat, np.min),
        "global_avg": stat(flat, np.mean),
        "global_std": stat(flat, np.std),
        "global_max": stat(flat, np.max),
        "complete_patrol_cycles": max(0, min((len(ts) - 1 for ts in times.values()), default=0)),
        "intervals": int(flat.size),
        "unmeasured_vertices": sorted(v for v, m in per_vertex.items() if m["visits"] < 2),
    }
