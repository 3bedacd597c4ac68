"""Route costs a local monitor judges by, and which node of an untrusted neighbour it takes (pure).

``E(MaxCycle)`` of an owner (:meth:`RouteCosts.expected_cycle`) is the planned closed route over the
owner's current nodes / nominal speed x ``monitor.expected_cycle_factor``; a one-node owner's cycle is
the 2 pi look-around dwell of :mod:`agents.core.patrol`.

The node to take (``local.node_choice``):

* ``closest`` (:func:`closest_node`): u's node closest by ``graph.distance`` to any of my nodes (ties:
  smallest node id), the paper's literal Fig. 3 rule.
* ``best`` (:func:`best_node`): the node that minimises max(my expected refresh with it, u's expected
  refresh without it), u's speed estimated from the refresh I observe on its nodes, and only if that max
  is below u's current refresh (None otherwise: a node u still has to pass through helps nobody). In
  the paper's simulations the local strategy gave away the side node that shortens the untrusted robot's
  loop by h; on our museum only the closest node of one of three neighbours is that node, ``best`` finds
  it from any neighbour.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any

from trustpatrol.agents.core.kinematics import DWELL_ANGLE
from trustpatrol.common.model.route import plan_route

logger = logging.getLogger(__name__)

__all__ = ["RouteCosts", "best_node", "closest_node"]


class RouteCosts:
    """Planned loop lengths and expected cycles of node sets, remembered per set."""

    def __init__(self, graph: Any, speed: float, turn_rate: float, cycle_factor: float) -> None:
        """Costs on ``graph`` for a good performer (nominal ``speed``, ``turn_rate``) and E(MaxCycle)'s factor."""
        self.graph = graph
        self.speed = float(speed)
        self.turn_rate = float(turn_rate)
        self.cycle_factor = float(cycle_factor)
        self._loops: dict[frozenset[int], float] = {}
        self._cycles: dict[frozenset[int], float] = {}

    def loop_length(self, nodes: Iterable[int]) -> float:
        """``plan_route(graph, nodes).length`` (planning sorts the nodes first, so a set is the key)."""
        key = frozenset(int(v) for v in nodes)
        length = self._loops.get(key)
        if length is None:
            length = self._loops[key] = plan_route(self.graph, key).length
        return length

    def expected_cycle(self, nodes: Iterable[int]) -> float:
        """E(MaxCycle) of an owner of ``nodes``: planned route length / nominal speed x expected_cycle_factor."""
        cycle = self._cycles.get(key := frozenset(nodes))  # an equal set of ints finds it, whatever the ints' type
        if cycle is None:
            key = frozenset(int(v) for v in key)
            base = DWELL_ANGLE / self.turn_rate if len(key) <= 1 else self.loop_length(key) / self.speed
            cycle = self._cycles[key] = base * self.cycle_factor
        return cycle


def closest_node(graph: Any, candidates: Iterable[int], mine: Sequence[int]) -> int | None:
    """The candidate closest (graph.distance) to any of ``mine``; ties to the smallest id."""
    best: tuple[float, int] | None = None
    for v in sorted(int(c) for c in candidates):
        d = min((graph.distance(m, v) for m in mine), default=math.inf)
        if best is None or d < best[0]:
            best = (d, v)
    return None if best is None else best[1]


def best_node(costs: RouteCosts, candidates: Sequence[int], mine: Sequence[int], u_nodes: Sequence[int],
              refresh: Callable[[int], float]) -> int | None:
    """The candidate of u that lowers max(my refresh with it, u's without it) most; None if none lowers it.

    Args:
        costs: the route costs (the nominal speed is mine).
        candidates: u's nodes I may take.
        mine: my nodes.
        u_nodes: all of u's nodes.
        refresh: A_k^v of a node, as I observe it now.
    """
    speed = costs.speed
    observed = max((refresh(v) for v in u_nodes), default=0.0)
    u_loop = costs.loop_length(u_nodes) if len(u_nodes) > 1 else 0.0
    u_speed = min(speed, u_loop / observed) if observed > 0 and u_loop > 0 else speed
    current = u_loop / u_speed if u_loop > 0 else 0.0
    best: tuple[float, float, int] | None = None
    for v in sorted(candidates):
        mine_with = costs.loop_length([*mine, v]) / speed
        rest = [n for n in u_nodes if n != v]
        u_without = costs.loop_length(rest) / u_speed if len(rest) > 1 else 0.0
        key = (max(mine_with, u_without), mine_with, v)
        if key[0] < current and (best is None or key < best):  # only a move that lowers the max
            best = key
    return None if best is None else best[2]
