"""Acknowledged delivery bookkeeping: retransmission schedule, give-up bound, de-duplication."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from trustpatrol.common.wire.contract import Ask, Send, Stamper
from trustpatrol.common.wire.reliable import Deduplicator, ReliableSender, RetryPolicy


@dataclass(frozen=True)
class FakeMsg:
    sender: str
    seq: int
    t: float


def test_stamper_numbers_messages_per_sender() -> None:
    stamp = Stamper("r1")
    first = stamp.make(FakeMsg, t=1.5)
    second = stamp.make(FakeMsg, t=2.0)
    assert (first.sender, first.seq, first.t) == ("r1", 0, 1.5)
    assert second.seq == 1 and stamp.next_seq == 2


def test_send_checks_channel_and_receiver() -> None:
    msg = FakeMsg("r1", 0, 0.0)
    with pytest.raises(ValueError):
        Send("task", msg)  # directed without receiver
    with pytest.raises(ValueError):
        Send("visit", msg, to="authority")  # broadcast with receiver
    with pytest.raises(ValueError):
        Send("nonsense", msg)
    with pytest.raises(ValueError):
        Ask("weather", msg)


def test_retransmits_with_doubling_timeout_until_acknowledged() -> None:
    policy = RetryPolicy(first_timeout=1.0, backoff=2.0, max_timeout=3.0, max_attempts=10)
    sender = ReliableSender(policy)
    action = Send("task", FakeMsg("authority", 7, 0.0), to="r3")
    sender.track(action, now=0.0)
    assert sender.next_deadline() == 1.0
    assert sender.due(0.5) == []
    # tries at 1, then +2 -> 3, then +3 (capped) -> 6
    assert sender.due(1.0) == [action]
    assert sender.next_deadline() == 3.0
    assert sender.due(3.0) == [action]
    assert sender.next_deadline() == 6.0
    assert sender.retransmissions == 2
    assert sender.acknowledge("r3", 7)
    assert not sender.acknowledge("r3", 7)
    assert sender.next_deadline() is None and sender.outstanding == 0


def test_broadcast_needs_the_acknowledging_receiver() -> None:
    sender = ReliableSender()
    visit = Send("visit", FakeMsg("r1", 0, 0.0))
    with pytest.raises(ValueError):
        sender.track(visit, now=0.0)
    sender.track(visit, now=0.0, receiver="authority")
    assert sender.outstanding_to("authority") == 1
    assert not sender.acknowledge("r2", 0)  # an ack from someone else does not count
    assert sender.acknowledge("authority", 0)


def test_gives_up_after_max_attempts() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=1.0, backoff=1.0, max_timeout=1.0, max_attempts=3))
    sender.track(Send("ack", FakeMsg("r1", 0, 0.0), to="r2"), now=0.0)
    sent = [len(sender.due(float(t))) for t in range(1, 6)]
    assert sent == [1, 1, 0, 0, 0]  # attempts 2 and 3, then dropped
    assert sender.given_up == 1 and sender.outstanding == 0


def test_deduplicator_processes_each_pair_once_in_any_order() -> None:
    dedup = Deduplicator()
    order = [0, 2, 1, 2, 0, 5, 3, 4, 5]
    firsts = [dedup.first_time("r1", s) for s in order]
    assert firsts == [True, True, True, False, False, True, True, True, False]
    assert dedup.duplicates == 3
    assert dedup.first_time("r2", 0)  # senders are independent
    restored = Deduplicator.from_state(dedup.state())
    assert not restored.first_time("r1", 4) and restored.first_time("r1", 6)


def test_policy_for_a_fast_clock_waits_at_least_a_quarter_wall_second() -> None:
    slow = RetryPolicy.for_time_scale(1.0)
    fast = RetryPolicy.for_time_scale(200.0)
    assert slow.first_timeout == RetryPolicy().first_timeout  # 0.25 sim s would be below the default
    assert fast.first_timeout == 50.0  # 0.25 wall s at 200 sim s per wall s
    assert fast.max_timeout >= fast.first_timeout
