"""The Zenoh driver's shell without Zenoh: the bounded inbox and CoreShell's loop over a fake bus.

The fake bus hands the shell real ``Subscription`` objects; a test "receives" a publication by pushing a
``Sample`` into one, exactly as the Zenoh callback's handoff does on the loop. Deadlines are short waits
on a sim clock running 1000x (1 sim s = 1 wall ms); nothing sleeps to synchronise.
"""

from __future__ import annotations

import asyncio
import time
from collections import Counter
from typing import Any

import pytest

from trustpatrol.common.runtime.core_shell import CoreShell, key_for
from trustpatrol.common.runtime.inbox import BusClosed, Inbox
from trustpatrol.common.runtime.message_bus import MessageBus
from trustpatrol.common.runtime.sim_clock import SimClock
from trustpatrol.common.runtime.subscriptions import LivelinessEvent, Sample, Subscription
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.contract import Send
from trustpatrol.common.wire.messages import Ack, VisitReport, encode

RUN = "run1"


# ------------------------------------------------------------------------------------------- inbox


async def test_inbox_drops_and_counts_bounded_items_beyond_its_size() -> None:
    inbox = Inbox(2)
    assert [inbox.push(i) for i in range(4)] == [True, True, False, False]
    assert inbox.push("control", bounded=False)  # always fits
    assert (len(inbox), inbox.dropped, inbox.accepted, inbox.high_water) == (3, 2, 3, 3)
    assert [await inbox.get(0) for _ in range(3)] == [0, 1, "control"]  # FIFO


async def test_inbox_get_waits_times_out_and_ends_on_close() -> None:
    inbox = Inbox(4)
    with pytest.raises(TimeoutError):
        await inbox.get(0)
    with pytest.raises(TimeoutError):
        await inbox.get(0.01)
    waiting = asyncio.create_task(inbox.get())
    await asyncio.sleep(0)  # ok: one loop turn, no wall time, so the getter is parked before the push
    inbox.push("x")
    assert await asyncio.wait_for(waiting, 5.0) == "x"
    waiting = asyncio.create_task(inbox.get())
    await asyncio.sleep(0)  # ok: one loop turn, so the getter is parked before the close
    inbox.close()
    with pytest.raises(BusClosed):
        await asyncio.wait_for(waiting, 5.0)
    assert not inbox.push("late") and inbox.dropped == 0  # discarded after close, not counted


def test_inbox_rejects_a_size_below_one() -> None:
    with pytest.raises(ValueError):
        Inbox(0)


# --------------------------------------------------------------------------------------- fake bus


class FakeBus:
    """The part of ``common.runtime.bus.Bus`` the shell uses, in memory."""

    name = "fake"

    def __init__(self) -> None:
        self.counters: Counter[str] = Counter()
        self.subs: dict[str, Subscription[Any]] = {}
        self.published: list[tuple[str, bytes]] = []
        self.sent: list[float | None] = []
        self.queryables: dict[str, Any] = {}

    def subscribe(self, key_expr: str, *, inbox: Inbox) -> Subscription[Sample]:
        self.subs[key_expr] = Subscription(key_expr, self.counters, lambda _s: None, inbox=inbox)
        return self.subs[key_expr]

    def subscribe_liveliness(self, key_expr: str, *, inbox: Inbox) -> Subscription[LivelinessEvent]:
        self.subs[key_expr] = Subscription(key_expr, self.counters, lambda _s: None, inbox=inbox, bounded=False)
        return self.subs[key_expr]

    async def publish(self, key: str, payload: bytes, sent: float | None = None) -> None:
        self.published.append((key, payload))
        self.sent.append(sent)

    def queryable(self, key_expr: str, handler: Any) -> None:
        self.queryables[key_expr] = handler


class FakeCore:
    """Records its calls; ``deadline`` is what ``next_deadline`` returns until ``on_timer`` runs."""

    node_id = "authority"

    def __init__(self, deadline: float | None = None) -> None:
        self.deadline = deadline
        self.calls: list[tuple[str, Any, float]] = []
        self.reply: list[Any] = []

    def on_message(self, msg: Any, now: float) -> list[Any]:
        self.calls.append(("message", msg, now))
        return []

    def on_timer(self, now: float) -> list[Any]:
        self.calls.append(("timer", None, now))
        self.deadline = None
        return self.reply

    def next_deadline(self) -> float | None:
        return self.deadline

    def on_ask(self, target: str, msg: Any, now: float) -> tuple[Any, list[Any]]:
        self.calls.append((f"ask {target}", msg, now))
        return Ack(sender="authority", seq=0, t=now, of_sender=msg.sender, of_seq=msg.seq), []


