"""The contract between the pure protocol cores and the drivers that run them.

A core (a robot, the authority) is a plain object driven by three calls, each given the sim time ``now``:

- ``on_message(msg, now)``: a decoded message arrived for it;
- ``on_timer(now)``: the time it asked for with ``next_deadline()`` has come;
- ``next_deadline()``: the earliest sim time at which it wants ``on_timer`` (None: no timer).

Each call returns a list of actions: ``Send`` (publish a message on a channel, to one receiver or to
all), ``Ask`` (a request/response the driver carries out; the answer comes back through
``on_message``) or ``Reply`` (the authority's answer to an ask it had deferred). The cores never see
key expressions, sockets, event loops or clocks: the Zenoh shell maps channels to keys (``keys.py``),
the in-process driver delivers them in memory. Both validate against the channel table (``channels.py``):
a ``Send`` names a channel of it, a receiver exactly when the channel is directed and then one of a role
the channel may be addressed to; an ``Ask`` names one of its asks.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final, Protocol, TypeVar, final

import msgspec

from trustpatrol.common.wire import channels


#: (channel, receiver) pairs a Send was built with and found valid (the check depends on nothing else)
_VALID_SENDS: Final[set[tuple[str, str | None]]] = set()


@final
class Send:
    """Publish ``msg`` on ``channel``; ``to`` names the receiver of a directed channel. Immutable.

    A plain class (``docs/compiled.md``): a run builds one per visit and ack. Compiled, it is built without the
    interpreter and its fields are read directly (a msgspec Struct's are looked up by name, about 190 instructions
    a read); pure, it is built in 0.19 us (a frozen Struct with the same check: 0.16).
    """

    __slots__ = ("channel", "msg", "to")
    channel: Final[str]
    msg: Final[Any]
    to: Final[str | None]

    def __init__(self, channel: str, msg: Any, to: str | None = None) -> None:
        self.channel = channel
        self.msg = msg
        self.to = to
        if (channel, to) not in _VALID_SENDS:  # checked once per pair: the check depends on nothing else
            _check_send(channel, to)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Send):
            return NotImplemented
        return self.channel == other.channel and self.msg == other.msg and self.to == other.to

    def __hash__(self) -> int:
        return hash((self.channel, self.msg, self.to))

    def __repr__(self) -> str:
        return f"Send(channel={self.channel!r}, msg={self.msg!r}, to={self.to!r})"


def _check_send(channel: str, to: str | None) -> None:
    """Raise ValueError unless the channel table allows a Send on ``channel`` to ``to``; remember it if so."""
    chan = channels.CHANNELS.get(channel)
    if chan is None:
        raise ValueError(f"unknown channel {channel!r}")
    if not chan.directed:
        if to is not None:
            raise ValueError(f"channel {channel!r} is a broadcast, got receiver {to!r}")
    elif not to:
        raise ValueError(f"channel {channel!r} needs a receiver")
    elif channels.role_of(to) not in chan.addressed_to:
        raise ValueError(f"channel {channel!r} is never addressed to {to!r}")
    _VALID_SENDS.add((channel, to))


@dataclass(frozen=True, slots=True)
class Ask:
    """Ask the authority's ``target`` queryable (a run-scoped ask); the answer is fed back with ``on_message``."""

    target: str
    msg: Any

    def __post_init__(self) -> None:
        if self.target not in channels.RUN_ASKS:
            raise ValueError(f"unknown ask target {self.target!r}")


@dataclass(frozen=True, slots=True)
class Reply:
    """The answer ``msg`` to the ask ``(to, of_seq)`` that the core's ``on_ask`` had deferred (:data:`DEFERRED`)."""

    to: str
    of_seq: int
    msg: Any


class Deferred:
    """The type of :data:`DEFERRED`."""

    __slots__ = ()

    def __repr__(self) -> str:
        return "DEFERRED"


#: What ``on_ask`` returns for an ask it answers later, with a :class:`Reply` among the actions of a later call.
DEFERRED: Final = Deferred()

Action = Send | Ask | Reply


def earliest(a: float | None, b: float | None) -> float | None:
    """The earlier of two deadlines, None meaning "no deadline" (a core's ``next_deadline`` from its parts)."""
    return a if b is None or (a is not None and a <= b) else b


class Core(Protocol):
    """What every protocol core offers its driver."""

    @property
    def node_id(self) -> str: ...

    def on_message(self, msg: Any, now: float) -> list[Action]: ...

    def on_timer(self, now: float) -> list[Action]: ...

    def next_deadline(self) -> float | None: ...


M = TypeVar("M", bound=msgspec.Struct)


class Stamper:
    """Gives one sender's messages their ``sender`` and a per-sender sequence number."""

    def __init__(self, sender: str, first_seq: int = 0) -> None:
        self.sender = sender
        self._next = first_seq

    @property
    def next_seq(self) -> int:
        return self._next

    def make(self, cls: type[M], t: float, **fields: Any) -> M:
        """Build a ``cls`` message stamped with this sender, the next sequence number and sim time ``t``."""
        msg = cls(sender=self.sender, seq=self._next, t=t, **fields)
        self._next += 1
        return msg

    def take(self) -> int:
        """The next sequence number, used up (a hot path builds its message itself: ``make``'s keywords cost ~0.5 us)."""
        seq = self._next
        self._next = seq + 1
        return seq

    def skip(self, count: int = 1) -> None:
        """Use up ``count`` sequence numbers without building messages (samples no one receives)."""
        self._next += count
