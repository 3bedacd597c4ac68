"""Tests for common/partition.py: chain cuts, room, chain and cyclic partitions.

Expected values come from brute force over all cut positions, hand calculation on uniform chains, and the
museum's construction parameters (room loop 2d + 2h), never from the code under test.
"""

from __future__ import annotations

import itertools
import math

import networkx as nx
import numpy as np
import pytest

from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.museum import D_DEFAULT, H_DEFAULT, L_DEFAULT, museum_graph
from trustpatrol.common.model.partition import Partition, chain_cuts, chain_partition, cyclic_partition, room_partition

SPEED = 0.25  # the paper's normal robot speed (m/s)


def closed_length(graph: PatrolGraph, order) -> float:
    order = list(order)
    if len(order) < 2:
        return 0.0
    return sum(graph.distance(order[i], order[(i + 1) % len(order)]) for i in range(len(order)))


def best_loop(graph: PatrolGraph, nodes) -> float:
    nodes = list(nodes)
    if len(nodes) < 3:
        return closed_length(graph, nodes)
    return min(closed_length(graph, [nodes[0], *p]) for p in itertools.permutations(nodes[1:]))


def block_cost(edges, start: int, end: int, speed: float) -> float:
    return 2.0 * float(sum(edges[start : end - 1])) / speed if end > start else 0.0


def brute_chain(edges, speeds) -> float:
    n, m = len(edges) + 1, len(speeds)
    best = math.inf
    for cuts in itertools.combinations(range(1, n), m - 1):
        bounds = [0, *cuts, n]
        best = min(best, max(block_cost(edges, bounds[k], bounds[k + 1], speeds[k]) for k in range(m)))
    return best


def assert_chain_blocks(blocks, n: int, m: int) -> None:
    assert len(blocks) == m
    assert blocks[0][0] == 0 and blocks[-1][1] == n
    for (s0, e0), (s1, _) in zip(blocks, blocks[1:]):
        assert e0 == s1
    for s, e in blocks:
        assert s <= e
        if n >= m:
            assert e > s


def robots(n: int) -> list[str]:
    return [f"r{i}" for i in range(1, n + 1)]


# ------------------------------------------------------------------------------------------ chain_cuts


def test_chain_cuts_matches_brute_force() -> None:
    rng = np.random.default_rng(2012)
    for _ in range(400):
        n = int(rng.integers(1, 11))
        m = int(rng.integers(1, min(n, 5) + 1))
        edges = [float(x) for x in rng.uniform(0.1, 5.0, n - 1)]
        speeds = [float(x) for x in rng.uniform(0.05, 1.0, m)]
        blocks, value = chain_cuts(edges, speeds)
        assert_chain_blocks(blocks, n, m)
        expected = brute_chain(edges, speeds)
        assert value == pytest.approx(expected, rel=1e-9, abs=1e-12)
        achieved = max(block_cost(edges, s, e, v) for (s, e), v in zip(blocks, speeds))
        assert achieved == pytest.approx(value, rel=1e-12, abs=1e-12)


def test_chain_cuts_with_zero_edges_and_integers() -> None:
    rng = np.random.default_rng(7)
    for _ in range(100):
        n = int(rng.integers(2, 10))
        m = int(rng.integers(1, min(n, 4) + 1))
        edges = [float(x) for x in rng.integers(0, 3, n - 1)]  # ties and zero-length edges
        speeds = [float(x) for x in rng.choice([0.5, 1.0, 2.0], m)]
        blocks, value = chain_cuts(edges, speeds)
        assert_chain_blocks(blocks, n, m)
        assert value == pytest.approx(brute_chain(edges, speeds), rel=1e-9, abs=1e-12)


def test_chain_cuts_by_hand() -> None:
    # 9 nodes, 8 unit edges, 3 equal robots: the two gaps remove 2 of 8, spans 2 + 2 + 2, cost 2 * 2 / 1
    assert chain_cuts([1.0] * 8, [1.0, 1.0, 1.0]) == ([(0, 3), (3, 6), (6, 9)], pytest.approx(4.0))
    # one robot sweeps everything; a single node costs nothing
    assert chain_cuts([1.0, 2.0], [0.5]) == ([(0, 3)], pytest.approx(12.0))
    assert chain_cuts([], [1.0]) == ([(0, 1)], 0.0)
    # more robots than nodes: one node each, the rest empty
    assert chain_cuts([3.0], [1.0, 1.0, 1.0]) == ([(0, 1), (1, 2), (2, 2)], 0.0)