def shell_for(core: FakeCore, *, inbox_size: int = 100) -> tuple[CoreShell, FakeBus]:
    bus = FakeBus()
    return CoreShell(core, MessageBus(bus), RUN, inbox_size=inbox_size), bus  # type: ignore[arg-type]


def visit(seq: int, sender: str = "r1") -> Sample:
    return Sample(keys.visit(RUN, sender), encode(VisitReport(sender=sender, seq=seq, t=float(seq), node=1)))


# -------------------------------------------------------------------------------------- the shell


async def test_publications_reach_the_core_decoded_and_malformed_ones_are_skipped() -> None:
    core = FakeCore()
    shell, bus = shell_for(core)
    sub = shell.listen(keys.all_from(RUN, "visit"))
    sub._push(visit(0))
    sub._push(Sample(keys.visit(RUN, "r1"), b"\xc1"))  # never valid msgpack
    sub._push(Sample(keys.visit(RUN, "r1"), visit(5, sender="r2").payload))  # r2's message on r1's key
    sub._push(visit(1, sender="r2"))
    for _ in range(4):
        assert await shell.drain_step(1.0)
    assert [(kind, msg.seq) for kind, msg, _ in core.calls] == [("message", 0), ("message", 1)]
    assert shell.counters["malformed"] == 2 and shell.counters["received"] == 2
    assert not await shell.drain_step(0.01)  # silence


async def test_a_full_inbox_drops_publications_and_reports_it_in_the_counters() -> None:
    core = FakeCore()
    shell, bus = shell_for(core, inbox_size=2)
    visits = shell.listen(keys.all_from(RUN, "visit"))
    for seq in range(5):  # nobody takes them out meanwhile
        visits._push(visit(seq))
    shell.post(Ack(sender="r1", seq=99, t=0.0, of_sender="authority", of_seq=0))  # a process input always fits
    while await shell.drain_step(0.01):
        pass
    assert [msg.seq for _, msg, _ in core.calls] == [0, 1, 99]
    counters = shell.counters
    assert counters["inbox_dropped"] == 3 and counters["dropped"] == 3 and counters["inbox_max_depth"] == 3
    assert visits.dropped == 3 and visits.received == 2


async def test_a_core_deadline_runs_the_timer_at_or_after_it() -> None:
    core = FakeCore(deadline=5.0)
    shell, _ = shell_for(core)
    shell.clock = SimClock(time.time(), 1000.0)
    assert await shell.step()
    assert core.calls[0][0] == "timer" and core.calls[0][2] >= 5.0


async def test_step_ends_once_the_sim_time_passes_until() -> None:
    core = FakeCore(deadline=50.0)  # after `until`: never run
    shell, _ = shell_for(core)
    shell.clock = SimClock(time.time(), 1000.0)
    assert not await shell.step(until=5.0)
    assert core.calls == [] and shell.now() >= 5.0


async def test_a_due_deadline_goes_before_waiting_inputs() -> None:
    core = FakeCore(deadline=1.0)
    shell, _ = shell_for(core)
    shell.clock = SimClock(time.time() - 1.0, 1000.0)  # sim time 1000 s: the deadline has passed
    shell.listen(keys.all_from(RUN, "visit"))._push(visit(0))
    assert await shell.step()
    assert await shell.step()
    assert [kind for kind, _, _ in core.calls] == ["timer", "message"]


async def test_a_loop_that_wakes_late_for_an_input_runs_the_due_timer_first() -> None:
    """A starved process (SIGSTOPped past its deadline) wakes with an input waiting: its timer goes first and its
    lateness counts from the deadline. Handled after the input, it counted from then (a robot stopped for 100
    sim s: timer lateness max 0.84 sim s, and the run passed as faithful)."""
    core = FakeCore(deadline=5.0)
    shell, _ = shell_for(core)
    wall = [0.0]
    shell.clock = SimClock(0.0, 1.0, wall=lambda: wall[0])  # the step waits 5 s for the deadline
    sub = shell.listen(keys.all_from(RUN, "visit"))

    def wake_late() -> None:  # the process did not run for 60 s, an input came meanwhile
        wall[0] = 65.0
        sub._push(visit(0))

    asyncio.get_running_loop().call_soon(wake_late)
    assert await shell.step()
    assert [(kind, now) for kind, _, now in core.calls] == [("timer", 65.0), ("message", 65.0)]
    assert shell.timing.lateness.max == 60.0


