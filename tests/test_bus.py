"""The sim clock, the router process and the Zenoh bus (real router, real client sessions on loopback).

Every bus test gets its own router on a fresh port. Conditions are awaited with timeouts (matching
status, subscription counters, the next message); nothing sleeps to synchronise. The key expressions
are tested in tests/test_keys.py.
"""

from __future__ import annotations

import asyncio
import logging
import random
import subprocess
import sys
import threading
import time

import pytest

from trustpatrol.common.wire import keys
from trustpatrol.common.runtime.bus import Bus, BusClosed, Inbox, LivelinessEvent, Reply, Sample
from trustpatrol.common.runtime.sim_clock import SimClock
from trustpatrol.common.runtime.zenoh_config import zenoh_config

T = 5.0  # seconds: generous bound for any single condition on loopback
RUN = "run1"


# -------------------------------------------------------------------------------------------- clock


def test_sim_clock_arithmetic() -> None:
    wall = [1000.0]
    clock = SimClock(epoch_wall=990.0, time_scale=4.0, wall=lambda: wall[0])
    assert clock.now() == 40.0  # (1000 - 990) * 4
    assert clock.wall_at(60.0) == 1005.0  # 990 + 60 / 4
    assert clock.wall_delay_until(60.0) == 5.0
    assert clock.wall_delay_until(20.0) == 0.0
    wall[0] = 1010.0
    assert clock.now() == 80.0


@pytest.mark.parametrize("epoch, scale", [(0.0, 0.0), (0.0, -1.0), (0.0, float("inf")), (float("nan"), 1.0)])
def test_sim_clock_rejects_bad_parameters(epoch: float, scale: float) -> None:
    with pytest.raises(ValueError):
        SimClock(epoch, scale)


async def test_sim_clock_sleep_until_reaches_the_target() -> None:
    clock = SimClock(epoch_wall=time.time(), time_scale=1000.0)
    target = clock.now() + 30.0  # 30 ms of wall time
    await clock.sleep_until(target)
    assert clock.wall_delay_until(target) == 0.0
    before = clock.now()
    await clock.sleep_until(before - 5.0)  # the past: returns at once
    assert clock.now() - before < 1000.0  # less than one wall second went by


# ------------------------------------------------------------------------------------------- router


def test_router_prints_ready_and_exits_0_on_sigint(router_factory) -> None:
    r = router_factory()
    assert r.endpoint.startswith("tcp/127.0.0.1:")
    assert r.stop() == 0, r.stderr()


def test_router_bad_arguments_exit_2() -> None:
    for args in ([], ["--listen", "not-an-endpoint"], ["--bogus"]):
        proc = subprocess.run(
            [sys.executable, "-m", "trustpatrol.deploy.router", *args], capture_output=True, text=True, timeout=30
        )
        assert proc.returncode == 2, (args, proc.stderr)
        assert proc.stdout == ""


def test_zenoh_config_keys() -> None:
    conf = zenoh_config(connect=["tcp/127.0.0.1:1"])
    assert conf.get_json("mode") == '"client"'
    assert conf.get_json("scouting/multicast/enabled") == "false"
    assert conf.get_json("scouting/gossip/enabled") == "false"
    assert conf.get_json("scouting/delay") == "0"
    assert conf.get_json("connect/timeout_ms") == "-1"
    assert conf.get_json("connect/endpoints") == '["tcp/127.0.0.1:1"]'
    with pytest.raises(ValueError):
        zenoh_config()  # a client needs a router to connect to


# ---------------------------------------------------------------------------------------------- bus


