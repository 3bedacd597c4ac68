"""The thin I/O shell around a protocol core: Zenoh messages in, the core's actions out, on a sim clock.

One ``CoreShell`` per process. Subscriptions feed one inbox; the main loop waits for the next inbox
item or the core's next deadline (whichever comes first, converted to wall time by the shared
``SimClock``), calls the core and carries out its actions. No polling: the only waits are on the inbox
with a timeout equal to the time left until the core's deadline.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable
from typing import Any

from trustpatrol.common.wire import keys
from trustpatrol.common.runtime.sim_clock import SimClock
from trustpatrol.common.wire.messages import MessageDecodeError, RunStart, decode, encode
from trustpatrol.common.runtime.message_bus import MessageBus, MessageSubscription
from trustpatrol.common.wire.contract import Ask, Send

log = logging.getLogger(__name__)

ASK_KEYS = {"trust": keys.trust_query, "assist": keys.assist_claim}
STOP = object()  # inbox sentinel: end the loop


def key_for(run: str, action: Send) -> str:
    """The key expression a core's ``Send`` is published on."""
    sender = action.msg.sender
    if action.to is not None:
        return keys.direct(run, sender, action.to, action.channel)
    if action.channel in ("control", "assignment"):
        return keys.control(run) if action.channel == "control" else keys.assignment(run)
    return keys.broadcast(run, sender, action.channel)


class CoreShell:
    """Runs one core over a ``MessageBus``."""

    def __init__(self, core: Any, mbus: MessageBus, run_id: str, *, ask_timeout: float = 2.0) -> None:
        self.core = core
        self.mbus = mbus
        self.run_id = run_id
        self.clock: SimClock | None = None
        self.inbox: asyncio.Queue[Any] = asyncio.Queue()
        self.ask_timeout = ask_timeout
        self.ask_failures = 0
        self._tasks: set[asyncio.Task[Any]] = set()
        self.stopping = False

    def request_stop(self) -> None:
        """End the loop at the next step (signal handlers call this)."""
        self.stopping = True
        self.inbox.put_nowait(STOP)

    # -- inputs ----------------------------------------------------------------------------------
    def listen(self, key_expr: str) -> MessageSubscription:
        """Subscribe to ``key_expr`` and feed every valid message into the inbox."""
        sub = self.mbus.subscribe(key_expr)
        self._spawn(self._pump(sub), f"pump {key_expr}")
        return sub

    async def _pump(self, sub: MessageSubscription) -> None:
        async for _key, msg in sub:
            self.inbox.put_nowait(msg)

    def _spawn(self, coro: Awaitable[Any], name: str) -> None:
        task = asyncio.ensure_future(coro)
        task.set_name(name)
        self._tasks.add(task)
        task.add_done_callback(self._task_done)

    def _task_done(self, task: asyncio.Task[Any]) -> None:
        self._tasks.discard(task)
        if not task.cancelled() and task.exception() is not None:
            log.error("shell task %s failed: %r", task.get_name(), task.exception())

    # -- outputs ---------------------------------------------------------------------------------
    async def execute(self, actions: list[Any]) -> None:
        """Publish every ``Send``; start every ``Ask`` (its answer comes back through the inbox)."""
        for action in actions:
            if isinstance(action, Ask):
                self._spawn(self._ask(action), f"ask {action.target}")
            else:
                await self.mbus.send(key_for(self.run_id, action), action.msg)

    async def _ask(self, action: Ask) -> None:
        key = ASK_KEYS[action.target](self.run_id)
        replies = await self.mbus.bus.query(key, encode(action.msg), timeout=self.ask_timeout)
        for reply in replies:
            if not reply.ok:
                self.ask_failures += 1
                continue
            try:
                self.inbox.put_nowait(decode(reply.payload))
            except MessageDecodeError as err:
                self.ask_failures += 1
                log.warning("malformed answer to %s: %s", key, err)
        if not replies:
            self.ask_failures += 1
            log.debug("no answer to %s", key)

    # -- the loop --------------------------------------------------------------------------------
    def now(self) -> float:
        return self.clock.now() if self.clock is not None else 0.0

    async def step(self, *, until: float | None = None) -> bool:
        """Handle the next inbox item or deadline; False once the sim time passed ``until``."""
        deadline = self.core.next_deadline()
        if until is not None and (deadline is None or deadline > until):
            deadline_for_wait = until
        else:
            deadline_for_wait = deadline
        timeout = None
        if deadline_for_wait is not None and self.clock is not None:
            timeout = self.clock.wall_delay_until(deadline_for_wait)
        try:
            msg = await asyncio.wait_for(self.inbox.get(), timeout)
        except TimeoutError:
            now = max(self.now(), deadline_for_wait or 0.0)
            if until is not None and now >= until and (deadline is None or deadline > until):
                return False
            await self.execute(self.core.on_timer(now))
            return True
        return await self._handle(msg)

    async def _handle(self, msg: Any) -> bool:
        if msg is STOP:
            return False
        if isinstance(msg, RunStart) and self.clock is None:
            self.clock = SimClock(msg.epoch_wall, msg.time_scale)
        await self.execute(self.core.on_message(msg, max(self.now(), 0.0)))
        return True

    async def drain_step(self, wall_timeout: float) -> bool:
        """Handle one inbox item without running timers; False after ``wall_timeout`` s of silence."""
        try:
            msg = await asyncio.wait_for(self.inbox.get(), max(wall_timeout, 0.0))
        except TimeoutError:
            return False
        return await self._handle(msg)

    async def serve(self, key_expr: str, target: str) -> None:
        """Answer ``target`` asks (the authority's queryables) with ``core.on_ask``."""

        async def handler(_key: str, payload: bytes) -> bytes | None:
            try:
                msg = decode(payload)
            except MessageDecodeError as err:
                self.mbus._reject(err.reason, _key, str(err))
                return None
            answer, actions = self.core.on_ask(target, msg, max(self.now(), 0.0))
            await self.execute(actions)
            return encode(answer) if answer is not None else None

        self.mbus.bus.queryable(key_expr, handler)

    async def aclose(self) -> None:
        for task in list(self._tasks):
            task.cancel()
        for task in list(self._tasks):
            try:
                await task
            except (asyncio.CancelledError, Exception):  # noqa: PERF203 - shutting down
                pass


def install_stop_signals(shell: CoreShell, name: str) -> None:
    """SIGINT/SIGTERM end ``shell``'s loop cleanly (the process then writes its files and exits)."""
    import signal

    loop = asyncio.get_running_loop()

    def handler(sig: int) -> None:
        log.info("%s: %s, stopping", name, signal.Signals(sig).name)
        shell.request_stop()

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, handler, sig)
