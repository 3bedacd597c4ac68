"""Candidate re-partitions around slow robots, scored by their expected max refresh (pure; beyond the paper).

Used by the ``adaptive`` strategy's re-planner (``adaptive_step.py``) and by the ``clairvoyant`` baseline's
search (``deploy/clairvoyant.py``). Given the owner table, the team, the slow robots with their believed
speeds and each slow robot's *anchor* (the node it stands at or drives to), the candidates are:

* ``current``: nothing moves;
* ``relieve`` (room-preserving): every slow robot keeps a share of its own nodes, the ``k`` nodes nearest
  its anchor (anchor first, ``k`` = 0 .. all; a share of one node may also be any other of its nodes,
  where the helpers' detours are shortest), and its other nodes go to the fast robots by the fail-over's
  exact min-max search (``failover.plan_failover``: neighbours first, each helper's own loop kept); the
  other robots' nodes do not move. With several slow robots each keeps the same share size, in turn;
* ``chain``: the chain partition of the whole map over every robot at its believed speed;
* ``tour`` (``plans.tour_plan``), when the robots' positions are given: one closed tour over the fast
  robots, spaced, every slow robot keeping the ``k`` nodes of its own nearest its anchor (``k`` = 1 ..
  all; not 0: a robot left without nodes keeps its last k refresh samples in M_k^r for ever), or, for
  the clairvoyant search only (``any_kept``), one node, any of its own (the tour over the others differs).

The scores are steady-state: a slow robot's drive to the share it keeps is a transient and is not
counted (counting it at the believed slow tail forced the share onto the node it happened to drive to:
museum, r3 poor, seeds 1-3, 114.9 / 114.7 / 114.9 s against 98.4 / 95.8 / 95.9 s without).

A tour needs no owner for its patrol, but the trust statistics do: the owner table gives each robot on
the tour its arc of it (``plans.py``). On the museum the tour beats every owner-based plan once a robot
is slow (bounds, r3 at the poor clip: tour over 7 robots 73.8 s, best room-preserving share 100.9 s),
although with 8 good robots the partition wins (l > h).
"""

from __future__ import annotations

import logging
import functools
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import TYPE_CHECKING, Final

from trustpatrol.authority.core.failover import failover_helpers, plan_failover
from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.model.plans import (
    Plan, RouteCache, blocks_of, chain_plan, expected_cycle, make_plan, tour_plan,
)

if TYPE_CHECKING:
    from trustpatrol.common.model.graph import PatrolGraph

logger = logging.getLogger(__name__)

__all__ = ["KEEP", "best_candidate", "best_plan", "candidate_plans", "relieve_plan"]

#: Placeholder owner of the nodes a slow robot keeps while the fail-over search hands out the others.
KEEP: Final = "\x00keep"


def _share(graph: PatrolGraph, nodes: Sequence[int], anchor: int | None, k: int) -> list[int]:
    """The ``k`` nodes of ``nodes`` nearest ``anchor`` (anchor first; ties by node id)."""
    if not nodes:
        return []
    if anchor is None or anchor not in nodes:
        anchor = min(nodes)
    return sorted(nodes, key=lambda v: (graph.distance(anchor, v), v))[:k]


def relieve_plan(
    graph: PatrolGraph,
    owners: Mapping[int, str],
    robots: Sequence[str],
    speeds: Mapping[str, float],
    anchors: Mapping[str, int | None],
    share: int,
    turn_rate: float,
    routes: RouteCache | None = None,
) -> Plan:
    """Every slow robot (a key of ``anchors``) keeps ``share`` nodes; its others go to the fast robots.

    Args:
        graph: the patrol graph.
        owners: the owner table now.
        robots: the team (robots found dead left out).
        speeds: every robot's believed speed (m/s).
        anchors: slow robot -> the node it is at or heading to (None: unknown).
        share: how many of its nodes each slow robot keeps.
        turn_rate: the robots' turn rate (rad/s).
        routes: remembered routes of the map (a fresh cache if None).
    """
    routes = routes if routes is not None else RouteCache(graph)
    fast = [r for r in sorted(robots, key=robot_sort_key) if r not in anchors]
    working = {v: r for v, r in owners.items() if r in robots}
    for slow in sorted(anchors, key=robot_sort_key):
        mine = sorted(v for v, r in working.items() if r == slow)
        if not mine or not fast:
            continue
        kept = set(_share(graph, mine, anchors[slow], share))
        trial = {v: (KEEP if v in kept else r) for v, r in working.items()}
        helpers = failover_helpers(graph, trial, slow, fast, fast)
        plan = plan_failover(graph, trial, slow, helpers, {h: speeds[h] for h in helpers}, route_length=routes.length)
        working.update(dict(plan.moves))
    return make_plan(graph, "relieve", blocks_of(working, robots), speeds, turn_rate, note=f"share {share}",
                     routes=routes)


def candidate_plans(
    graph: PatrolGraph,
    owners: Mapping[int, str],
    robots: Sequence[str],
    speeds: Mapping[str, float],
    anchors: Mapping[str, int | None],
    turn_rate: float,
    routes: RouteCache | None = None,
    positions: Mapping[str, int] | None = None,
    speed: float | None = None,
    any_kept: bool = False,
) -> list[Plan]:
    """Every candidate of the module docstring, ``current`` first (ties in :func:`best_plan` keep it).

    ``routes``: remembered routes of the map, best kept by the caller for the whole run; ``positions``
    (robot -> the node it starts from) and ``speed`` (nominal): given both, the ``tour`` candidates too;
    ``any_kept``: also the tours where a slow robot keeps any one of its nodes, not only its anchor (the
    clairvoyant search's: scored by simulation, which counts the slow robot's drive to it; the plans'
    scores do not, and at the slow tail that drive cost the re-planner more than the shorter tour saved:
    museum, seed 1, three periods at 181-241 s where the anchor's tour had 121 s).
    """
    routes = routes if routes is not None else RouteCache(graph)
    robots = sorted(robots, key=robot_sort_key)
    plans = [make_plan(graph, "current", blocks_of(owners, robots), speeds, turn_rate, routes=routes)]
    found = (build() for _, build in _candidates(graph, owners, robots, speeds, anchors, turn_rate, routes, positions,
                                                 speed, any_kept))
    return plans + [plan for plan in found if plan is not None]