def test_faster_robot_gets_the_longer_span() -> None:
    # 11 nodes, 10 unit edges, block [0, k) and [k, 11): spans k - 1 and 10 - k.
    # speeds (1, 2): max(2(k - 1), 10 - k) is smallest at k = 4: spans 3 and 6, value 6.
    blocks, value = chain_cuts([1.0] * 10, [1.0, 2.0])
    assert blocks == [(0, 4), (4, 11)] and value == pytest.approx(6.0)
    # speeds (2, 1): max(k - 1, 2(10 - k)) is smallest at k = 7: spans 6 and 3, value 6.
    blocks, value = chain_cuts([1.0] * 10, [2.0, 1.0])
    assert blocks == [(0, 7), (7, 11)] and value == pytest.approx(6.0)
    # generally, on a uniform chain the twice-as-fast robot never gets the shorter span
    for n in range(5, 30):
        (a, b), (c, d) = chain_cuts([1.0] * (n - 1), [1.0, 2.0])[0]
        assert d - c >= b - a


def test_chain_cuts_bad_input() -> None:
    with pytest.raises(ValueError):
        chain_cuts([1.0], [])
    with pytest.raises(ValueError):
        chain_cuts([1.0], [0.0])
    with pytest.raises(ValueError):
        chain_cuts([-1.0], [1.0])
    with pytest.raises(ValueError):
        chain_cuts([math.nan], [1.0])


# ------------------------------------------------------------------------------------------ room partition


def test_room_partition_museum() -> None:
    graph = museum_graph()
    partition = room_partition(graph)
    assert partition.strategy == "room"
    assert partition.robots() == robots(8)
    for i in range(1, 9):
        block = partition.blocks[f"r{i}"]
        assert len(block) == 4
        assert {graph.room(n) for n in block} == {i}
    assert sorted(n for b in partition.blocks.values() for n in b) == list(range(32))
    for node in graph.nodes:
        assert partition.owner(node) == f"r{graph.room(node)}"
    with pytest.raises(ValueError):
        partition.owner(99)
    custom = room_partition(graph, ["r3", "r1", "r2", "r4", "r5", "r6", "r7", "r8"])
    assert {graph.room(n) for n in custom.blocks["r3"]} == {1}
    with pytest.raises(ValueError):
        room_partition(graph, robots(7))


def test_room_partition_needs_rooms() -> None:
    g = nx.Graph()
    g.add_node(0, x=0.0, y=0.0)
    g.add_node(1, x=1.0, y=0.0)
    g.add_edge(0, 1, length=1.0)
    with pytest.raises(ValueError):
        room_partition(PatrolGraph(g))
    g.nodes[0]["room"] = 1
    with pytest.raises(ValueError):
        room_partition(PatrolGraph(g))  # node 1 has no room


def test_museum_refresh_room_beats_cyclic() -> None:
    graph = museum_graph()
    speeds = {r: SPEED for r in robots(8)}
    room = room_partition(graph).expected_refresh(graph, speeds)
    assert set(room) == set(speeds)
    for value in room.values():
        assert value == pytest.approx((2 * D_DEFAULT + 2 * H_DEFAULT) / SPEED)
    assert room_partition(graph).expected_max_refresh(graph, speeds) == pytest.approx(
        (2 * D_DEFAULT + 2 * H_DEFAULT) / SPEED
    )
    cyclic = cyclic_partition(graph, robots(8))
    tour = cyclic.blocks["r1"]
    cyclic_refresh = cyclic.expected_max_refresh(graph, speeds)
    assert cyclic_refresh == pytest.approx(closed_length(graph, tour) / (8 * SPEED))
    assert cyclic_refresh > (2 * D_DEFAULT + 2 * H_DEFAULT) / SPEED
    # the tour enters and leaves all 8 rooms (>= 8 corridors of l) and crosses each room on a path of
    # >= 2d + h (with l = 5 > h, splitting a room's visit saves less than the extra corridors cost)
    assert L_DEFAULT > H_DEFAULT
    assert cyclic_refresh >= (2 * D_DEFAULT + H_DEFAULT + L_DEFAULT) / SPEED - 1e-9


# ------------------------------------------------------------------------------------------ cyclic


