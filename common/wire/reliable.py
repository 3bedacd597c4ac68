"""Acknowledged delivery, pure: retransmission bookkeeping for senders, de-duplication for receivers.

The paper pairs every message with an acknowledgement. A sender keeps each reliable message until its
receiver acknowledges it (an ``Ack`` naming the original sender and sequence number) and sends it again
after a timeout that doubles on every try, up to a cap and a bounded number of tries. A receiver
processes each (sender, seq) once and acknowledges every copy, so a lost acknowledgement only costs a
duplicate that is recognised and dropped. All times are sim seconds, handed in by the caller.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

from trustpatrol.common.wire.contract import Send

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class RetryPolicy:
    """When to send an unacknowledged message again (sim seconds)."""

    first_timeout: float = 2.0
    backoff: float = 2.0
    max_timeout: float = 20.0
    max_attempts: int = 40

    @classmethod
    def for_time_scale(cls, time_scale: float, wall_first_timeout: float = 0.25) -> RetryPolicy:
        """A policy for processes on a wall clock running ``time_scale`` sim seconds per second.

        Sim-second timeouts shrink in wall time as the scale grows; below ``wall_first_timeout`` wall
        seconds a loaded machine answers late and every message would be sent twice.
        """
        default = cls()
        first = max(default.first_timeout, wall_first_timeout * time_scale)
        return cls(first_timeout=first, max_timeout=max(default.max_timeout, 8 * first))

    def lasting(self, span_s: float) -> RetryPolicy:
        """This policy with enough attempts that a message is retried for at least ``span_s`` sim seconds.

        A robot uses its run's duration: it never gives up on a report while the run lasts (an authority
        restart, a partition), and its final flush bounds the retries after the end.
        """
        total, attempts = 0.0, 0
        while total < span_s:
            attempts += 1
            total += self.timeout(attempts)
        return replace(self, max_attempts=max(self.max_attempts, attempts + 1))

    def timeout(self, attempt: int) -> float:
        """Wait after the ``attempt``-th transmission (1-based) before the next one."""
        return min(self.first_timeout * self.backoff ** (attempt - 1), self.max_timeout)


@dataclass(slots=True)
class _Pending:
    action: Send
    attempts: int
    due: float


@dataclass
class ReliableSender:
    """Outstanding reliable messages of one sender, keyed by (receiver, seq)."""

    policy: RetryPolicy = field(default_factory=RetryPolicy)
    retransmissions: int = 0
    given_up: int = 0
    cancelled: int = 0
    _pending: dict[tuple[str, int], _Pending] = field(default_factory=dict)

    def track(self, action: Send, now: float, receiver: str | None = None) -> Send:
        """Remember ``action`` (being sent now) until ``receiver`` acknowledges it.

        ``receiver`` defaults to the action's own receiver; a broadcast (a visit report, which the
        authority acknowledges) must name the one whose acknowledgement counts.
        """
        receiver = receiver or action.to
        if receiver is None:
            raise ValueError("a reliable message needs a named receiver")
        key = (receiver, action.msg.seq)
        self._pending[key] = _Pending(action, 1, now + self.policy.timeout(1))
        return action

    def acknowledge(self, receiver: str, seq: int) -> bool:
        """Forget the message ``seq`` sent to ``receiver``; False if it was not outstanding."""
        return self._pending.pop((receiver, seq), None) is not None

    def next_deadline(self) -> float | None:
        return min((p.due for p in self._pending.values()), default=None)

    def due(self, now: float) -> list[Send]:
        """The messages to send again at ``now``; drops (and counts) those out of attempts."""
        out: list[Send] = []
        for key, pending in list(self._pending.items()):
            if pending.due > now:
                continue
            if pending.attempts >= self.policy.max_attempts:
                del self._pending[key]
                self.given_up += 1
                log.warning("gave up on %s seq %d to %s after %d tries",
                            type(pending.action.msg).__name__, key[1], key[0], pending.attempts)
                continue
            pending.attempts += 1
            pending.due = now + self.policy.timeout(pending.attempts)
            self.retransmissions += 1
            out.append(pending.action)
        return out

    @property
    def outstanding(self) -> int:
        return len(self._pending)

    def cancel(self, receiver: str) -> int:
        """Forget every message outstanding to ``receiver`` (gone for good); returns how many (also in ``cancelled``)."""
        keys = [key for key in self._pending if key[0] == receiver]
        for key in keys:
            del self._pending[key]
        self.cancelled += len(keys)
        return len(keys)

    def outstanding_to(self, receiver: str) -> int:
        return sum(1 for to, _ in self._pending if to == receiver)

    def pending_actions(self) -> list[Send]:
        """Every unacknowledged message, oldest first (for persistence and shutdown flushes)."""
        return [p.action for p in sorted(self._pending.values(), key=lambda p: p.action.msg.seq)]


class Deduplicator:
    """Remembers which (sender, seq) pairs were processed; compact for in-order streams."""

    def __init__(self) -> None:
        self._floor: dict[str, int] = {}  # every seq <= floor was seen
        self._above: dict[str, set[int]] = {}
        self.duplicates = 0

    def first_time(self, sender: str, seq: int) -> bool:
        """True the first time (sender, seq) is offered, False (and counted) for every repeat."""
        floor = self._floor.get(sender, -1)
        above = self._above.setdefault(sender, set())
        if seq <= floor or seq in above:
            self.duplicates += 1
            return False
        above.add(seq)
        while floor + 1 in above:
            floor += 1
            above.discard(floor)
        self._floor[sender] = floor
        return True

    def seen(self, sender: str, seq: int) -> bool:
        return seq <= self._floor.get(sender, -1) or seq in self._above.get(sender, ())

    def state(self) -> dict[str, tuple[int, list[int]]]:
        """A plain snapshot (for durable storage)."""
        return {s: (self._floor.get(s, -1), sorted(self._above.get(s, ()))) for s in
                set(self._floor) | set(self._above)}

    @classmethod
    def from_state(cls, state: dict[str, tuple[int, list[int]]]) -> Deduplicator:
        dedup = cls()
        for sender, (floor, above) in state.items():
            dedup._floor[sender] = floor
            dedup._above[sender] = set(above)
        return dedup
