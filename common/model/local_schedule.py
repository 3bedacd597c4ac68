"""When local monitors check and query (Fig. 3 line 2), as data every core derives alike (pure).

The robot's timers (``agents/core/local_clock.py``) and the authority's event-time answers
(``authority/core/ask_order.py``) both start from these times and add the period to them, so both sides
compute the very same floats.
"""

from __future__ import annotations

from typing import Any

__all__ = ["first_check", "first_query"]


def first_check(period: float, scenario: Any) -> float:
    """The first check of every local monitor: ``monitor.first_observed_period`` x P."""
    return scenario.monitor.first_observed_period * period


def first_query(period: float, scenario: Any, rank: int, team_size: int) -> float:
    """The first trust query of the robot of ``rank`` (0-based): ``local.query_offset_periods`` P after the first
    check, plus ``local.query_stagger_periods * rank / N`` P (r1 first)."""
    local = scenario.local
    offset = period * (local.query_offset_periods + local.query_stagger_periods * rank / max(1, team_size))
    return first_check(period, scenario) + offset