async def test_run_start_sets_the_clock_and_messages_get_sim_time() -> None:
    from trustpatrol.common.wire.messages import RunStart

    core = FakeCore()
    shell, _ = shell_for(core)
    start = RunStart(sender="authority", seq=0, t=0.0, run_id=RUN, epoch_wall=time.time() - 2.0, time_scale=10.0,
                     duration_s=100.0, strategy="naive")
    shell.listen(keys.control(RUN))._push(Sample(keys.control(RUN), encode(start)))
    assert await shell.drain_step(1.0)
    assert shell.clock is not None and shell.clock.epoch_wall == start.epoch_wall
    assert core.calls[0][2] >= 20.0  # 2 wall s into the run at 10x


async def test_stop_request_ends_the_loop() -> None:
    core = FakeCore()
    shell, _ = shell_for(core)
    shell.request_stop()
    assert not await shell.step() and shell.stopping


class FakeWatcher:
    def __init__(self, deadline: float | None) -> None:
        self.deadline = deadline
        self.tokens: list[tuple[str, bool]] = []

    def on_token(self, participant: str, alive: bool, now: float) -> list[Any]:
        self.tokens.append((participant, alive))
        return [f"token {participant}"]

    def on_timer(self, now: float) -> list[Any]:
        assert now >= self.deadline
        self.deadline = None
        return ["watch timer"]

    def next_deadline(self) -> float | None:
        return self.deadline


async def test_liveliness_events_go_through_the_inbox_to_the_watcher_and_its_inputs_to_the_core() -> None:
    core = FakeCore()
    shell, _ = shell_for(core, inbox_size=1)
    watcher = FakeWatcher(deadline=None)
    tokens = shell.follow(keys.alive_all(RUN), watcher)
    shell.listen(keys.all_from(RUN, "visit"))._push(visit(0))  # the inbox is full now
    tokens._push(LivelinessEvent(keys.alive(RUN, "r2"), False))  # a token event still fits
    tokens._push(LivelinessEvent(f"{keys.run_prefix(RUN)}/nonsense", True))  # outside the scheme: ignored
    while await shell.drain_step(0.01):
        pass
    assert watcher.tokens == [("r2", False)]
    assert [msg.seq if isinstance(msg, VisitReport) else msg for _, msg, _ in core.calls] == [0, "token r2"]


async def test_a_watcher_deadline_before_the_core_runs_first() -> None:
    core = FakeCore(deadline=10_000.0)
    shell, _ = shell_for(core)
    shell.clock = SimClock(time.time(), 1000.0)
    watcher = FakeWatcher(deadline=shell.wall() + 0.005)
    shell.follow(keys.alive_all(RUN), watcher)
    assert await shell.step()
    assert [msg for _, msg, _ in core.calls] == ["watch timer"] and watcher.next_deadline() is None


async def test_actions_are_published_on_their_keys_and_asks_are_served() -> None:
    core = FakeCore(deadline=0.0)
    ack = Ack(sender="authority", seq=1, t=0.0, of_sender="r3", of_seq=7)
    core.reply = [Send("ack", ack, to="r3")]
    shell, bus = shell_for(core)
    shell.clock = SimClock(time.time(), 1000.0)
    assert await shell.step()
    assert bus.published == [(keys.direct(RUN, "authority", "r3", "ack"), encode(ack))]
    shell.serve(keys.trust_query(RUN))
    query = VisitReport(sender="r1", seq=4, t=0.0, node=1)
    answer = await bus.queryables[keys.trust_query(RUN)](keys.trust_query(RUN), encode(query))
    assert answer is not None and core.calls[-1][0] == "ask trust"
    assert await bus.queryables[keys.trust_query(RUN)](keys.trust_query(RUN), b"\xc1") is None
    assert shell.counters["malformed"] == 1


def test_key_for_puts_every_send_under_its_sender() -> None:
    visit_msg = VisitReport(sender="r2", seq=0, t=0.0, node=1)
    assert key_for(RUN, Send("visit", visit_msg)) == keys.visit(RUN, "r2")
    ack = Ack(sender="r2", seq=1, t=0.0, of_sender="authority", of_seq=0)
    assert key_for(RUN, Send("ack", ack, to="authority")) == keys.direct(RUN, "r2", "authority", "ack")
