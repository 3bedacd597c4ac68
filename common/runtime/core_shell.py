"""The thin I/O shell around a protocol core: Zenoh messages in, the core's actions out, on a sim clock.

One ``CoreShell`` per process, with one bounded :class:`~common.runtime.inbox.Inbox`: every subscription
hands its samples straight into it, and so do the answers to the core's asks, the liveliness events
and the stop request (see ``inbox.py`` for what is bounded). Samples are decoded when they are taken
out (the MessageBus counts and skips malformed ones). The main loop waits for the next inbox item or
the first deadline: the core's (sim time, converted to wall time by the shared ``SimClock``) or the
watcher's (wall time; the authority's liveliness), whichever comes first. No polling: the only waits
are on the inbox, with a timeout equal to the time left until that deadline.

Two rules of the loop: a deadline that has come runs before the inputs that are waiting (a robot's
motion is not held up by a backlog; also when the loop wakes for an input after the deadline it waited
for, as a starved process does: SIGSTOPped for 100 sim s, a robot handled a message first, and its timer's
lateness was counted from then, 0.84 sim s, so the run passed as faithful), and the loop yields once per
input, so the network's handoffs reach the inbox's bound (and its drop counter) while the core works
through a backlog, and the queryable handlers run in between.

A partition injected from the command line (``--partition T+D``, ``common/model/faults.py``) is played here:
while one of :attr:`CoreShell.partitions` holds, every publication the core would send, every ask it would
make, every sample it would receive and every ask it would answer is dropped (``partition_dropped``).

The shell also measures how well the loop kept the sim clock (``timing.py``): the lateness of every core
timer it runs (from its deadline, or, for a deadline already past when the core call that set it returned,
from then: a long call, such as the adaptive re-plan's search, may set a move's first resend in the past),
and the delivery lag of every stamped message whose first copy reaches the core once the run's clock
exists (publications, answers to asks, the asks it serves), and how long each core call held the loop;
``counters["timing"]`` reports them.
Every publication carries its send time (sim s, the sample's attachment: ``bus.py``), and a publication's
lag is counted from it, not from its stamp: a period's messages are stamped at the period's end but sent
when its window closes, a retransmission keeps its first stamp (``timing.py``).
"""

from __future__ import annotations

import asyncio
import logging
import signal
import time
from collections.abc import Awaitable, Callable
from typing import Any, Protocol

from trustpatrol.common.runtime.bus import LivelinessEvent, Sample, Subscription
from trustpatrol.common.runtime.inbox import Inbox
from trustpatrol.common.runtime.message_bus import SENDER_MISMATCH, MessageBus
from trustpatrol.common.runtime.sim_clock import SimClock
from trustpatrol.common.runtime.timing import Timing
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.contract import DEFERRED, Ask, Reply, Send
from trustpatrol.common.wire.messages import Message, MessageDecodeError, RunStart, decode, encode

log = logging.getLogger(__name__)

#: Items the inbox holds before a publication is dropped (one inbox per process).
INBOX_MAXSIZE = 10000
STOP = object()  # inbox sentinel: end the loop


class Watcher(Protocol):
    """A pure component the shell runs beside the core, fed with liveliness events on the wall clock.

    What it returns are core inputs, fed to ``core.on_message`` in order; its times are wall seconds.
    """

    def on_token(self, participant: str, alive: bool, now: float, /) -> list[Any]: ...

    def on_timer(self, now: float, /) -> list[Any]: ...

    def next_deadline(self) -> float | None: ...


def key_for(run: str, action: Send) -> str:
    """The key expression a core's ``Send`` is published on (under its sender's own prefix)."""
    sender = action.msg.sender
    if action.to is not None:
        return keys.direct(run, sender, action.to, action.channel)
    return keys.broadcast(run, sender, action.channel)


