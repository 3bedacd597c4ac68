"""The robot's push at the authority's period ends: resend what the closing window still waits for (pure).

The authority closes period k once every robot's watermark is past ``k P`` (``authority/core/windows.py``),
and a robot's watermark only counts once every visit before it has arrived. So at ``k P`` the report
that matters is the robot's latest visit stamped up to ``k P`` (its promise passes ``k P``) and any earlier
one still unacknowledged. Lost, it would wait for its retransmission timeout, which under load is many
sim seconds (the measured round trip plus four deviations, backed off after each loss: measured here at
30 % loss, 100x and a load average of 18, 5 to 66 sim s), and the window, and every decision stamped at
its end, with it. At each period end the robot therefore sends its visit reports still unacknowledged
and stamped up to that end again, and does so up to :data:`PUSHES` times, a round trip apart (twice the
smoothed round-trip time, not the timeout with its four deviations and its floor), until the authority has
acknowledged them (:meth:`~common.wire.reliable.ReliableSender.hurry`; the regular timers go on beside
it). At 30 % loss a report then misses its window's end by more than five round trips 1 time in 1,400.

A lost visit that is not the latest stamped up to a period end shows sooner: the authority's Ack of a
later visit names the earliest one it lacks (``Ack.hole``), and :meth:`WindowPush.repair` resends that
one at once, at most once per two round trips, like TCP's fast retransmit. Without it a visit lost at
30 % loss three or four times in a row waited for its backed-off timers (capped at 200 sim s at 100x) and
held every window until then (museum, central seed 23: r1's visit 28, stamped at 377 s, came at about
880 s; ten periods closed by lateness), and the pushes were off while more than :data:`BACKLOG` reports,
most of them delivered but their Acks lost, were outstanding.

Bounded so that it cannot storm: only visit reports (nothing else gates a window), at most
:data:`PUSHES` rounds per period end, and at most :data:`BACKLOG` copies per round, the latest reports
stamped up to the end (they carry the watermark past it; an earlier one still missing is named by the
Ack of a later one and repaired). Without these bounds a lossy local run at 150x on a loaded machine
pushed 4,000-13,000 copies per robot. With more than :data:`BACKLOG` outstanding there used to be no push
at all, and that is when a window is at risk: under 30 % loss, delivered reports whose Acks were lost
count too (museum, central seed 23, load 3: r5 had 4 outstanding at 1508.88 s; its visits 111 and 112
came 60-100 s late and the period closed by lateness, twice in one run).

Over a lossy link (the sender has had to resend before) the report whose leg crosses a period end goes
out twice at once (:meth:`WindowPush.second_copy`): lost once, it held its window for at least the
spacing of the push rounds, often 10-20 sim s under load, and a node move decided there (effective 10 s
after the end) came after its time (museum, central seed 23, 30 % loss, load 10: r7's visit 1.5 s before
the end of period 12 came 16.6 s after it, and r3's reassignment with it). Tried and dropped: resending
that report without back-off until the end, as a node move is until its effective time (for a report
lost long before the end, whose timers back off meanwhile): with the in-process round trip of 0 its
resends came every 0.01 s and a partition used up their attempts (tests/test_faults.py).

The rounds are two round trips apart, closer where that fits :data:`PUSHES` of them in the window's allowed
lateness (``timing.central_lateness_s``), but never under one round trip (:meth:`WindowPush._within`):
before the first round-trip sample the spacing was twice the timeout, backed off, 100 sim s at 100x (r3's
visit 2 of the same runs, stamped 106 s: one round before its window closed by lateness, in every
repetition). With 5 rounds and the round trip of a loaded
machine (the rounds then 10 s apart, the cap), a report and its copies were still lost 1 time in 1,000,
one lossy run in 5 (r4's visit 11 of central seed 23, load 9: first copy 105 s after its stamp): 10 rounds.
"""

from __future__ import annotations

import math
from typing import Final

from trustpatrol.common.wire.contract import Send
from trustpatrol.common.wire.messages import VisitReport
from trustpatrol.common.wire.reliable import ReliableSender

__all__ = ["BACKLOG", "PUSHES", "WindowPush"]

#: Push rounds per period end at most (5 left a visit lost once 1 time in 1,400 to its timers; under load, with
#: rounds the 10 s of the spacing cap apart, a lost one came after its window 1 time in 5 lossy runs).
PUSHES: Final = 10
#: No push while more visit reports stamped up to the period end than this are outstanding.
BACKLOG: Final = 3


