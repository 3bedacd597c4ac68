"""The in-process driver's timers: each core's deadline, the earliest first, ties in core order.

A heap of ``(deadline, rank, core)`` tuples did this with two tuple comparisons per level. In a 1,000-robot grid
every robot's deadline falls on the same period boundaries, so the comparisons went on to the ranks: 8 % of the
run's instructions (callgrind, 4.5 k a ``heapreplace``). Here the heap holds each distinct deadline once (float
comparisons) and each deadline keeps its cores' ranks in a sorted list that is read from the front: cores that
push the same deadline in core order, as the robots do at a boundary, append in O(1). Compiled, at 1,000 robots:
4.9 -> 4.5 k instructions per robot and sim second; museum: 59.5 -> 58.0 M a central run, 107.1 -> 106.8 adaptive.

Entries go stale lazily, as in the heap before: an entry is live while its core's deadline (the driver's
``deadlines`` table) still equals it; :meth:`TimerQueue.first` drops stale entries as they come to the front.
A core may have several live entries of one deadline (its deadline moved away and back); each makes it due.
"""

from __future__ import annotations

import bisect
import heapq
from typing import Any, Final

# Final names, not heapq.x (compiled, a module attribute read per call) nor imported names (a module global: a dict
# lookup per call); a Final is a C static.
heappop: Final = heapq.heappop
heappush: Final = heapq.heappush
heapreplace: Final = heapq.heapreplace


class _Ranks:
    """The ranks of the cores due at ``day``, sorted, the first ``head`` of them taken; ``key``: ``day`` as the float
    object the heap and the table hold (kept, not made again: each boxing was an allocation)."""

    def __init__(self, key: Any, day: float, rank: int) -> None:
        self.key = key
        self.day = day
        self.ranks = [rank]
        self.head = 0

    def add(self, rank: int) -> None:
        ranks = self.ranks
        if rank >= ranks[-1]:
            ranks.append(rank)
        else:  # before some not yet taken (a taken one's rank is no larger than theirs)
            bisect.insort(ranks, rank, self.head)


class TimerQueue:
    """The cores' deadlines as last read, earliest first and, at one deadline, in rank order."""

    def __init__(self, ids: list[str], deadlines: dict[str, float | None]) -> None:
        """``ids[rank]`` is the core of each rank; ``deadlines`` is the driver's table of live deadlines."""
        self._ids = ids
        self._deadlines = deadlines
        self._days: list[Any] = []  # heap of the distinct deadlines with entries (floats)
        self._at: dict[Any, _Ranks] = {}
        self._front: _Ranks | None = None  # the entries of the earliest deadline, _at[_days[0]]
        #: the deadline of the core :meth:`first` returned
        self.due = 0.0

    def push(self, key: Any, rank: int) -> None:
        """Add the entry of the core of ``rank`` due at ``key``, a float (its deadline just moved there). The object
        itself goes into the heap and the table: annotated ``float``, mypyc would make a new one for each."""
        deadline: float = key
        front = self._front
        if front is not None and deadline != front.day and front.ranks[front.head] == rank:
            front.head += 1  # the core's own entry in front is stale now: taken at once (heapreplace did this)
            if front.head == len(front.ranks):
                self._replace_front(key, deadline, rank)
                return
            front = self._front
        at = self._at.get(key)
        if at is None:
            at = self._at[key] = _Ranks(key, deadline, rank)
            heappush(self._days, key)
            if front is None or deadline < front.day:
                self._front = at
        else:
            at.add(rank)

    def _replace_front(self, key: Any, deadline: float, rank: int) -> None:
        """The front deadline has no entries left, and the core of ``rank`` is due at ``deadline``: one sift."""
        days, table, front = self._days, self._at, self._front
        assert front is not None  # the caller took its last entry
        del table[front.key]
        at = table.get(key)
        if at is None:  # the front's entries, used again for the new deadline
            at = table[key] = front
            front.key, front.day, front.head = key, deadline, 0
            front.ranks.clear()
            front.ranks.append(rank)
            heapreplace(days, key)
        else:
            at.add(rank)
            heappop(days)
        self._front = at if days[0] is at.key else table[days[0]]

    def first(self) -> str | None:
        """The core due first (its deadline in :attr:`due`), after dropping the stale entries ahead of it;
        None when no entry is live. The entry stays: it goes stale when the core's deadline moves."""
        at = self._front
        while at is not None:
            core = self._ids[at.ranks[at.head]]
            deadline = self._deadlines.get(core)
            if deadline is not None and deadline == at.day:
                self.due = deadline
                return core
            at.head += 1
            if at.head == len(at.ranks):
                days = self._days
                del self._at[at.key]
                heappop(days)
                at = self._front = self._at[days[0]] if days else None
        return None

    def __len__(self) -> int:
        """Entries held, stale ones included."""
        return sum(len(at.ranks) - at.head for at in self._at.values())
