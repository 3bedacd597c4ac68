"""Resumable Dijkstra: the same distances and paths as networkx's full search, float for float."""

from __future__ import annotations

import random

import networkx as nx

from trustpatrol.common.model.maps import room_grid
from trustpatrol.common.model.shortest import ResumableDijkstra


def _adjacency(g: nx.Graph) -> dict[int, list[tuple[int, float]]]:
    return {u: [(v, d["length"]) for v, d in nbrs.items()] for u, nbrs in g.adjacency()}


def _random_graph(rnd: random.Random) -> nx.Graph:
    g = nx.Graph()
    n = rnd.randint(2, 40)
    g.add_nodes_from(range(n))
    for _ in range(rnd.randint(n - 1, 3 * n)):
        u, v = rnd.sample(range(n), 2)
        g.add_edge(u, v, length=rnd.choice([1.0, 2.0, 0.5, rnd.uniform(0.1, 3.0)]))  # many equal-length ties
    return g


def test_matches_networkx_in_any_query_order() -> None:
    rnd = random.Random(3)
    for _ in range(200):
        g = _random_graph(rnd)
        adj = _adjacency(g)
        source = rnd.randrange(len(g))
        dist, paths = nx.single_source_dijkstra(g, source, weight="length")
        search = ResumableDijkstra(adj, source)
        targets = list(g.nodes)
        rnd.shuffle(targets)
        for v in targets:
            assert search.distance(v) == dist.get(v, float("inf"))
            assert search.path(v) == paths.get(v)


def test_matches_networkx_on_a_room_grid_and_stops_early() -> None:
    graph = room_grid(6, 6)
    dist, paths = nx.single_source_dijkstra(graph.nx, 0, weight="length")
    search = ResumableDijkstra(_adjacency(graph.nx), 0)
    assert search.path(3) == paths[3] and search.distance(3) == dist[3]
    assert len(search.dist) < len(graph.nodes) // 4  # a node of the same room: most of the grid is not searched
    far = max(dist, key=dist.get)
    assert search.path(far) == paths[far] and graph.path(0, far) == paths[far]
    assert graph.distance(0, far) == dist[far]
