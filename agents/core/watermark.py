"""The robot's watermark: what its visit reports promise, and the heartbeat of a robot with nothing to report (pure).

Every visit report carries the robot's *watermark*, a promise that any visit it reports later is stamped
at or after that sim time (``common/model/watermarks.py`` says how receivers use it). Legs are never cut
short (``patrol.py``), so a moving robot promises the arrival of the leg it has just started. A robot with
no leg under way (its route is empty) promises only that its next visit comes after ``now``: it needs a
leg of positive length first. Its promise goes stale as time passes, so it sends a :class:`Heartbeat`
with a fresh one every ``timing.heartbeat_interval_s``; a moving robot's latest report still promises
more than that interval, so it sends none.
"""

from __future__ import annotations

import math

from trustpatrol.agents.core.kinematics import Leg
from trustpatrol.common.wire.contract import Send, Stamper
from trustpatrol.common.wire.messages import Heartbeat, VisitReport

__all__ = ["WatermarkBeat", "promise"]


def promise(leg: Leg | None, now: float) -> float:
    """The watermark of a robot at ``now``: its leg's arrival, or just after ``now`` with no leg."""
    return leg.arrival if leg is not None else math.nextafter(now, math.inf)


class WatermarkBeat:
    """When the robot's latest promise went out, and the heartbeat that renews a stale one."""

    def __init__(self, interval: float, stamper: Stamper) -> None:
        self.interval = float(interval)
        self._stamper = stamper
        self.advertised = 0.0  # the latest watermark sent
        self.sent_at = 0.0  # when it was sent
        self.heartbeats = 0

    def sent(self, t: float, watermark: float) -> None:
        """A message with ``watermark`` went out at ``t``."""
        self.advertised, self.sent_at = watermark, t

    def report(self, t: float, node: int, index: int, leg: Leg | None) -> VisitReport:
        """The report of visit number ``index`` (0-based), of ``node`` at ``t``, once the next leg has started."""
        stamper = self._stamper
        watermark = leg.arrival if leg is not None else promise(leg, t)
        self.advertised, self.sent_at = watermark, t  # sent(t, watermark), inlined (one report per visit)
        return VisitReport(sender=stamper.sender, seq=stamper.take(), t=t, node=node, index=index, watermark=watermark)

    def next_time(self) -> float | None:
        """When a heartbeat is due: one interval after the latest promise, if that promise is stale by then."""
        due = self.sent_at + self.interval
        return due if self.advertised <= due else None

    def beat(self, now: float, visits: int, leg: Leg | None) -> Send:
        """The heartbeat at ``now`` after ``visits`` reported visits, promising :func:`promise`."""
        watermark = promise(leg, now)
        self.sent(now, watermark)
        self.heartbeats += 1
        return Send("heartbeat", self._stamper.make(Heartbeat, t=now, visits=visits, watermark=watermark))
