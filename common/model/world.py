"""The world of a run, built from its scenario: the patrol graph and the initial partition (pure)."""

from __future__ import annotations

from dataclasses import dataclass

from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.museum import museum_graph
from trustpatrol.common.model.partition import Partition, chain_partition, room_partition


@dataclass(frozen=True)
class World:
    """What every process of a run derives identically from the scenario."""

    graph: PatrolGraph
    partition: Partition

    @property
    def robots(self) -> list[str]:
        return self.partition.robots()


def robot_ids(count: int) -> list[str]:
    """The paper's robot names, ``r1``..``rN``."""
    return [f"r{i}" for i in range(1, count + 1)]


def build_world(scenario: Scenario) -> World:
    """Load or generate the map and partition it among ``scenario.robots.count`` robots.

    A map whose rooms match the team size gets the room partition (one robot per room, the paper's
    museum); any other map gets the chain partition of the paper's reference [7].
    """
    cfg = scenario.map
    if cfg.kind == "museum":
        params = {k: v for k, v in (("d", cfg.d), ("h", cfg.h), ("l", cfg.l)) if v is not None}
        graph = museum_graph(**params)
    else:
        graph = PatrolGraph.load(cfg.file)
    robots = robot_ids(scenario.robots.count)
    if len(graph.rooms()) == len(robots):
        partition = room_partition(graph, robots)
    else:
        if len(graph.nodes) < len(robots):
            raise ValueError(f"{graph.source}: {len(graph.nodes)} nodes cannot be shared by "
                             f"{len(robots)} robots (robots.count)")
        partition = chain_partition(graph, robots, {r: scenario.robots.speed for r in robots})
    return World(graph, partition)
