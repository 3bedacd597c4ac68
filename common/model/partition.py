"""Partitions of the patrol graph among robots: per room, chain (Pasqualetti et al.) and cyclic.

* ``room``: room ``i`` (in ascending room id) goes to ``robots[i-1]``; each robot loops its room.
* ``chain``: the paper's choice (Section IV.A, ref. [7]: Pasqualetti, Franchi, Bullo, IEEE T-RO 2012).
  One closed tour over all nodes is planned; removing one tour edge makes a chain; the chain is cut into
  contiguous blocks, robot ``k`` (in the given order) taking block ``k``. A block's cost is
  ``2 * span / speed`` (the robot sweeps its segment back and forth; a single node costs 0) and the cuts
  minimise the largest cost (:func:`chain_cuts`, exact for the given order). Every cut of the tour is
  tried and the best is kept.
* ``cyclic``: all robots share one closed tour, spaced evenly along it; each robot's block is the whole
  tour rotated to begin at its own starting node.

Expected refresh (the time between two visits of a node in steady state):

* room / chain: the robot loops its block along :func:`~common.model.route.plan_route`, so its refresh is
  ``route length / speed``. (The chain's sweep cost ``2 * span / speed`` bounds this from above.)
* cyclic: ``tour length / (N * v)`` for every robot, where ``v`` is the *minimum* speed of the team: robots
  spaced evenly can only stay evenly spaced if they move together at the slowest one's pace.
"""

from __future__ import annotations

import functools
import logging
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Final

import numpy as np

from trustpatrol.common.model.chain_solver import best_cut, solve_chain
from trustpatrol.common.model.route import plan_route, route_length

if TYPE_CHECKING:
    from trustpatrol.common.model.graph import PatrolGraph

logger = logging.getLogger(__name__)

STRATEGIES: Final = ("room", "chain", "cyclic")
_ROBOT_ID: Final = re.compile(r"^r(\d+)$")


class PartitionError(ValueError):
    """Bad input to partitioning (unknown robot or node, bad speed, graph without rooms)."""


def robot_sort_key(robot: str) -> tuple[int, float, str]:
    """Natural order r1 < r2 < ... < r10; ids not of the form ``r<int>`` come after, by string."""
    match = _ROBOT_ID.match(robot)
    return (0, int(match.group(1)), robot) if match else (1, 0.0, robot)


@dataclass(frozen=True)
class Partition:
    """An assignment of patrol nodes to robots.

    Attributes:
        strategy: ``"room"``, ``"chain"`` or ``"cyclic"``.
        blocks: robot id -> its nodes (room: sorted; chain: chain order; cyclic: the full tour, rotated
            to begin at the robot's evenly spaced starting node). Stored read-only in natural robot order.
    """

    strategy: str
    blocks: Mapping[str, tuple[int, ...]]
    _owner: dict[int, str] = field(init=False, repr=False, compare=False, hash=False)

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise PartitionError(f"partition.py: Partition.strategy: {self.strategy!r} is not one of {STRATEGIES}")
        if not self.blocks:
            raise PartitionError("partition.py: Partition.blocks: no robots")
        ordered = {r: tuple(int(n) for n in self.blocks[r]) for r in sorted(self.blocks, key=robot_sort_key)}
        owner: dict[int, str] = {}
        for robot, nodes in ordered.items():
            if len(set(nodes)) != len(nodes):
                raise PartitionError(f"partition.py: Partition.blocks[{robot!r}]: a node appears more than once")
            if self.strategy != "cyclic":
                for node in nodes:
                    if node in owner:
                        raise PartitionError(
                            f"partition.py: Partition.blocks: node {node} is in both {owner[node]!r} and {robot!r}"
                        )
                    owner[node] = robot
        if self.strategy == "cyclic":
            _check_rotations(ordered)
        object.__setattr__(self, "blocks", MappingProxyType(ordered))
        object.__setattr__(self, "_owner", owner)

    def owner(self, node: int) -> str:
        """The robot patrolling ``node``.

        Raises:
            PartitionError: the partition is cyclic (every node is shared) or ``node`` is in no block.
        """
        if self.strategy == "cyclic":
            raise PartitionError(f"partition.py: Partition.owner: node {node!r} is shared by all robots (cyclic)")
        try:
            return self._owner[node]
        except KeyError:
            raise PartitionError(f"partition.py: Partition.owner: node {node!r} is in no block") from None

    def robots(self) -> list[str]:
        """Robot ids in natural order (r1, r2, ..., r10)."""
        return list(self.blocks)

    def expected_refresh(self, graph: PatrolGraph, speeds: Mapping[str, float]) -> dict[str, float]:
        """Steady-state refresh time of each robot's nodes (see the module docstring for the model).

        A robot with no node, or one node, has refresh 0.

        Raises:
            PartitionError: a robot's speed is missing, not finite or not positive.
        """
        _check_speeds(self.robots(), speeds, "Partition.expected_refresh")
        if self.strategy == "cyclic":
            robots = self.robots()
            tour = self.blocks[robots[0]]
            slowest = min(float(speeds[r]) for r in robots)
            refresh = route_length(graph, tour) / (len(robots) * slowest)
            return {r: refresh for r in robots}
        return {r: plan_route(graph, nodes).length / float(speeds[r]) for r, nodes in self.blocks.items()}

    def expected_max_refresh(self, graph: PatrolGraph, speeds: Mapping[str, float]) -> float:
        """Largest :meth:`expected_refresh` over the robots."""
        return max(self.expected_refresh(graph, speeds).values(), default=0.0)


