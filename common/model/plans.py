"""Candidate assignments of the patrol nodes and their expected max refresh (pure; beyond the paper).

A :class:`Plan` is a whole assignment, robot -> nodes, with each robot's *expected cycle*: the time its
route takes at the speed it is believed to have. The cycle of a route is its kinematic bound
(:func:`expected_cycle`): every leg drives its shortest path at the speed and may first turn through up
to pi at the robot's turn rate before each path segment (the turn-then-drive model of
``agents/core/kinematics.py``); a one-node route is the robot's dwell, a full turn in place. A good robot
at nominal speed never takes longer than this bound, so plans compare on an upper bound of M_k^R rather
than on a guess.

The families built here (the ``adaptive`` re-planner and the ``clairvoyant`` search add the
room-preserving one, which needs the fail-over's exact search, in ``authority/core/replan.py``):

* ``current``: the assignment as it is;
* ``chain``: the chain partition of the paper's ref. [7] (``partition.chain_partition``) with the robots'
  believed speeds, so a slow robot's block shrinks with its speed (a single node costs nothing there);
* ``tour`` (:func:`tour_plan`): one closed tour over every node the slow robots do not keep, shared by the
  fast robots spaced evenly *in time* along it, the tour's bound ``T`` divided by their number ``n``. Each
  fast robot gets an entry node and a departure offset: slot ``k`` is the tour time ``phase + k T / n``,
  its entry the first node at or after it, its offset the difference (it waits that much longer, so the
  spacing is exact); the phase (one per node) and which robot takes which slot (the robots keep their
  cyclic order along the tour, every rotation tried) minimise the longest drive to an entry less its
  offset (``Plan.travel_s``): the team departs together once the last robot can be there. The owner
  table gives each fast robot its slot's arc of the tour (for the trust statistics); it patrols all of it.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final, TypeVar

import numpy as np

from trustpatrol.common.model.partition import chain_partition, robot_sort_key
from trustpatrol.common.model.route import plan_route

if TYPE_CHECKING:
    from trustpatrol.common.model.graph import PatrolGraph

logger = logging.getLogger(__name__)

__all__ = ["Plan", "RouteCache", "blocks_of", "chain_plan", "expected_cycle", "free_at", "leg_bound", "make_plan",
           "tour_plan"]

#: Most routes a :class:`RouteCache` keeps (then it starts afresh).
ROUTE_CACHE_SIZE: Final = 200_000
T = TypeVar("T")
#: A tour's node times and lap, per phase its slots (entry index, wait), and those as :func:`slot_arrays`:
#: :func:`tour_slots`.
Slots = tuple[tuple[float, ...], tuple[tuple[tuple[int, float], ...], ...], tuple[np.ndarray, np.ndarray, np.ndarray]]


class RouteCache:
    """``plan_route`` per node set, remembered: candidate plans of one map share most of their routes."""

    def __init__(self, graph: PatrolGraph) -> None:
        self.graph = graph
        self._routes: dict[frozenset[int], tuple[int, ...]] = {}
        self._bounds: dict[tuple[int, int, float, float], float] = {}
        #: chain plans by (robots, their speeds, turn rate): a run re-plans with the same beliefs again
        self.chains: dict[tuple[tuple[str, ...], tuple[float | None, ...], float], Plan] = {}
        self._slots: dict[tuple[tuple[int, ...], float, float, int], Slots] = {}
        self._lengths: dict[frozenset[int], float] = {}

    def order(self, nodes: Iterable[int]) -> tuple[int, ...]:
        """The route order over ``nodes`` (``plan_route``'s)."""
        key = frozenset(nodes)
        found = self._routes.get(key)
        if found is None:
            found = _keep(self._routes, key, plan_route(self.graph, sorted(key)).order)
        return found

    def bound(self, a: int, b: int, speed: float, turn_rate: float) -> float:
        """:func:`leg_bound` of a -> b, remembered (a tour plan asks for every robot to every tour node)."""
        key = (a, b, speed, turn_rate)
        found = self._bounds.get(key)
        if found is None:
            found = _keep(self._bounds, key, leg_bound(self.graph, a, b, speed, turn_rate))
        return found

    def slots(self, order: tuple[int, ...], speed: float, turn_rate: float, n: int) -> Slots:
        """:func:`tour_slots`, remembered: a tour is planned again from where the robots are when it is handed out."""
        key = (order, speed, turn_rate, n)
        found = self._slots.get(key)
        if found is None:
            found = _keep(self._slots, key, tour_slots(self.graph, order, speed, turn_rate, n))
        return found

    def length(self, nodes: Iterable[int]) -> float:
        """The closed length of the route over ``nodes``, remembered (the fail-over's exact search asks again)."""
        key = frozenset(nodes)
        found = self._lengths.get(key)
        if found is None:
            order = self.order(key)
            closed = zip(order, (*order[1:], order[0]))
            length = sum(self.graph.distance(a, b) for a, b in closed) if len(order) > 1 else 0.0
            found = _keep(self._lengths, key, length)
        return found


def leg_bound(graph: PatrolGraph, a: int, b: int, speed: float, turn_rate: float) -> float:
    """The longest a leg from node ``a`` to node ``b`` takes at max speed ``speed`` (s).

    The shortest path's length over ``speed`` plus a turn of at most pi before each of its segments; a
    leg from a node to itself is the dwell, a full turn (2 pi) in place.
    """
    if a == b:
        return 2.0 * math.pi / turn_rate
    return graph.distance(a, b) / speed + graph.hops(a, b) * math.pi / turn_rate


def _keep(table: dict, key: object, value: T) -> T:
    """Remember ``value`` under ``key`` in one of a :class:`RouteCache`'s tables (emptied first when full); returns it."""
    if len(table) >= ROUTE_CACHE_SIZE:
        table.clear()
    table[key] = value
    return value


def expected_cycle(graph: PatrolGraph, nodes: Sequence[int], speed: float, turn_rate: float,
                   routes: RouteCache | None = None) -> float:
    """The bound of one loop of the route over ``nodes`` at ``speed`` (0.0 for no node)."""
    if not nodes:
        return 0.0
    if routes is None:
        order = plan_route(graph, nodes).order
        return sum(leg_bound(graph, a, b, speed, turn_rate) for a, b in zip(order, (*order[1:], order[0])))
    order = routes.order(nodes)
    return sum(routes.bound(a, b, speed, turn_rate) for a, b in zip(order, (*order[1:], order[0])))


@dataclass(frozen=True)
class Plan:
    """One candidate assignment.

    Attributes:
        family: where it comes from (``current``, ``chain``, ``relieve``, ...).
        blocks: robot -> its nodes (sorted), every robot of the team (possibly with no node).
        expected_s: robot -> its expected cycle at its believed speed.
        note: what distinguishes it within its family (the slow robot's share, say).
        tour: a ``tour`` plan's closed tour order (empty: every robot patrols its own block).
        entries: a ``tour`` plan's robot -> (index of its entry node in ``tour``, departure offset, s).
        travel_s: a ``tour`` plan's departure, after the decision, for every robot to be at its entry in time.
    """

    family: str
    blocks: Mapping[str, tuple[int, ...]]
    expected_s: Mapping[str, float]
    note: str = ""
    tour: tuple[int, ...] = ()
    entries: Mapping[str, tuple[int, float]] = field(default_factory=dict)
    travel_s: float = 0.0

    @property
    def score(self) -> float:
        """The expected max refresh of the team: the largest expected cycle."""
        return max(self.expected_s.values(), default=0.0)

    def owners(self) -> dict[int, str]:
        """node -> robot."""
        return {v: r for r, nodes in self.blocks.items() for v in nodes}


def blocks_of(owners: Mapping[int, str], robots: Sequence[str]) -> dict[str, tuple[int, ...]]:
    """robot -> its sorted nodes, for every robot of ``robots`` (natural order)."""
    out: dict[str, list[int]] = {r: [] for r in sorted(robots, key=robot_sort_key)}
    for v, r in owners.items():
        out.setdefault(r, []).append(v)
    return {r: tuple(sorted(nodes)) for r, nodes in out.items()}


def make_plan(graph: PatrolGraph, family: str, blocks: Mapping[str, Sequence[int]], speeds: Mapping[str, float],
              turn_rate: float, note: str = "", routes: RouteCache | None = None) -> Plan:
    """A :class:`Plan` of ``blocks``, each robot's cycle at ``speeds[robot]``."""
    ordered = {r: tuple(sorted(blocks[r])) for r in sorted(blocks, key=robot_sort_key)}
    expected = {r: expected_cycle(graph, nodes, speeds[r], turn_rate, routes) for r, nodes in ordered.items()}
    return Plan(family, ordered, expected, note)


def chain_plan(graph: PatrolGraph, robots: Sequence[str], speeds: Mapping[str, float], turn_rate: float,
               routes: RouteCache | None = None) -> Plan:
    """The chain partition over ``robots`` with their believed ``speeds`` (see the module docstring); remembered by
    ``routes`` (a chain partition bisects ~60 times: the re-planner's largest single cost)."""
    robots = sorted(robots, key=robot_sort_key)
    key = (tuple(robots), tuple(speeds.get(r) for r in robots), turn_rate) if routes is not None else None
    if key is not None and (found := routes.chains.get(key)) is not None:  # type: ignore[union-attr]
        return found
    partition = chain_partition(graph, robots, speeds)
    plan = make_plan(graph, "chain", dict(partition.blocks), speeds, turn_rate, routes=routes)
    return _keep(routes.chains, key, plan) if key is not None else plan  # type: ignore[union-attr]


def _tour_times(graph: PatrolGraph, order: Sequence[int], speed: float, turn_rate: float) -> list[float]:
    """Time of each node's position along the closed ``order`` from its first node, then the whole lap.

    Not the bound: the robots sharing a tour are spaced by these times, so each leg is timed as the robots
    drive it in steady state (turn in place by the heading change at every waypoint of the shortest path,
    then drive the edge's graph length at ``speed``: ``agents/core/kinematics.py``); the bound's pi per
    turn would space them unevenly (museum: gaps of 64 to 76 s where 69 s was due).
    """
    walk = [order[0]]
    marks = [0]  # index in walk of each tour node
    for a, b in zip(order, (*order[1:], order[0])):
        walk.extend(graph.path(a, b)[1:])
        marks.append(len(walk) - 1)
    points = [graph.position(v) for v in walk]
    headings = [math.atan2(q[1] - p[1], q[0] - p[0]) for p, q in zip(points, points[1:])]
    elapsed = [0.0]
    for i, (a, b) in enumerate(zip(walk, walk[1:])):
        turn = abs(math.remainder(headings[i] - headings[i - 1], 2.0 * math.pi))  # the lap closes: i - 1 wraps
        elapsed.append(elapsed[-1] + turn / turn_rate + graph.edge_length(a, b) / speed)
    return [elapsed[m] for m in marks]


def tour_slots(graph: PatrolGraph, order: tuple[int, ...], speed: float, turn_rate: float, n: int) -> Slots:
    """The time of each node of the closed ``order`` and the lap (:func:`_tour_times`), and for each phase (one per
    node) its ``n`` slots a lap / n apart: (the first node at or after the slot's time, the wait there)."""
    times = _tour_times(graph, order, speed, turn_rate)
    lap, size = times[-1], len(order)
    gap = lap / n
    phases = []
    for phase in range(size):
        slots = []
        for k in range(n):
            at = (times[phase] + k * gap) % lap
            i = bisect.bisect_left(times, at - 1e-9, 0, size)  # the first node at or after it (times ascend)
            slots.append((i, max(0.0, times[i] - at)) if i < size else (0, lap - at))  # past the last: wrap
        phases.append(tuple(slots))
    return tuple(times), tuple(phases), slot_arrays(phases, n)


def free_at(graph: PatrolGraph, order: Sequence[int], last: int, t_last: float, at: float, speed: float,
            turn_rate: float) -> tuple[int, float]:
    """Where a robot that reported ``last`` at ``t_last`` on route ``order`` is free to turn away at ``at`` or later.

    Legs are never cut short, so a route change effective at ``at`` takes effect at the end of the leg under
    way then. Each leg takes between its straight drive (no turn) and its bound, so the robot is followed
    along its route to the first node it cannot have reached by ``at`` even driving straight (a robot that
    arrives exactly at ``at`` has already left again). Returns that node and the latest the robot is there,
    in s after ``at`` (an empty route: where it is, at once).
    """
    if not order:
        return last, 0.0
    node, early, late = last, t_last, t_last
    for _ in range(2 * len(order) + 1):
        if early > at:
            break
        succ = order[(order.index(node) + 1) % len(order)] if node in order else min(
            order, key=lambda v: (graph.distance(node, v), order.index(v)))
        early += graph.distance(node, succ) / speed if succ != node else 2.0 * math.pi / turn_rate
        late += leg_bound(graph, node, succ, speed, turn_rate)
        node = succ
    return node, max(0.0, late - at)


def slot_arrays(phases: Sequence[Sequence[tuple[int, float]]], n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The ``n`` slots of each phase as :func:`spacing_needs` gathers them: ([1, q, k] -> (k + q) % n, [phase, 1, k]
    -> entry index, [phase, 1, k] -> wait); built once per tour (``RouteCache.slots``), not per plan."""
    slots = np.array(phases, dtype=float).reshape(len(phases), n, 2)  # [phase, k] -> (i, wait)
    rows = ((np.arange(n)[None, :] + np.arange(n)[:, None]) % n)[None, :, :]
    return rows, slots[:, None, :, 0].astype(np.int64), slots[:, None, :, 1]


def spacing_needs(drive: Sequence[Sequence[float]], phases: Sequence[Sequence[tuple[int, float]]],
                  arrays: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> list[list[float]]:
    """Per phase and rotation q: ``max over k of drive[(k + q) % n][i_k] - wait_k`` over the phase's slots
    (i_k, wait_k), n = len(drive): the latest departure a tour's spacing needs. One numpy gather for all (a tour plan
    tried every phase and rotation in a loop of n per pair); the same float subtractions and maxima. ``arrays``: the
    phases' :func:`slot_arrays`, if kept."""
    rows, index, wait = arrays if arrays is not None else slot_arrays(phases, len(drive))
    return (np.asarray(drive, dtype=float)[rows, index] - wait).max(axis=2).tolist()


def tour_plan(graph: PatrolGraph, robots: Sequence[str], speeds: Mapping[str, float], kept: Mapping[str, Sequence[int]],
              positions: Mapping[str, int], speed: float, turn_rate: float, routes: RouteCache | None = None,
              ready: Mapping[str, float] | None = None) -> Plan | None:
    """The ``tour`` candidate (module docstring); None when the fast robots outnumber the tour's nodes.

    Args:
        graph: the patrol graph.
        robots: the team.
        speeds: every robot's believed speed (the slow robots' cycles over their kept nodes).
        kept: slow robot -> the nodes it keeps (it is not on the tour); the other robots share the tour.
        positions: robot -> the node it will start from (where it is, or the end of its leg under way).
        speed: the fast robots' (nominal) speed.
        turn_rate: the robots' turn rate (rad/s).
        routes: remembered routes of the map.
        ready: robot -> when it can leave ``positions[robot]``, in s after the plan takes effect (:func:`free_at`;
            default 0); ``Plan.travel_s`` counts from that time too.
    """
    ready, routes = ready or {}, routes if routes is not None else RouteCache(graph)
    fast = [r for r in sorted(robots, key=robot_sort_key) if r not in kept]
    taken = {v for nodes in kept.values() for v in nodes}
    nodes = [v for v in graph.nodes if v not in taken]
    if not fast or len(nodes) < max(2, len(fast)):
        return None
    order = routes.order(nodes)
    n, size = len(fast), len(order)
    times, phases, arrays = routes.slots(order, speed, turn_rate, n)
    lap = times[-1]
    gap = lap / n
    index = {v: i for i, v in enumerate(order)}
    fast.sort(key=lambda r: index.get(positions.get(r, order[0]), 0))
    drive = [[ready.get(r, 0.0) + (0.0 if positions.get(r, order[i]) == order[i] else  # [robot's index][entry]
                                   routes.bound(positions[r], order[i], speed, turn_rate)) for i in range(size)]
             for r in fast]
    best: tuple[float, int, int] | None = None
    for phase, needs in enumerate(spacing_needs(drive, phases, arrays)):
        for q, need in enumerate(needs):
            if best is None or need < best[0] - 1e-9:
                best = (need, phase, q)
    assert best is not None
    need, slots, q = best[0], phases[best[1]], best[2]
    if len({i for i, _ in slots}) < n:
        return None  # two robots would enter at one node: the tour is too short to space them
    entries = {fast[(k + q) % n]: slots[k] for k in range(n)}
    starts = sorted(i for i, _ in slots)
    blocks: dict[str, tuple[int, ...]] = {r: tuple(sorted(kept.get(r, ()))) for r in robots}
    for r, (i, _) in entries.items():
        following = next((j for j in starts if j > i), starts[0] + size)
        blocks[r] = tuple(sorted(order[j % size] for j in range(i, following)))
    expected = {r: (gap if r in entries else expected_cycle(graph, blocks[r], speeds[r], turn_rate, routes))
                for r in blocks}
    ordered = {r: blocks[r] for r in sorted(blocks, key=robot_sort_key)}
    note = f"{n} robots, lap {lap:.0f} s"
    return Plan("tour", ordered, expected, note, tuple(order), entries, max(0.0, need))
