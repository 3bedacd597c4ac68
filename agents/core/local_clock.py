"""When a local monitor checks and queries: Fig. 3 line 2, "Do Every P Seconds" (pure).

The first check comes at ``monitor.first_observed_period * P`` (``startup_grace_periods`` + 1 periods:
the meaning is documented there, the same as the central monitor's), then one every P. The trust query comes every ``P * local.query_period_factor``, the first a little
after the first check: ``local.query_offset_periods`` P later (so this period's observations have reached
the authority), plus ``local.query_stagger_periods * rank / N`` P by the robot's rank in the team (r1
first), so "first" coordination has the same winner whatever the network timing; both are stamped with the
time they were due for, not the moment the timer ran. A driver that calls late gets one check and one query,
not the missed ones. The first times come from ``common/model/local_schedule.py``.
"""

from __future__ import annotations

import logging
from typing import Any

from trustpatrol.common.model.local_schedule import first_check, first_query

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
        self.period = period
        self.query_period = period * scenario.local.query_period_factor
        self.first_check = first_check(period, scenario)
        self.first_query = first_query(period, scenario, rank, team_size)
        self.next_check: float | None = None
        self.next_query: float | None = None

    def start(self) -> None:
        """Arm the timers (sim time 0 is the run start); a second call changes nothing."""
        if self.next_check is None:
            self.next_check = self.first_check
            self.next_query = self.first_query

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

    def query_due(self, now: float) -> float | None:
        """The time the query due at ``now`` was scheduled for (its stamp), or None if none is due; the timer then
        moves on to the next query period."""
        due = self.next_query
        if due is None or due > now:
            return None
        self.next_query = _after(due, self.query_period, now)
        return due