async def test_pubsub_round_trip_of_typed_messages(router: str) -> None:
    from trustpatrol.common.wire.messages import VisitReport
    from trustpatrol.common.runtime.message_bus import MessageBus

    async with MessageBus.open([router], name="r1") as a, MessageBus.open([router], name="authority") as b:
        sub = b.subscribe(keys.all_from(RUN, "visit"))
        assert await a.bus.wait_for_subscribers(keys.visit(RUN, "r1"), T)
        sent = [VisitReport(sender="r1", seq=i, t=0.5 * i, node=i % 4) for i in range(50)]
        for msg in sent:
            await a.send(keys.visit(RUN, "r1"), msg)
        got = [await sub.next(T) for _ in sent]
        assert got == [(keys.visit(RUN, "r1"), m) for m in sent]  # all of them, in order
        assert a.counters["published"] == 50 and a.bus.counters["published"] == 50
        assert b.counters["received"] == 50 and b.counters["malformed"] == 0
        with pytest.raises(ValueError):  # the key names another sender than the message
            await a.send(keys.visit(RUN, "r2"), sent[0])


async def test_a_publication_carries_its_send_time(router: str) -> None:
    async with Bus.open([router], name="a") as a, Bus.open([router], name="b") as b:
        sub = b.subscribe(keys.all_from(RUN, "pose"))
        assert await a.wait_for_subscribers(keys.pose(RUN, "r1"), T)
        await a.publish(keys.pose(RUN, "r1"), b"\x02", sent=12.5)  # as the sample's attachment
        await a.publish(keys.pose(RUN, "r1"), b"\x03")
        assert [await sub.next(T), await sub.next(T)] == [Sample(keys.pose(RUN, "r1"), b"\x02", 12.5),
                                                          Sample(keys.pose(RUN, "r1"), b"\x03")]


async def test_raw_pubsub_and_subscription_close_ends_iteration(router: str) -> None:
    async with Bus.open([router], name="a") as a, Bus.open([router], name="b") as b:
        sub = b.subscribe(keys.all_from(RUN, "pose"))
        assert await a.wait_for_subscribers(keys.pose(RUN, "r1"), T)
        first: asyncio.Future[Sample] = asyncio.get_running_loop().create_future()

        async def drain() -> list[Sample]:
            rest = []
            async for s in sub:
                if not first.done():
                    first.set_result(s)  # we resume only once this task waits for the next sample
                else:
                    rest.append(s)
            return rest

        task = asyncio.create_task(drain())
        await a.publish(keys.pose(RUN, "r1"), b"\x00\x01")
        assert await asyncio.wait_for(first, T) == Sample(keys.pose(RUN, "r1"), b"\x00\x01")
        sub.close()  # wakes the consumer blocked in the iteration
        sub.close()
        assert await asyncio.wait_for(task, T) == []
        with pytest.raises(BusClosed):
            await sub.next(T)


async def test_queue_overflow_drops_and_counts(router: str) -> None:
    async with Bus.open([router], name="a") as a, Bus.open([router], name="b") as b:
        sub = b.subscribe(keys.all_from(RUN, "pose"), maxsize=3)
        assert await a.wait_for_subscribers(keys.pose(RUN, "r1"), T)
        for i in range(20):
            await a.publish(keys.pose(RUN, "r1"), bytes([i]))
        await sub.wait_seen(20, T)  # nobody consumed: 3 queued, 17 dropped
        assert (sub.received, sub.dropped) == (3, 17)
        assert b.counters["dropped"] == 17 and b.counters["received"] == 3
        assert [(await sub.next(T)).payload for _ in range(3)] == [b"\x00", b"\x01", b"\x02"]
        await a.publish(keys.pose(RUN, "r1"), b"next")  # room again: delivered
        assert (await sub.next(T)).payload == b"next"