class CoreShell:
    """Runs one core over a ``MessageBus``.

    Args:
        core: the protocol core (``common.wire.contract.Core``; the authority's also ``on_ask``).
        mbus: the process's message bus.
        run_id: the run, for the key expressions.
        ask_timeout: wall seconds an ask waits for its answer.
        inbox_size: the bound of the inbox.
        wall: the wall clock for the watcher and for the process's own waits (monotonic seconds).
        timing: the telemetry accumulator (default: one with the default bounds).
    """

    def __init__(
        self,
        core: Any,
        mbus: MessageBus,
        run_id: str,
        *,
        ask_timeout: float = 2.0,
        inbox_size: int = INBOX_MAXSIZE,
        wall: Callable[[], float] = time.monotonic,
        timing: Timing | None = None,
    ) -> None:
        self.core = core
        self.mbus = mbus
        self.run_id = run_id
        self.clock: SimClock | None = None
        self.inbox = Inbox(inbox_size)
        self.wall = wall
        self.watcher: Watcher | None = None
        self.timing = timing or Timing()
        self.ask_timeout = ask_timeout
        self.ask_failures = 0
        self._tasks: set[asyncio.Task[Any]] = set()
        self._replies: dict[tuple[str, int], asyncio.Future[Any]] = {}  # deferred asks: (asker, seq) -> its answer
        self.stopping = False
        self._deadline: tuple[float | None, float] = (None, 0.0)  # a deadline already past when set, and when
        self.partitions: list[Any] = []  # common.model.faults.Fault windows cutting this process off
        self.partition_dropped = 0

    def request_stop(self) -> None:
        """End the loop at the next step (signal handlers call this)."""
        self.stopping = True
        self.inbox.push(STOP, bounded=False)

    # -- inputs ----------------------------------------------------------------------------------
    def listen(self, key_expr: str) -> Subscription[Sample]:
        """Subscribe to ``key_expr``; its publications go straight into the inbox."""
        return self.mbus.bus.subscribe(key_expr, inbox=self.inbox)

    def follow(self, key_expr: str, watcher: Watcher) -> Subscription[LivelinessEvent]:
        """Follow the liveliness tokens on ``key_expr`` (through the inbox) and feed them to ``watcher``."""
        self.watcher = watcher
        return self.mbus.bus.subscribe_liveliness(key_expr, inbox=self.inbox)

    def post(self, item: Any) -> None:
        """A core input from the process itself, handled in inbox order (never dropped)."""
        self.inbox.push(item, bounded=False)

    def serve(self, key_expr: str, *, target: str | None = None,
              asker: Callable[[str], str] | None = None) -> None:
        """Answer the asks on the queryable ``key_expr`` with ``core.on_ask`` (run on the loop, not queued).

        Args:
            key_expr: the queryable's key expression (a run's ``authority/<target>`` key by default).
            target: the ask's name (default: the kind ``key_expr`` parses to).
            asker: gives the asker a concrete key names (the join keys name their robot); a request whose
                sender differs is counted as malformed and not answered.
        """
        target = target or keys.parse(key_expr).kind

        async def handler(key: str, payload: bytes) -> bytes | None:
            try:
                msg = decode(payload)
            except MessageDecodeError as err:
                self.mbus.reject(err.reason, key, str(err))
                return None
            if asker is not None and asker(key) != msg.sender:
                self.mbus.reject(SENDER_MISMATCH, key, f"{msg.sender!r} asked on another's key")
                return None
            if self.cut_off():
                self.partition_dropped += 1
                return None
            self._arrived(msg)
            began = time.perf_counter()
            answer, actions = self.core.on_ask(target, msg, max(self.now(), 0.0))
            self._held(began)
            if answer is DEFERRED:  # a Reply among the actions of a later core call answers it
                answer = await self._deferred(msg, actions)
            else:
                await self.execute(actions)
            return encode(answer) if answer is not None else None

        self.mbus.bus.queryable(key_expr, handler)

    async def _deferred(self, msg: Any, actions: list[Any]) -> Any:
        """Wait (at most the ask timeout) for the core's :class:`Reply` to ``msg``; None if none came."""
        key = (msg.sender, msg.seq)
        waiter = self._replies[key] = asyncio.get_running_loop().create_future()
        try:
            await self.execute(actions)
            return await asyncio.wait_for(waiter, self.ask_timeout)
        except asyncio.TimeoutError:
            log.debug("no answer to %s's ask %d within %.1f s", *key, self.ask_timeout)
            return None
        finally:
            self._replies.pop(key, None)

    # -- outputs ---------------------------------------------------------------------------------
    async def execute(self, actions: list[Any]) -> None:
        """Publish every ``Send``; start every ``Ask`` (its answer comes back through the inbox); during a
        partition, drop them."""
        if actions and self.cut_off():
            self.partition_dropped += len(actions)
            return
        sent = self.clock.now() if self.clock is not None else None
        for action in actions:
            if isinstance(action, Ask):
                self._spawn(self._ask(action), f"ask {action.target}")
            elif isinstance(action, Reply):
                if (waiter := self._replies.get((action.to, action.of_seq))) is not None and not waiter.done():
                    waiter.set_result(action.msg)
            else:
                await self.mbus.send(key_for(self.run_id, action), action.msg, sent)

    async def _ask(self, action: Ask) -> None:
        key = keys.authority_query(self.run_id, action.target)
        replies = await self.mbus.bus.query(key, encode(action.msg), timeout=self.ask_timeout)
        for reply in replies:
            if not reply.ok:
                self.ask_failures += 1
                continue
            try:
                self.inbox.push(decode(reply.payload), bounded=False)
            except MessageDecodeError as err:
                self.ask_failures += 1
                log.warning("malformed answer to %s: %s", key, err)
        if not replies:
            self.ask_failures += 1
            log.debug("no answer to %s", key)

    def _spawn(self, coro: Awaitable[Any], name: str) -> None:
        task = asyncio.ensure_future(coro)
        task.set_name(name)
        self._tasks.add(task)
        task.add_done_callback(self._task_done)

    def _task_done(self, task: asyncio.Task[Any]) -> None:
        self._tasks.discard(task)
        if not task.cancelled() and task.exception() is not None:
            log.error("shell task %s failed: %r", task.get_name(), task.exception())

    def cut_off(self) -> bool:
        """Whether an injected partition holds now (sim time; never before the run's clock exists)."""
        return bool(self.partitions) and self.clock is not None and any(p.active(self.now()) for p in self.partitions)

    # -- the loop --------------------------------------------------------------------------------
    def now(self) -> float:
        """Sim time by the shared clock (0 before the run's epoch is known)."""
        return self.clock.now() if self.clock is not None else 0.0

    async def step(self, *, until: float | None = None) -> bool:
        """Handle the next inbox item or deadline; False once the sim time passed ``until``."""
        deadline = self.core.next_deadline()
        due = until if until is not None and (deadline is None or deadline > until) else deadline
        wait = self.clock.wall_delay_until(due) if due is not None and self.clock is not None else None
        watch = self._watch_wait()
        if watch is not None and (wait is None or watch < wait):
            return await self._input_or_watch(watch)
        try:
            item = await self._get(wait)
        except TimeoutError:
            return await self._timer(deadline, due, until)
        if due is not None and due == deadline and self.clock is not None and self.now() >= due:  # woke late:
            await self._timer(deadline, due, until)  # the core's timer first, as its events came before the input
        return await self._handle(item)

    async def _timer(self, deadline: float | None, due: float | None, until: float | None) -> bool:
        """Run the core's timer that came at ``due`` (``deadline``, the core's; else ``until``); False past ``until``."""
        now = max(self.now(), due or 0.0)
        if until is not None and now >= until and (deadline is None or deadline > until):
            return False
        if deadline is not None and due == deadline:
            self.timing.timer(self._deadline[1] if deadline == self._deadline[0] else deadline, now)
        began = time.perf_counter()
        actions = self.core.on_timer(now)
        self._held(began)
        await self.execute(actions)
        return True

    async def drain_step(self, wall_timeout: float) -> bool:
        """Handle one inbox item (or a due watcher timer) without the core's timers; False after
        ``wall_timeout`` s of silence or on the stop request."""
        wait = max(wall_timeout, 0.0)
        watch = self._watch_wait()
        if watch is not None and watch < wait:
            return await self._input_or_watch(watch)
        try:
            item = await self._get(wait)
        except TimeoutError:
            return False
        return await self._handle(item)

    async def _get(self, wait: float | None) -> Any:
        if wait is not None and wait <= 0.0:
            raise TimeoutError  # a deadline that has come goes before the waiting inputs
        if len(self.inbox):
            await asyncio.sleep(0)  # one loop turn per input (see the module docstring)
        return await self.inbox.get(wait)

    def _watch_wait(self) -> float | None:
        at = self.watcher.next_deadline() if self.watcher is not None else None
        return None if at is None else max(0.0, at - self.wall())

    async def _input_or_watch(self, wait: float) -> bool:
        try:
            item = await self._get(wait)
        except TimeoutError:
            assert self.watcher is not None
            at = self.watcher.next_deadline()
            now = self.wall() if at is None else max(self.wall(), at)
            await self._feed_all(self.watcher.on_timer(now))
            return True
        return await self._handle(item)

    async def _handle(self, item: Any) -> bool:
        if item is STOP:
            return False
        if isinstance(item, Sample):
            if self.cut_off():
                self.partition_dropped += 1
                return True
            msg = self.mbus.accept(item.key, item.payload)
            if msg is not None:
                await self._feed(msg, item.sent)
        elif isinstance(item, LivelinessEvent):
            await self._feed_all(self._on_token(item))
        else:
            await self._feed(item)
        return True

    def _on_token(self, event: LivelinessEvent) -> list[Any]:
        if self.watcher is None:
            return []
        try:
            participant = keys.parse(event.key).sender
        except ValueError:
            log.debug("liveliness event on a key outside the scheme: %s", event.key)
            return []
        return self.watcher.on_token(participant, event.alive, self.wall())

    async def _feed_all(self, inputs: list[Any]) -> None:
        for item in inputs:
            await self._feed(item)

    async def _feed(self, msg: Any, sent: float | None = None) -> None:
        self._arrived(msg, sent)
        if isinstance(msg, RunStart) and self.clock is None:
            self.clock = SimClock(msg.epoch_wall, msg.time_scale)
        began = time.perf_counter()
        actions = self.core.on_message(msg, max(self.now(), 0.0))
        self._held(began)
        await self.execute(actions)

    def _held(self, began: float) -> None:
        """Count how long a core call that began at ``began`` (``perf_counter``) held the loop, in sim s, and
        remember a deadline it left already past (its timer's lateness counts from now)."""
        if self.clock is not None:
            self.timing.step((time.perf_counter() - began) * self.clock.time_scale)
            deadline, now = self.core.next_deadline(), self.clock.now()
            if deadline is not None and deadline < now and deadline != self._deadline[0]:
                self._deadline = (deadline, now)

    def _arrived(self, msg: Any, sent: float | None = None) -> None:
        """Measure the delivery lag of a stamped message's first copy (not before the run's clock exists):
        from the time its sender published it (``sent``), or from its stamp when the sample did not say."""
        if isinstance(msg, Message) and self.timing.heard(msg.sender, msg.seq) and self.clock is not None:
            self.timing.arrival(msg.t if sent is None else sent, self.clock.now())

    @property
    def counters(self) -> dict[str, Any]:
        """The bus counters plus the shell's: ``ask_failures``, ``inbox_dropped`` (publications the full
        inbox dropped), ``inbox_max_depth`` (the most items that waited in it at once) and ``timing``
        (``Timing.report``)."""
        return {**self.mbus.counters, "ask_failures": self.ask_failures, "inbox_dropped": self.inbox.dropped,
                "partition_dropped": self.partition_dropped,
                "inbox_max_depth": self.inbox.high_water, "timing": self.timing.report()}

    async def aclose(self) -> None:
        """Cancel the asks in flight and close the inbox (the bus is closed by its owner)."""
        for task in list(self._tasks):
            task.cancel()
        for task in list(self._tasks):
            try:
                await task
            except (asyncio.CancelledError, Exception):  # noqa: PERF203 - shutting down
                pass
        self.inbox.close()


def install_stop_signals(shell: CoreShell, name: str) -> None:
    """SIGINT/SIGTERM end ``shell``'s loop cleanly (the process then writes its files and exits)."""
    loop = asyncio.get_running_loop()

    def handler(sig: int) -> None:
        log.info("%s: %s, stopping", name, signal.Signals(sig).name)
        shell.request_stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, handler, sig)
