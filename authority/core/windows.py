"""Fig. 2 line 2, "Do Every P Seconds", in event time: when the authority closes patrol period k (pure).

Period k is the window of visits stamped up to ``k P`` (k = 1, 2, ... while ``k P <= duration_s``). It
closes at the first moment, at or after sim time ``k P``, when either

* every live robot's watermark is past ``k P`` (``common/model/watermarks.py``: every visit stamped up to
  ``k P`` has arrived): closed *by watermark*, the decision is the one the in-process driver takes; or
* ``k P + allowed_lateness_s`` has come (the scenario's ``timing.central_lateness_s``): closed *by
  lateness*, with what has arrived.

The statistics of a closed window are evaluated at ``k P`` whatever the moment of closing, and its
messages are stamped ``k P``, so a node move still takes effect at ``k P + task_apply_delay_s``. Windows
close in order, each once: a late timer closes every window that is due, none is skipped. A visit
stamped after the open window's end is held back until that window has closed (``intake.py``); one
stamped at or before the end of a closed window is late. The counters hold how each closed and
``window_close_max_s``, the longest any took after its end (its moves have the rest of the apply delay).
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from typing import Any, NamedTuple

logger = logging.getLogger(__name__)

__all__ = ["Closed", "PeriodWindows"]


class Closed(NamedTuple):
    """One closed window: period ``k`` ending at ``end``; ``by_lateness`` if its watermarks had not passed."""

    k: int
    end: float
    by_lateness: bool


class PeriodWindows:
    """The schedule of period windows and how each one closed (see the module docstring)."""

    def __init__(self, period: float, duration_s: float, allowed_lateness_s: float,
                 counters: Counter[str] | None = None) -> None:
        """Windows of ``period`` sim s up to ``duration_s``; ``counters`` counts how each one closed."""
        self.period = period
        self.duration_s = duration_s
        self.allowed_lateness_s = allowed_lateness_s
        self.k = 1
        #: the end of the open window (None: every window has closed)
        self.end: float | None = self.end_of(1)
        #: the end of the latest closed window (0 before the first)
        self.closed = 0.0
        self.counters: Counter[str] = counters if counters is not None else Counter()
        self._waiting = False  # the open window's end has come and its watermarks have not passed yet

    @property
    def waiting(self) -> bool:
        """The open window's end has come and it is waiting for watermarks (a message may now close it)."""
        return self._waiting

    def end_of(self, k: int) -> float | None:
        """The end of window ``k`` (None past the run's duration)."""
        end = k * self.period
        return end if end <= self.duration_s else None

    def next_deadline(self) -> float | None:
        """When the core must look again: the open window's end, then its lateness bound."""
        if self.end is None:
            return None
        return self.end + self.allowed_lateness_s if self._waiting else self.end

    def holds(self, stamp: float) -> bool:
        """True if a visit stamped ``stamp`` belongs to a window after the open one (hold it back)."""
        return self.end is not None and stamp > self.end

    def is_late(self, stamp: float) -> bool:
        """True if a visit stamped ``stamp`` belongs to a window that has closed."""
        return stamp <= self.closed

    def due(self, now: float, complete: Callable[[float], bool]) -> list[Closed]:
        """Close every window that is due at ``now``; ``complete(end)`` tells whether the watermarks passed ``end``."""
        out: list[Closed] = []
        while self.end is not None and now >= self.end:
            end = self.end
            if complete(end):
                self.counters["windows_closed_by_watermark"] += 1
                out.append(Closed(self.k, end, False))
            elif now >= end + self.allowed_lateness_s:
                self.counters["windows_closed_by_lateness"] += 1
                logger.info("period %d (end %.2f) closed by lateness at %.2f", self.k, end, now)
                out.append(Closed(self.k, end, True))
            else:
                self._waiting = True
                break
            self._waiting = False
            counters: Any = self.counters  # a Counter that also holds this float
            counters["window_close_max_s"] = max(counters["window_close_max_s"], now - end)
            self.closed = end
            self.k += 1
            self.end = self.end_of(self.k)
        return out