class WindowPush:
    """When the robot next pushes the reports a period window waits for, and the push."""

    def __init__(self, period: float, duration_s: float, receiver: str, lateness_s: float = math.inf) -> None:
        """Pushes at ``k P`` (``k P <= duration_s``) to ``receiver``, all rounds within ``lateness_s`` of the end;
        none for a non-positive or non-finite P."""
        self.period = float(period)
        self.spacing_cap = float(lateness_s) / (PUSHES + 1)
        self.duration_s = float(duration_s)
        self.receiver = receiver
        self.end = 0.0  # the period end being pushed for (0: none yet)
        self.rounds = 0  # push rounds made for it
        self.at: float | None = self.period if math.isfinite(self.period) and 0 < self.period <= duration_s else None
        self.pushes = 0
        self.repairs = 0  # copies sent by :meth:`repair`
        self.copies = 0  # copies sent by :meth:`second_copy`

    def next_time(self) -> float | None:
        """When the next push is due (None: no period end left)."""
        return self.at

    def due(self, now: float, sender: ReliableSender) -> list[Send]:
        """The copies to send at ``now`` (empty before the next push)."""
        if self.at is None or now < self.at:
            return []
        end = min(math.floor(now / self.period + 1e-9) * self.period, self.duration_s)
        if end > self.end:
            self.end, self.rounds = end, 0
        within = self._within(sender)
        waiting = sender.outstanding_to(self.receiver, stamped_until=self.end, kind=VisitReport)
        out: list[Send] = []
        if waiting:
            latest = sender.latest_outstanding(self.receiver, self.end, BACKLOG, kind=VisitReport)
            out = sender.hurry_where(self.receiver, now, within, lambda msg: msg.seq in latest)
            self.rounds += 1
            self.pushes += len(out)
        if waiting and self.rounds < PUSHES:
            self.at = now + within
        else:
            following = (math.floor(self.end / self.period + 1e-9) + 1) * self.period
            self.at = following if following <= self.duration_s else None
        return out

    def crossed(self, report: VisitReport, sender: ReliableSender) -> float | None:
        """The period end the leg of ``report`` crosses (its watermark carries the robot past that end: the window
        waits for exactly this report) if this sender has had to resend before (a lossy link), else None."""
        if not sender.retransmissions or self.at is None:
            return None
        end = math.ceil(report.t / self.period - 1e-9) * self.period
        return end if report.t <= end < report.watermark and end <= self.duration_s else None

    def second_copy(self, report: VisitReport, now: float, sender: ReliableSender) -> list[Send]:
        """A copy, at once, of the visit report just tracked if its leg :meth:`crossed` a period end."""
        if self.crossed(report, sender) is None:
            return []
        out = sender.hurry_where(self.receiver, now, 0.0, lambda msg: msg is report)
        self.copies += len(out)
        return out

    def repair(self, index: int, now: float, sender: ReliableSender) -> list[Send]:
        """The copy of visit number ``index`` an Ack says the authority lacks (``Ack.hole`` - 1) while it holds
        a later one, unless it went out within the last two round trips (then it is on its way)."""
        within = self._within(sender)
        out = sender.hurry_where(self.receiver, now, within,
                                 lambda msg: type(msg) is VisitReport and msg.index == index)
        self.repairs += len(out)
        return out

    def _within(self, sender: ReliableSender) -> float:
        """Two smoothed round trips to the receiver (its timeout before the first sample), at most the spacing
        that fits every round in the allowed lateness but never under one smoothed round trip, at least the
        granularity.

        The floor is what keeps the pushes from storming: a copy sent sooner than a round trip after the last
        one resends what is only on its way, and each copy delays the Acks further. Capped at the spacing alone,
        a central museum run at 900x (8 robots, idle machine) pushed copies every 5.5 sim s (6 ms wall) while
        the loaded authority's round trip grew past them: 4,000-7,000 duplicate arrivals and a delivery lag of
        800-1,500 sim s, against 22-42 duplicates without the pushes' copies of the latest reports."""
        est = sender.estimator(self.receiver)
        if est.srtt is None:
            return max(sender.policy.granularity, min(2.0 * est.rto, self.spacing_cap))
        return max(sender.policy.granularity, est.srtt, min(2.0 * est.srtt, self.spacing_cap))