async def test_subscriptions_share_one_bounded_inbox_and_tokens_always_fit(router: str) -> None:
    async with Bus.open([router], name="a") as a, Bus.open([router], name="b") as b:
        inbox = Inbox(3)
        visits = b.subscribe(keys.all_from(RUN, "visit"), inbox=inbox)
        poses = b.subscribe(keys.all_from(RUN, "pose"), inbox=inbox)
        tokens = b.subscribe_liveliness(keys.alive_all(RUN), inbox=inbox)
        assert await a.wait_for_subscribers(keys.visit(RUN, "r1"), T)
        assert await a.wait_for_subscribers(keys.pose(RUN, "r1"), T)
        for i in range(4):
            await a.publish(keys.visit(RUN, "r1"), bytes([i]))
        await visits.wait_seen(4, T)
        for i in range(2):
            await a.publish(keys.pose(RUN, "r1"), bytes([i]))
        await poses.wait_seen(2, T)
        a.declare_token(keys.alive(RUN, "r1"))
        await tokens.wait_seen(1, T)
        assert (visits.received, visits.dropped, poses.received, poses.dropped) == (3, 1, 0, 2)
        assert inbox.dropped == 3 and b.counters["dropped"] == 3
        assert [await inbox.get(T) for _ in range(4)] == [
            *(Sample(keys.visit(RUN, "r1"), bytes([i])) for i in range(3)),
            LivelinessEvent(keys.alive(RUN, "r1"), True),
        ]
        with pytest.raises(TypeError):  # a shared inbox is read, not the subscription
            visits.__aiter__()


async def test_query_and_queryable_round_trip_on_the_loop(router: str) -> None:
    async with Bus.open([router], name="r1") as a, Bus.open([router], name="authority") as b:
        loop = asyncio.get_running_loop()
        seen: list[tuple[str, bytes, bool]] = []

        async def trust(key: str, payload: bytes) -> bytes | None:
            on_loop = asyncio.get_running_loop() is loop and threading.current_thread() is threading.main_thread()
            seen.append((key, payload, on_loop))
            return None if payload == b"silent" else b"answer:" + payload

        b.queryable(keys.trust_query(RUN), trust)
        assert await a.wait_for_queryables(keys.trust_query(RUN), T)
        replies = await a.query(keys.trust_query(RUN), b"q1", timeout=T)
        assert replies == [Reply(keys.trust_query(RUN), b"answer:q1", True)]
        assert seen == [(keys.trust_query(RUN), b"q1", True)]

        start = time.monotonic()
        assert await a.query(keys.trust_query(RUN), b"silent", timeout=T) == []
        assert time.monotonic() - start < T / 2  # the query was finalised, not left to time out


async def test_queryable_handler_that_raises_is_counted_and_survives(router: str, caplog) -> None:
    async with Bus.open([router], name="r1") as a, Bus.open([router], name="authority") as b:

        async def claim(key: str, payload: bytes) -> bytes:
            if payload == b"boom":
                raise RuntimeError("handler bug")
            return b"granted"

        qable = b.queryable(keys.assist_claim(RUN), claim)
        assert await a.wait_for_queryables(keys.assist_claim(RUN), T)
        with caplog.at_level(logging.ERROR, logger="trustpatrol.common.runtime.bus"):
            start = time.monotonic()
            replies = await a.query(keys.assist_claim(RUN), b"boom", timeout=T)
            assert time.monotonic() - start < T / 2
        assert replies == [Reply(None, b"handler error: RuntimeError", False)]  # not left to time out
        assert b.counters["handler_errors"] == 1 and qable.errors == 1
        assert a.counters["query_errors"] == len(replies)
        assert "handler failed" in caplog.text
        assert await a.query(keys.assist_claim(RUN), b"ok", timeout=T) == [
            Reply(keys.assist_claim(RUN), b"granted", True)
        ]
        assert qable.handled == 1


