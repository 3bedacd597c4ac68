"""Acknowledged delivery bookkeeping: retransmission timer (RFC 6298, Karn), resend addressing, give-up bound,
de-duplication."""

from __future__ import annotations

import logging
import random
from dataclasses import dataclass

import pytest

from trustpatrol.common.wire.contract import Ask, Send, Stamper
from trustpatrol.common.wire.reliable import DEADLINE_COPIES, Deduplicator, ReliableSender, RetryPolicy
from trustpatrol.common.wire.rto import RtoEstimator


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
        Send("assist", msg, to="r2")  # assist is only ever addressed to the authority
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
    assert sender.track(visit, now=0.0, receiver="authority") is visit  # the first send is the broadcast
    assert sender.outstanding_to("authority") == 1
    assert not sender.acknowledge("r2", 0)  # an ack from someone else does not count
    assert sender.acknowledge("authority", 0)
    with pytest.raises(ValueError):
        sender.track(Send("assignment", FakeMsg("authority", 1, 0.0)), now=0.0, receiver="r1")  # no resend channel
    with pytest.raises(ValueError):
        sender.track(Send("task", FakeMsg("authority", 2, 0.0), to="r3"), now=0.0, receiver="r4")


def test_a_resent_broadcast_goes_to_the_missing_acknowledger_only() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=1.0))
    msg = FakeMsg("r1", 4, 0.0)
    sender.track(Send("visit", msg), now=0.0, receiver="authority")
    again = Send("resend", msg, to="authority")
    assert sender.due(1.0) == [again]  # the same message, on the authority's directed key
    assert sender.pending_actions() == [again]  # the final flush resends the same way
    task = Send("task", FakeMsg("authority", 0, 0.0), to="r2")
    sender.track(task, now=1.0)
    assert sender.due(2.0) == [task]  # a directed message is resent as it is


def test_counts_first_sends_and_retransmissions() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=1.0))
    assert sender.retransmissions_per_first_send == 0.0
    for seq in range(4):
        sender.track(Send("task", FakeMsg("authority", seq, 0.0), to="r1"), now=0.0)
    for seq in range(3):
        sender.acknowledge("r1", seq, now=0.5)
    sender.due(1.0)
    assert (sender.first_sends, sender.retransmissions) == (4, 1)
    assert sender.retransmissions_per_first_send == 0.25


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
    assert slow.min_timeout == RetryPolicy().min_timeout
    assert fast.first_timeout == 50.0  # 0.25 wall s at 200 sim s per wall s
    assert fast.min_timeout == 20.0  # measured round trips never time out below 0.1 wall s
    assert fast.max_timeout >= fast.first_timeout >= fast.min_timeout


def test_lasting_counts_with_the_shortest_waits() -> None:
    policy = RetryPolicy(first_timeout=4.0, backoff=2.0, max_timeout=8.0, max_attempts=1, min_timeout=1.0)
    # floor 1, then 2, 4, 8, 8, ...: 1 + 2 + 4 + 8 + 8 = 23 >= 20 after 5 waits, so 6 transmissions
    assert policy.lasting(20.0).max_attempts == 6
    assert RetryPolicy(max_attempts=40).lasting(1.0).max_attempts == 40  # never fewer than before


# ---------------------------------------------------------------------------------- RFC 6298 timer

def estimator(**kw: float) -> RtoEstimator:
    return RtoEstimator(**{"initial": 3.0, "floor": 1.0, "cap": 60.0, "granularity": 0.1, **kw})


def test_rto_before_any_sample_is_the_initial_timeout() -> None:
    assert estimator().rto == 3.0
    assert estimator(cap=2.0).rto == 2.0


def test_first_sample_sets_srtt_and_half_of_it_as_rttvar() -> None:
    est = estimator()
    est.sample(2.0)
    assert (est.srtt, est.rttvar) == (2.0, 1.0)
    assert est.rto == 2.0 + 4 * 1.0  # SRTT + max(G, K * RTTVAR)


def test_later_samples_update_rttvar_with_the_old_srtt_then_srtt() -> None:
    est = estimator()
    est.sample(2.0)
    est.sample(4.0)
    rttvar = 0.75 * 1.0 + 0.25 * abs(2.0 - 4.0)  # beta = 1/4, from the SRTT before this sample
    srtt = 0.875 * 2.0 + 0.125 * 4.0  # alpha = 1/8
    assert est.rttvar == pytest.approx(rttvar) and est.srtt == pytest.approx(srtt)
    assert est.rto == pytest.approx(srtt + 4 * rttvar)
    assert est.samples == 2


def test_granularity_floor_and_cap() -> None:
    steady = estimator(floor=0.0, granularity=0.5)
    for _ in range(200):
        steady.sample(3.0)
    assert steady.rttvar < 0.1 and steady.rto == pytest.approx(3.0 + 0.5)  # G when 4 * RTTVAR is below it
    fast = estimator()
    fast.sample(0.01)
    assert fast.rto == 1.0  # the floor: a fast round trip never makes the timer fire after milliseconds
    slow = estimator(cap=10.0)
    slow.sample(30.0)
    assert slow.rto == 10.0


