"""Re-partition of a failed robot's nodes among the robots still alive (pure).

When a robot's process dies (its liveliness token disappears), its current nodes are *orphaned*. The
authority hands every orphaned node to a *helper*: a live robot owning a node joined by a graph edge to an
orphaned node (trusted helpers first; untrusted ones only when no trusted robot borders the orphaned nodes;
any live robot when none borders them). The assignment minimises the largest expected refresh among the
helpers, ``plan_route(own nodes + received nodes).length / speed(helper)``; robots that receive nothing keep
their expected refresh, so this also minimises the team's expected max refresh. Ties go to the smaller sum
of the helpers' expected refreshes, then to the first assignment in (natural robot order, node id) order.

The search is exact for at most ``exact_limit`` orphaned nodes: a dynamic programme over (helper, subset of
orphaned nodes) that enumerates every assignment implicitly (3^n subset pairs per helper, each subset's
route planned once). Beyond the limit a greedy pass gives each node, nearest-first from the helpers' nodes,
to the helper whose expected refresh after taking it is smallest.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Final

from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.model.route import plan_route

if TYPE_CHECKING:
    from trustpatrol.common.model.graph import PatrolGraph

logger = logging.getLogger(__name__)

__all__ = ["EXACT_LIMIT", "FailoverPlan", "failover_helpers", "plan_failover"]

#: Largest number of orphaned nodes searched exactly (3^8 * helpers subset pairs; beyond it, greedy).
EXACT_LIMIT: Final = 8


@dataclass(frozen=True, slots=True)
class FailoverPlan:
    """Where the failed robot's nodes go.

    Attributes:
        robot: the failed robot.
        moves: ``(node, helper)`` pairs, sorted by node.
        expected_s: every helper's expected refresh after the moves (also those receiving nothing).
        max_expected_s: the largest of ``expected_s`` (0.0 when nothing moves).
        method: ``"exact"``, ``"greedy"`` or ``"none"`` (no orphaned node or no live robot).
    """

    robot: str
    moves: tuple[tuple[int, str], ...]
    expected_s: Mapping[str, float]
    max_expected_s: float
    method: str


def failover_helpers(
    graph: PatrolGraph, owners: Mapping[int, str], robot: str, alive: Iterable[str], trusted: Iterable[str]
) -> list[str]:
    """The robots that may take ``robot``'s nodes (see the module docstring), in natural robot order."""
    alive_set = frozenset(alive) - {robot}
    orphaned = [n for n, r in owners.items() if r == robot]
    bordering = {owners[m] for n in orphaned for m in graph.neighbors(n) if m in owners} & alive_set
    trusted_set = frozenset(trusted)
    pool = (bordering & trusted_set) or bordering or alive_set
    return sorted(pool, key=robot_sort_key)


def plan_failover(
    graph: PatrolGraph,
    owners: Mapping[int, str],
    robot: str,
    helpers: Iterable[str],
    speeds: Mapping[str, float],
    *,
    exact_limit: int = EXACT_LIMIT,
    route_length: Callable[[list[int]], float] | None = None,
) -> FailoverPlan:
    """Assign every node of ``robot`` to one of ``helpers`` minimising the helpers' max expected refresh.

    Args:
        graph: the patrol graph.
        owners: the owner table, node -> robot, before the failure.
        robot: the failed robot.
        helpers: the robots that may receive nodes (``failover_helpers``).
        speeds: each helper's speed (m/s), finite and > 0.
        exact_limit: the largest orphaned-node count searched exactly.
        route_length: the closed route length over a node list (default ``plan_route``'s); a caller that
            plans many fail-overs on one map passes a remembering one.
    """
    orphaned = tuple(sorted(n for n, r in owners.items() if r == robot))
    helpers = sorted(dict.fromkeys(h for h in helpers if h != robot), key=robot_sort_key)
    for h in helpers:
        if not (speeds[h] > 0.0 and math.isfinite(speeds[h])):
            raise ValueError(f"failover.py: speeds[{h!r}] must be finite and > 0, got {speeds[h]!r}")
    own = {h: tuple(n for n, r in owners.items() if r == h) for h in helpers}

    @lru_cache(maxsize=None)
    def cost(h: str, mask: int) -> float:
        nodes = [*own[h], *(orphaned[i] for i in range(len(orphaned)) if mask >> i & 1)]
        length = route_length(nodes) if route_length is not None else plan_route(graph, nodes).length
        return length / speeds[h]

    if not orphaned or not helpers:
        expected = {h: cost(h, 0) for h in helpers}
        return FailoverPlan(robot, (), expected, max(expected.values(), default=0.0), "none")
    if len(orphaned) <= exact_limit:
        masks, method = _exact(len(orphaned), helpers, cost), "exact"
    else:
        masks, method = _greedy(graph, orphaned, helpers, own, cost), "greedy"
    moves = tuple(sorted((orphaned[i], h) for h, mask in masks.items() for i in range(len(orphaned)) if mask >> i & 1))
    expected = {h: cost(h, masks.get(h, 0)) for h in helpers}
    return FailoverPlan(robot, moves, expected, max(expected.values()), method)


