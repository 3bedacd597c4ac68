"""Event-time watermarks of the robots' visit streams, and the visits held back for a later window (pure).

A robot stamps every visit with its sim time and promises, in each visit report and heartbeat, that any
visit it reports later is stamped at or after a *watermark* (the arrival of the leg under way; an idle
robot's own time). A receiver that has every visit the sender reported before such a message may take
the promise: it then knows every visit of the sender stamped before the watermark. So a window ending at
``t`` is complete for a source once its watermark is past ``t`` (:meth:`Watermarks.passed`), the way a
stream processor (Flink, Beam) closes an event-time window.

In order (``ordered=True``, the authority: every visit reaches it, retransmitted until acknowledged): a
message counts only once every visit before it has arrived (each report carries its ``index``, a
heartbeat the number of visits reported before it); a message that overtook a missing visit waits until
that visit arrives. Unordered (``ordered=False``, a local monitor: it only hears the broadcast, a visit
lost there never comes again): the latest promise counts.

:class:`HeldVisits` keeps the visits stamped after the window being filled until that window closes.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

__all__ = ["HeldVisits", "Watermarks"]


@dataclass(slots=True)
class _Source:
    received: int = 0  # visits 0 .. received - 1 have all arrived
    ahead: set[int] = field(default_factory=set)  # indices arrived out of order, above ``received``
    waiting: dict[int, float] = field(default_factory=dict)  # visits needed -> the best promise waiting for them
    mark: float = 0.0


class Watermarks:
    """The watermark of each source (see the module docstring)."""

    def __init__(self, sources: Iterable[str], *, ordered: bool = True) -> None:
        self.ordered = ordered
        self._sources = {s: _Source() for s in sources}

    def mark(self, source: str) -> float:
        """The source's watermark: every visit of it stamped before this sim time has arrived (0 at first)."""
        entry = self._sources.get(source)
        return entry.mark if entry is not None else 0.0

    def visit(self, source: str, index: int, stamp: float, promise: float) -> int:
        """Visit number ``index`` of ``source``, stamped ``stamp``, arrived with ``promise`` (its watermark); returns
        :meth:`hole` of ``source`` after it."""
        entry = self._sources.get(source)
        if entry is None:
            return 0
        promise = promise if promise > stamp else stamp  # max(stamp, promise), inlined
        if self.ordered and index >= entry.received:
            if index == entry.received and not entry.ahead:  # the next one, none overtook it: the common case
                entry.received = index + 1
                if not entry.waiting:  # then all _offer does: its promise counts at once
                    if promise > entry.mark:
                        entry.mark = promise
                    return 0
            else:
                entry.ahead.add(index)
                while entry.received in entry.ahead:
                    entry.ahead.discard(entry.received)
                    entry.received += 1
        self._offer(entry, index + 1, promise)
        return entry.received + 1 if entry.ahead else 0

    def heartbeat(self, source: str, visits: int, promise: float) -> None:
        """A heartbeat of ``source``: ``visits`` visits reported before it, then ``promise``."""
        entry = self._sources.get(source)
        if entry is not None:
            self._offer(entry, visits, promise)

    def _offer(self, entry: _Source, needs: int, promise: float) -> None:
        if not self.ordered or needs <= entry.received:
            if promise > entry.mark:
                entry.mark = promise
        elif promise > entry.waiting.get(needs, entry.mark):
            entry.waiting[needs] = promise
        if entry.waiting:
            for needs in [n for n in entry.waiting if n <= entry.received]:
                entry.mark = max(entry.mark, entry.waiting.pop(needs))

    def hole(self, source: str) -> int:
        """1 + the index of the earliest visit of ``source`` missing while a later one has arrived (0: none)."""
        entry = self._sources.get(source)
        return entry.received + 1 if entry is not None and entry.ahead else 0

    def passed(self, t: float, sources: Iterable[str]) -> bool:
        """True if every one of ``sources`` has a watermark past ``t`` (its visits up to ``t`` all arrived)."""
        return all(self.mark(s) > t for s in sources)

    def laggards(self, t: float, sources: Iterable[str]) -> list[str]:
        """The ``sources`` whose watermark is not past ``t``."""
        return [s for s in sources if self.mark(s) <= t]


class HeldVisits:
    """Visits stamped after the open window's end, released in stamp order once it closes."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, Any]] = []
        self._order = itertools.count()

    def __len__(self) -> int:
        return len(self._heap)

    def hold(self, stamp: float, visit: Any) -> None:
        """Keep ``visit`` (stamped ``stamp``) until :meth:`release` reaches its stamp."""
        heapq.heappush(self._heap, (stamp, next(self._order), visit))

    def release(self, until: float | None) -> list[Any]:
        """The held visits stamped at or before ``until`` (all of them for None), in stamp order."""
        out: list[Any] = []
        while self._heap and (until is None or self._heap[0][0] <= until):
            out.append(heapq.heappop(self._heap)[2])
        return out