def test_back_off_doubles_up_to_the_cap_and_doubles_the_timeout_of_new_messages_until_a_sample() -> None:
    est = estimator(cap=40.0)
    assert est.back_off(3.0) == 6.0 and est.rto == 6.0  # new messages: twice the timeout
    assert est.back_off(6.0) == 12.0 and est.rto == 12.0
    assert est.back_off(3.0) == 6.0 and est.rto == 12.0  # an older, shorter timer does not lower it
    est.sample(1.0)
    assert est.rto == 3.0  # a valid sample ends the back-off: SRTT 1 + 4 * 0.5
    # a straggler's long wait raises the timeout one doubling per expiry, not to its own wait
    assert est.back_off(24.0) == 40.0 and est.rto == 6.0
    assert est.back_off(40.0) == 40.0 and est.rto == 12.0


def test_sender_samples_round_trips_per_receiver() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=3.0, min_timeout=0.5, max_timeout=60.0, granularity=0.1))
    sender.track(Send("task", FakeMsg("authority", 0, 10.0), to="r1"), now=10.0)
    assert sender.next_deadline() == 13.0  # the first timeout until r1's round trip is known
    assert sender.acknowledge("r1", 0, now=10.4)
    assert sender.estimator("r1").srtt == pytest.approx(0.4)
    assert sender.estimator("r1").rto == pytest.approx(0.4 + 4 * 0.2)
    assert sender.estimator("r2").samples == 0  # receivers are measured separately
    sender.track(Send("task", FakeMsg("authority", 1, 20.0), to="r1"), now=20.0)
    sender.track(Send("task", FakeMsg("authority", 2, 20.0), to="r2"), now=20.0)
    assert sender.next_deadline() == pytest.approx(21.2)  # r1's measured timeout
    assert sender.acknowledge("r1", 1, now=20.4)
    assert sender.next_deadline() == 23.0  # r2's is still the first timeout
    sender.acknowledge("r2", 2)  # no arrival time: no sample
    assert sender.estimator("r2").samples == 0


def test_karns_rule_no_sample_from_a_resent_message() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=1.0, min_timeout=0.5, max_timeout=60.0))
    sender.track(Send("task", FakeMsg("authority", 0, 0.0), to="r1"), now=0.0)
    assert len(sender.due(1.0)) == 1  # resent: its acknowledgement may answer either copy
    assert sender.acknowledge("r1", 0, now=1.05)
    est = sender.estimator("r1")
    assert est.samples == 0 and est.srtt is None
    assert est.rto == 2.0  # the backed-off timer stays for the next message
    sender.track(Send("task", FakeMsg("authority", 1, 2.0), to="r1"), now=2.0)
    assert sender.next_deadline() == 4.0
    assert sender.acknowledge("r1", 1, now=2.2)  # sent once: a valid sample, the back-off ends
    assert est.samples == 1 and est.rto == pytest.approx(0.2 + 4 * 0.1)


def test_retries_back_off_from_the_measured_timeout_with_a_cap() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=5.0, backoff=2.0, min_timeout=1.0, max_timeout=6.0,
                                        max_attempts=10, granularity=0.0))
    sender.track(Send("task", FakeMsg("authority", 0, 0.0), to="r1"), now=0.0)
    sender.acknowledge("r1", 0, now=0.2)  # rto = max(0.2 + 4 * 0.1, floor 1) = 1
    sender.track(Send("task", FakeMsg("authority", 1, 10.0), to="r1"), now=10.0)
    deadlines = []
    for _ in range(4):
        now = sender.next_deadline()
        deadlines.append(now)
        sender.due(now)
    assert deadlines == [11.0, 13.0, 17.0, 23.0]  # waits 1, 2, 4, then 6 (capped)


def test_a_message_with_a_deadline_is_first_resent_well_before_it() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=50.0, min_timeout=10.0, max_timeout=200.0))
    sender.track(Send("task", FakeMsg("authority", 1, 0.0), to="r2"), 0.0, deadline=9.0)
    assert sender.next_deadline() == pytest.approx(1.8)  # no round trip measured: a fifth of the 9 s to its deadline
    sender.track(Send("task", FakeMsg("authority", 2, 0.0), to="r3"), 0.0)
    assert sender.acknowledge("r2", 1) and sender.next_deadline() == 50.0  # no deadline: the first timeout
    sender.acknowledge("r3", 2)
    sender.track(Send("task", FakeMsg("authority", 3, 10.0), to="r2"), 10.0)
    sender.acknowledge("r2", 3, 10.5)  # a round trip of 0.5 s: the timeout is the floor, 10 s
    sender.track(Send("task", FakeMsg("authority", 4, 100.0), to="r2"), 100.0, deadline=110.0)
    assert sender.next_deadline() == pytest.approx(101.0)  # two round trips
    assert [a.msg.seq for a in sender.due(101.0)] == [4]
    assert sender.next_deadline() == pytest.approx(102.0)  # before its deadline: no back-off
    sender.acknowledge("r2", 4)


