"""Tests for common/route.py: exact and heuristic closed routes, insertion and removal.

Expected values come from brute force over permutations, geometry (points in convex position: the optimal
tour is the hull order) and grid parity (an even grid has a Hamiltonian cycle of unit legs, an odd x odd one
needs one leg of 2), or independent networkx routines (MST, Christofides), never from the code under test.
"""

from __future__ import annotations

import itertools
import math

import networkx as nx
import numpy as np
import pytest

from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.route import EXACT_LIMIT, Route, add_node, plan_route, remove_node, route_length

# ------------------------------------------------------------------------------------------ helpers


def complete_graph(points: np.ndarray, ids: list[int] | None = None) -> PatrolGraph:
    """Complete graph with Euclidean edge lengths."""
    ids = list(range(len(points))) if ids is None else ids
    g = nx.Graph()
    for node, (x, y) in zip(ids, points):
        g.add_node(node, x=float(x), y=float(y))
    for (a, pa), (b, pb) in itertools.combinations(zip(ids, points), 2):
        g.add_edge(a, b, length=float(math.dist(pa, pb)))
    return PatrolGraph(g)


def geometric_graph(n: int, seed: int) -> PatrolGraph:
    """Connected random geometric graph with Euclidean lengths (not complete: paths go through other nodes)."""
    for attempt in range(100):
        g = nx.random_geometric_graph(n, 0.45, seed=seed * 1000 + attempt)
        if nx.is_connected(g):
            break
    else:
        raise AssertionError("no connected geometric graph")
    h = nx.Graph()
    for node, data in g.nodes(data=True):
        h.add_node(node, x=float(data["pos"][0]), y=float(data["pos"][1]))
    for u, v in g.edges:
        h.add_edge(u, v, length=math.dist(g.nodes[u]["pos"], g.nodes[v]["pos"]))
    return PatrolGraph(h)


def grid_graph(a: int, b: int) -> PatrolGraph:
    g = nx.grid_2d_graph(a, b)
    index = {u: i for i, u in enumerate(sorted(g.nodes))}
    h = nx.Graph()
    for u in g.nodes:
        h.add_node(index[u], x=float(u[0]), y=float(u[1]))
    for u, v in g.edges:
        h.add_edge(index[u], index[v], length=1.0)
    return PatrolGraph(h)


def closed_length(graph: PatrolGraph, order: list[int] | tuple[int, ...]) -> float:
    order = list(order)
    if len(order) < 2:
        return 0.0
    return sum(graph.distance(order[i], order[(i + 1) % len(order)]) for i in range(len(order)))


def brute_force(graph: PatrolGraph, nodes: list[int]) -> float:
    first, rest = nodes[0], nodes[1:]
    return min(closed_length(graph, [first, *perm]) for perm in itertools.permutations(rest))


