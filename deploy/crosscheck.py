"""Do two runs of one scenario agree? The check between a multi-process run and the in-process reference.

Tolerances (the reasons are in ``tests/test_crosscheck.py``): the same sequence of trust transitions
(robot, direction) and of reassignments (node, from, to), each within half a patrol period of the
reference's time (decisions happen at period ticks, so this means "in the same period"), and the team's
max refresh within ``MAX_REFRESH_TOLERANCE`` of the reference's.
"""

from __future__ import annotations

from typing import Any

MAX_REFRESH_TOLERANCE = 0.05


def compare(reference: dict[str, Any], other: dict[str, Any],
            max_refresh_tolerance: float = MAX_REFRESH_TOLERANCE) -> list[str]:
    """The differences between two run summaries beyond the tolerances, one line each (empty: they agree)."""
    problems: list[str] = []
    half_period = reference["patrol_period_s"] / 2.0
    for what, key, fields in (("transitions", "transitions", ("robot", "to_trusted")),
                              ("reassignments", "reassignments", ("node", "from", "to"))):
        ref = [tuple(e[f] for f in fields) for e in reference[key]]
        oth = [tuple(e[f] for f in fields) for e in other[key]]
        if ref != oth:
            problems.append(f"{what} {oth} != reference {ref}")
            continue
        for a, b in zip(reference[key], other[key]):
            if abs(a["t"] - b["t"]) > half_period:
                problems.append(f"{what}: {tuple(b[f] for f in fields)} at {b['t']:.2f} s, reference {a['t']:.2f} s")
    ref_max, oth_max = reference["max_refresh_s"], other["max_refresh_s"]
    if abs(ref_max - oth_max) > max_refresh_tolerance * ref_max:
        problems.append(f"team max refresh {oth_max:.2f} s, reference {ref_max:.2f} s")
    return problems


def time_offsets(reference: dict[str, Any], other: dict[str, Any]) -> dict[str, float]:
    """Largest |t - t_ref| of the matched transitions and reassignments, and the max refresh difference."""
    out: dict[str, float] = {}
    for key in ("transitions", "reassignments"):
        pairs = list(zip(reference[key], other[key]))
        out[f"{key}_dt_s"] = max((abs(a["t"] - b["t"]) for a, b in pairs), default=0.0)
    out["max_refresh_diff_s"] = abs(reference["max_refresh_s"] - other["max_refresh_s"])
    return out