def _exact(n: int, helpers: list[str], cost) -> dict[str, int]:
    """Optimal masks by DP: best[i][S] = the best (max, sum) giving subset S to helpers i.. (S all given)."""
    full = (1 << n) - 1
    k = len(helpers)
    # best[S] for the suffix of helpers starting at i, built from the last helper backwards
    best: dict[int, tuple[float, float, tuple[int, ...]]] = {}
    last = helpers[-1]
    for s in range(full + 1):
        c = cost(last, s)
        best[s] = (c, c, (s,))
    for i in range(k - 2, -1, -1):
        h = helpers[i]
        nxt: dict[int, tuple[float, float, tuple[int, ...]]] = {}
        for s in range(full + 1):
            choice = None
            t = s
            while True:  # every subset t of s goes to helper i, the rest to helpers i+1..
                c = cost(h, t)
                rest = best[s & ~t]
                cand = (max(c, rest[0]), c + rest[1], (t, *rest[2]))
                if choice is None or _better(cand, choice):
                    choice = cand
                if t == 0:
                    break
                t = (t - 1) & s
            nxt[s] = choice  # type: ignore[assignment]
        best = nxt
    masks = best[full][2]
    return {h: m for h, m in zip(helpers, masks)}


def _better(a: tuple[float, float, tuple[int, ...]], b: tuple[float, float, tuple[int, ...]]) -> bool:
    """Lower max, then lower sum (with a relative tolerance), then the canonical order of the masks."""
    if not math.isclose(a[0], b[0], rel_tol=1e-9, abs_tol=1e-9):
        return a[0] < b[0]
    if not math.isclose(a[1], b[1], rel_tol=1e-9, abs_tol=1e-9):
        return a[1] < b[1]
    return _order_key(a[2]) < _order_key(b[2])


def _order_key(masks: tuple[int, ...]) -> tuple[int, ...]:
    """Earlier helpers taking lower node indices first: compare each node's helper index."""
    n = max((m.bit_length() for m in masks), default=0)
    return tuple(next((i for i, m in enumerate(masks) if m >> j & 1), -1) for j in range(n))


def _greedy(graph: PatrolGraph, orphaned: tuple[int, ...], helpers: list[str], own, cost) -> dict[str, int]:
    """Nearest-first: each orphaned node to the helper whose expected refresh after taking it is smallest."""
    masks = {h: 0 for h in helpers}
    held = {h: list(own[h]) for h in helpers}
    left = set(range(len(orphaned)))
    while left:
        def gap(i: int) -> float:
            return min((graph.distance(orphaned[i], m) for h in helpers for m in held[h]), default=0.0)
        i = min(left, key=lambda j: (gap(j), orphaned[j]))
        h = min(helpers, key=lambda g: (cost(g, masks[g] | 1 << i), helpers.index(g)))
        masks[h] |= 1 << i
        held[h].append(orphaned[i])
        left.discard(i)
    return masks
