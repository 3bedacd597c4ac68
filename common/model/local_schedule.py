"""When local monitors check and query (Fig. 3 line 2) and whom they claim (line 10), as every core derives it (pure).

The robot's timers (``agents/core/local_clock.py``) and the authority's event-time answers
(``authority/core/ask_order.py``) both start from these times and add the period to them, so both sides
compute the very same floats; the local step (``agents/core/local_step.py``) and the authority's wait for a
claim that may still come both choose the claimed robot by :func:`most_untrusted`.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, Protocol, TypeVar

from trustpatrol.common.model.partition import robot_sort_key

__all__ = ["first_check", "first_query", "most_untrusted"]

class _Trust(Protocol):
    robot: str
    tau: float
    trusted: bool


Entry = TypeVar("Entry", bound=_Trust)  # a trust entry (``common.wire.messages.TrustEntry``)


def first_check(period: float, scenario: Any) -> float:
    """The first check of every local monitor: ``monitor.first_observed_period`` x P."""
    return scenario.monitor.first_observed_period * period


def first_query(period: float, scenario: Any, rank: int, team_size: int) -> float:
    """The first trust query of the robot of ``rank`` (0-based): ``local.query_offset_periods`` P after the first
    check, plus ``local.query_stagger_periods * rank / N`` P (r1 first)."""
    local = scenario.local
    offset = period * (local.query_offset_periods + local.query_stagger_periods * rank / max(1, team_size))
    return first_check(period, scenario) + offset


def most_untrusted(entries: Iterable[Entry], neighbours: Iterable[str]) -> Entry | None:
    """MostUntrusted(U ∩ N_r): the untrusted neighbour's entry with the lowest tau, ties in team order (None:
    no neighbour is untrusted)."""
    near = set(neighbours)
    untrusted = [e for e in entries if e.robot in near and not e.trusted]
    return min(untrusted, key=lambda e: (e.tau, robot_sort_key(e.robot)), default=None)