def default_robots(count: int) -> list[str]:
    """``["r1", ..., "r<count>"]``."""
    return [f"r{i}" for i in range(1, count + 1)]


def room_partition(graph: PatrolGraph, robots: Sequence[str] | None = None) -> Partition:
    """One room per robot: the i-th room in ascending room id goes to ``robots[i-1]`` (default r1..rN).

    Raises:
        PartitionError: the graph has no rooms, some node has none, or the robot count differs from the
            room count.
    """
    rooms = graph.rooms()
    if not rooms:
        raise PartitionError(f"partition.py: room_partition: graph {graph.source} has no rooms")
    roomless = sorted(n for n in graph.nodes if graph.room(n) is None)
    if roomless:
        raise PartitionError(f"partition.py: room_partition: nodes {roomless} of {graph.source} have no room")
    room_ids = sorted(rooms)
    robots = default_robots(len(room_ids)) if robots is None else list(robots)
    _check_robots(robots, "room_partition")
    if len(robots) != len(room_ids):
        raise PartitionError(
            f"partition.py: room_partition: {len(robots)} robots for {len(room_ids)} rooms of {graph.source}"
        )
    return Partition("room", {robot: tuple(sorted(rooms[room])) for robot, room in zip(robots, room_ids)})


def chain_cuts(edge_lengths: Sequence[float], speeds: Sequence[float]) -> tuple[list[tuple[int, int]], float]:
    """Optimal min-max partition of a chain into contiguous blocks, robots in the given order.

    The chain has ``n = len(edge_lengths) + 1`` nodes; edge ``i`` joins nodes ``i`` and ``i + 1``. Robot
    ``k`` gets the block ``[start_k, end_k)`` of node indices (``end_k == start_{k+1}``); its cost is
    ``2 * span / speeds[k]``. The largest cost is minimised by bisection on the value with an exact greedy
    feasibility test (each robot in turn takes the longest segment within the value, which maximises the
    covered prefix), so the result is optimal up to floating-point rounding. When ``n >= len(speeds)``
    every robot gets at least one node; otherwise the first ``n`` robots get one node each and the rest
    the empty block ``(n, n)``.

    Returns:
        ``(blocks, value)``: one ``(start, end)`` per robot and the largest block cost.

    Raises:
        PartitionError: no robots, a speed that is not finite and positive, or an edge length that is
            not finite and non-negative.
    """
    edges = np.asarray(list(edge_lengths), dtype=float).reshape(-1)
    s = _speed_array(speeds, "chain_cuts")
    if edges.size and (not np.all(np.isfinite(edges)) or edges.min() < 0):
        raise PartitionError("partition.py: chain_cuts: edge_lengths must be finite and non-negative")
    n, m = edges.size + 1, s.size
    if n <= m:
        blocks = [(i, i + 1) for i in range(n)] + [(n, n)] * (m - n)
        return blocks, 0.0
    prefix = np.concatenate([[0.0], np.cumsum(edges)])
    starts, ends, value = solve_chain(prefix.tolist(), 0, n, s.tolist())
    return list(zip(starts, ends)), value


