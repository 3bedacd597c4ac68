"""One Zenoh session per process, bridged to asyncio.

Zenoh runs callbacks on its own threads. They never touch asyncio objects: each callback copies what
it needs out of the Zenoh object (key as ``str``, payload as ``bytes``) and hands it to the event loop
with ``loop.call_soon_threadsafe``; queues, counters, handlers and decoding all live on the loop.

Shutdown safety of that handoff (the callback -> loop bridge):

1. every handoff goes through :func:`common.runtime.subscriptions.handoff`, which swallows the
   ``RuntimeError`` that ``call_soon_threadsafe`` raises once the loop is closed (the item is
   dropped; a ``Query`` is dropped on the spot so its requester is not left waiting);
2. an item that reaches the loop after its :class:`Subscription` / :class:`Queryable` was closed is
   discarded (a ``Query`` is finalised), so late callbacks cannot resurrect a closed entity;
3. :meth:`Bus.close` first marks the bus closed and undeclares every entity (subscribers,
   queryables, tokens, publishers), cancels and awaits the handler tasks, and only then closes the
   session, in a worker thread so Zenoh threads with a callback in flight can take the GIL and finish.

Always close the bus (``async with`` or ``finally``): a callback subscriber left on an unclosed
session hangs the interpreter at exit.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import AsyncIterator, Awaitable, Callable, Coroutine
from contextlib import asynccontextmanager
from typing import Any

import zenoh
from zenoh.handlers import Callback

from trustpatrol.common.runtime.inbox import Inbox
from trustpatrol.common.runtime.subscriptions import (
    SENT,
    BusClosed,
    LivelinessEvent,
    Queryable,
    Reply,
    Sample,
    Subscription,
    Token,
    handoff,
    sent_attachment,
    undeclare,
)
from trustpatrol.common.runtime.zenoh_config import zenoh_config

__all__ = [
    "Bus",
    "BusClosed",
    "Inbox",
    "LivelinessEvent",
    "Queryable",
    "Reply",
    "Sample",
    "Subscription",
    "Token",
]

log = logging.getLogger(__name__)

#: Publishers are cached per key up to this many keys; beyond it ``session.put`` is used.
MAX_CACHED_PUBLISHERS = 1024


class Bus:
    """One Zenoh session of this process, with an asyncio face.

    Open it with ``async with Bus.open(connect=[...], name="r1") as bus:`` (or ``await
    Bus.connect(...)`` and ``await bus.close()`` in ``finally``). All methods must be called from the
    event loop that opened the bus.
    """

    def __init__(self, session: zenoh.Session, loop: asyncio.AbstractEventLoop, name: str = "") -> None:
        self.name = name
        self._session = session
        self._loop = loop
        self._closed = False
        self._close_done = asyncio.Event()
        self._counters = {"published": 0, "received": 0, "dropped": 0, "query_errors": 0, "handler_errors": 0}
        self._publishers: dict[str, Any] = {}
        self._subscriptions: set[Subscription[Any]] = set()
        self._queryables: set[Queryable] = set()
        self._tokens: set[Token] = set()
        self._tasks: set[asyncio.Task[None]] = set()

    @classmethod
    async def connect(
        cls,
        connect: list[str] | None = None,
        listen: list[str] | None = None,
        *,
        mode: str = "client",
        name: str = "",
        config: zenoh.Config | None = None,
    ) -> Bus:
        """Open the session in a thread (opening blocks, a client waits for its router) and wrap it.

        ``config`` overrides the one :func:`zenoh_config` would build. If the opening task is
        cancelled, a session that opens later is closed as soon as it does.
        """
        loop = asyncio.get_running_loop()
        conf = config if config is not None else zenoh_config(connect, listen, mode)
        fut: asyncio.Future[zenoh.Session] = loop.create_future()

        def opener() -> None:  # daemon thread: a client waiting forever must not block exit
            try:
                session = zenoh.open(conf)
            except BaseException as exc:  # handed to the awaiting task
                handoff(loop, _settle, fut, None, exc)
                return
            if not handoff(loop, _settle, fut, session, None):
                session.close()

        threading.Thread(target=opener, name=f"zenoh-open-{name}", daemon=True).start()
        session = await fut
        log.debug("bus %s: session open (%s)", name, mode)
        return cls(session, loop, name)

    @classmethod
    @asynccontextmanager
    async def open(
        cls,
        connect: list[str] | None = None,
        listen: list[str] | None = None,
        *,
        mode: str = "client",
        name: str = "",
        config: zenoh.Config | None = None,
    ) -> AsyncIterator[Bus]:
        """``async with Bus.open(...) as bus``: connect, and close on the way out whatever happens."""
        bus = await cls.connect(connect, listen, mode=mode, name=name, config=config)
        try:
            yield bus
        finally:
            await bus.close()

    async def __aenter__(self) -> Bus:
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def session(self) -> zenoh.Session:
        """The raw session, for what this wrapper does not cover."""
        self._check_open()
        return self._session

    @property
    def counters(self) -> dict[str, int]:
        """A snapshot: published, received, dropped, query_errors (error replies received),
        handler_errors (queryable handlers that raised or failed to reply)."""
        return dict(self._counters)

    def _check_open(self) -> None:
        if self._closed:
            raise BusClosed(f"bus {self.name!r} is closed")

    async def publish(self, key: str, payload: bytes, sent: float | None = None) -> None:
        """Put ``payload`` on ``key``, reliable, congestion control BLOCK (a burst waits, it is not dropped).

        The put runs on the loop: it is a cheap enqueue, and blocks only while the transmission
        queue is full (bounded by Zenoh's ``wait_before_close``, 5 s by default). ``sent`` (the sender's
        sim time now) travels as the sample's attachment (:func:`sent_attachment`): receivers measure
        the delivery lag from it.
        """
        self._check_open()
        attachment = None if sent is None else SENT.pack(sent)
        pub = self._publishers.get(key)
        if pub is None and len(self._publishers) < MAX_CACHED_PUBLISHERS:
            pub = self._session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE
            )
            self._publishers[key] = pub
        if pub is not None:
            pub.put(payload, attachment=attachment)
        else:
            self._session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK, attachment=attachment)
        self._counters["published"] += 1

    def subscribe(self, key_expr: str, *, maxsize: int = 10000, inbox: Inbox | None = None) -> Subscription[Sample]:
        """Subscribe to ``key_expr``: :class:`Sample` items into ``inbox``, or into the subscription's own
        inbox of ``maxsize`` (iterate the result)."""
        self._check_open()
        sub: Subscription[Sample] = Subscription(
            key_expr, self._counters, self._subscriptions.discard, maxsize=maxsize, inbox=inbox
        )
        loop = self._loop

        def on_sample(s: zenoh.Sample) -> None:  # Zenoh thread
            handoff(loop, sub._push, Sample(str(s.key_expr), s.payload.to_bytes(), sent_attachment(s.attachment)))

        sub._zsub = self._session.declare_subscriber(key_expr, Callback(on_sample))
        self._subscriptions.add(sub)
        return sub

    def subscribe_liveliness(
        self, key_expr: str, *, history: bool = True, maxsize: int = 10000, inbox: Inbox | None = None
    ) -> Subscription[LivelinessEvent]:
        """Liveliness events on ``key_expr``; with ``history`` the tokens alive now are reported first.

        Into a shared ``inbox`` the events always fit (``bounded=False``: one per token change, and a lost
        one would hide a robot's death); otherwise into the subscription's own inbox of ``maxsize``.
        """
        self._check_open()
        sub: Subscription[LivelinessEvent] = Subscription(
            key_expr, self._counters, self._subscriptions.discard, maxsize=maxsize, inbox=inbox,
            bounded=inbox is None,
        )
        loop = self._loop

        def on_sample(s: zenoh.Sample) -> None:  # Zenoh thread
            handoff(loop, sub._push, LivelinessEvent(str(s.key_expr), s.kind == zenoh.SampleKind.PUT))

        sub._zsub = self._session.liveliness().declare_subscriber(key_expr, Callback(on_sample), history=history)
        self._subscriptions.add(sub)
        return sub

    def declare_token(self, key: str) -> Token:
        """Declare a liveliness token on ``key``; it disappears on ``undeclare()``, close or crash."""
        self._check_open()
        token = Token(key, self._session.liveliness().declare_token(key), self._tokens.discard)
        self._tokens.add(token)
        return token

    async def query(self, key_expr: str, payload: bytes = b"", *, timeout: float = 2.0) -> list[Reply]:
        """Send a query and collect every reply (ConsolidationMode.NONE: no reply is held back).

        Returns when every matching queryable has finalised the query or after ``timeout``; an empty
        list means nobody answered. Error replies come back as ``Reply(ok=False)``.
        """
        self._check_open()
        loop = self._loop
        done: asyncio.Future[None] = loop.create_future()
        replies: list[Reply] = []

        def add(reply: Reply) -> None:  # on the loop
            if not reply.ok:
                self._counters["query_errors"] += 1
            if not done.done():
                replies.append(reply)

        def on_reply(r: zenoh.Reply) -> None:  # Zenoh thread
            ok = r.ok
            if ok is not None:
                item = Reply(str(ok.key_expr), ok.payload.to_bytes(), True)
            else:
                err = r.err
                item = Reply(None, err.payload.to_bytes() if err is not None else b"", False)
            handoff(loop, add, item)

        def on_done() -> None:  # Zenoh thread, after the last reply
            handoff(loop, _settle, done, None, None)

        self._session.get(
            key_expr,
            Callback(on_reply, on_done),
            consolidation=zenoh.ConsolidationMode.NONE,
            payload=payload,
            timeout=timeout,
        )
        try:
            # Zenoh ends the query itself at `timeout`; the margin only guards a lost finalisation.
            await asyncio.wait_for(asyncio.shield(done), timeout + 1.0)
        except TimeoutError:
            log.warning("bus %s: query %s not finalised by zenoh after %.1f s", self.name, key_expr, timeout)
        return list(replies)

    def queryable(self, key_expr: str, handler: Callable[[str, bytes], Awaitable[bytes | None]]) -> Queryable:
        """Serve queries on ``key_expr`` with ``await handler(query_key, payload)``, run on the loop.

        The returned bytes are the reply (on the queryable's key, or the query's key if the
        queryable's is a wildcard); ``None`` sends no reply. The query is finalised right after, so
        the requester does not wait for its timeout. A handler that raises is logged and counted
        and the requester gets an error reply; the queryable keeps serving.
        """
        self._check_open()
        qable = Queryable(key_expr, handler, self._counters, self._spawn, self._queryables.discard)
        loop = self._loop

        def on_query(q: zenoh.Query) -> None:  # Zenoh thread
            if not handoff(loop, qable._on_query, q):
                q.drop()

        qable._zq = self._session.declare_queryable(key_expr, Callback(on_query))
        self._queryables.add(qable)
        return qable

    def _spawn(self, coro: Coroutine[Any, Any, None], name: str) -> bool:
        """Run a handler task owned by the bus (cancelled and awaited by close); False once closed."""
        if self._closed:
            coro.close()
            return False
        task = self._loop.create_task(coro, name=name)
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)
        return True

    async def wait_for_subscribers(self, key: str, timeout: float = 5.0) -> bool:
        """Wait until some subscriber matches ``key`` (publisher matching status); False on timeout."""
        self._check_open()
        pub = self._session.declare_publisher(key)
        try:
            return await self._wait_matching(pub, timeout)
        finally:
            undeclare(pub, f"probe publisher {key!r}")

    async def wait_for_queryables(self, key_expr: str, timeout: float = 5.0) -> bool:
        """Wait until some queryable matches ``key_expr`` (querier matching status); False on timeout."""
        self._check_open()
        querier = self._session.declare_querier(key_expr)
        try:
            return await self._wait_matching(querier, timeout)
        finally:
            undeclare(querier, f"probe querier {key_expr!r}")

    async def _wait_matching(self, entity: Any, timeout: float) -> bool:
        loop = self._loop
        matched = asyncio.Event()

        def on_status(status: Any) -> None:  # Zenoh thread
            if status.matching:
                handoff(loop, matched.set)

        listener = entity.declare_matching_listener(Callback(on_status))
        try:
            if _matching_now(entity):
                return True
            try:
                await asyncio.wait_for(matched.wait(), timeout)
            except TimeoutError:
                return False
            return True
        finally:
            undeclare(listener, "matching listener")

    async def close(self) -> None:
        """Undeclare everything and close the session (idempotent; concurrent callers all wait)."""
        if self._closed:
            await self._close_done.wait()
            return
        self._closed = True
        try:
            for sub in list(self._subscriptions):
                sub.close()
            for qable in list(self._queryables):
                qable.close()
            tasks = list(self._tasks)
            for task in tasks:
                task.cancel()
            if tasks:
                await asyncio.gather(*tasks, return_exceptions=True)
            for token in list(self._tokens):
                token.undeclare()
            for key, pub in self._publishers.items():
                undeclare(pub, f"publisher {key!r}")
            self._publishers.clear()
        finally:
            try:
                await asyncio.shield(asyncio.to_thread(self._session.close))
            except Exception:
                log.exception("bus %s: closing the session failed", self.name)
            finally:
                self._close_done.set()
                log.debug("bus %s: closed %s", self.name, self._counters)


def _settle(fut: asyncio.Future[Any], result: Any, exc: BaseException | None) -> None:
    """Resolve ``fut`` on the loop; a session delivered to an abandoned future is closed."""
    if fut.done():
        if isinstance(result, zenoh.Session):
            result.close()
        return
    if exc is not None:
        fut.set_exception(exc)
    else:
        fut.set_result(result)


def _matching_now(entity: Any) -> bool:
    status = entity.matching_status
    return bool(status if isinstance(status, bool) else status.matching)