def circle_points(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    angles = np.sort(rng.uniform(0.0, 2 * math.pi, n))
    return np.column_stack([5 + 4 * np.cos(angles), 5 + 4 * np.sin(angles)]), angles


def same_cycle(a: tuple[int, ...], b: tuple[int, ...]) -> bool:
    """True if ``a`` and ``b`` are the same closed cycle up to rotation and direction."""
    if len(a) != len(b) or set(a) != set(b):
        return False
    if not a:
        return True
    i = b.index(a[0])
    forward = b[i:] + b[:i]
    backward = (forward[0],) + forward[:0:-1]
    return a in (forward, backward)


def assert_valid(route: Route, graph: PatrolGraph, nodes: set[int]) -> None:
    assert sorted(route.order) == sorted(nodes)
    assert len(route.order) == len(set(route.order))
    assert route.length == pytest.approx(closed_length(graph, route.order), rel=1e-9, abs=1e-12)


# ------------------------------------------------------------------------------------------ Route


def test_route_basics() -> None:
    route = Route((3, 1, 2), 7.0)
    assert route.successor(3) == 1 and route.successor(2) == 3
    assert 1 in route and 5 not in route
    assert len(route) == 3
    assert Route((4,), 0.0).successor(4) == 4
    with pytest.raises(ValueError):
        route.successor(5)
    with pytest.raises(ValueError):
        Route((1, 2, 1), 3.0)
    with pytest.raises(ValueError):
        Route((1, 2), -1.0)


def test_route_length_by_hand() -> None:
    # unit square 0-1-2-3 with only its four sides: distance(0, 2) = distance(1, 3) = 2
    g = nx.Graph()
    for node, (x, y) in enumerate([(0, 0), (1, 0), (1, 1), (0, 1)]):
        g.add_node(node, x=float(x), y=float(y))
    for u, v in [(0, 1), (1, 2), (2, 3), (3, 0)]:
        g.add_edge(u, v, length=1.0)
    graph = PatrolGraph(g)
    assert route_length(graph, [0, 1, 2, 3]) == pytest.approx(4.0)
    assert route_length(graph, [0, 2, 1, 3]) == pytest.approx(6.0)
    assert route_length(graph, [0, 2]) == pytest.approx(4.0)
    assert route_length(graph, [1]) == 0.0
    assert route_length(graph, []) == 0.0
    assert plan_route(graph, [0, 2]).length == pytest.approx(4.0)
    assert plan_route(graph, [2]) == Route((2,), 0.0)
    assert plan_route(graph, []) == Route((), 0.0)
    assert plan_route(graph, [0, 1, 2, 3]).length == pytest.approx(4.0)


# ------------------------------------------------------------------------------------------ exact


@pytest.mark.parametrize("n", range(3, 9))
def test_plan_route_matches_brute_force_complete(n: int) -> None:
    for seed in range(4):
        points = np.random.default_rng(100 * n + seed).uniform(0, 10, (n, 2))
        graph = complete_graph(points)
        route = plan_route(graph, graph.nodes)
        assert_valid(route, graph, set(graph.nodes))
        assert route.length == pytest.approx(brute_force(graph, graph.nodes), rel=1e-9)


@pytest.mark.parametrize("n", range(3, 9))
def test_plan_route_matches_brute_force_subset_of_sparse_graph(n: int) -> None:
    for seed in range(3):
        graph = geometric_graph(16, 10 * n + seed)
        rng = np.random.default_rng(seed)
        nodes = sorted(int(x) for x in rng.choice(graph.nodes, size=n, replace=False))
        route = plan_route(graph, nodes)
        assert_valid(route, graph, set(nodes))
        assert route.length == pytest.approx(brute_force(graph, nodes), rel=1e-9)


def test_exact_limit_convex_position() -> None:
    # points in convex position: the optimal tour is the hull (angle) order
    for n in (EXACT_LIMIT - 1, EXACT_LIMIT):
        points, _ = circle_points(n, seed=n)
        ids = [int(i) for i in np.random.default_rng(n).permutation(n)]  # node ids unrelated to the angle order
        graph = complete_graph(points, ids)
        route = plan_route(graph, ids)
        perimeter = sum(math.dist(points[i], points[(i + 1) % n]) for i in range(n))
        assert route.length == pytest.approx(perimeter, rel=1e-9)
        assert same_cycle(route.order, tuple(ids))


# ------------------------------------------------------------------------------------------ heuristic


@pytest.mark.parametrize("n", [30, 40, 60])
def test_heuristic_convex_position_is_optimal(n: int) -> None:
    # a 2-opt local optimum in the Euclidean plane has no crossing; a crossing-free tour through points in
    # convex position is the hull order, which is optimal
    points, _ = circle_points(n, seed=n)
    ids = [int(i) for i in np.random.default_rng(n).permutation(n)]
    graph = complete_graph(points, ids)
    route = plan_route(graph, ids)
    perimeter = sum(math.dist(points[i], points[(i + 1) % n]) for i in range(n))
    assert route.length == pytest.approx(perimeter, rel=1e-9)
    assert same_cycle(route.order, tuple(ids))


@pytest.mark.parametrize(("a", "b", "optimum"), [(6, 6, 36), (5, 8, 40), (8, 10, 80), (5, 5, 26), (7, 7, 50)])
def test_heuristic_grid_optimum(a: int, b: int, optimum: int) -> None:
    # every leg is >= 1; an even grid has a Hamiltonian cycle of unit legs; an odd x odd grid is bipartite with
    # unequal sides, so some leg joins two nodes of one colour (distance >= 2), and N + 1 is reachable
    graph = grid_graph(a, b)
    route = plan_route(graph, graph.nodes)
    assert_valid(route, graph, set(graph.nodes))
    assert route.length == pytest.approx(optimum)


@pytest.mark.parametrize("n", [30, 45, 60])
def test_heuristic_bounds_and_local_optimality(n: int) -> None:
    points = np.random.default_rng(n).uniform(0, 10, (n, 2))
    graph = complete_graph(points)
    route = plan_route(graph, graph.nodes)
    assert_valid(route, graph, set(graph.nodes))
    closure = nx.Graph()
    for u, v in itertools.combinations(graph.nodes, 2):
        closure.add_edge(u, v, weight=graph.distance(u, v))
    mst = nx.minimum_spanning_tree(closure).size(weight="weight")
    christofides = nx.approximation.christofides(closure)
    assert route.length >= mst - 1e-9  # removing one tour edge leaves a spanning path
    assert route.length <= closed_length(graph, christofides[:-1]) + 1e-9
    # no improving 2-opt move and no improving single-node move remain
    order = list(route.order)
    d = graph.distance
    for i in range(n):
        for j in range(i + 2, n):
            a, b, c, e = order[i], order[i + 1], order[j], order[(j + 1) % n]
            if a == e:
                continue
            assert d(a, c) + d(b, e) >= d(a, b) + d(c, e) - 1e-9
    for i in range(n):
        prev, node, nxt = order[i - 1], order[i], order[(i + 1) % n]
        gain = d(prev, node) + d(node, nxt) - d(prev, nxt)
        rest = order[:i] + order[i + 1 :]
        for k in range(len(rest)):
            u, v = rest[k], rest[(k + 1) % len(rest)]
            assert d(u, node) + d(node, v) - d(u, v) >= gain - 1e-9


# ------------------------------------------------------------------------------------------ start, determinism


def test_start_rotation() -> None:
    graph = geometric_graph(20, 7)
    nodes = graph.nodes[:9]
    free = plan_route(graph, nodes)
    for start in nodes:
        route = plan_route(graph, nodes, start=start)
        assert route.order[0] == start
        assert route.length == pytest.approx(free.length)
        assert same_cycle(route.order, free.order)
    big = plan_route(graph, graph.nodes, start=13)
    assert big.order[0] == 13
    assert_valid(big, graph, set(graph.nodes))
    with pytest.raises(ValueError):
        plan_route(graph, nodes, start=graph.nodes[-1])


def test_deterministic_and_order_independent() -> None:
    for n in (8, 40):
        points = np.random.default_rng(n + 1).uniform(0, 10, (n, 2))
        graph = complete_graph(points)
        first = plan_route(graph, graph.nodes)
        shuffled = [int(x) for x in np.random.default_rng(3).permutation(graph.nodes)]
        assert plan_route(graph, graph.nodes) == first
        assert plan_route(graph, shuffled) == first
        assert plan_route(graph, set(shuffled)) == first


def test_bad_input() -> None:
    graph = geometric_graph(10, 1)
    with pytest.raises(ValueError):
        plan_route(graph, [0, 1, 1])
    with pytest.raises(ValueError):
        plan_route(graph, [0, 99])
    g = nx.Graph()
    g.add_node(0, x=0.0, y=0.0)
    g.add_node(1, x=1.0, y=0.0)
    with pytest.raises(ValueError):
        plan_route(PatrolGraph(g), [0, 1])


# ------------------------------------------------------------------------------------------ add / remove


def test_add_node_small_is_optimal() -> None:
    for seed in range(6):
        graph = geometric_graph(14, 50 + seed)
        rng = np.random.default_rng(seed)
        chosen = [int(x) for x in rng.choice(graph.nodes, size=8, replace=False)]
        route = plan_route(graph, chosen[:1])
        for k, node in enumerate(chosen[1:], start=2):
            start = route.order[0]
            route = add_node(graph, route, node)
            assert_valid(route, graph, set(chosen[:k]))
            assert route.order[0] == start
            if k >= 3:
                assert route.length == pytest.approx(brute_force(graph, chosen[:k]), rel=1e-9)
        with pytest.raises(ValueError):
            add_node(graph, route, chosen[0])


def test_remove_node_small_is_optimal() -> None:
    for seed in range(6):
        graph = geometric_graph(14, 70 + seed)
        rng = np.random.default_rng(seed)
        chosen = [int(x) for x in rng.choice(graph.nodes, size=8, replace=False)]
        route = plan_route(graph, chosen)
        absent = next(n for n in graph.nodes if n not in chosen)
        with pytest.raises(ValueError):
            remove_node(graph, route, absent)
        remaining = list(chosen)
        for node in [chosen[3], chosen[0], *chosen[5:], chosen[1]]:
            first = route.order[0]
            successor = route.successor(node)
            route = remove_node(graph, route, node)
            remaining.remove(node)
            assert_valid(route, graph, set(remaining))
            assert route.order[0] == (first if node != first else successor)
            if len(remaining) >= 3:
                assert route.length == pytest.approx(brute_force(graph, remaining), rel=1e-9)
        while len(route) > 1:
            route = remove_node(graph, route, route.order[-1])
        assert remove_node(graph, route, route.order[0]) == Route((), 0.0)
    assert add_node(graph, Route((), 0.0), 4) == Route((4,), 0.0)


def test_add_remove_large_stay_valid_and_not_worse_than_insertion() -> None:
    points = np.random.default_rng(11).uniform(0, 10, (50, 2))
    graph = complete_graph(points)
    d = graph.distance
    nodes = list(range(40))
    route = plan_route(graph, nodes)
    for node in range(40, 50):
        order = route.order
        insertion = min(
            d(order[i], node) + d(node, order[(i + 1) % len(order)]) - d(order[i], order[(i + 1) % len(order)])
            for i in range(len(order))
        )
        new = add_node(graph, route, node)
        nodes.append(node)
        assert_valid(new, graph, set(nodes))
        assert new.order[0] == order[0]
        assert new.length <= route.length + insertion + 1e-9
        route = new
    for pick in [7, 45, None, 2, 33, 49, None, 12, 19, 28, 41, 5, 6]:  # None: the route's current start
        order = route.order
        node = order[0] if pick is None else pick
        i = order.index(node)
        p, q = order[i - 1], order[(i + 1) % len(order)]
        shortcut = route.length - d(p, node) - d(node, q) + d(p, q)
        new = remove_node(graph, route, node)
        nodes.remove(node)
        assert_valid(new, graph, set(nodes))
        assert new.length <= shortcut + 1e-9
        assert new.order[0] == (order[0] if node != order[0] else q)
        route = new
    assert len(route) == 50 - 13


@pytest.mark.parametrize("seed", range(6))
def test_the_list_and_numpy_local_searches_give_the_same_tour(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    from trustpatrol.common.model import route_search

    rng = np.random.default_rng(seed)
    points = rng.random((20 + 7 * seed, 2))
    dist = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))
    if seed % 2:
        dist = np.round(dist * 3) / 3  # many equal moves: the first best must win in both
    start = rng.permutation(len(points))
    monkeypatch.setattr(route_search, "LIST_LIMIT", 10**6)
    lists = route_search.local_search(start, dist)
    monkeypatch.setattr(route_search, "LIST_LIMIT", 0)
    numpy = route_search.local_search(start, dist)
    assert lists.tolist() == numpy.tolist() and sorted(lists.tolist()) == list(range(len(points)))
    assert route_length_of(lists, dist) < route_length_of(start, dist)


def route_length_of(tour: np.ndarray, dist: np.ndarray) -> float:
    return float(sum(dist[a, b] for a, b in zip(tour, np.roll(tour, -1))))
