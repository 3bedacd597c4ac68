"""The robot's push at the authority's period ends: resend what the closing window still waits for (pure).

The authority closes period k once every robot's watermark is past ``k P`` (``authority/core/windows.py``),
and a robot's watermark only counts once every visit before it has arrived. So at ``k P`` the report
that matters is the robot's latest visit stamped up to ``k P`` (its promise passes ``k P``) and any earlier
one still unacknowledged. Lost, it would wait for its retransmission timeout, which under load is many
sim seconds (the measured round trip plus four deviations, backed off after each loss: measured here at
30 % loss, 100x and a load average of 18, 5 to 66 sim s), and the window, and every decision stamped at
its end, with it. At each period end the robot therefore sends every visit report still unacknowledged
and stamped up to that end again, and keeps doing so every round trip (the smoothed round-trip time,
at least the retry policy's floor) until the authority has acknowledged them all
(:meth:`~common.wire.reliable.ReliableSender.hurry`; the regular timers go on beside it). The cost is a
copy per robot and period when an acknowledgement is merely on its way.
"""

from __future__ import annotations

import math

from trustpatrol.common.wire.contract import Send
from trustpatrol.common.wire.reliable import ReliableSender

__all__ = ["WindowPush"]


class WindowPush:
    """When the robot next pushes the reports a period window waits for, and the push."""

    def __init__(self, period: float, duration_s: float, receiver: str) -> None:
        """Pushes at ``k P`` (``k P <= duration_s``) to ``receiver``; none for a non-positive or non-finite P."""
        self.period = float(period)
        self.duration_s = float(duration_s)
        self.receiver = receiver
        self.end = 0.0  # the period end being pushed for (0: none yet)
        self.at: float | None = self.period if math.isfinite(self.period) and 0 < self.period <= duration_s else None
        self.pushes = 0

    def next_time(self) -> float | None:
        """When the next push is due (None: no period end left)."""
        return self.at

    def due(self, now: float, sender: ReliableSender) -> list[Send]:
        """The copies to send at ``now`` (empty before the next push)."""
        if self.at is None or now < self.at:
            return []
        k = math.floor(now / self.period + 1e-9)
        if k * self.period > self.end:
            self.end = min(k * self.period, self.duration_s)
        est = sender.estimator(self.receiver)
        within = max(sender.policy.min_timeout, est.srtt or 0.0)
        out = sender.hurry(self.receiver, now, self.end, within)
        self.pushes += len(out)
        if sender.outstanding_to(self.receiver, stamped_until=self.end):
            self.at = now + within
        else:
            following = (math.floor(self.end / self.period + 1e-9) + 1) * self.period
            self.at = following if following <= self.duration_s else None
        return out
