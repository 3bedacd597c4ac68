"""When a local monitor checks and queries: Fig. 3 line 2, "Do Every P Seconds" (pure).

The first check comes at ``monitor.first_observed_period * P`` (``startup_grace_periods`` + 1 periods:
the meaning is documented there, the same as the central monitor's), then one every P. The trust query comes every ``P * local.query_period_factor``, the first a little
after the first check: ``local.query_offset_periods`` P later (so this period's observations have reached
the authority), plus ``local.query_stagger_periods * rank / N`` P by the robot's rank in the team (r1
first), so "first" coordination has the same winner whatever the network timing. A driver that calls late
gets one check and one query, not the missed ones.
"""

from __future__ import annotations

import logging
from typing import Any

logger = logging.getLogger(__name__)

__all__ = ["LocalClock"]


def _after(t: float, step: float, now: float) -> float:
    """The next tick after ``t`` that is past ``now``."""
    t += step
    while t <= now:
        t += step
    return t


class LocalClock:
    """The check and query timers of one local monitor."""

    def __init__(self, period: float, scenario: Any, rank: int, team_size: int) -> None:
        """Timers for patrol period ``period`` (P) of the robot of ``rank`` (0-based) in a team of ``team_size``."""
        local = scenario.local
        self.period = period
        self.query_period = period * local.query_period_factor
        self.query_offset = period * (local.query_offset_periods
                                      + local.query_stagger_periods * rank / max(1, team_size))
        self.first_check = scenario.monitor.first_observed_period * period
        self.next_check: float | None = None
        self.next_query: float | None = None

    def start(self) -> None:
        """Arm the timers (sim time 0 is the run start); a second call changes nothing."""
        if self.next_check is None:
            self.next_check = self.first_check
            self.next_query = self.first_check + self.query_offset

    def next_deadline(self) -> float | None:
        """The next check or query (None before :meth:`start`)."""
        check, query = self.next_check, self.next_query
        if check is None or (query is not None and query < check):
            return query
        return check

    def check_due(self, now: float) -> bool:
        """True if a check is due at ``now``; the timer then moves on to the next period."""
        if self.next_check is None or self.next_check > now:
            return False
        self.next_check = _after(self.next_check, self.period, now)
        return True

    def query_due(self, now: float) -> bool:
        """True if a query is due at ``now``; the timer then moves on to the next query period."""
        if self.next_query is None or self.next_query > now:
            return False
        self.next_query = _after(self.next_query, self.query_period, now)
        return True
