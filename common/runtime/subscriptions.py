"""The entities of :mod:`common.runtime.bus`: received items, subscriptions, queryables, tokens.

Everything here runs on the event loop except :func:`handoff`, which Zenoh callback threads call to
move an item onto the loop (see :mod:`common.runtime.bus` for the shutdown rules of that handoff).
A subscription hands its items into an :class:`~common.runtime.inbox.Inbox`: its own, or the one inbox
its process shares between all its subscriptions (``common/runtime/core_shell.py``).
"""

from __future__ import annotations

import asyncio
import logging
import math
import struct
from collections.abc import Awaitable, Callable, Coroutine
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import zenoh

from trustpatrol.common.runtime.inbox import BusClosed, Inbox

__all__ = ["SENT", "BusClosed", "LivelinessEvent", "Queryable", "Reply", "Sample", "Subscription", "Token", "handoff",
           "sent_attachment", "undeclare"]

log = logging.getLogger(__name__)

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Sample:
    """A received publication; ``sent``: its sender's sim time when it published it (None: not stated)."""

    key: str
    payload: bytes
    sent: float | None = None


#: A sample's attachment: its sender's sim time at the put (little-endian float64).
SENT = struct.Struct("<d")


def sent_attachment(attachment: Any) -> float | None:
    """The send time in a sample's attachment (a Zenoh ``ZBytes`` or bytes); None when absent or not one."""
    if attachment is None:
        return None
    raw = attachment if isinstance(attachment, bytes) else attachment.to_bytes()
    if len(raw) != SENT.size:
        return None
    sent = SENT.unpack(raw)[0]
    return sent if math.isfinite(sent) else None


@dataclass(frozen=True, slots=True)
class LivelinessEvent:
    """A liveliness token appeared (``alive``) or disappeared (not ``alive``)."""

    key: str
    alive: bool


@dataclass(frozen=True, slots=True)
class Reply:
    """One reply to a query; an error reply has ``ok=False``, ``key=None`` and the error payload."""

    key: str | None
    payload: bytes
    ok: bool


def handoff(loop: asyncio.AbstractEventLoop, fn: Callable[..., object], *args: object) -> bool:
    """Schedule ``fn(*args)`` on ``loop`` from any thread; False if the loop is closed."""
    try:
        loop.call_soon_threadsafe(fn, *args)
    except RuntimeError:  # loop closed: the process is shutting down, drop the item
        return False
    return True


def undeclare(entity: Any, what: str) -> None:
    """Undeclare a Zenoh entity; one already undeclared (or whose session is gone) is ignored."""
    try:
        entity.undeclare()
    except Exception as exc:  # already undeclared, or session gone: nothing left to release
        log.debug("undeclare %s: %s", what, exc)


class Subscription(Generic[T]):
    """A Zenoh subscriber whose items (``Sample`` or ``LivelinessEvent``) go into a bounded inbox.

    Without ``inbox`` the subscription has its own of ``maxsize`` items and is an async iterator over
    it; after :meth:`close` the iteration ends (items still queued are discarded). With a shared
    ``inbox`` its items go there instead (the process's one inbox, bounded by it) and the inbox's
    consumer reads them: the subscription itself is then not iterable. Either way an item that does not
    fit is dropped and counted in :attr:`dropped`; with ``bounded=False`` every item fits (see ``inbox.py``).
    """

    def __init__(
        self,
        key_expr: str,
        counters: dict[str, int],
        on_close: Callable[[Any], None],
        *,
        maxsize: int = 10000,
        inbox: Inbox | None = None,
        bounded: bool = True,
    ) -> None:
        self.key_expr = key_expr
        self.received = 0
        self.dropped = 0
        self._own = inbox is None
        self._inbox = Inbox(maxsize) if inbox is None else inbox
        self._bounded = bounded
        self._counters = counters
        self._on_close = on_close
        self._zsub: Any = None
        self._closed = False
        self._waiters: list[tuple[int, asyncio.Future[None]]] = []

    @property
    def maxsize(self) -> int:
        return self._inbox.maxsize

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def seen(self) -> int:
        """Items that reached this subscription: queued (``received``) plus ``dropped``."""
        return self.received + self.dropped

    def _push(self, item: T) -> None:  # on the loop
        if self._closed or self._inbox.closed:
            return
        if self._inbox.push(item, bounded=self._bounded):
            self.received += 1
            self._counters["received"] += 1
        else:
            self.dropped += 1
            self._counters["dropped"] += 1
        if self._waiters:
            self._wake()

    def _wake(self) -> None:
        seen = self.seen
        pending = []
        for count, fut in self._waiters:
            if fut.done():
                continue
            if seen >= count:
                fut.set_result(None)
            else:
                pending.append((count, fut))
        self._waiters = pending

    async def wait_seen(self, count: int, timeout: float | None = None) -> None:
        """Wait until :attr:`seen` reaches ``count`` (for diagnostics and tests of overflow).

        Raises:
            TimeoutError: not reached in time.
            BusClosed: the subscription was closed first.
        """
        if self.seen >= count:
            return
        self._check_open()
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        self._waiters.append((count, fut))
        await asyncio.wait_for(fut, timeout)

    def _check_open(self) -> None:
        if self._closed:
            raise BusClosed(f"subscription {self.key_expr!r} is closed")

    def __aiter__(self) -> Subscription[T]:
        if not self._own:
            raise TypeError(f"subscription {self.key_expr!r} feeds a shared inbox: read the inbox")
        return self

    async def __anext__(self) -> T:
        if self._closed:
            raise StopAsyncIteration
        try:
            return await self._inbox.get()
        except BusClosed:
            raise StopAsyncIteration from None

    async def next(self, timeout: float | None = None) -> T:
        """Next item, waiting at most ``timeout`` seconds.

        Raises:
            TimeoutError: nothing arrived in time.
            BusClosed: the subscription is closed.
        """
        self.__aiter__()
        try:
            return await self._inbox.get(timeout)
        except BusClosed:
            raise BusClosed(f"subscription {self.key_expr!r} is closed") from None

    def close(self) -> None:
        """Undeclare the subscriber and end the iteration (idempotent); a shared inbox stays open."""
        if self._closed:
            return
        self._closed = True
        if self._zsub is not None:
            undeclare(self._zsub, f"subscriber {self.key_expr!r}")
            self._zsub = None
        if self._own:
            self._inbox.close()
        for _, fut in self._waiters:
            if not fut.done():
                fut.set_exception(BusClosed(f"subscription {self.key_expr!r} is closed"))
        self._waiters = []
        self._on_close(self)


