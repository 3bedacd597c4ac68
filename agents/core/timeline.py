"""The robot's next timed event: which of its components is due first (pure).

The robot core's hottest loop (the in-process driver asks after every event), so it is written as plain
comparisons, without building lists. Ties go to the earlier kind in :data:`KINDS` order.
"""

from __future__ import annotations

import math
from typing import Any, Final

__all__ = ["ARRIVAL", "CHANGE", "HEARTBEAT", "KINDS", "MONITOR", "POSE", "next_event"]

#: kinds of timed events, in their tie order
ARRIVAL: Final = 0
CHANGE: Final = 1
MONITOR: Final = 2
HEARTBEAT: Final = 3
POSE: Final = 4
KINDS: Final = ("arrival", "change", "monitor", "heartbeat", "pose")


def next_event(leg: Any, tasks: Any, monitor: Any, beat: Any, poses: Any) -> tuple[float | None, int, float]:
    """``(t, kind, bound)`` of the earliest due event; ``t`` None when nothing is due.

    Args:
        leg: the leg under way (its ``arrival``), or None.
        tasks: the task schedule (``next_time()``: its earliest due route change).
        monitor: the local monitor (``next_deadline()``), or None.
        beat: the heartbeat (``next_time()``).
        poses: the pose sampler (``next_time()``), or None to leave pose samples out.

    ``bound`` is the time of the earliest event that is not a pose sample (``inf`` if none): pose samples
    before it can be taken in one batch.
    """
    t, kind = (leg.arrival if leg is not None else None), ARRIVAL
    due = tasks.next_time()
    if due is not None and (t is None or due < t):
        t, kind = due, CHANGE
    if monitor is not None:
        due = monitor.next_deadline()
        if due is not None and (t is None or due < t):
            t, kind = due, MONITOR
    due = beat.next_time()
    if due is not None and (t is None or due < t):
        t, kind = due, HEARTBEAT
    bound = math.inf if t is None else t
    if poses is not None:
        due = poses.next_time()
        if due is not None and due < bound:
            t, kind = due, POSE
    return t, kind, bound