async def test_liveliness_token_appears_and_disappears_when_owner_closes(router: str) -> None:
    async with Bus.open([router], name="authority") as b:
        events = b.subscribe_liveliness(keys.alive_all(RUN))
        a = await Bus.connect([router], name="r1")
        try:
            a.declare_token(keys.alive(RUN, "r1"))
            assert await events.next(T) == LivelinessEvent(keys.alive(RUN, "r1"), True)
            # history: a subscriber declared later still learns about the token alive now
            late = b.subscribe_liveliness(keys.alive_all(RUN))
            assert await late.next(T) == LivelinessEvent(keys.alive(RUN, "r1"), True)
        finally:
            await a.close()
        assert await events.next(T) == LivelinessEvent(keys.alive(RUN, "r1"), False)
        assert await late.next(T) == LivelinessEvent(keys.alive(RUN, "r1"), False)


async def test_token_undeclare_is_reported(router: str) -> None:
    async with Bus.open([router], name="a") as a, Bus.open([router], name="b") as b:
        events = b.subscribe_liveliness(keys.alive_all(RUN))
        token = a.declare_token(keys.alive(RUN, "r2"))
        assert await events.next(T) == LivelinessEvent(keys.alive(RUN, "r2"), True)
        token.undeclare()
        token.undeclare()
        assert await events.next(T) == LivelinessEvent(keys.alive(RUN, "r2"), False)


async def test_malformed_and_sender_mismatch_are_counted_and_skipped(router: str, caplog) -> None:
    from trustpatrol.common.wire import messages
    from trustpatrol.common.wire.messages import VisitReport
    from trustpatrol.common.runtime.message_bus import MessageBus

    garbage = [random.Random(seed).randbytes(24) for seed in (1, 2)]
    reasons = []
    for data in garbage:  # what the schema module itself says about these bytes
        with pytest.raises(messages.MessageDecodeError) as info:
            messages.decode(data)
        reasons.append(info.value.reason)

    async with Bus.open([router], name="raw") as raw, MessageBus.open([router], name="authority") as b:
        sub = b.subscribe(keys.run_all(RUN))
        assert await raw.wait_for_subscribers(keys.visit(RUN, "r1"), T)
        with caplog.at_level(logging.WARNING, logger="trustpatrol.common.runtime.message_bus"):
            for data in garbage:
                await raw.publish(keys.visit(RUN, "r1"), data)
            impostor = VisitReport(sender="r2", seq=0, t=0.0, node=1)
            await raw.publish(keys.visit(RUN, "r1"), messages.encode(impostor))
            await raw.publish(f"{keys.run_prefix(RUN)}/from/r1/bogus", messages.encode(impostor))
            valid = VisitReport(sender="r1", seq=7, t=1.5, node=3)
            await raw.publish(keys.visit(RUN, "r1"), messages.encode(valid))
            # same session, same priority: delivered in order, so the bad ones were handled first
            assert await sub.next(T) == (keys.visit(RUN, "r1"), valid)
        expected: dict[str, int] = {"sender mismatch": 1, "bad key": 1}
        for reason in reasons:
            expected[reason] = expected.get(reason, 0) + 1
        c = b.counters
        assert c["malformed_by_reason"] == expected
        assert c["malformed"] == 4 and c["received"] == 1
        warnings = [r for r in caplog.records if r.name == "trustpatrol.common.runtime.message_bus" and r.levelno == logging.WARNING]
        assert len(warnings) == len(expected)  # once per reason
        # and the subscription keeps delivering
        again = VisitReport(sender="r1", seq=8, t=2.0, node=0)
        await raw.publish(keys.visit(RUN, "r1"), b"\xc1")  # 0xc1 is never valid msgpack
        await raw.publish(keys.visit(RUN, "r1"), messages.encode(again))
        assert await sub.next(T) == (keys.visit(RUN, "r1"), again)


