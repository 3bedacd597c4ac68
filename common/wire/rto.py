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
  and the timeout for new messages to the receiver doubles (up to that message's wait) until a valid
  sample arrives. TCP has one timer, for its oldest segment, so its RTO doubles once per expiry; here
  every message has its own, and raising the shared timeout straight to a straggler's backed-off wait
  (64, 128 s, ...) made one unlucky visit under 30 % loss hold all the later ones at the cap (measured:
  p90 delivery 200 sim s at 100x, windows never closed on watermarks), while never raising it left an
  overloaded receiver (its inbox full) to a storm of resends.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final

ALPHA: Final = 1 / 8
BETA: Final = 1 / 4
K: Final = 4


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

    def __post_init__(self) -> None:
        self.rto = min(self.initial, self.cap)

    def sample(self, rtt: float) -> None:
        """Fold in one measured round trip of a message sent once (negative values count as 0)."""
        if rtt < 0.0:  # max(rtt, 0.0); the builtins' picks below are written out (a sample per acknowledged message)
            rtt = 0.0
        srtt = self.srtt
        if srtt is None:
            srtt, self.rttvar = rtt, rtt / 2
        else:
            self.rttvar = (1 - BETA) * self.rttvar + BETA * abs(srtt - rtt)
            srtt = (1 - ALPHA) * srtt + ALPHA * rtt
        self.srtt = srtt
        spread = K * self.rttvar
        rto = srtt + (spread if spread > self.granularity else self.granularity)  # max(G, K RTTVAR)
        if self.floor > rto:  # min(max(rto, floor), cap)
            rto = self.floor
        self.rto = self.cap if self.cap < rto else rto
        self.samples += 1

    def back_off(self, expired: float) -> float:
        """A timer of ``expired`` seconds ran out: the wait before the next try; the timeout for new
        messages doubles, up to that wait, until the next sample."""
        wait = min(expired * self.backoff, self.cap)
        self.rto = max(self.rto, min(wait, self.rto * self.backoff))
        return wait