def chain_partition(graph: PatrolGraph, robots: Sequence[str], speeds: Mapping[str, float]) -> Partition:
    """Chain partition of the paper (Section IV.A): best cut of one closed tour, split by :func:`chain_cuts`.

    The tour is :func:`~common.model.route.plan_route` over all nodes; chain edges are ``graph.distance``
    between consecutive tour nodes. Every one of the ``n`` cuts is solved (``chain_solver.best_cut``); the cut
    with the smallest optimal value wins (ties: the earliest cut). Blocks list their nodes in chain order.

    Raises:
        PartitionError: no robots, duplicate robots, or a missing or non-positive speed.
    """
    robots = list(robots)
    _check_robots(robots, "chain_partition")
    _check_speeds(robots, speeds, "chain_partition")
    s = np.array([float(speeds[r]) for r in robots])
    tour, prefix = _chain_tour(graph)
    n, m = len(tour), len(robots)
    if n <= m:
        blocks: dict[str, tuple[int, ...]] = {r: ((tour[k],) if k < n else ()) for k, r in enumerate(robots)}
        return Partition("chain", blocks)
    best, starts, ends = best_cut(prefix, n, s)
    logger.debug("chain_partition: best cut before tour index %d", best)
    blocks = {r: tuple(tour[i % n] for i in range(starts[k], ends[k])) for k, r in enumerate(robots)}
    return Partition("chain", blocks)


@functools.lru_cache(maxsize=8)
def _chain_tour(graph: PatrolGraph) -> tuple[tuple[int, ...], np.ndarray]:
    """The closed tour over every node and the positions along it twice round (read-only), per graph: the
    ``adaptive`` re-planner asks for a chain partition with new speeds while its map stays the same."""
    tour = tuple(plan_route(graph, graph.nodes).order)
    n = len(tour)
    dist = np.asarray(graph.distance_matrix(tour), dtype=float)
    idx = np.arange(n)
    edges = dist[idx, (idx + 1) % n]  # edge i joins tour[i] and tour[i+1]
    prefix = np.concatenate([[0.0], np.cumsum(np.concatenate([edges, edges]))])
    prefix.setflags(write=False)
    return tour, prefix


def cyclic_partition(graph: PatrolGraph, robots: Sequence[str]) -> Partition:
    """All robots on one closed tour, evenly spaced.

    Robot ``k`` (0-based, in the given order) starts at the tour node whose arc position is nearest to
    ``k * L / N`` (``L`` the tour length; ties to the earlier node); its block is the tour rotated to
    begin there.

    Raises:
        PartitionError: no robots or duplicate robots.
    """
    robots = list(robots)
    _check_robots(robots, "cyclic_partition")
    tour = list(plan_route(graph, graph.nodes).order)
    if not tour:
        raise PartitionError(f"partition.py: cyclic_partition: graph {graph.source} has no nodes")
    legs = [graph.distance(tour[i], tour[i + 1]) for i in range(len(tour) - 1)]
    position = np.concatenate([[0.0], np.cumsum(legs)])
    total = route_length(graph, tour)
    blocks = {}
    for k, robot in enumerate(robots):
        first = int(np.argmin(np.abs(position - k * total / len(robots))))
        blocks[robot] = tuple(tour[first:] + tour[:first])
    return Partition("cyclic", blocks)


# --------------------------------------------------------------------------------------------------
# internals


def _speed_array(speeds: Sequence[float], where: str) -> np.ndarray:
    s = np.asarray(list(speeds), dtype=float).reshape(-1)
    if s.size == 0:
        raise PartitionError(f"partition.py: {where}: speeds: no robots")
    if not np.all(np.isfinite(s)) or s.min() <= 0:
        raise PartitionError(
            f"partition.py: {where}: speeds: every speed must be finite and positive, got {s.tolist()}"
        )
    return s


def _check_robots(robots: Sequence[str], where: str) -> None:
    if not robots:
        raise PartitionError(f"partition.py: {where}: robots: no robots")
    if len(set(robots)) != len(robots):
        raise PartitionError(f"partition.py: {where}: robots: duplicate ids in {list(robots)}")


def _check_speeds(robots: Sequence[str], speeds: Mapping[str, float], where: str) -> None:
    missing = [r for r in robots if r not in speeds]
    if missing:
        raise PartitionError(f"partition.py: {where}: speeds: no speed for robots {missing}")
    _speed_array([speeds[r] for r in robots], where)


def _check_rotations(blocks: Mapping[str, tuple[int, ...]]) -> None:
    tours = list(blocks.items())
    ref_robot, ref = tours[0]
    for robot, tour in tours[1:]:
        if set(tour) != set(ref) or len(tour) != len(ref):
            raise PartitionError(f"partition.py: Partition.blocks[{robot!r}]: cyclic tour differs from {ref_robot!r}'s")
        if ref:
            i = ref.index(tour[0])
            if ref[i:] + ref[:i] != tour:
                raise PartitionError(
                    f"partition.py: Partition.blocks[{robot!r}]: not a rotation of {ref_robot!r}'s cyclic tour"
                )
