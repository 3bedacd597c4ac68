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
  believed speeds, so a slow robot's block shrinks with its speed (a single node costs nothing there).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from trustpatrol.common.model.partition import chain_partition, robot_sort_key
from trustpatrol.common.model.route import plan_route

if TYPE_CHECKING:
    from trustpatrol.common.model.graph import PatrolGraph

logger = logging.getLogger(__name__)

__all__ = ["Plan", "RouteCache", "blocks_of", "chain_plan", "expected_cycle", "leg_bound", "make_plan"]

#: Most routes a :class:`RouteCache` keeps (then it starts afresh).
ROUTE_CACHE_SIZE = 200_000


class RouteCache:
    """``plan_route`` per node set, remembered: candidate plans of one map share most of their routes."""

    def __init__(self, graph: PatrolGraph) -> None:
        self.graph = graph
        self._routes: dict[frozenset[int], tuple[int, ...]] = {}

    def order(self, nodes: Iterable[int]) -> tuple[int, ...]:
        """The route order over ``nodes`` (``plan_route``'s)."""
        key = frozenset(nodes)
        found = self._routes.get(key)
        if found is None:
            if len(self._routes) >= ROUTE_CACHE_SIZE:
                self._routes.clear()
            found = self._routes[key] = plan_route(self.graph, sorted(key)).order
        return found

    def length(self, nodes: Iterable[int]) -> float:
        """The closed length of the route over ``nodes``."""
        order = self.order(nodes)
        return sum(self.graph.distance(a, b) for a, b in zip(order, (*order[1:], order[0]))) if len(order) > 1 else 0.0


def leg_bound(graph: PatrolGraph, a: int, b: int, speed: float, turn_rate: float) -> float:
    """The longest a leg from node ``a`` to node ``b`` takes at max speed ``speed`` (s).

    The shortest path's length over ``speed`` plus a turn of at most pi before each of its segments; a
    leg from a node to itself is the dwell, a full turn (2 pi) in place.
    """
    if a == b:
        return 2.0 * math.pi / turn_rate
    segments = len(graph.path(a, b)) - 1
    return graph.distance(a, b) / speed + segments * math.pi / turn_rate


def expected_cycle(graph: PatrolGraph, nodes: Sequence[int], speed: float, turn_rate: float,
                   routes: RouteCache | None = None) -> float:
    """The bound of one loop of the route over ``nodes`` at ``speed`` (0.0 for no node)."""
    if not nodes:
        return 0.0
    order = routes.order(nodes) if routes is not None else plan_route(graph, nodes).order
    return sum(leg_bound(graph, a, b, speed, turn_rate) for a, b in zip(order, (*order[1:], order[0])))


@dataclass(frozen=True)
class Plan:
    """One candidate assignment.

    Attributes:
        family: where it comes from (``current``, ``chain``, ``relieve``, ...).
        blocks: robot -> its nodes (sorted), every robot of the team (possibly with no node).
        expected_s: robot -> its expected cycle at its believed speed.
        note: what distinguishes it within its family (the slow robot's share, say).
    """

    family: str
    blocks: Mapping[str, tuple[int, ...]]
    expected_s: Mapping[str, float]
    note: str = ""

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
    """The chain partition over ``robots`` with their believed ``speeds`` (see the module docstring)."""
    partition = chain_partition(graph, sorted(robots, key=robot_sort_key), speeds)
    return make_plan(graph, "chain", dict(partition.blocks), speeds, turn_rate, routes=routes)
