"""Closed patrol routes on the metric closure of a patrol graph.

A :class:`Route` is a closed visiting order: the robot goes ``order[0] -> order[1] -> ... -> order[-1]
-> order[0]`` and travels between consecutive nodes along shortest paths of the patrol graph, so every
length here is measured with ``graph.distance`` (the metric closure), never with single edges.

Planning is exact (Held-Karp dynamic programming) for at most :data:`EXACT_LIMIT` nodes. Beyond that a
Christofides tour (networkx) on the metric closure, or a nearest-neighbour tour beyond
:data:`CHRISTOFIDES_LIMIT` nodes, is improved by 2-opt and Or-opt (segments of 1-3 nodes, both
orientations) until neither finds an improving move. Everything is deterministic: nodes are sorted before planning, ties go to the first
candidate, and no randomness is used.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Final

import numpy as np

from trustpatrol.common.model.route_search import local_search as _local_search

if TYPE_CHECKING:
    from trustpatrol.common.model.graph import PatrolGraph

logger = logging.getLogger(__name__)

#: Largest node count planned exactly by Held-Karp (2**11 subsets x 11 x 11 at the limit: about 3 ms). Twelve
#: covers a robot that patrols three museum rooms of four nodes, e.g. its own and two it assists.
EXACT_LIMIT: Final = 12
#: Largest node count whose heuristic start tour is Christofides; larger sets start from nearest neighbour
#: (Christofides' minimum-weight matching grows quickly: about 1 s at 256 scattered points).
CHRISTOFIDES_LIMIT: Final = 300
#: Routes planned so far, per (graph fingerprint, sorted nodes, start). Planning is deterministic, and a run
#: (a sweep of runs on one map even more) plans the same node sets again and again: every robot's block at
#: set-up by the world, the robot and the authority, every candidate of a reassignment, every route edit.
_PLANNED: Final[dict[tuple[str, tuple[int, ...], int | None], Route]] = {}
#: The cache is emptied when it holds this many routes (a bound on memory, not a tuning knob).
PLANNED_LIMIT: Final = 8192


class RouteError(ValueError):
    """Bad input to route planning (unknown node, duplicate node, bad start)."""


@dataclass(frozen=True)
class Route:
    """A closed visiting order and its closed length on ``graph.distance``.

    Attributes:
        order: closed visiting order, each node once; empty for a robot without nodes.
        length: closed length (0 for one node, twice the distance for two nodes).
    """

    order: tuple[int, ...]
    length: float
    _index: dict[int, int] = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        order = tuple(int(n) for n in self.order)
        object.__setattr__(self, "order", order)
        index = {node: i for i, node in enumerate(order)}
        if len(index) != len(order):
            dup = sorted({n for n in order if order.count(n) > 1})
            raise RouteError(f"route.py: Route.order: nodes {dup} appear more than once")
        length = float(self.length)
        if not math.isfinite(length) or length < 0.0:
            raise RouteError(f"route.py: Route.length: {self.length!r} is not a finite non-negative number")
        object.__setattr__(self, "length", length)
        object.__setattr__(self, "_index", index)

    def successor(self, node: int) -> int:
        """The node visited after ``node`` (the route wraps around; a one-node route returns ``node``).

        Raises:
            RouteError: ``node`` is not on the route.
        """
        try:
            i = self._index[node]
        except KeyError:
            raise RouteError(f"route.py: Route.successor: node {node!r} is not on the route") from None
        return self.order[(i + 1) % len(self.order)]

    def __contains__(self, node: object) -> bool:
        return node in self._index

    def __len__(self) -> int:
        return len(self.order)


def route_length(graph: PatrolGraph, order: Sequence[int]) -> float:
    """Closed length of ``order`` on ``graph.distance`` (0 for fewer than two nodes)."""
    order = list(order)
    if len(order) < 2:
        return 0.0
    return float(sum(graph.distance(order[i], order[(i + 1) % len(order)]) for i in range(len(order))))


def plan_route(graph: PatrolGraph, nodes: Iterable[int], start: int | None = None) -> Route:
    """Plan a short closed route through ``nodes``.

    Exact for at most :data:`EXACT_LIMIT` nodes; heuristic beyond (see the module docstring). Without
    ``start`` the route begins at the smallest node; the direction is the one whose second node is the
    smaller of the first node's two tour neighbours, so equal inputs give equal routes.

    Args:
        graph: the patrol graph (distances are its shortest paths).
        nodes: nodes to visit, each once (any order; duplicates are an error).
        start: optional node the order is rotated to begin with; must be among ``nodes``.

    Raises:
        RouteError: duplicate or unknown nodes, or ``start`` not among ``nodes``.
    """
    node_list = _checked_nodes(graph, nodes, "plan_route")
    if start is not None and start not in node_list:
        raise RouteError(f"route.py: plan_route: start {start!r} is not among the route nodes")
    if not node_list:
        return Route((), 0.0)
    node_list.sort()
    key = (graph.fingerprint, tuple(node_list), start)
    route = _PLANNED.get(key)
    if route is None:
        dist = _matrix(graph, node_list, "plan_route")
        tour = _canonical(_solve(dist), node_list.index(start) if start is not None else 0)
        route = _make_route(node_list, tour, dist)
        if len(_PLANNED) >= PLANNED_LIMIT:
            _PLANNED.clear()
        _PLANNED[key] = route
    return route


def add_node(graph: PatrolGraph, route: Route, node: int) -> Route:
    """Add ``node`` by cheapest insertion, then re-optimise (exactly when small).

    The result keeps the route's first node as its start.

    Raises:
        RouteError: ``node`` is already on the route or not in the graph.
    """
    if node in route:
        raise RouteError(f"route.py: add_node: node {node!r} is already on the route")
    _checked_nodes(graph, [node], "add_node")
    if not route.order:
        return Route((int(node),), 0.0)
    start = route.order[0]
    if len(route) + 1 <= EXACT_LIMIT:
        return plan_route(graph, [*route.order, node], start=start)
    node_list = [*route.order, int(node)]
    dist = _matrix(graph, node_list, "add_node")
    n_old = len(route)
    new = n_old
    old = np.arange(n_old)
    nxt = np.roll(old, -1)
    extra = dist[old, new] + dist[new, nxt] - dist[old, nxt]
    pos = int(np.argmin(extra))
    tour = np.concatenate([old[: pos + 1], [new], old[pos + 1 :]])
    tour = _local_search(tour, dist)
    return _make_route(node_list, _rotate(tour, 0), dist)


def remove_node(graph: PatrolGraph, route: Route, node: int) -> Route:
    """Remove ``node`` by shortcutting past it, then re-optimise (exactly when small).

    The result starts at the route's first node, or at the removed node's successor if the first node
    was removed. Removing the last node gives the empty route ``Route((), 0.0)``.

    Raises:
        RouteError: ``node`` is not on the route.
    """
    if node not in route:
        raise RouteError(f"route.py: remove_node: node {node!r} is not on the route")
    if len(route) == 1:
        return Route((), 0.0)
    start = route.order[0] if route.order[0] != node else route.successor(node)
    remaining = [n for n in route.order if n != node]
    if len(remaining) <= EXACT_LIMIT:
        return plan_route(graph, remaining, start=start)
    dist = _matrix(graph, remaining, "remove_node")
    tour = _local_search(np.arange(len(remaining)), dist)
    return _make_route(remaining, _rotate(tour, remaining.index(start)), dist)


# --------------------------------------------------------------------------------------------------
# internals: everything below works on indices 0..n-1 into a distance matrix


def _checked_nodes(graph: PatrolGraph, nodes: Iterable[int], where: str) -> list[int]:
    node_list = [int(n) for n in nodes]
    if len(set(node_list)) != len(node_list):
        dup = sorted({n for n in node_list if node_list.count(n) > 1})
        raise RouteError(f"route.py: {where}: nodes {dup} are given more than once")
    known = graph.node_set
    unknown = sorted(n for n in node_list if n not in known)
    if unknown:
        raise RouteError(f"route.py: {where}: nodes {unknown} are not in the patrol graph {graph.source}")
    return node_list


def _matrix(graph: PatrolGraph, node_list: Sequence[int], where: str) -> np.ndarray:
    dist = np.asarray(graph.distance_matrix(node_list), dtype=float)
    if not np.all(np.isfinite(dist)):
        i, j = (int(x) for x in np.argwhere(~np.isfinite(dist))[0])
        raise RouteError(
            f"route.py: {where}: node {node_list[j]} cannot be reached from node {node_list[i]} in {graph.source}"
        )
    return dist


def _make_route(node_list: Sequence[int], tour: np.ndarray, dist: np.ndarray) -> Route:
    return Route(tuple(int(node_list[i]) for i in tour), _tour_length(tour, dist))


def _tour_length(tour: np.ndarray, dist: np.ndarray) -> float:
    tour = np.asarray(tour, dtype=int)
    if len(tour) < 2:
        return 0.0
    return float(dist[tour, np.roll(tour, -1)].sum())


def _rotate(tour: np.ndarray, first: int) -> np.ndarray:
    tour = np.asarray(tour, dtype=int)
    pos = int(np.flatnonzero(tour == first)[0])
    return np.roll(tour, -pos)


def _canonical(tour: np.ndarray, first: int) -> np.ndarray:
    """Rotate to begin at ``first``; orient so the second node has the smaller index of the two neighbours."""
    tour = _rotate(tour, first)
    if len(tour) >= 3 and tour[1] > tour[-1]:
        tour = np.concatenate([tour[:1], tour[:0:-1]])
    return tour


def _solve(dist: np.ndarray) -> np.ndarray:
    n = len(dist)
    if n <= 3:
        return np.arange(n)
    if n <= EXACT_LIMIT:
        return _held_karp(dist)
    start = _christofides(dist) if n <= CHRISTOFIDES_LIMIT else _greedy(dist)
    return _local_search(start, dist)


def _held_karp(dist: np.ndarray) -> np.ndarray:
    """Optimal closed tour by Held-Karp; node 0 is fixed as the start, subsets are processed by size."""
    n = len(dist)
    m = n - 1  # nodes 1..n-1 are bits 0..m-1
    sub = dist[1:, 1:]
    full = (1 << m) - 1
    cost = np.full((1 << m, m), np.inf)
    parent = np.full((1 << m, m), -1, dtype=np.int64)
    bits = 1 << np.arange(m)
    cost[bits, np.arange(m)] = dist[0, 1:]
    masks = np.arange(1 << m)
    popcount = np.array([bin(x).count("1") for x in range(1 << m)])
    for size in range(2, m + 1):
        layer = masks[popcount == size]
        for j in range(m):
            sel = layer[(layer & bits[j]) != 0]
            prev = sel ^ bits[j]
            cand = cost[prev] + sub[:, j]  # (len(sel), m): arrive at j from k
            k = np.argmin(cand, axis=1)
            cost[sel, j] = cand[np.arange(len(sel)), k]
            parent[sel, j] = k
    last = int(np.argmin(cost[full] + dist[1:, 0]))
    order = []
    mask = full
    while last >= 0:
        order.append(last + 1)
        prev_last = int(parent[mask, last])
        mask ^= 1 << last
        last = prev_last
    order.append(0)
    return np.array(order[::-1], dtype=int)


def _christofides(dist: np.ndarray) -> np.ndarray:
    import networkx as nx  # only here: a process that plans no large route never imports networkx

    n = len(dist)
    complete = nx.Graph()
    complete.add_nodes_from(range(n))
    complete.add_weighted_edges_from((i, j, float(dist[i, j])) for i in range(n) for j in range(i + 1, n))
    cycle = nx.approximation.christofides(complete, weight="weight")
    return np.array(cycle[:-1], dtype=int)


def _greedy(dist: np.ndarray) -> np.ndarray:
    """Nearest-neighbour tour from node 0 (ties to the smallest index)."""
    n = len(dist)
    visited = np.zeros(n, dtype=bool)
    tour = [0]
    visited[0] = True
    for _ in range(n - 1):
        row = np.where(visited, np.inf, dist[tour[-1]])
        nxt = int(np.argmin(row))
        tour.append(nxt)
        visited[nxt] = True
    return np.array(tour, dtype=int)
