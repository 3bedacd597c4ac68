"""The retransmission timeout of one receiver, from its measured round trip (RFC 6298; pure).

RFC 6298 for one sender-receiver pair, in sim seconds:

- until the first sample the timeout is the initial one (the retry policy's ``first_timeout``);
- the first round-trip sample R gives SRTT = R, RTTVAR = R / 2; every later sample R' gives
  RTTVAR = (1 - beta) RTTVAR + beta |SRTT - R'| and then SRTT = (1 - alpha) SRTT + alpha R', with
  alpha = 1/8 and beta = 1/4;
- after each sample RTO = SRTT + max(G, K RTTVAR) with K = 4 and G the clock granularity, raised to the
  floor and lowered to the cap;
- Karn's rule: a message that was sent more than once gives no sample (its acknowledgement may answer
  any of the copies); the sender (``reliable.py``) only offers samples of messages sent once;
- back-off: when a timer runs out, that message waits twice as long for its next try (up to the cap),
  and new messages to the receiver wait one back-off step longer than the measured timeout until a valid
  sample arrives. TCP has one timer, for its oldest segment, so its backed-off RTO is that segment's;
  here every message has its own, and carrying a straggler's backed-off wait (64, 128 s, ...) over to
  every new message made one unlucky visit under 30 % loss hold all the later ones at the cap (measured:
  p90 delivery 200 sim s at 100x, windows never closed on watermarks);
- loss is not congestion: while the receiver is answering (it acknowledged something within the cap),
  a message's wait stops growing :data:`RESPONSIVE_STEPS` back-off steps above the measured timeout
  (2, 4, 8, 8 s for a measured 2 s), so a visit lost 4 times under 30 % loss is not held for minutes
  (simulated at 100x, 30 % loss of data and of acks: p99 delivery 20 sim s, max 100, against 28 and
  494 with back-off to the cap); a receiver silent for a whole cap (a restart, a partition) is backed
  off to the cap.
"""

from __future__ import annotations

from dataclasses import dataclass, field

ALPHA = 1 / 8
BETA = 1 / 4
K = 4
#: Back-off steps above the measured timeout a message's wait keeps growing while its receiver answers.
RESPONSIVE_STEPS = 2


@dataclass(slots=True)
class RtoEstimator:
    """Smoothed round trip, its variation and the resulting retransmission timeout of one receiver.

    Attributes:
        initial: the timeout before the first sample.
        floor: the least timeout computed from samples (sim seconds).
        cap: the greatest timeout, backed off or not.
        granularity: G, the clock granularity (sim seconds).
        backoff: the factor a timeout grows by when it runs out.
        srtt: the smoothed round-trip time (None before the first sample).
        rttvar: the round-trip time variation.
        rto: the timeout a new message waits before its first retransmission.
        samples: round trips measured so far.
        measured: the timeout from the samples (or the initial one), not backed off.
        heard: when the receiver last acknowledged a message (None: never).
    """

    initial: float
    floor: float
    cap: float
    granularity: float
    backoff: float = 2.0
    srtt: float | None = None
    rttvar: float = 0.0
    rto: float = field(init=False)
    samples: int = 0
    measured: float = field(init=False)
    heard: float | None = None

    def __post_init__(self) -> None:
        self.rto = self.measured = min(self.initial, self.cap)

    def sample(self, rtt: float) -> None:
        """Fold in one measured round trip of a message sent once (negative values count as 0)."""
        rtt = max(rtt, 0.0)
        if self.srtt is None:
            self.srtt, self.rttvar = rtt, rtt / 2
        else:
            self.rttvar = (1 - BETA) * self.rttvar + BETA * abs(self.srtt - rtt)
            self.srtt = (1 - ALPHA) * self.srtt + ALPHA * rtt
        self.rto = self.measured = min(max(self.srtt + max(self.granularity, K * self.rttvar), self.floor), self.cap)
        self.samples += 1

    def responsive_cap(self) -> float:
        """The longest wait while the receiver answers: :data:`RESPONSIVE_STEPS` back-off steps above the
        measured timeout (never above the cap)."""
        return min(self.measured * self.backoff ** RESPONSIVE_STEPS, self.cap)

    def back_off(self, expired: float, now: float | None = None) -> float:
        """A timer of ``expired`` seconds ran out at ``now``: the wait before the next try (see the module
        docstring); new messages wait one back-off step above the measured timeout until the next sample."""
        wait = min(expired * self.backoff, self.cap)
        if now is not None and self.heard is not None and now - self.heard <= self.cap:
            wait = min(wait, max(expired, self.responsive_cap()))
        self.rto = max(self.rto, min(wait, self.measured * self.backoff))
        return wait
