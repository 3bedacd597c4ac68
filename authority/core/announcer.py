"""The run announcer: the RunStart broadcast and its resend timer, pure.

RunStart (stamped t = 0) tells every robot the run id, the wall-clock epoch of sim time 0 and the time
scale. It is a broadcast on the control channel that every robot acknowledges; the authority sends it
again every ``RESEND_WALL_S`` wall seconds (``RESEND_WALL_S x time_scale`` sim s) while some robot has not
acknowledged it. The Zenoh driver announces a little before the epoch, so the first resends fall at
negative sim times; the in-process driver's robots acknowledge at the instant of the announcement, so it
never resends there. A robot found dead is no longer waited for.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Iterable

from trustpatrol.common.wire.contract import Send, Stamper
from trustpatrol.common.wire.messages import RunStart

logger = logging.getLogger(__name__)

__all__ = ["RESEND_WALL_S", "RunAnnouncer"]

#: Wall seconds between two copies of RunStart while a robot has not acknowledged it.
RESEND_WALL_S = 0.2


class RunAnnouncer:
    """Announces the run once and resends RunStart until every robot has acknowledged it."""

    def __init__(
        self, robots: Iterable[str], stamper: Stamper, counters: Counter[str], *, duration_s: float, strategy: str
    ) -> None:
        """Nothing is announced yet.

        Args:
            robots: the team; each must acknowledge RunStart.
            stamper: the authority's stamper (RunStart takes its next sequence number).
            counters: the core's event counters (``start_resends`` is counted here).
            duration_s: the run's sim duration, announced in RunStart.
            strategy: the run's strategy name, announced in RunStart.
        """
        self._robots = tuple(robots)
        self._stamper = stamper
        self._counters = counters
        self._duration_s = duration_s
        self._strategy = strategy
        self._start: RunStart | None = None
        self._awaiting: set[str] = set()
        self._interval = math.inf
        self._resend_at = math.inf

    @property
    def run_start(self) -> RunStart | None:
        """The announced RunStart (None before ``announce``)."""
        return self._start

    def awaiting(self) -> set[str]:
        """Robots that have not acknowledged RunStart yet (a copy)."""
        return set(self._awaiting)

    def announce(self, run_id: str, epoch_wall: float, time_scale: float, now: float) -> Send:
        """Build the RunStart broadcast and arm the resend timer at ``now + RESEND_WALL_S x time_scale``.

        Raises:
            RuntimeError: the run was already announced.
            ValueError: ``time_scale`` is not finite and > 0.
        """
        if self._start is not None:
            raise RuntimeError(f"authority/core/announcer.py: announce: the run {self._start.run_id!r} "
                               "was already announced")
        if not (math.isfinite(time_scale) and time_scale > 0.0):
            raise ValueError(f"authority/core/announcer.py: announce: time_scale must be finite and > 0, "
                             f"got {time_scale!r}")
        self._start = self._stamper.make(
            RunStart, t=0.0, run_id=run_id, epoch_wall=epoch_wall, time_scale=time_scale,
            duration_s=self._duration_s, strategy=self._strategy,
        )
        self._awaiting = set(self._robots)
        self._interval = RESEND_WALL_S * time_scale
        self._resend_at = now + self._interval
        return Send("control", self._start)

    def acknowledged(self, robot: str, seq: int) -> bool:
        """An Ack from ``robot`` of the authority's message ``seq``: True if it acknowledges RunStart."""
        if self._start is None or seq != self._start.seq:
            return False
        self._awaiting.discard(robot)
        return True

    def forget(self, robot: str) -> None:
        """``robot`` died: it will acknowledge nothing, stop waiting for it."""
        self._awaiting.discard(robot)

    def next_deadline(self) -> float | None:
        """The next resend time while a robot has not acknowledged RunStart (None otherwise)."""
        return self._resend_at if self._start is not None and self._awaiting else None

    def due(self, now: float) -> list[Send]:
        """RunStart again if its resend time has come and a robot is still missing; the next one after ``now``."""
        if self._start is None or not self._awaiting or now < self._resend_at:
            return []
        self._counters["start_resends"] += 1
        self._resend_at = now + self._interval
        logger.debug("RunStart again at %.2f s: %s have not acknowledged it", now, sorted(self._awaiting))
        return [Send("control", self._start)]