def test_cyclic_partition_museum() -> None:
    graph = museum_graph()
    partition = cyclic_partition(graph, robots(8))
    assert partition.strategy == "cyclic" and partition.robots() == robots(8)
    tour = partition.blocks["r1"]
    assert sorted(tour) == list(range(32))
    starts = []
    for robot, block in partition.blocks.items():
        i = tour.index(block[0])
        assert block == tour[i:] + tour[:i]
        starts.append(i)
    assert starts == sorted(starts) and len(set(starts)) == 8  # in robot order along the tour, all distinct
    legs = [graph.distance(tour[i], tour[(i + 1) % 32]) for i in range(32)]
    position = np.concatenate([[0.0], np.cumsum(legs)])
    total = position[-1]
    for k, i in enumerate(starts):  # each start within one leg of its ideal point k * L / 8
        assert abs(position[i] - k * total / 8) <= max(legs)
    with pytest.raises(ValueError):
        partition.owner(0)
    # everyone moves at the slowest robot's pace
    speeds = {r: SPEED for r in robots(8)} | {"r5": 0.1}
    for value in partition.expected_refresh(graph, speeds).values():
        assert value == pytest.approx(closed_length(graph, tour) / (8 * 0.1))


# ------------------------------------------------------------------------------------------ chain partition


def check_chain_partition(graph: PatrolGraph, partition: Partition, names: list[str]) -> list[int]:
    """Valid chain partition: disjoint non-empty blocks covering all nodes; returns the tour they concatenate to."""
    assert partition.strategy == "chain" and partition.robots() == names
    tour = [n for r in names for n in partition.blocks[r]]
    assert sorted(tour) == graph.nodes
    for r in names:
        assert partition.blocks[r]
        for n in partition.blocks[r]:
            assert partition.owner(n) == r
    return tour


def test_chain_partition_museum() -> None:
    graph = museum_graph()
    names = robots(8)
    speeds = {r: SPEED for r in names}
    partition = chain_partition(graph, names, speeds)
    check_chain_partition(graph, partition, names)
    refresh = partition.expected_refresh(graph, speeds)
    for r in names:
        assert refresh[r] == pytest.approx(best_loop(graph, partition.blocks[r]) / SPEED)
    assert partition.expected_max_refresh(graph, speeds) == pytest.approx(max(refresh.values()))
    # the room partition is optimal for the museum
    assert partition.expected_max_refresh(graph, speeds) >= (2 * D_DEFAULT + 2 * H_DEFAULT) / SPEED - 1e-9


def test_chain_partition_best_cut_brute_force() -> None:
    rng = np.random.default_rng(5)
    for trial in range(12):
        n = int(rng.integers(4, 9))
        m = int(rng.integers(1, 5))
        points = rng.uniform(0, 10, (n, 2))
        g = nx.Graph()
        for i, (x, y) in enumerate(points):
            g.add_node(i, x=float(x), y=float(y))
        for i, j in itertools.combinations(range(n), 2):
            g.add_edge(i, j, length=math.dist(points[i], points[j]))
        graph = PatrolGraph(g)
        names = robots(m)
        speeds = {r: float(v) for r, v in zip(names, rng.uniform(0.1, 1.0, m))}
        partition = chain_partition(graph, names, speeds)
        tour = check_chain_partition(graph, partition, names)
        # n <= EXACT_LIMIT, so the tour is optimal
        assert closed_length(graph, tour) == pytest.approx(best_loop(graph, graph.nodes))

        def chain_value(blocks) -> float:
            return max(
                2 * sum(graph.distance(b[i], b[i + 1]) for i in range(len(b) - 1)) / speeds[r]
                for r, b in zip(names, blocks)
            )

        got = chain_value([partition.blocks[r] for r in names])
        best = math.inf
        for cut in range(n):  # every rotation of the same tour, every split into m non-empty blocks
            chain = tour[cut:] + tour[:cut]
            for cuts in itertools.combinations(range(1, n), m - 1):
                bounds = [0, *cuts, n]
                best = min(best, chain_value([chain[bounds[k] : bounds[k + 1]] for k in range(m)]))
        assert got == pytest.approx(best, rel=1e-9), trial


def test_chain_partition_more_robots_than_nodes() -> None:
    graph = museum_graph()
    sub = nx.Graph(graph.nx.subgraph([0, 1, 2]))
    small = PatrolGraph(sub)
    names = robots(5)
    partition = chain_partition(small, names, {r: 1.0 for r in names})
    sizes = [len(partition.blocks[r]) for r in names]
    assert sizes == [1, 1, 1, 0, 0]
    assert partition.expected_max_refresh(small, {r: 1.0 for r in names}) == 0.0


