"""Each robot's visits in the order the robot made them, whatever order they arrive in (pure).

The leg test (``leg_evidence.py``) closes a leg between a robot's visit and the one it heard before. A
report that arrives after its successor (lost and resent, as under loss or a partition) made the successor
close a leg from the visit before the missing one: two legs judged against one leg's bound, an alarm
against a good robot (in-process museum, ``adaptive`` seed 1, ``r8:partition@20+30``: visit 29 -> 28 at
51.4 s judged as a 41.4 s leg against its 12.1 s bound, r8 untrusted). Every report carries its ``index``
(visits the robot reported before it), so a visit ahead of a missing one waits here until the gap fills,
as a watermark does (``common/model/watermarks.py``), and is then handed on in the robot's order.

A restarted robot counts its visits from 0 again: a visit with a lower index than expected that is stamped
after every visit handed on starts the robot's count afresh (what waited is dropped). One stamped earlier
is an old report come late: handed on at once, the leg test counts it as late.
"""

from __future__ import annotations

from collections import Counter
from typing import Any

__all__ = ["ReportOrder"]


class ReportOrder:
    """Per robot: the next index expected, the latest stamp handed on, and the visits waiting for a gap."""

    def __init__(self, counters: Counter[str] | None = None) -> None:
        """``counters`` counts the visits that had to wait (``visits_out_of_order``)."""
        self._next: dict[str, int] = {}
        self._latest: dict[str, float] = {}
        self._ahead: dict[str, dict[int, tuple[Any, float]]] = {}
        self.counters: Counter[str] = counters if counters is not None else Counter()

    def take(self, robot: str, index: int, item: Any, t: float) -> tuple[tuple[Any, float], ...]:
        """Visit number ``index`` of ``robot`` (``item``, stamped ``t``) arrived: the visits now in order, as
        ``(item, t)``: this one and those that waited for it, or none while an earlier one is missing."""
        expected = self._next.get(robot, 0)
        if index == expected and robot not in self._ahead:  # the common case: in order, nothing waits
            self._next[robot] = index + 1
            if t > self._latest.get(robot, -1.0):
                self._latest[robot] = t
            return ((item, t),)
        if index > expected:
            self._ahead.setdefault(robot, {})[index] = (item, t)
            self.counters["visits_out_of_order"] += 1
            return ()
        if index < expected:
            if t <= self._latest.get(robot, -1.0):
                return ((item, t),)  # an old report come late
            self._ahead.pop(robot, None)  # a new life: its count starts again
        out = [(item, t)]
        self._latest[robot] = max(t, self._latest.get(robot, -1.0))
        index += 1
        ahead = self._ahead.get(robot)
        while ahead and index in ahead:
            item, t = ahead.pop(index)
            out.append((item, t))
            self._latest[robot] = max(t, self._latest[robot])
            index += 1
        if ahead is not None and not ahead:
            del self._ahead[robot]
        self._next[robot] = index
        return tuple(out)
