"""Event time for a local monitor's check: it decides on the visits stamped up to its time (pure).

A check due at sim time ``t`` (``local_clock.py``) runs once every other robot's watermark is past ``t``
(``common/model/watermarks.py``, unordered: a local monitor only hears the broadcast, a visit lost there
never comes), or at ``t + timing.allowed_lateness_s`` with what has arrived; it is evaluated at ``t``.
Every robot, not only the neighbours: any robot may visit a node the monitor observes (a helper that took
it over, a tour), and gated on its neighbours alone a monitor counted 1-5 such visits per run as late
(museum, local seed 22, 100x, load 6: a check at 482.84 s, r7's visit stamped 482.26 s after it).
Until then, a visit stamped after ``t`` (the robot's own or another's) is held back, so that it
cannot count in the check (and so is one stamped after a trust query until its answer is in:
``local_monitor.py`` chooses the node to take as of the query); another robot's visit stamped at or
before a check that has already run is late: it is recorded (for later checks) and counted. A visit that
never arrives (a broadcast lost on the way to this monitor: only the authority gets resends) shows as a
gap in the neighbour's visit numbers; those are counted too (``visits_missed``), so that a run whose
checks missed visits does not pass for faithful.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from trustpatrol.agents.core.local_clock import LocalClock
from trustpatrol.common.model.watermarks import HeldVisits
from trustpatrol.common.wire.messages import Heartbeat, VisitReport

__all__ = ["CheckGate"]


class CheckGate:
    """The watermarks of the robots a monitor hears, the check waiting for them and the visits held back."""

    def __init__(self, sources: Iterable[str], clock: LocalClock, allowed_lateness_s: float,
                 counts: dict[str, int]) -> None:
        """Gate the checks ``clock`` makes due on the watermarks of ``sources`` (every other robot); ``counts``
        (the monitor's) gets two counters."""
        self.sources = tuple(sorted(sources))
        self.clock = clock
        #: per source its watermark, unordered (``Watermarks(ordered=False)``'s rule: the latest promise counts, a
        #: report's stamp promising at least itself); a plain dict: a call and a dataclass fewer per heard visit
        self.marks: dict[str, float] = dict.fromkeys(self.sources, 0.0)
        self.allowed_lateness_s = float(allowed_lateness_s)
        self.held = HeldVisits()
        #: the time of the check that is due and waiting for watermarks (None: none)
        self.waiting: float | None = None
        #: the time of the latest check that ran
        self.last = 0.0
        #: the stamp of the trust query whose answer is awaited (None: none): the step on the answer judges the
        #: visits stamped up to it, so later ones are held back until then (the monitor sets and clears it)
        self.query_at: float | None = None
        self.counts = counts
        counts.update(checks_by_lateness=0, visits_after_check=0, visits_missed=0)
        self._next: dict[str, int] = {}  # per neighbour: the visit number after the highest heard
        self._missing: set[tuple[str, int]] = set()

    def held_back(self, robot: str, node: int, t: float) -> bool:
        """Hold the visit of ``node`` by ``robot`` at ``t`` if it comes after the check that is waiting or due next,
        or after the trust query whose answer is awaited (released as ``(robot, node, t)``); True if held."""
        horizon = self.waiting if self.waiting is not None else self.clock.next_check
        if self.query_at is not None and (horizon is None or self.query_at < horizon):
            horizon = self.query_at
        if horizon is None or t <= horizon:
            return False
        self.held.hold(t, (robot, node, t))
        return True

    def heard(self, msg: VisitReport, t: float) -> bool:
        """Another robot's visit report (first copy), which counts at ``t`` (its stamp, or the time it was heard if
        that is earlier): counted (``visits_heard``, and ``visits_after_check`` if its check has already run), its
        watermark taken; then held back as :meth:`held_back` holds (True: held)."""
        counts, sender, index, stamp = self.counts, msg.sender, msg.index, msg.t
        counts["visits_heard"] += 1
        marks = self.marks
        if (mark := marks.get(sender)) is not None:  # Watermarks.visit, unordered: max(stamp, promise) if higher
            promise = msg.watermark
            promise = promise if promise > stamp else stamp
            if promise > mark:
                marks[sender] = promise
        expected = self._next.get(sender, 0)
        if index == expected:  # the next one: the common case
            self._next[sender] = index + 1
        else:
            if index > expected:  # some were missed (a generator per heard visit cost ~0.4 us)
                self._missing.update((sender, i) for i in range(expected, index))
                self._next[sender] = index + 1
            else:
                self._missing.discard((sender, index))
            counts["visits_missed"] = len(self._missing)
        if 0.0 < self.last and stamp <= self.last:
            counts["visits_after_check"] += 1
        horizon = self.waiting if self.waiting is not None else self.clock.next_check  # held_back's, inlined
        if (query := self.query_at) is not None and (horizon is None or query < horizon):
            horizon = query
        if horizon is None or t <= horizon:
            return False
        self.held.hold(t, (sender, msg.node, t))
        return True

    def heartbeat(self, msg: Heartbeat) -> None:
        """A neighbour's heartbeat: its watermark."""
        promise, marks = max(msg.t, msg.watermark), self.marks
        if msg.sender in marks and promise > marks[msg.sender]:
            marks[msg.sender] = promise

    def deadline(self) -> float | None:
        """When the waiting check runs whatever the watermarks (None: no check waiting)."""
        return self.waiting + self.allowed_lateness_s if self.waiting is not None else None

    def ready(self, now: float) -> float | None:
        """The time of the check that may run at ``now`` (due and its watermarks passed, or its lateness over;
        it then stops waiting); else None. A check that comes due starts waiting."""
        if self.waiting is None:
            due = self.clock.next_check
            if self.clock.check_due(now):
                self.waiting = due
        t = self.waiting
        if t is None:
            return None
        marks = self.marks
        if not all(marks[s] > t for s in self.sources):  # every watermark past t
            if now < t + self.allowed_lateness_s:
                return None
            self.counts["checks_by_lateness"] += 1
        self.waiting, self.last = None, t
        return t

    def expire_query(self, now: float) -> list[Any]:
        """Stop waiting for a query's answer once the next check is due at ``now`` (the visits stamped up to that
        check must count in it); returns the visits that were held only for the answer."""
        check = self.waiting if self.waiting is not None else self.clock.next_check
        if self.query_at is None or check is None or now < check:
            return []
        self.query_at = None
        return self.held.release(check)

    def release(self) -> list[Any]:
        """The held visits stamped up to the check that is waiting or due next (all if there is none), in stamp
        order."""
        return self.held.release(self.waiting if self.waiting is not None else self.clock.next_check)
