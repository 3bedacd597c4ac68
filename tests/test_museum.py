"""Tests for common.model.museum: the paper's 8-room museum graph."""

from __future__ import annotations

import itertools
import math

import networkx
import pytest

from trustpatrol.common.model.museum import D_DEFAULT, L_DEFAULT, museum_graph

SQRT2 = math.sqrt(2.0)
# the paper's Section VI.A layout, drawn by hand: north row 1 3 2 4, south row 8 5 7 6
EXPECTED_NEIGHBOURS = {
    1: {3, 8}, 3: {1, 2, 5}, 2: {3, 4, 7}, 4: {2, 6},
    8: {1, 5}, 5: {8, 3, 7}, 7: {5, 2, 6}, 6: {7, 4},
}
# (column, row) of each room's 7.5 m x 5 m cell; row 0 is north (y in [5, 10])
CELLS = {1: (0, 0), 3: (1, 0), 2: (2, 0), 4: (3, 0), 8: (0, 1), 5: (1, 1), 7: (2, 1), 6: (3, 1)}
OTHER = (2.0, 3.0, 6.0)  # another valid (d, h, l)


def ids(room: int) -> list[int]:
    return [4 * (room - 1) + k for k in range(4)]


def best_loop(graph, nodes) -> float:
    """Brute force: shortest closed walk visiting ``nodes`` (graph metric)."""
    first, *rest = nodes
    best = math.inf
    for order in itertools.permutations(rest):
        cycle = [first, *order, first]
        best = min(best, sum(graph.distance(a, b) for a, b in zip(cycle, cycle[1:])))
    return best


def test_nodes_and_rooms():
    g = museum_graph()
    assert g.nodes == list(range(32))
    assert g.rooms() == {room: ids(room) for room in range(1, 9)}
    assert networkx.is_connected(g.nx)


@pytest.mark.parametrize("args", [(), OTHER], ids=["default", "other"])
def test_room_neighbours(args):
    g = museum_graph(*args)
    neighbours = g.room_neighbours()
    assert neighbours == EXPECTED_NEIGHBOURS
    assert neighbours[3] == {1, 2, 5}
    assert {4, 7} <= neighbours[6]
    for room, others in neighbours.items():
        corner = CELLS[room][0] in (0, 3)
        assert len(others) == (2 if corner else 3)


@pytest.mark.parametrize("d, h, l", [(D_DEFAULT, SQRT2 * D_DEFAULT, L_DEFAULT), OTHER, (2.0, 1.8, 6.0)])
def test_in_room_loop_is_2d_plus_2h(d, h, l):
    g = museum_graph(d, h, l)
    for room in range(1, 9):
        assert best_loop(g, ids(room)) == pytest.approx(2 * d + 2 * h)


def test_in_room_edges_match_geometry():
    d, h, _ = OTHER
    g = museum_graph(*OTHER)
    for room in range(1, 9):
        a, b, c, dd = ids(room)
        pos = g.position
        for u, v, length in [(a, b, d), (a, dd, d), (b, c, h), (dd, c, h), (b, dd, SQRT2 * d)]:
            assert g.edge_length(u, v) == pytest.approx(length)
            assert math.dist(pos(u), pos(v)) == pytest.approx(length)
        assert not g.nx.has_edge(a, c)


@pytest.mark.parametrize("d", [D_DEFAULT, 2.0])
def test_loop_without_c_is_2d_plus_h(d):
    g = museum_graph(d)  # h defaults to sqrt(2) d
    h = SQRT2 * d
    for room in range(1, 9):
        a, b, _c, dd = ids(room)
        assert best_loop(g, [a, b, dd]) == pytest.approx(2 * d + h)


def test_layout_fits_30_by_10():
    g = museum_graph()
    s = g.summary()
    assert abs(s["width"] - 30.0) < 3.0 and abs(s["height"] - 10.0) < 3.0
    for room, (col, row) in CELLS.items():
        x0, y0 = 7.5 * col, 5.0 if row == 0 else 0.0
        for node in ids(room):
            x, y = g.position(node)
            margin = min(x - x0, x0 + 7.5 - x, y - y0, y0 + 5.0 - y)
            assert margin > 0.5, (room, node, margin)


