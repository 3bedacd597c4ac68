"""The bounded inbox: the one queue between a process's inputs and its core (runs on the event loop).

Every subscription of a process hands its samples straight into one :class:`Inbox` (from Zenoh's
threads via ``loop.call_soon_threadsafe``, see ``bus.py``); so do the answers to the core's asks, the
liveliness events and the stop request. There is no other queue between the network and the core.

A publication that finds ``maxsize`` items waiting is dropped and counted in :attr:`Inbox.dropped`
(a process reports it as ``inbox_dropped`` in its bus counters): the network's rate is set by the
other processes, so it is the input that must be bounded. Inputs whose number their source bounds
are put with ``bounded=False`` and always fit: a liveliness event (one per token change; losing one
would lose a robot), an ask's answer (one per ask the core made), the stop request.

A subscription that is not given a shared inbox gets one of its own (``Bus.subscribe``): tests and
tools iterate it.
"""

from __future__ import annotations

import asyncio
from collections import deque
from typing import Any

__all__ = ["BusClosed", "Inbox"]


class BusClosed(RuntimeError):
    """The bus (or one of its entities: a subscription, an inbox) was used after ``close()``."""


class Inbox:
    """A FIFO with a bound on the items put with ``bounded=True``; its consumer awaits :meth:`get`.

    Args:
        maxsize: how many items may wait before a bounded put is dropped (>= 1).

    Raises:
        ValueError: ``maxsize`` below 1.
    """

    def __init__(self, maxsize: int) -> None:
        if maxsize < 1:
            raise ValueError(f"common/runtime/inbox.py: maxsize must be >= 1, got {maxsize}")
        self.maxsize = maxsize
        self.accepted = 0
        self.dropped = 0
        self.high_water = 0  # the most items that waited at once
        self._items: deque[Any] = deque()
        self._waiters: list[asyncio.Future[None]] = []
        self._closed = False

    def __len__(self) -> int:
        return len(self._items)

    @property
    def closed(self) -> bool:
        return self._closed

    def push(self, item: Any, *, bounded: bool = True) -> bool:
        """Append ``item``; False (counted in :attr:`dropped`) if it is bounded and ``maxsize`` items wait.

        After :meth:`close` every item is discarded (False, not counted).
        """
        if self._closed:
            return False
        if bounded and len(self._items) >= self.maxsize:
            self.dropped += 1
            return False
        self._items.append(item)
        self.accepted += 1
        if len(self._items) > self.high_water:
            self.high_water = len(self._items)
        for waiter in self._waiters:
            if not waiter.done():
                waiter.set_result(None)
                break
        return True

    async def get(self, timeout: float | None = None) -> Any:
        """The oldest item, waiting at most ``timeout`` seconds (None: forever).

        Raises:
            TimeoutError: nothing arrived in time (at once for a ``timeout`` <= 0 and an empty inbox).
            BusClosed: the inbox is closed.
        """
        if self._items:
            return self._items.popleft()
        if self._closed:
            raise BusClosed("inbox is closed")
        if timeout is not None and timeout <= 0:
            raise TimeoutError
        loop = asyncio.get_running_loop()
        expired = False
        waiter: asyncio.Future[None] | None = None

        def time_up() -> None:
            nonlocal expired
            expired = True
            if waiter is not None and not waiter.done():
                waiter.set_result(None)

        timer = loop.call_later(timeout, time_up) if timeout is not None else None
        try:
            while True:
                waiter = loop.create_future()
                self._waiters.append(waiter)
                try:
                    await waiter
                finally:
                    self._waiters.remove(waiter)
                if self._items:
                    return self._items.popleft()
                if self._closed:
                    raise BusClosed("inbox is closed")
                if expired:
                    raise TimeoutError
        finally:
            if timer is not None:
                timer.cancel()

    def close(self) -> None:
        """Discard what is queued and end every waiting :meth:`get` with ``BusClosed`` (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._items.clear()
        for waiter in self._waiters:
            if not waiter.done():
                waiter.set_result(None)
