"""A finished robot's final flush: resend what the authority has not acknowledged, then give up (pure).

After the run's sim duration a robot process still holds the reliable messages nobody acknowledged;
the shell drives :class:`FinalFlush` until everything is acknowledged or it gives up, and only then
writes its files and leaves. Times are **wall seconds** handed in by the shell (its monotonic clock):
the flush runs after the run, on the network's time, not the patrol's.

Self-clocked rounds, not the retry policy: wait until no acknowledgement has arrived for a quiet
interval (``quiet_s``, growing by half each round up to ``quiet_max_s``), then resend every
still-unacknowledged message once. While acks keep arriving the authority is working through its inbox
and nothing is resent (resending then only deepens its backlog); each round costs one attempt per
message, whatever else arrives in between (resending at every inbox item used up the attempt bound in a
second when other robots' traffic kept arriving). Under 30 % loss of data and acks a round trip
succeeds with p = 0.49; the 17 rounds of 8 s leave a message undelivered with p = 0.51 ** 17, about
1e-5 (0.75 ** 17, under 1 %, at 50 % loss). The authority waits up to its --drain-timeout (10 s) for
the robots to leave.
"""

from __future__ import annotations

from dataclasses import dataclass

from trustpatrol.common.wire.contract import Send
from trustpatrol.common.wire.reliable import ReliableSender

__all__ = ["FinalFlush", "FlushTiming"]


@dataclass(frozen=True, slots=True)
class FlushTiming:
    """The flush's wall-clock constants.

    Attributes:
        timeout_s: how long a finished robot keeps resending before it gives up.
        quiet_s: the first round's interval without an acknowledgement before everything is resent.
        quiet_max_s: the bound the interval grows to (by half each round).
    """

    timeout_s: float = 8.0
    quiet_s: float = 0.2
    quiet_max_s: float = 0.5


class FinalFlush:
    """Rounds of "wait for quiet, resend everything" over one robot's outstanding reliable messages.

    The shell calls :meth:`on_input` after every input it handled (an acknowledgement may have come) and
    :meth:`on_timer` when :meth:`next_deadline` has come; it stops once :attr:`done`.

    Args:
        reliable: the robot's reliable sender (its retransmission counter counts the resends).
        now: wall time the flush starts.
        timing: the constants.
    """

    def __init__(self, reliable: ReliableSender, now: float, timing: FlushTiming = FlushTiming()) -> None:
        self._reliable = reliable
        self._timing = timing
        self._give_up_at = now + timing.timeout_s
        self._quiet = timing.quiet_s
        self._before = reliable.outstanding
        self._until = now + self._quiet
        self.rounds = 0
        self.gave_up = False

    @property
    def done(self) -> bool:
        """Everything is acknowledged, or the flush gave up."""
        return self.gave_up or not self._reliable.outstanding

    def next_deadline(self) -> float | None:
        """When the current round ends (quiet for long enough, or time to give up); None once done."""
        return None if self.done else min(self._until, self._give_up_at)

    def on_input(self, now: float) -> None:
        """An input was handled at ``now``: if it acknowledged something the quiet interval starts again."""
        outstanding = self._reliable.outstanding
        if outstanding < self._before:  # progress: the authority is answering, give it time
            self._before = outstanding
            self._until = now + self._quiet

    def on_timer(self, now: float) -> list[Send]:
        """At the round's end: every unacknowledged message again, oldest first (counted as
        retransmissions), or nothing and :attr:`gave_up` once the timeout has passed."""
        deadline = self.next_deadline()
        if deadline is None or now < deadline:
            return []
        if now >= self._give_up_at:
            self.gave_up = True
            return []
        pending = self._reliable.pending_actions()
        self._reliable.retransmissions += len(pending)
        self.rounds += 1
        self._quiet = min(self._quiet * 1.5, self._timing.quiet_max_s)
        self._before = self._reliable.outstanding
        self._until = now + self._quiet
        return pending