def best_candidate(current: Plan, graph: PatrolGraph, owners: Mapping[int, str], robots: Sequence[str],
                   speeds: Mapping[str, float], anchors: Mapping[str, int | None], turn_rate: float,
                   routes: RouteCache, positions: Mapping[str, int] | None = None,
                   speed: float | None = None) -> Plan:
    """``best_plan`` of ``current`` and :func:`candidate_plans`' others, without building a candidate whose slow
    robots' kept nodes alone already cost the best score so far (its score is at least that: it cannot be
    strictly better, and the first of equal plans wins). A stalled robot's tail makes every share over one node
    hopeless: museum, r3 untrusted, 7 of 12 candidates skipped."""
    best = current
    for floor, build in _candidates(graph, owners, sorted(robots, key=robot_sort_key), speeds, anchors, turn_rate,
                                    routes, positions, speed, False):
        if floor < best.score and (plan := build()) is not None and plan.score < best.score:
            best = plan
    return best


Candidate = tuple[float, Callable[[], "Plan | None"]]


def _candidates(graph: PatrolGraph, owners: Mapping[int, str], robots: list[str], speeds: Mapping[str, float],
                anchors: Mapping[str, int | None], turn_rate: float, routes: RouteCache,
                positions: Mapping[str, int] | None, speed: float | None, any_kept: bool) -> Iterator[Candidate]:
    """The candidates after ``current``, in :func:`candidate_plans`' order, each as (floor, build): ``build()``
    plans it (None: no such plan), ``floor`` is the largest expected cycle of its slow robots' kept nodes, a
    lower bound of its score (0 for the chain)."""
    if not anchors:
        return
    mine = {slow: sorted(v for v, r in owners.items() if r == slow) for slow in sorted(anchors, key=robot_sort_key)}
    largest = max(len(nodes) for nodes in mine.values())
    fast = any(r not in anchors for r in robots)

    def floor(kept: Mapping[str, Sequence[int]]) -> float:  # a slow robot not in the team is in no plan
        return max((expected_cycle(graph, tuple(sorted(nodes)), speeds[s], turn_rate, routes)
                    for s, nodes in kept.items() if s in robots), default=0.0)

    def relieve(share: int, at: Mapping[str, int | None]) -> dict[str, list[int]]:  # relieve_plan's kept nodes
        return {s: (_share(graph, nodes, at[s], share) if fast else nodes) for s, nodes in mine.items()}

    for share in range(largest):  # keeping all its nodes is ``current`` for that robot
        yield floor(relieve(share, anchors)), functools.partial(relieve_plan, graph, owners, robots, speeds, anchors,
                                                                share, turn_rate, routes)
    for slow, nodes in mine.items():  # a share of one node: any of its nodes, not only the anchor
        for node in (v for v in nodes if v != anchors[slow]):
            at = {**anchors, slow: node}
            yield floor(relieve(1, at)), functools.partial(_relieve_at, graph, owners, robots, speeds, at, node,
                                                           turn_rate, routes)
    if len(robots) <= len(graph.nodes):
        yield 0.0, functools.partial(chain_plan, graph, robots, speeds, turn_rate, routes)
    if positions is None or speed is None:
        return
    for share in range(1, largest + 1):
        kept = {slow: _share(graph, nodes, anchors[slow], share) for slow, nodes in mine.items()}
        yield floor(kept), functools.partial(tour_plan, graph, robots, speeds, kept, positions, speed, turn_rate,
                                             routes)
    for slow, nodes in mine.items() if any_kept else ():  # one node, any of its nodes
        for node in (v for v in nodes if v != anchors[slow]):
            kept = {s: _share(graph, mine[s], anchors[s], 1) for s in mine} | {slow: [node]}
            yield floor(kept), functools.partial(_tour_keeping, graph, robots, speeds, kept, positions, speed,
                                                 turn_rate, routes, f"{slow} keeps {node}")


def _relieve_at(graph: PatrolGraph, owners: Mapping[int, str], robots: Sequence[str], speeds: Mapping[str, float],
                anchors: Mapping[str, int | None], node: int, turn_rate: float, routes: RouteCache) -> Plan:
    plan = relieve_plan(graph, owners, robots, speeds, anchors, 1, turn_rate, routes)
    return Plan(plan.family, plan.blocks, plan.expected_s, f"share 1 at node {node}")


def _tour_keeping(graph: PatrolGraph, robots: Sequence[str], speeds: Mapping[str, float],
                  kept: Mapping[str, Sequence[int]], positions: Mapping[str, int], speed: float, turn_rate: float,
                  routes: RouteCache, note: str) -> Plan | None:
    tour = tour_plan(graph, robots, speeds, kept, positions, speed, turn_rate, routes)
    if tour is None:
        return None
    return Plan(tour.family, tour.blocks, tour.expected_s, f"{tour.note}, {note}", tour.tour, tour.entries,
                tour.travel_s)


def best_plan(plans: Sequence[Plan]) -> Plan:
    """The plan of the smallest expected max refresh (the first of equal ones)."""
    return min(plans, key=lambda p: p.score)