def test_chain_partition_large_grid() -> None:
    # 16 x 16 unit grid: a Hamiltonian cycle of 256 unit legs exists; 64 equal robots on the cut chain of
    # 255 unit edges: 63 gaps leave spans summing to 192, so the optimum is span 3 each (cost 2 * 3 / v)
    g = nx.grid_2d_graph(16, 16)
    index = {u: i for i, u in enumerate(sorted(g.nodes))}
    h = nx.Graph()
    for u in g.nodes:
        h.add_node(index[u], x=float(u[0]), y=float(u[1]))
    for u, v in g.edges:
        h.add_edge(index[u], index[v], length=1.0)
    graph = PatrolGraph(h)
    names = robots(64)
    speeds = {r: SPEED for r in names}
    partition = chain_partition(graph, names, speeds)
    tour = check_chain_partition(graph, partition, names)
    assert closed_length(graph, tour) == pytest.approx(256.0)
    for r in names:
        block = partition.blocks[r]
        assert len(block) == 4
        assert sum(graph.distance(block[i], block[i + 1]) for i in range(3)) == pytest.approx(3.0)


def test_partition_validation_and_speeds() -> None:
    graph = museum_graph()
    with pytest.raises(ValueError):
        Partition("star", {"r1": (0,)})
    with pytest.raises(ValueError):
        Partition("room", {"r1": (0, 1), "r2": (1, 2)})
    with pytest.raises(ValueError):
        Partition("cyclic", {"r1": (0, 1, 2), "r2": (0, 2, 1)})
    partition = Partition("room", {"r10": (5,), "r2": (0, 1), "r1": (2, 3)})
    assert partition.robots() == ["r1", "r2", "r10"]
    with pytest.raises(ValueError):
        partition.expected_refresh(graph, {"r1": 1.0, "r2": 1.0})
    with pytest.raises(ValueError):
        partition.expected_refresh(graph, {"r1": 1.0, "r2": 0.0, "r10": 1.0})
    refresh = partition.expected_refresh(graph, {"r1": 1.0, "r2": 2.0, "r10": 1.0})
    assert refresh["r10"] == 0.0
    assert refresh["r2"] == pytest.approx(2 * graph.distance(0, 1) / 2.0)
    assert refresh["r1"] == pytest.approx(2 * graph.distance(2, 3))
    with pytest.raises(ValueError):
        chain_partition(graph, ["r1", "r1"], {"r1": 1.0})
    with pytest.raises(ValueError):
        chain_partition(graph, ["r1", "r2"], {"r1": 1.0})


@pytest.mark.parametrize("seed", range(4))
def test_the_bisections_feasibility_test_is_the_uncapped_greedys(seed: int) -> None:
    """partition._feasible (the lean test the bisection calls) says what the uncapped greedy's last block end says."""
    from trustpatrol.common.model.chain_solver import _feasible, _greedy_blocks

    rng = np.random.default_rng(seed)
    n = 12
    prefix = np.concatenate([[0.0], np.cumsum(np.round(rng.uniform(0.0, 5.0, 2 * n), 1))])  # ties and zero edges
    starts, s = np.arange(n), rng.uniform(0.1, 1.0, 4)
    for value in np.linspace(0.0, 2.0 * prefix[-1] / s.min(), 60):
        values = np.full(n, value)
        _, ends = _greedy_blocks(prefix, starts, starts + n, values, s, cap=False)
        assert (_feasible(prefix, starts, starts + n, values, s) == (ends[-1] >= starts + n)).all()


@pytest.mark.parametrize("seed", range(4))
def test_the_feasibility_test_on_exact_ties_and_a_chain_to_the_last_position(seed: int) -> None:
    """Whole-metre positions and speeds of powers of two: reaches land exactly on positions (side right counts
    them); and one chain ending at the last position, whose reaches past it are clipped."""
    from trustpatrol.common.model.chain_solver import _feasible, _greedy_blocks

    rng = np.random.default_rng(seed)
    n = 10
    prefix = np.concatenate([[0.0], np.cumsum(rng.integers(0, 4, 2 * n).astype(float))])
    s = rng.choice([0.5, 1.0, 2.0], 3)
    for starts, ends in ((np.arange(n), np.arange(n) + n), (np.array([n]), np.array([2 * n + 1]))):
        for value in np.arange(0.0, 2.0 * prefix[-1] / s.min() + 1.0, 0.5):
            values = np.full(len(starts), value)
            _, block_ends = _greedy_blocks(prefix, starts, ends, values, s, cap=False)
            assert (_feasible(prefix, starts, ends, values, s) == (block_ends[-1] >= ends)).all()