class Queryable:
    """A Zenoh queryable whose handler runs on the event loop; see :meth:`Bus.queryable`."""

    def __init__(
        self,
        key_expr: str,
        handler: Callable[[str, bytes], Awaitable[bytes | None]],
        counters: dict[str, int],
        spawn: Callable[[Coroutine[Any, Any, None], str], bool],
        on_close: Callable[[Any], None],
    ) -> None:
        self.key_expr = key_expr
        self.handled = 0
        self.errors = 0
        self._counters = counters
        self._spawn = spawn
        self._on_close = on_close
        self._handler = handler
        self._reply_key = key_expr if not _is_wild(key_expr) else None
        self._zq: Any = None
        self._closed = False

    @property
    def closed(self) -> bool:
        return self._closed

    def _on_query(self, query: zenoh.Query) -> None:  # on the loop
        if self._closed:
            query.drop()
            return
        if not self._spawn(self._serve(query), f"queryable {self.key_expr}"):
            query.drop()  # the bus is closing

    async def _serve(self, query: zenoh.Query) -> None:
        try:
            key = str(query.key_expr)
            payload = query.payload.to_bytes() if query.payload is not None else b""
            try:
                result = await self._handler(key, payload)
                if result is not None and not isinstance(result, (bytes, bytearray, memoryview)):
                    raise TypeError(f"handler returned {type(result).__name__}, expected bytes or None")
            except Exception as exc:
                self.errors += 1
                self._counters["handler_errors"] += 1
                log.exception("queryable %s: handler failed on %s", self.key_expr, key)
                self._reply(query.reply_err, f"handler error: {type(exc).__name__}".encode())
                return
            self.handled += 1
            if result is not None:
                reply_key = self._reply_key or key
                self._reply(lambda data: query.reply(reply_key, data), bytes(result))
        finally:
            query.drop()  # finalise now, or the requester waits for its timeout

    def _reply(self, send: Callable[[bytes], object], data: bytes) -> None:
        try:
            send(data)
        except Exception:  # e.g. wildcard reply key, session closing
            self._counters["handler_errors"] += 1
            log.exception("queryable %s: reply failed", self.key_expr)

    def close(self) -> None:
        """Undeclare the queryable (idempotent); queries already handed to the loop are still answered."""
        if self._closed:
            return
        self._closed = True
        if self._zq is not None:
            undeclare(self._zq, f"queryable {self.key_expr!r}")
            self._zq = None
        self._on_close(self)


class Token:
    """A declared liveliness token; :meth:`undeclare` is idempotent and runs on ``Bus.close``."""

    def __init__(self, key: str, ztoken: Any, on_close: Callable[[Any], None]) -> None:
        self.key = key
        self._on_close = on_close
        self._ztoken: Any = ztoken

    def undeclare(self) -> None:
        if self._ztoken is not None:
            undeclare(self._ztoken, f"token {self.key!r}")
            self._ztoken = None
            self._on_close(self)


def _is_wild(key_expr: str) -> bool:
    return "*" in key_expr