def test_a_message_with_a_deadline_is_tried_five_times_before_it_however_long_the_round_trip() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=50.0, min_timeout=1.0, max_timeout=200.0))
    sender.track(Send("task", FakeMsg("authority", 1, 0.0), to="r2"), 0.0)
    sender.acknowledge("r2", 1, 6.0)  # a loaded machine: a round trip of 6 s, two of them longer than 10 s
    sender.track(Send("task", FakeMsg("authority", 2, 100.0), to="r2"), 100.0, deadline=110.0)
    times = []
    while (due := sender.next_deadline()) is not None and due < 140.0:
        times.append(round(due, 6))
        sender.due(due)
    fifth = 10.0 / DEADLINE_COPIES
    assert times[:5] == [round(100.0 + k * fifth, 6) for k in (1, 2, 3, 4, 5)]  # every fifth of the time to 110
    gaps = [b - a for a, b in zip(times[4:], times[5:])]
    assert gaps[-1] > 2 * fifth and gaps == sorted(gaps)  # past its deadline it is backed off as any other


def test_due_skips_the_scan_only_when_nothing_can_be_due(caplog: pytest.LogCaptureFixture) -> None:
    rng = random.Random(3)
    fast, scan = ReliableSender(policy=RetryPolicy(max_attempts=4)), ReliableSender(policy=RetryPolicy(max_attempts=4))
    now, seq, answers = 0.0, 0, 0
    caplog.set_level(logging.ERROR)  # the give-ups' warnings
    for _ in range(3000):
        op = rng.random()
        if op < 0.3:
            msg, deadline = FakeMsg("r1", seq, now), now + rng.choice([5.0, -1.0, 30.0])
            seq += 1
            for sender in (fast, scan):
                sender.track(Send("ack", msg, to="r2"), now, deadline=deadline)
        elif op < 0.5 and seq:
            acked = rng.randrange(seq)
            assert fast.acknowledge("r2", acked, now) == scan.acknowledge("r2", acked, now)
        else:
            now += rng.choice([0.0, 0.3, 1.0, 2.5])
            scan._soonest = float("-inf")  # always scans
            out = fast.due(now)
            assert out == scan.due(now) and fast.next_deadline() == scan.next_deadline()
            answers += bool(out)
    assert answers > 50 and (fast.retransmissions, fast.given_up) == (scan.retransmissions, scan.given_up)


def test_rto_sample_takes_the_builtins_min_and_max_picks() -> None:
    rng = random.Random(5)
    est = RetryPolicy().estimator()
    srtt, rttvar = None, 0.0
    for _ in range(2000):
        rtt = rng.choice([0.0, -0.0, -1.0, 1e-4, 0.5, 3.0, 40.0, rng.expovariate(1.0)])
        est.sample(rtt)
        r = max(rtt, 0.0)  # RFC 6298 as written with the builtins
        if srtt is None:
            srtt, rttvar = r, r / 2
        else:
            rttvar = 0.75 * rttvar + 0.25 * abs(srtt - r)
            srtt = 0.875 * srtt + 0.125 * r
        rto = min(max(srtt + max(est.granularity, 4 * rttvar), est.floor), est.cap)
        assert (est.srtt, est.rttvar, est.rto) == (srtt, rttvar, rto)


def test_deduplicator_of_a_gapped_stream_moves_its_floor_only_when_the_gap_fills() -> None:
    dedup = Deduplicator()  # a local monitor hears only a robot's visit reports: seqs with gaps
    assert [dedup.first_time("r1", s) for s in (0, 3, 6, 3, 6)] == [True, True, True, False, False]
    assert dedup.state() == {"r1": (0, [3, 6])}
    assert dedup.first_time("r1", 2) and dedup.state() == {"r1": (0, [2, 3, 6])}
    assert dedup.first_time("r1", 1) and dedup.state() == {"r1": (3, [6])}
    assert [dedup.first_time("r1", s) for s in (4, 5, 6, 7)] == [True, True, False, True]
    assert dedup.state() == {"r1": (7, [])} and dedup.duplicates == 3


def test_deduplicator_from_a_state_whose_floor_is_followed_by_its_seqs_merges_them() -> None:
    dedup = Deduplicator.from_state({"r1": (1, [2, 3, 5])})
    assert dedup.state() == {"r1": (3, [5])}
    assert not dedup.first_time("r1", 3) and dedup.first_time("r1", 4) and dedup.state() == {"r1": (5, [])}
