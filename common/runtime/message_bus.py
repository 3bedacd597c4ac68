"""Typed messages over :class:`common.runtime.bus.Bus`: encode on send, decode (on the loop) on receive.

A receiver never lets a bad publication reach the protocol: bytes that do not decode, a key outside
the scheme, a message of a type the key's channel does not carry (a Pose on a visit key, say: the
channel table, ``common/wire/channels.py``, says which types each channel carries), and a
message whose ``sender`` differs from the sender named by its key are counted in
``malformed[reason]``, logged once per reason at warning level, and skipped. The sender check is
what makes the per-sender key prefixes meaningful: with access control a robot can only publish
under its own prefix, and with this check it cannot speak in another robot's name inside it.
"""

from __future__ import annotations

import asyncio
import logging
from collections import Counter
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

import zenoh

from trustpatrol.common.wire import channels, keys
from trustpatrol.common.runtime.bus import Bus, BusClosed, Subscription
from trustpatrol.common.wire.loss import LossModel
from trustpatrol.common.wire.messages import AnyMessage, MessageDecodeError, decode, encode

log = logging.getLogger(__name__)

SENDER_MISMATCH = "sender mismatch"
BAD_KEY = "bad key"
WRONG_TYPE = "wrong type for key"


class MessageSubscription:
    """Async iterator of ``(key, message)``; malformed publications are counted and skipped."""

    def __init__(self, owner: MessageBus, sub: Subscription[Any]) -> None:
        self._owner = owner
        self._sub = sub

    @property
    def key_expr(self) -> str:
        return self._sub.key_expr

    @property
    def dropped(self) -> int:
        """Publications lost to a full queue (before decoding)."""
        return self._sub.dropped

    @property
    def seen(self) -> int:
        """Publications that reached the subscription (valid, malformed or dropped)."""
        return self._sub.seen

    async def wait_seen(self, count: int, timeout: float | None = None) -> None:
        """Wait until :attr:`seen` reaches ``count`` (see :meth:`Subscription.wait_seen`)."""
        await self._sub.wait_seen(count, timeout)

    def __aiter__(self) -> MessageSubscription:
        return self

    async def __anext__(self) -> tuple[str, AnyMessage]:
        while True:
            sample = await self._sub.__anext__()
            msg = self._owner.accept(sample.key, sample.payload)
            if msg is not None:
                return sample.key, msg

    async def next(self, timeout: float | None = None) -> tuple[str, AnyMessage]:
        """Next valid message, waiting at most ``timeout`` seconds in all.

        Raises:
            TimeoutError: no valid message in time.
            BusClosed: the subscription is closed.
        """
        try:
            return await asyncio.wait_for(self.__anext__(), timeout)
        except StopAsyncIteration:
            raise BusClosed(f"subscription {self.key_expr!r} is closed") from None

    def close(self) -> None:
        """Undeclare the subscriber and end the iteration (idempotent)."""
        self._sub.close()


class MessageBus:
    """A :class:`Bus` that speaks :mod:`common.wire.messages`."""

    def __init__(self, bus: Bus, *, loss: LossModel | None = None) -> None:
        self.bus = bus
        self.loss = loss  # injected message loss (common/wire/loss.py): publications only, never queries
        self._published = 0
        self._received = 0
        self._malformed: Counter[str] = Counter()
        self._warned: set[str] = set()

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
        loss: LossModel | None = None,
    ) -> AsyncIterator[MessageBus]:
        """``async with MessageBus.open(...) as mbus``: a new Bus, closed on the way out."""
        async with Bus.open(connect, listen, mode=mode, name=name, config=config) as bus:
            yield cls(bus, loss=loss)

    async def send(self, key: str, msg: Any, sent: float | None = None) -> None:
        """Encode ``msg`` and publish it on ``key`` (``sent``: the sim time now, for the receivers' lag).

        Raises:
            ValueError: ``key`` is outside the scheme or names another sender than ``msg.sender``
                (a programming error: receivers would reject it).
        """
        info = keys.parse(key)
        if info.sender != msg.sender:
            raise ValueError(
                f"common/runtime/message_bus.py: key {key!r} is for sender {info.sender!r}, message is from {msg.sender!r}"
            )
        if self.loss is not None and self.loss.drop(msg):
            return  # injected loss: counted in the loss model, never published
        await self.bus.publish(key, encode(msg), sent)
        self._published += 1

    def subscribe(self, key_expr: str, *, maxsize: int = 10000) -> MessageSubscription:
        """Subscribe to ``key_expr``; iterate for decoded ``(key, message)`` pairs."""
        return MessageSubscription(self, self.bus.subscribe(key_expr, maxsize=maxsize))

    def accept(self, key: str, payload: bytes) -> AnyMessage | None:
        """Decode one publication on the loop; None (counted, logged once per reason) if malformed."""
        try:
            info = keys.parse(key)
        except ValueError as exc:
            self.reject(BAD_KEY, key, str(exc))
            return None
        try:
            msg = decode(payload)
        except MessageDecodeError as exc:
            self.reject(exc.reason, key, str(exc))
            return None
        if msg.sender != info.sender:
            self.reject(SENDER_MISMATCH, key, f"message sender {msg.sender!r}, key sender {info.sender!r}")
            return None
        allowed = channels.types_for_kind(info.kind)
        if allowed is not None and not isinstance(msg, allowed):
            self.reject(WRONG_TYPE, key, f"a {type(msg).__name__} on a {info.kind!r} key")
            return None
        self._received += 1
        return msg

    def reject(self, reason: str, key: str, detail: str) -> None:
        """Count one malformed input on ``key`` under ``reason``; the first of each reason is logged."""
        self._malformed[reason] += 1
        if reason not in self._warned:
            self._warned.add(reason)
            log.warning(
                "bus %s: malformed message on %s: %s (%s); further ones are only counted",
                self.bus.name,
                key,
                reason,
                detail,
            )

    @property
    def counters(self) -> dict[str, Any]:
        """A snapshot: published, received (valid messages), malformed (total), malformed_by_reason,
        the underlying bus's dropped count, and the injected drops (all, and of them acknowledgements)."""
        return {
            "published": self._published,
            "received": self._received,
            "malformed": sum(self._malformed.values()),
            "malformed_by_reason": dict(self._malformed),
            "dropped": self.bus.counters["dropped"],
            "injected_drops": self.loss.dropped if self.loss is not None else 0,
            "injected_drops_ack": self.loss.dropped_ack if self.loss is not None else 0,
        }

    async def close(self) -> None:
        """Close the underlying bus (idempotent)."""
        await self.bus.close()
