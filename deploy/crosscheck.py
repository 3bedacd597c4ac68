"""Do two runs of one scenario agree? The check between a multi-process run and the in-process reference.

The rule of issue 11 (the reasons are in ``tests/test_crosscheck.py``):

* the same sequence of trust transitions (robot, direction) and of reassignments (node, from, to), each in
  the same patrol period as the reference's (``floor(t / P)``): decisions are taken at period ends in
  event time, so a multi-process run that decided on the same stamps lands in the same period whatever
  its delivery delay;
* the team's running max refresh averaged over the periods (``running_max_mean_s``, the paper's Fig. 13
  quantity) within :data:`RUNNING_MAX_TOLERANCE` (1 %) of the reference's.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["EVENTS", "RUNNING_MAX_TOLERANCE", "compare", "period_events", "time_offsets"]

#: The relative tolerance of ``running_max_mean_s``.
RUNNING_MAX_TOLERANCE = 0.01
#: The decision logs compared, as (summary key, fields identifying one entry).
EVENTS = (("transitions", ("robot", "to_trusted")), ("reassignments", ("node", "from", "to")))
#: A stamp this close below a period end counts as at the end (``k P`` computed twice may differ in the last bit).
_EPS = 1e-9


def period_events(summary: dict[str, Any], key: str, fields: tuple[str, ...]) -> list[tuple[Any, ...]]:
    """The entries of ``summary[key]`` as ``(*fields, period)`` with ``period = floor(t / P)``."""
    period = summary["patrol_period_s"]
    return [(*(e[f] for f in fields), math.floor(e["t"] / period + _EPS)) for e in summary[key]]


def compare(reference: dict[str, Any], other: dict[str, Any],
            tolerance: float = RUNNING_MAX_TOLERANCE) -> list[str]:
    """The differences between two run summaries beyond the rule above, one line each (empty: they agree)."""
    problems: list[str] = []
    for key, fields in EVENTS:
        ref, oth = period_events(reference, key, fields), period_events(other, key, fields)
        if ref != oth:
            problems.append(f"{key} (..., period) {oth} != reference {ref}")
    ref_mean, oth_mean = reference.get("running_max_mean_s"), other.get("running_max_mean_s")
    if ref_mean is None or oth_mean is None:
        problems.append(f"running_max_mean_s {oth_mean}, reference {ref_mean}: nothing to compare")
    elif abs(ref_mean - oth_mean) > tolerance * ref_mean:
        problems.append(f"running_max_mean_s {oth_mean:.2f} s, reference {ref_mean:.2f} s "
                        f"(more than {100 * tolerance:g} % apart)")
    return problems


def time_offsets(reference: dict[str, Any], other: dict[str, Any]) -> dict[str, float]:
    """Largest |t - t_ref| of the paired transitions and reassignments, and the running-max difference (s)."""
    out: dict[str, float] = {}
    for key, _ in EVENTS:
        pairs = list(zip(reference[key], other[key]))
        out[f"{key}_dt_s"] = max((abs(a["t"] - b["t"]) for a, b in pairs), default=0.0)
    ref_mean, oth_mean = reference.get("running_max_mean_s"), other.get("running_max_mean_s")
    if ref_mean is not None and oth_mean is not None:
        out["running_max_mean_diff_s"] = abs(ref_mean - oth_mean)
    return out
