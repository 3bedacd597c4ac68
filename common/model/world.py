"""The world of a run, built from its scenario: graph, initial partition, N_r, the patrol period P (pure).

Every core of a run derives the same world from the same scenario; nothing in it changes during the run
(the current ownership is each core's :class:`~trustpatrol.common.model.owners.OwnerTable`).
"""

from __future__ import annotations

import functools
import hashlib
import math
from dataclasses import dataclass, field
from pathlib import Path

from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.museum import museum_graph
from trustpatrol.common.model.owners import OwnerTable, all_neighbours, owners_of_blocks
from trustpatrol.common.model.partition import Partition, chain_partition, room_partition


@dataclass(frozen=True)
class World:
    """What every process of a run derives identically from the scenario."""

    graph: PatrolGraph
    partition: Partition
    #: P: the expected max refresh of the largest initial block at nominal speed x ``patrol_period_factor``
    #: (inf for a partition whose blocks all have one node; the cores refuse it)
    period: float = math.nan
    #: N_r of the initial partition, natural order
    neighbours: dict[str, list[str]] = field(default_factory=dict)

    @property
    def robots(self) -> list[str]:
        return self.partition.robots()

    @functools.cached_property
    def team(self) -> frozenset[str]:
        """The robots, one set for every core built from this world (a set per robot was 33 MB for 1,000)."""
        return frozenset(self.partition.robots())

    @functools.cached_property
    def initial_owners(self) -> OwnerTable:
        """The owner table of the initial partition, built once: a template for :meth:`OwnerTable.mirror`
        (never changed itself)."""
        return OwnerTable(self.partition.blocks)

    @classmethod
    def of(cls, graph: PatrolGraph, partition: Partition, scenario: Scenario) -> World:
        """The world of ``graph`` and ``partition`` under ``scenario`` (P and N_r derived)."""
        robots = partition.robots()
        speeds = {r: float(scenario.robots.speed) for r in robots}
        period = float(partition.expected_max_refresh(graph, speeds)) * scenario.monitor.patrol_period_factor
        owners = owners_of_blocks(partition.blocks) if partition.strategy != "cyclic" else {}
        return cls(graph, partition, period, all_neighbours(graph, owners, robots))


def robot_ids(count: int) -> list[str]:
    """The paper's robot names, ``r1``..``rN``."""
    return [f"r{i}" for i in range(1, count + 1)]


@functools.lru_cache(maxsize=16)
def _museum(**params: float) -> PatrolGraph:
    """One museum graph per parameter set, shared by the runs of a process (a graph is read-only; its
    shortest paths are worked out once for all of them)."""
    return museum_graph(**params)


#: Graph files loaded so far, by content (digest and file type): the robots of one host each write their copy of
#: the graph the authority sent (under their run folder) and load it; forked from one warm parent
#: (``deploy/forkserver.py``), they find it loaded, with its shortest paths. A graph is read-only.
_LOADED: dict[str, PatrolGraph] = {}
#: The cache is emptied when it holds this many graphs (a bound on memory, not a tuning knob).
LOADED_LIMIT = 16


def _load(path: str) -> PatrolGraph:
    """The graph of the file at ``path``, loaded once per content (see :data:`_LOADED`)."""
    key = f"{hashlib.sha256(Path(path).read_bytes()).hexdigest()}{Path(path).suffix.lower()}"
    graph = _LOADED.get(key)
    if graph is None:
        if len(_LOADED) >= LOADED_LIMIT:
            _LOADED.clear()
        graph = _LOADED[key] = PatrolGraph.load(path)
    return graph


def build_world(scenario: Scenario) -> World:
    """Load or generate the map and partition it among ``scenario.robots.count`` robots.

    A map whose rooms match the team size gets the room partition (one robot per room, the paper's
    museum); any other map gets the chain partition of the paper's reference [7].
    """
    cfg = scenario.map
    if cfg.kind == "museum":
        params = {k: v for k, v in (("d", cfg.d), ("h", cfg.h), ("l", cfg.l)) if v is not None}
        graph = _museum(**params)
    else:
        graph = _load(cfg.file)
    robots = robot_ids(scenario.robots.count)
    if len(graph.rooms()) == len(robots):
        partition = room_partition(graph, robots)
    else:
        if len(graph.nodes) < len(robots):
            raise ValueError(f"{graph.source}: {len(graph.nodes)} nodes cannot be shared by "
                             f"{len(robots)} robots (robots.count)")
        partition = chain_partition(graph, robots, {r: scenario.robots.speed for r in robots})
    world = World.of(graph, partition, scenario)
    if cfg.blocks:
        _given_blocks(world, cfg.blocks)  # checked even when they take over later
    later = cfg.blocks_from_s > 0.0 or bool(cfg.tour_robots)  # a tour is handed out by the authority
    return world if not cfg.blocks or later else _given_blocks(world, cfg.blocks)


def _given_blocks(world: World, blocks: dict[str, list[int]]) -> World:
    """``world`` started from the scenario's ``map.blocks`` instead (P stays the default partition's).

    Raises:
        ValueError: the blocks leave a node out, name one the graph lacks, or leave a robot out.
    """
    graph = world.graph
    missing = sorted(set(graph.nodes) - {v for nodes in blocks.values() for v in nodes})
    unknown = sorted({v for nodes in blocks.values() for v in nodes} - set(graph.nodes))
    robots = sorted(set(world.robots) - set(blocks))
    for problem, items in (("nodes not in any block", missing), ("nodes not in the graph", unknown),
                           ("robots without a block", robots)):
        if items:
            raise ValueError(f"{graph.source}: map.blocks: {problem}: {items}")
    partition = Partition(world.partition.strategy, {r: tuple(sorted(v)) for r, v in blocks.items()})
    owners = owners_of_blocks(partition.blocks)
    return World(graph, partition, world.period, all_neighbours(graph, owners, partition.robots()))