async def test_two_runs_do_not_hear_each_other(router: str) -> None:
    async with Bus.open([router], name="a") as a, Bus.open([router], name="b") as b:
        sub_a = b.subscribe(keys.all_from("runA", "visit"))
        sub_b = b.subscribe(keys.all_from("runB", "visit"))
        assert await a.wait_for_subscribers(keys.visit("runA", "r1"), T)
        assert await a.wait_for_subscribers(keys.visit("runB", "r1"), T)
        assert not await a.wait_for_subscribers(keys.visit("runC", "r1"), 0.2)  # nobody listens there
        await a.publish(keys.visit("runB", "r1"), b"b1")
        await a.publish(keys.visit("runA", "r1"), b"a1")
        await a.publish(keys.visit("runB", "r1"), b"b2")
        assert await sub_a.next(T) == Sample(keys.visit("runA", "r1"), b"a1")
        assert [await sub_b.next(T) for _ in range(2)] == [
            Sample(keys.visit("runB", "r1"), b"b1"),
            Sample(keys.visit("runB", "r1"), b"b2"),
        ]
        await sub_a.wait_seen(1, T)
        assert (sub_a.seen, sub_b.seen) == (1, 2)


async def test_close_twice_and_use_after_close(router: str) -> None:
    bus = await Bus.connect([router], name="x")
    sub = bus.subscribe(keys.all_from(RUN, "visit"))
    bus.declare_token(keys.alive(RUN, "x"))

    async def handler(key: str, payload: bytes) -> bytes:
        return b""

    bus.queryable(keys.trust_query(RUN), handler)
    await asyncio.gather(bus.close(), bus.close())
    await bus.close()
    assert bus.closed and sub.closed
    with pytest.raises(BusClosed):
        await bus.publish(keys.visit(RUN, "x"), b"")
    with pytest.raises(BusClosed):
        bus.subscribe(keys.all_from(RUN, "visit"))
    assert [s async for s in sub] == []


async def test_opening_is_cancellable_while_waiting_for_a_router(free_port: int) -> None:
    # no router on this port: the client waits (connect/timeout_ms -1) until cancelled
    task = asyncio.create_task(Bus.connect([f"tcp/127.0.0.1:{free_port}"], name="waiting"))
    done, _ = await asyncio.wait({task}, timeout=0.3)
    assert not done  # still waiting for its router, and the loop stays responsive
    task.cancel()
    with pytest.raises(asyncio.CancelledError):
        await task


async def test_closing_the_bus_finalises_queries_in_flight(router: str) -> None:
    async with Bus.open([router], name="r1") as a:
        b = await Bus.connect([router], name="authority")
        try:
            started = asyncio.Event()

            async def stuck(key: str, payload: bytes) -> bytes:
                started.set()
                await asyncio.Event().wait()  # never answers by itself
                return b""

            b.queryable(keys.trust_query(RUN), stuck)
            assert await a.wait_for_queryables(keys.trust_query(RUN), T)
            query = asyncio.create_task(a.query(keys.trust_query(RUN), b"", timeout=30.0))
            await asyncio.wait_for(started.wait(), T)
        finally:
            await b.close()  # cancels the handler and drops the query
        assert await asyncio.wait_for(query, T) == []


async def test_clients_reconnect_after_a_router_restart(router_factory, free_port: int) -> None:
    r = router_factory(free_port)
    async with Bus.open([r.endpoint], name="r1") as a, Bus.open([r.endpoint], name="authority") as b:
        sub = b.subscribe(keys.all_from(RUN, "visit"))
        events = b.subscribe_liveliness(keys.alive_all(RUN))
        a.declare_token(keys.alive(RUN, "r1"))
        assert await events.next(T) == LivelinessEvent(keys.alive(RUN, "r1"), True)
        assert r.stop() == 0
        assert await events.next(T) == LivelinessEvent(keys.alive(RUN, "r1"), False)  # router gone
        router_factory(free_port)  # same endpoint again
        assert await events.next(T) == LivelinessEvent(keys.alive(RUN, "r1"), True)  # redeclared by zenoh
        assert await a.wait_for_subscribers(keys.visit(RUN, "r1"), T)
        await a.publish(keys.visit(RUN, "r1"), b"after restart")
        assert await sub.next(T) == Sample(keys.visit(RUN, "r1"), b"after restart")
