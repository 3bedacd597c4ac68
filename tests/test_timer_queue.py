"""The in-process driver's timer queue: the order a heap of (deadline, rank, core) with lazy deletion gives."""

from __future__ import annotations

import heapq
import random

import pytest

from trustpatrol.deploy.timer_queue import TimerQueue

IDS = ["authority", *(f"r{i}" for i in range(1, 13))]


class _HeapReference:
    """The driver's timers before the queue: a heap of tuples, stale entries popped when they come on top."""

    def __init__(self, deadlines: dict[str, float | None]) -> None:
        self.heap: list[tuple[float, int, str]] = []
        self.deadlines = deadlines

    def push(self, deadline: float, rank: int) -> None:
        heapq.heappush(self.heap, (deadline, rank, IDS[rank]))

    def first(self) -> tuple[str, float] | None:
        while self.heap and self.deadlines.get(self.heap[0][2]) != self.heap[0][0]:
            heapq.heappop(self.heap)
        return (self.heap[0][2], self.heap[0][0]) if self.heap else None


def _first(queue: TimerQueue) -> tuple[str, float] | None:
    core = queue.first()
    return None if core is None else (core, queue.due)


def _set(deadlines: dict[str, float | None], queues: list, core: str, deadline: float | None) -> None:
    """What the driver does when it reads a core's deadline again."""
    if deadline != deadlines.get(core):
        deadlines[core] = deadline
        if deadline is not None:
            for q in queues:
                q.push(deadline, IDS.index(core))


@pytest.mark.parametrize("seed", range(20))
def test_the_queue_gives_the_heap_s_order_with_ties_stale_entries_and_moves(seed: int) -> None:
    rng = random.Random(seed)
    deadlines: dict[str, float | None] = {}
    queue, reference = TimerQueue(IDS, deadlines), _HeapReference(deadlines)
    queues = [queue, reference]
    boundaries = [60.0 * k + 0.355 for k in range(1, 40)]  # most deadlines tie on a few instants
    for core in IDS:
        _set(deadlines, queues, core, rng.choice(boundaries[:3]))
    now, steps = 0.0, 0
    while (due := _first(queue)) is not None and steps < 3_000:
        steps += 1
        assert due == reference.first()
        core, now = due[0], due[1]
        kind = rng.random()
        if kind < 0.5:  # the core runs and waits for a later boundary, or for an instant of its own
            later = [b for b in boundaries if b > now]
            _set(deadlines, queues, core, rng.choice(later[:2]) if later and rng.random() < 0.7 else now + rng.random())
        elif kind < 0.6:  # it sends something at once to another core, maybe one of a lower rank: due now too
            _set(deadlines, queues, core, now + 1.0)
            _set(deadlines, queues, rng.choice(IDS), now)
        elif kind < 0.7:  # another core's deadline moves away, and maybe back later (two live entries of one)
            other = rng.choice(IDS)
            back = deadlines.get(other)
            _set(deadlines, queues, other, now + 5.0)
            _set(deadlines, queues, core, now + 2.0)
            if back is not None and rng.random() < 0.5:
                _set(deadlines, queues, other, back)
        elif kind < 0.75:  # the core stops (a dead robot): never due again
            _set(deadlines, queues, core, None)
        else:
            _set(deadlines, queues, core, now + rng.choice([0.5, 1.0, 30.0]))
    assert reference.first() is None if due is None else steps == 3_000
    assert steps > 100


def test_a_core_of_a_lower_rank_due_at_the_instant_being_run_comes_next() -> None:
    deadlines: dict[str, float | None] = dict.fromkeys(IDS[1:6], 10.0)
    queue = TimerQueue(IDS, deadlines)
    for rank in range(1, 6):
        queue.push(10.0, rank)
    assert queue.first() == "r1"
    deadlines["r1"] = 20.0  # r1 ran: it waits for 20 s; r2 ran and woke the authority (rank 0) for now
    queue.push(20.0, 1)
    assert queue.first() == "r2"
    deadlines["r2"], deadlines["authority"] = 20.0, 10.0
    queue.push(20.0, 2)
    queue.push(10.0, 0)
    assert [queue.first()] == ["authority"] and queue.due == 10.0
    deadlines["authority"] = None
    order = []
    while (core := queue.first()) is not None:
        order.append((core, queue.due))
        deadlines[core] = None
    assert order == [("r3", 10.0), ("r4", 10.0), ("r5", 10.0), ("r1", 20.0), ("r2", 20.0)]


def test_stale_entries_are_held_until_they_come_to_the_front() -> None:
    deadlines: dict[str, float | None] = {"r1": 5.0, "r2": 7.0}
    queue = TimerQueue(IDS, deadlines)
    queue.push(5.0, 1)
    queue.push(7.0, 2)
    deadlines["r2"] = 11.0
    queue.push(11.0, 2)
    assert len(queue) == 3  # r2's entry at 7 s is stale, still held
    assert queue.first() == "r1" and queue.due == 5.0
    deadlines["r1"] = None
    assert queue.first() == "r2" and queue.due == 11.0
    assert len(queue) == 1


def test_the_entry_in_front_is_taken_when_its_core_moves() -> None:
    deadlines: dict[str, float | None] = {"r1": 5.0, "r2": 7.0}
    queue = TimerQueue(IDS, deadlines)
    queue.push(5.0, 1)
    queue.push(7.0, 2)
    assert queue.first() == "r1"
    for t in (6.0, 8.0):  # r1 ran at 5 s and waits for 6 s (still first), then ran again and waits for 8 s
        deadlines["r1"] = t
        queue.push(t, 1)
        assert len(queue) == 2  # no stale entry left behind
    assert queue.first() == "r2" and queue.due == 7.0
    deadlines["r2"] = 8.0
    queue.push(8.0, 2)  # a tie with r1: r1 first
    assert len(queue) == 2 and queue.first() == "r1" and queue.due == 8.0
