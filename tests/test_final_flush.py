"""A finished robot's final flush (agents/core/final_flush.py): quiet rounds, resends, giving up."""

from __future__ import annotations

import pytest

from trustpatrol.agents.core.final_flush import FinalFlush, FlushTiming
from trustpatrol.common.wire.contract import Send
from trustpatrol.common.wire.messages import VisitReport
from trustpatrol.common.wire.reliable import ReliableSender

TIMING = FlushTiming(timeout_s=8.0, quiet_s=0.2, quiet_max_s=0.5)


def sender_with(count: int) -> ReliableSender:
    """A robot's reliable sender holding ``count`` unacknowledged visit reports (seq 0..count-1)."""
    reliable = ReliableSender()
    for seq in range(count):
        reliable.track(Send("visit", VisitReport(sender="r1", seq=seq, t=float(seq), node=seq)), 0.0, "authority")
    return reliable


def test_nothing_outstanding_is_done_at_once() -> None:
    flush = FinalFlush(sender_with(0), 100.0, TIMING)
    assert flush.done and flush.next_deadline() is None and flush.on_timer(200.0) == []


def test_after_a_quiet_interval_everything_is_resent_oldest_first_and_counted() -> None:
    reliable = sender_with(3)
    flush = FinalFlush(reliable, 100.0, TIMING)
    assert flush.next_deadline() == pytest.approx(100.2)
    assert flush.on_timer(100.1) == []  # not yet
    resent = flush.on_timer(100.2)
    assert [a.msg.seq for a in resent] == [0, 1, 2]
    assert reliable.retransmissions == 3 and flush.rounds == 1
    assert flush.next_deadline() == pytest.approx(100.2 + 0.3)  # the quiet interval grew by half


def test_the_quiet_interval_grows_up_to_its_bound() -> None:
    flush = FinalFlush(sender_with(1), 0.0, TIMING)
    now, gaps = 0.0, []
    for _ in range(5):
        deadline = flush.next_deadline()
        gaps.append(round(deadline - now, 6))
        now = deadline
        assert flush.on_timer(now)
    assert gaps == [0.2, 0.3, 0.45, 0.5, 0.5]


def test_acknowledgements_arriving_hold_the_resend_back() -> None:
    reliable = sender_with(3)
    flush = FinalFlush(reliable, 100.0, TIMING)
    reliable.acknowledge("authority", 0)
    flush.on_input(100.15)  # progress: the quiet interval starts again
    assert flush.next_deadline() == pytest.approx(100.35)
    assert flush.on_timer(100.3) == []
    flush.on_input(100.3)  # an input that acknowledged nothing changes nothing
    assert flush.next_deadline() == pytest.approx(100.35)
    assert [a.msg.seq for a in flush.on_timer(flush.next_deadline())] == [1, 2]


def test_done_once_everything_is_acknowledged() -> None:
    reliable = sender_with(2)
    flush = FinalFlush(reliable, 0.0, TIMING)
    reliable.acknowledge("authority", 0)
    reliable.acknowledge("authority", 1)
    flush.on_input(0.1)
    assert flush.done and not flush.gave_up and flush.next_deadline() is None


def test_it_gives_up_after_the_timeout_without_resending() -> None:
    reliable = sender_with(1)
    flush = FinalFlush(reliable, 0.0, TIMING)
    now = 0.0
    while not flush.done:
        now = flush.next_deadline()
        flush.on_timer(now)
    assert flush.gave_up and now == pytest.approx(8.0)
    assert reliable.outstanding == 1  # still unacknowledged: the robot leaves without it
    assert reliable.retransmissions == flush.rounds == 17  # 0.2 + 0.3 + 0.45 + 14 x 0.5 = 7.95 s of rounds
