"""Single-source shortest paths that stop as soon as the asked-for node is settled, and resume later (pure).

A patrol robot asks for paths to the nodes near it; planning the whole graph from every source (what
``networkx.single_source_dijkstra`` does) costs V log V per source and keeps V paths, which made a team
of 1,000 robots on a grid of 4,000 nodes quadratic in time and memory. :class:`ResumableDijkstra` is the
same algorithm, step for step, as networkx's ``_dijkstra_multisource`` with one source (the same heap
entries with the same tie counter, the same neighbour order, the same ``<`` test that keeps the first
path found among equal ones), interrupted once the target is settled. Dijkstra settles nodes in an order
that does not depend on when it stops, so every distance and path equals the full run's, float for float.
Paths are kept as parent links and built on request.
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Mapping, Sequence

__all__ = ["ResumableDijkstra"]


class ResumableDijkstra:
    """Shortest paths from one source over an adjacency of ``node -> [(neighbour, length), ...]``."""

    __slots__ = ("_adj", "_source", "dist", "_seen", "_parent", "_fringe", "_count", "_hops")

    def __init__(self, adj: Mapping[int, Sequence[tuple[int, float]]], source: int) -> None:
        self._adj = adj
        self._source = source
        #: settled nodes: final distance from the source
        self.dist: dict[int, float] = {}
        self._seen: dict[int, float] = {source: 0}
        self._parent: dict[int, int] = {}
        self._count = itertools.count()
        self._fringe: list[tuple[float, int, int]] = [(0, next(self._count), source)]
        self._hops: dict[int, int] = {}

    def _settle(self, target: int) -> None:
        """Run until ``target`` is settled or nothing is left to settle."""
        dist, seen, parent, fringe, adj, count = \
            self.dist, self._seen, self._parent, self._fringe, self._adj, self._count
        pop, push = heapq.heappop, heapq.heappush
        while fringe and target not in dist:
            d, _, v = pop(fringe)
            if v in dist:
                continue
            dist[v] = d
            for u, cost in adj[v]:
                vu_dist = d + cost
                if u in dist:
                    continue  # lengths are positive: a settled node is never improved
                if u not in seen or vu_dist < seen[u]:
                    seen[u] = vu_dist
                    push(fringe, (vu_dist, next(count), u))
                    parent[u] = v

    def distance(self, target: int) -> float:
        """The shortest distance to ``target`` (``math.inf`` if it cannot be reached)."""
        self._settle(target)
        return self.dist.get(target, math.inf)

    def path(self, target: int) -> list[int] | None:
        """The shortest path to ``target``, both ends included (None if it cannot be reached)."""
        self._settle(target)
        if target not in self.dist:
            return None
        path = [target]
        while path[-1] != self._source:
            path.append(self._parent[path[-1]])
        path.reverse()
        return path

    def hops(self, target: int) -> int:
        """Edges on the shortest path to ``target``, remembered (a leg's bound turns before each of them).

        Raises:
            ValueError: if ``target`` cannot be reached.
        """
        n = self._hops.get(target)
        if n is None:
            path = self.path(target)
            if path is None:
                raise ValueError(f"no path from node {self._source} to node {target}")
            n = self._hops[target] = len(path) - 1
        return n
