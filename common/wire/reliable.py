"""Acknowledged delivery, pure: retransmission bookkeeping for senders, de-duplication for receivers.

The paper pairs every message with an acknowledgement. A sender keeps each reliable message until its
receiver acknowledges it (an ``Ack`` naming the original sender and sequence number) and sends it again
when its timer runs out, up to a bounded number of tries. The timer comes from the round trip measured
per receiver (``rto.py``, RFC 6298: smoothed RTT plus four deviations, Karn's rule, back-off with a
cap), starting from the policy's first timeout until a sample exists. A resent broadcast goes to the
receiver that has not acknowledged it, on the directed channel the channel table names for it
(``channels.py``), not to every subscriber again. A receiver processes each (sender, seq) once and
acknowledges every copy, so a lost acknowledgement only costs a duplicate that is recognised and
dropped. All times are sim seconds, handed in by the caller.

A message with a deadline (a node move: it takes effect at its stamp plus ``robots.task_apply_delay_s``,
10 sim s) is resent every two smoothed round trips, but at least :data:`DEADLINE_COPIES` (5) times before its
deadline (every fifth of its time to it), when that is sooner than the timeout with its four deviations and its floor
(0.1 wall s, 10 sim s at 100x; before a sample, the first timeout: 25 sim s; a lost move always came
after its effective time), and not backed off until its deadline has passed, then as any other. Under
load the round trip grows: two of them came to the whole 10 s, one copy was all a move had before its
deadline, and at 30 % loss 6 of 10 lossy load-experiment runs had a late move; with three copies a move
was still lost on all of them 1 time in 37 (0.3^3), with five 1 in 410. Moves are few, so the extra copies
are too.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Final

import msgspec

from trustpatrol.common.wire import channels
from trustpatrol.common.wire.contract import Send
from trustpatrol.common.wire.rto import RtoEstimator

log = logging.getLogger(__name__)

#: A message with a deadline is sent at least this many times before it (the first send included).
DEADLINE_COPIES: Final = 5
#: The resend channel of each reliable broadcast (channels.CHANNELS', looked up once per message)
_RESEND: Final = {name: c.resend for name, c in channels.CHANNELS.items() if c.resend}
_NEVER: Final = float("-inf")  # the deadline of a message without one


@dataclass(frozen=True, slots=True)
class RetryPolicy:
    """When to send an unacknowledged message again (sim seconds).

    Attributes:
        first_timeout: the timeout towards a receiver before its round trip was measured.
        backoff: the factor a message's timeout grows by each time it runs out.
        max_timeout: the cap of every timeout.
        max_attempts: transmissions of one message (the first included) before giving up.
        min_timeout: the floor of a timeout computed from round-trip samples.
        granularity: the clock granularity G of RFC 6298.
    """

    first_timeout: float = 2.0
    backoff: float = 2.0
    max_timeout: float = 20.0
    max_attempts: int = 40
    min_timeout: float = 1.0
    granularity: float = 0.01

    @classmethod
    def for_time_scale(cls, time_scale: float, wall_first_timeout: float = 0.25,
                       wall_min_timeout: float = 0.1, wall_granularity: float = 0.001) -> RetryPolicy:
        """A policy for processes on a wall clock running ``time_scale`` sim seconds per second.

        Sim-second timeouts shrink in wall time as the scale grows: before the first round-trip sample
        a loaded machine answers late, so the first timeout stays at ``wall_first_timeout`` wall seconds;
        after it the measured round trip decides, but never below ``wall_min_timeout`` wall seconds (a run
        at 100x must not resend after a few milliseconds of scheduling delay).
        """
        default = cls()
        first = max(default.first_timeout, wall_first_timeout * time_scale)
        return cls(first_timeout=first, max_timeout=max(default.max_timeout, 8 * first),
                   min_timeout=max(default.min_timeout, wall_min_timeout * time_scale),
                   granularity=max(default.granularity, wall_granularity * time_scale))

    def lasting(self, span_s: float) -> RetryPolicy:
        """This policy with enough attempts that a message is retried for at least ``span_s`` sim seconds.

        A robot uses its run's duration: it never gives up on a report while the run lasts (an authority
        restart, a partition), and its final flush bounds the retries after the end. Counted with the
        shortest waits a measured round trip allows (the floor, backed off).
        """
        total, attempts = 0.0, 0
        while total < span_s:
            attempts += 1
            total += min(self.min_timeout * self.backoff ** (attempts - 1), self.max_timeout)
        return replace(self, max_attempts=max(self.max_attempts, attempts + 1))

    def estimator(self) -> RtoEstimator:
        """A fresh round-trip estimator for one receiver."""
        return RtoEstimator(initial=self.first_timeout, floor=self.min_timeout, cap=self.max_timeout,
                            granularity=self.granularity, backoff=self.backoff)


class _Pending(msgspec.Struct):  # not a dataclass: built in 0.07 us instead of 0.42 (one per visit report)
    action: Send  # the first transmission
    via: str | None  # a broadcast's resend channel (None: a directed message, resent as it is)
    receiver: str  # whose acknowledgement is missing
    sent: float  # time of the first transmission
    timeout: float  # the current wait before the next try
    due: float
    attempts: int = 1
    last: float = 0.0  # time of the latest transmission
    hurried: bool = False  # sent again by :meth:`ReliableSender.hurry` (no round-trip sample then)
    deadline: float = float("-inf")  # when it must have arrived: resent without back-off until then

    @property
    def msg(self) -> Any:
        return self.action.msg

    @property
    def resend(self) -> Send:
        """What a retransmission sends: to the receiver whose acknowledgement is missing (built when resent)."""
        return self.action if self.via is None else Send(self.via, self.action.msg, to=self.receiver)


@dataclass
class ReliableSender:
    """Outstanding reliable messages of one sender, keyed by (receiver, seq).

    Attributes:
        first_sends: messages tracked (first transmissions).
        retransmissions: further transmissions (so ``retransmissions / first_sends`` is the resend rate).
        hurried: those of them sent by :meth:`hurry`.
        given_up: messages dropped after ``policy.max_attempts`` transmissions.
        cancelled: messages forgotten by :meth:`cancel`.
    """

    policy: RetryPolicy = field(default_factory=RetryPolicy)
    first_sends: int = 0
    retransmissions: int = 0
    hurried: int = 0
    given_up: int = 0
    cancelled: int = 0
    _pending: dict[tuple[str, int], _Pending] = field(default_factory=dict)
    _rto: dict[str, RtoEstimator] = field(default_factory=dict)
    _soonest: float = math.inf  # no pending message is due before this (a lower bound: acknowledged ones may have set it)

    def track(self, action: Send, now: float, receiver: str | None = None, deadline: float | None = None) -> Send:
        """Remember ``action`` (being sent now) until ``receiver`` acknowledges it; returns ``action``.

        ``deadline``: when it must have arrived, which hastens its first resend (see the module docstring).

        ``receiver`` defaults to the action's own receiver; a broadcast (a visit report, which the
        authority acknowledges) must name the one whose acknowledgement counts, and is resent to it
        alone on the channel's ``resend`` channel.

        Raises:
            ValueError: a broadcast without a receiver or without a resend channel, or a directed
                message with another receiver than its own.
        """
        via = None
        if action.to is not None:
            if receiver not in (None, action.to):
                raise ValueError(f"a message to {action.to!r} is acknowledged by {action.to!r}, not {receiver!r}")
            receiver = action.to
        elif receiver is None:
            raise ValueError("a reliable broadcast needs a named receiver")
        else:
            via = _RESEND.get(action.channel) or channels.channel(action.channel).resend  # raises for an unknown one
            if not via:
                raise ValueError(f"channel {action.channel!r} has no channel to resend on")
        est = self._rto.get(receiver) or self.estimator(receiver)
        timeout = est.rto
        if deadline is not None and deadline > now:  # a deadline already past: the plain timeout
            share = (deadline - now) / DEADLINE_COPIES
            soon = min(2.0 * est.srtt, share) if est.srtt is not None else share
            timeout = min(timeout, max(self.policy.granularity, soon))
        due = now + timeout
        self._pending[(receiver, action.msg.seq)] = _Pending(
            action, via, receiver, now, timeout, due, last=now, deadline=_NEVER if deadline is None else deadline)
        if due < self._soonest:
            self._soonest = due
        self.first_sends += 1
        return action

    def acknowledge(self, receiver: str, seq: int, now: float | None = None) -> bool:
        """Forget the message ``seq`` sent to ``receiver``; False if it was not outstanding.

        With ``now`` (the arrival time of the acknowledgement) a message sent only once gives a
        round-trip sample (Karn's rule: a resent one gives none).
        """
        key = (receiver, seq)
        pending = self._pending.get(key)  # get and del, not pop(key, None): a generic method call compiled
        if pending is None:
            return False
        del self._pending[key]
        if not self._pending:  # nothing is due any more: the next track sets the bound afresh
            self._soonest = math.inf
        if now is not None and pending.attempts == 1 and not pending.hurried:
            (self._rto.get(receiver) or self.estimator(receiver)).sample(now - pending.sent)
        return True

    def estimator(self, receiver: str) -> RtoEstimator:
        """The round-trip estimator of ``receiver`` (created on first use)."""
        est = self._rto.get(receiver)
        if est is None:
            est = self._rto[receiver] = self.policy.estimator()
        return est

    def next_deadline(self) -> float | None:
        if not self._pending:  # the common case: a driver asks after every event
            return None
        return min(p.due for p in self._pending.values())

    def due(self, now: float) -> list[Send]:
        """The messages to send again at ``now``; drops (and counts) those out of attempts."""
        if now < self._soonest:  # the common case: a robot's timer event right after it tracked a report
            return []
        out: list[Send] = []
        soonest = math.inf
        for key, pending in list(self._pending.items()):
            if pending.due > now:
                soonest = min(soonest, pending.due)
                continue
            if pending.attempts >= self.policy.max_attempts:
                del self._pending[key]
                self.given_up += 1
                log.warning("gave up on %s seq %d to %s after %d tries",
                            type(pending.msg).__name__, key[1], key[0], pending.attempts)
                continue
            pending.attempts += 1
            if now >= pending.deadline:
                pending.timeout = self.estimator(key[0]).back_off(pending.timeout)
            pending.due = now + pending.timeout
            soonest = min(soonest, pending.due)
            pending.last = now
            self.retransmissions += 1
            out.append(pending.resend)
        self._soonest = soonest
        return out

    def hurry(self, receiver: str, now: float, stamped_until: float, within: float,
              kind: type | None = None) -> list[Send]:
        """Copies, to send at ``now``, of the messages (of type ``kind`` if given) outstanding to ``receiver``,
        stamped up to ``stamped_until`` and not sent within the last ``within`` s nor due within the next
        (their regular timer is left as it is, and they give no round-trip sample); counted in
        ``retransmissions`` and ``hurried``."""
        return self.hurry_where(receiver, now, within, lambda msg: msg.t <= stamped_until and (
            kind is None or isinstance(msg, kind)))

    def hurry_where(self, receiver: str, now: float, within: float, where: Callable[[Any], bool]) -> list[Send]:
        """:meth:`hurry` for the outstanding messages to ``receiver`` whose message ``where`` accepts."""
        out: list[Send] = []
        for (to, _), pending in self._pending.items():
            # a copy sent ``within`` ago is due again (a round scheduled then is not lost to a rounding error)
            if (to == receiver and now - pending.last + 1e-9 >= within and pending.due > now + within
                    and where(pending.action.msg)):
                pending.last, pending.hurried = now, True
                out.append(pending.resend)
        self.retransmissions += len(out)
        self.hurried += len(out)
        return out

    @property
    def outstanding(self) -> int:
        return len(self._pending)

    @property
    def retransmissions_per_first_send(self) -> float:
        """Retransmissions per first send (0 before any send)."""
        return self.retransmissions / self.first_sends if self.first_sends else 0.0

    def cancel(self, receiver: str) -> int:
        """Forget every message outstanding to ``receiver`` (gone for good); returns how many (also in ``cancelled``)."""
        keys = [key for key in self._pending if key[0] == receiver]
        for key in keys:
            del self._pending[key]
        self.cancelled += len(keys)
        return len(keys)

    def restart(self, receiver: str) -> int:
        """``receiver`` is a new process now (a robot that rejoined): forget what is outstanding to its previous
        life and the round trips measured to it; returns how many messages were forgotten (also in ``cancelled``)."""
        self._rto.pop(receiver, None)
        return self.cancel(receiver)

    def outstanding_to(self, receiver: str, stamped_until: float | None = None, kind: type | None = None) -> int:
        """Messages outstanding to ``receiver`` (only those stamped up to ``stamped_until``, of type ``kind``,
        if given)."""
        return sum(1 for (to, _), p in self._pending.items()
                   if to == receiver and (stamped_until is None or p.action.msg.t <= stamped_until)
                   and (kind is None or isinstance(p.action.msg, kind)))

    def latest_outstanding(self, receiver: str, stamped_until: float, count: int, kind: type | None = None) -> set[int]:
        """The seqs of the ``count`` latest-stamped messages (of type ``kind``) outstanding to ``receiver``,
        stamped up to ``stamped_until``."""
        found = sorted(((p.action.msg.t, seq) for (to, seq), p in self._pending.items()
                        if to == receiver and p.action.msg.t <= stamped_until
                        and (kind is None or isinstance(p.action.msg, kind))), reverse=True)
        return {seq for _, seq in found[:count]}

    def pending_actions(self) -> list[Send]:
        """Every unacknowledged message as it is resent, oldest first (for persistence and shutdown flushes)."""
        return [p.resend for p in sorted(self._pending.values(), key=lambda p: p.action.msg.seq)]


class Deduplicator:
    """Remembers which (sender, seq) pairs were processed; compact for in-order streams."""

    def __init__(self) -> None:
        self._floor: dict[str, int] = {}  # every seq <= floor was seen
        self._above: dict[str, set[int]] = {}
        self.duplicates = 0

    def first_time(self, sender: str, seq: int) -> bool:
        """True the first time (sender, seq) is offered, False (and counted) for every repeat."""
        floor = self._floor.get(sender, -1)
        if seq > floor + 1:  # past a gap (a monitor hears only a robot's visit reports: most of its seqs)
            above = self._above.get(sender)
            if above is None:  # not setdefault(sender, set()): that builds a set on every call
                self._above[sender] = {seq}
                return True
            if seq in above:
                self.duplicates += 1
                return False
            above.add(seq)  # the floor stays: floor + 1 is never in above, so only seq == floor + 1 moves it
            return True
        if seq <= floor:
            self.duplicates += 1
            return False
        floor = seq  # the next one in order (floor + 1 is never in above): the floor moves past the seqs above it
        above = self._above.get(sender)
        if above:
            while floor + 1 in above:
                floor += 1
                above.discard(floor)
        self._floor[sender] = floor
        return True

    def seen(self, sender: str, seq: int) -> bool:
        return seq <= self._floor.get(sender, -1) or seq in self._above.get(sender, ())

    def seen_below(self, sender: str, seq: int) -> None:
        """Count every seq of ``sender`` below ``seq`` as processed (a restarted robot's view of the authority's
        messages that its Welcome already reflects); later copies of them are duplicates."""
        floor = max(self._floor.get(sender, -1), seq - 1)
        above = {s for s in self._above.get(sender, ()) if s > floor}
        while floor + 1 in above:
            floor += 1
            above.discard(floor)
        self._floor[sender], self._above[sender] = floor, above

    def state(self) -> dict[str, tuple[int, list[int]]]:
        """A plain snapshot (for durable storage)."""
        return {s: (self._floor.get(s, -1), sorted(self._above.get(s, ()))) for s in
                set(self._floor) | set(self._above)}

    @classmethod
    def from_state(cls, state: dict[str, tuple[int, list[int]]]) -> Deduplicator:
        dedup = cls()
        for sender, (floor, above) in state.items():
            dedup._floor[sender], dedup._above[sender] = floor, set(above)
            dedup.seen_below(sender, floor + 1)  # keeps floor + 1 out of above, as first_time expects
        return dedup