@pytest.mark.parametrize("args", [(), OTHER], ids=["default", "other"])
def test_corridor_edges(args):
    g = museum_graph(*args)
    l = args[2] if args else L_DEFAULT
    corridors = [(u, v, data) for u, v, data in g.nx.edges(data=True) if g.room(u) != g.room(v)]
    assert len(corridors) == 10  # one per adjacent pair of a 2 x 4 grid: 2 * 3 + 4
    pairs = {frozenset((g.room(u), g.room(v))) for u, v, _ in corridors}
    assert pairs == {frozenset((a, b)) for a, others in EXPECTED_NEIGHBOURS.items() for b in others}
    for u, v, data in corridors:
        assert data["length"] == pytest.approx(l)
        # the corridor joins the closest pair of nodes of the two rooms
        closest = min(math.dist(g.position(p), g.position(q)) for p in ids(g.room(u)) for q in ids(g.room(v)))
        assert math.dist(g.position(u), g.position(v)) == pytest.approx(closest)
    # every middle room has three different doorway nodes
    doors = {room: set() for room in range(1, 9)}
    for u, v, _ in corridors:
        doors[g.room(u)].add(u)
        doors[g.room(v)].add(v)
    for room, nodes in doors.items():
        assert len(nodes) == len(EXPECTED_NEIGHBOURS[room])


@pytest.mark.parametrize("kwargs, name", [
    ({"d": 0.0}, "d="),
    ({"d": -1.0}, "d="),
    ({"d": math.inf}, "d="),
    ({"h": 1.0}, "h="),          # <= 2.5 / sqrt(2) = 1.77: not convex
    ({"h": -3.0}, "h="),
    ({"l": 3.0}, "l="),          # shorter than the 4.19 m doorway gap
    ({"l": 0.0}, "l="),
    ({"d": 5.0}, "d="),          # the room shape no longer fits
])
def test_bad_parameters(kwargs, name):
    with pytest.raises(ValueError, match=name):
        museum_graph(**kwargs)


def test_short_corridor_message_gives_minimum():
    with pytest.raises(ValueError, match=r"l=4\.0 .*need l >= 4\.1"):
        museum_graph(l=4.0)


def min_cover(graph, nodes, k: int) -> float:
    """Brute force: least total in-room length of k walks that together visit all ``nodes``."""
    room = graph.nx.subgraph(nodes)
    dist = dict(networkx.all_pairs_dijkstra_path_length(room, weight="length"))
    best = math.inf
    for order in itertools.permutations(nodes):
        for cuts in itertools.combinations(range(1, len(nodes)), k - 1):
            bounds = (0, *cuts, len(nodes))
            total = sum(dist[order[i]][order[i + 1]]
                        for lo, hi in zip(bounds, bounds[1:]) for i in range(lo, hi - 1))
            best = min(best, total)
    return best


def test_partition_beats_cyclic_tour():
    """Max in-room loop 2d+2h < (shortest closed walk through all 32 nodes) / 8 for the defaults.

    Lower bound: a closed walk splits into in-room segments joined by corridor traversals (length l
    each), one traversal per segment. If room r is entered k_r times its segments are k_r walks covering
    its 4 nodes, so the walk costs at least sum_r min_k (k l + cover_r(k)). Upper bound: Christofides'
    tour on the metric closure.
    """
    g = museum_graph()
    d, h, l = D_DEFAULT, SQRT2 * D_DEFAULT, L_DEFAULT
    partition = max(best_loop(g, ids(room)) for room in range(1, 9))
    assert partition == pytest.approx(2 * d + 2 * h)

    lower = sum(min(k * l + min_cover(g, ids(room), k) for k in range(1, 5)) for room in range(1, 9))
    assert lower == pytest.approx(8 * (2 * d + h + l))  # the docstring's T >= 8(2d + h) + 8l

    closure = networkx.Graph()
    for u, v in itertools.combinations(g.nodes, 2):
        closure.add_edge(u, v, weight=g.distance(u, v))
    tour = networkx.approximation.traveling_salesman_problem(closure, weight="weight", cycle=True)
    assert sorted(set(tour)) == g.nodes
    upper = sum(closure.edges[a, b]["weight"] for a, b in zip(tour, tour[1:]))
    assert lower <= upper + 1e-9
    assert partition < lower / 8 <= upper / 8
