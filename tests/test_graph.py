"""Tests for common.model.graph: validation, JSON and patrolling_sim loaders, shortest paths."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import networkx
import pytest

from trustpatrol.common.model.graph import GraphFileError, PatrolGraph

DATA = Path(__file__).parent / "data" / "patrolling_sim"
EXAMPLE = DATA / "example.graph"
GRID = DATA / "grid.graph"


def small_graph() -> networkx.Graph:
    """A 3-4-5 triangle plus a tail, with rooms and an extra attribute."""
    g = networkx.Graph(name="small")
    g.add_node(0, x=0.0, y=0.0, room=1, label="door")
    g.add_node(1, x=3.0, y=0.0, room=1)
    g.add_node(2, x=3.0, y=4.0, room=2)
    g.add_node(3, x=10.0, y=4.0)
    g.add_edge(0, 1, length=3.0)
    g.add_edge(1, 2, length=4.5)
    g.add_edge(0, 2, length=5.0, corridor=True)
    g.add_edge(2, 3, length=7.0)
    return g


def file_lines(path: Path) -> list[str]:
    return path.read_text().split("\n")


def write(tmp_path: Path, lines: list[str], name: str = "broken.graph") -> Path:
    path = tmp_path / name
    path.write_text("\n".join(lines))
    return path


def expect_error(path: Path, line: int) -> str:
    with pytest.raises(GraphFileError) as info:
        PatrolGraph.load(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}:{line}:"), message
    return message


# ------------------------------------------------------------------ in memory
def test_accessors_on_hand_built_graph():
    pg = PatrolGraph(small_graph())
    assert pg.nodes == [0, 1, 2, 3]
    assert pg.position(2) == (3.0, 4.0)
    assert pg.room(0) == 1 and pg.room(3) is None
    assert pg.rooms() == {1: [0, 1], 2: [2]}
    assert pg.room_neighbours() == {1: {2}, 2: {1}}
    assert pg.edge_length(2, 1) == 4.5
    assert pg.neighbors(2) == [0, 1, 3]
    # 0 -> 3: via the 5 m edge (5 + 7) beats 3 + 4.5 + 7
    assert pg.distance(0, 3) == pytest.approx(12.0)
    assert pg.path(0, 3) == [0, 2, 3]
    assert pg.path(1, 1) == [1]
    s = pg.summary()
    assert (s["nodes"], s["edges"], s["rooms"]) == (4, 4, 2)
    assert s["total_length"] == pytest.approx(3 + 4.5 + 5 + 7)
    assert s["bbox"] == (0.0, 0.0, 10.0, 4.0)
    with pytest.raises(KeyError):
        pg.position(99)
    with pytest.raises(KeyError):
        pg.edge_length(0, 3)


def test_graph_is_copied_and_frozen():
    g = small_graph()
    pg = PatrolGraph(g)
    g.add_edge(1, 3, length=7.1)
    assert not pg.nx.has_edge(1, 3)
    with pytest.raises(networkx.NetworkXError):
        pg.nx.add_edge(1, 3, length=7.1)


def test_metric_violation_rejected():
    g = small_graph()
    g.edges[0, 2]["length"] = 4.0  # the ends are 5 m apart
    with pytest.raises(GraphFileError, match=r"edge \(0, 2\).*length.*shorter"):
        PatrolGraph(g)
    g.edges[0, 2]["length"] = 5.0 - 1e-12  # within the tolerance
    PatrolGraph(g)


@pytest.mark.parametrize("mutate, pattern", [
    (lambda g: g.nodes[1].pop("x"), r"node 1: field x: missing"),
    (lambda g: g.nodes[1].update(y=math.nan), r"node 1: field y"),
    (lambda g: g.nodes[1].update(room="kitchen"), r"node 1: field room"),
    (lambda g: g.edges[0, 1].update(length=-3.0), r"edge \(0, 1\): field length"),
    (lambda g: g.edges[0, 1].pop("length"), r"edge \(0, 1\): field length: missing"),
    (lambda g: g.add_edge(1, 1, length=1.0), r"self loop"),
    (lambda g: g.add_node("a", x=0.0, y=0.0), r"node 'a': node ids must be int"),
])
def test_invalid_in_memory_graphs(mutate, pattern):
    g = small_graph()
    mutate(g)
    with pytest.raises(GraphFileError, match=pattern):
        PatrolGraph(g, source="mem")


def test_directed_graph_rejected():
    with pytest.raises(GraphFileError, match="undirected"):
        PatrolGraph(networkx.DiGraph(small_graph()))


# ----------------------------------------------------------------------- JSON
def assert_same_graph(a: PatrolGraph, b: PatrolGraph) -> None:
    assert a.nodes == b.nodes
    assert {n: dict(a.nx.nodes[n]) for n in a.nodes} == {n: dict(b.nx.nodes[n]) for n in b.nodes}
    edges_a = {frozenset((u, v)): dict(d) for u, v, d in a.nx.edges(data=True)}
    edges_b = {frozenset((u, v)): dict(d) for u, v, d in b.nx.edges(data=True)}
    assert edges_a == edges_b
    assert dict(a.nx.graph) == dict(b.nx.graph)


def test_json_round_trip(tmp_path):
    pg = PatrolGraph(small_graph())
    path = tmp_path / "small.json"
    pg.save_json(path)
    data = json.loads(path.read_text())
    assert data["directed"] is False and "edges" in data
    back = PatrolGraph.load(path)
    assert_same_graph(pg, back)
    assert back.nx.nodes[0]["label"] == "door"
    assert back.edge_length(0, 2) == 5.0 and back.nx.edges[0, 2]["corridor"] is True


def test_node_link_readable_by_networkx():
    pg = PatrolGraph(small_graph())
    g = networkx.node_link_graph(pg.to_node_link(), edges="edges")
    assert sorted(g.edges) == sorted(pg.nx.edges)


def json_file(tmp_path: Path, mutate) -> Path:
    data = PatrolGraph(small_graph()).to_node_link()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d["nodes"][1].pop("x"), "nodes[1].x"),
    (lambda d: d["nodes"][2].update(y="north"), "nodes[2].y"),
    (lambda d: d["nodes"][2].update(id=0), "nodes[2].id"),
    (lambda d: d["edges"][0].update(length=-1.0), "edges[0].length"),
    (lambda d: d["edges"][0].update(length=0.5), "edges[0].length"),
    (lambda d: d["edges"][1].update(target=42), "edges[1].target"),
    (lambda d: d["edges"][1].pop("length"), "edges[1].length"),
    (lambda d: d.pop("nodes"), "nodes"),
    (lambda d: d.update(directed=True), "directed"),
])
def test_malformed_json_names_field(tmp_path, mutate, field):
    path = json_file(tmp_path, mutate)
    with pytest.raises(GraphFileError) as info:
        PatrolGraph.load_json(path)
    assert str(info.value).startswith(f"{path}: field {field}:"), str(info.value)


def test_bad_json_syntax_names_line(tmp_path):
    path = tmp_path / "syntax.json"
    path.write_text('{\n "nodes": [\n  {"id": 0,, "x": 1}\n ]\n}\n')
    with pytest.raises(GraphFileError, match=rf"^{path}:3: invalid JSON"):
        PatrolGraph.load(path)


def test_unknown_extension(tmp_path):
    with pytest.raises(GraphFileError, match=r"\.txt"):
        PatrolGraph.load(tmp_path / "graph.txt")


# -------------------------------------------------------------- patrolling_sim
def test_load_example_graph():
    pg = PatrolGraph.load(EXAMPLE)
    assert len(pg.nodes) == 29 and pg.nodes == list(range(29))
    # header: resolution 0.15 m/px, offset (0, 0); vertex 0 at (26, 190) px, vertex 1 at (38, 170) px
    assert pg.position(0) == pytest.approx((3.9, 28.5))
    assert pg.position(1) == pytest.approx((5.7, 25.5))
    assert pg.neighbors(1) == [0, 4, 5]
    # stated cost 20 px = 3.0 m is shorter than the straight line: raised to hypot(12, 20) * 0.15
    assert pg.edge_length(0, 1) == pytest.approx(math.hypot(12, 20) * 0.15)
    # vertex 1 -> 5: 93 px (longer than the straight line, kept)
    assert pg.edge_length(1, 5) == pytest.approx(93 * 0.15)
    # 8 and 12 are joined by two routes (W and E, 65 px each): one undirected edge
    assert pg.edge_length(8, 12) == pytest.approx(65 * 0.15)
    # 72 neighbour entries, 8 of them for the two doubled routes (8-12, 14-16): (72 - 8) / 2 + 2
    assert pg.nx.number_of_edges() == 34


def test_load_grid_graph():
    pg = PatrolGraph.load(GRID)
    assert len(pg.nodes) == 25
    assert pg.nx.number_of_edges() == 40  # 5 x 5 grid: 2 * 5 * 4 edges
    # resolution 0.075; vertex 0 at (19, 325) px, vertex 1 at (19, 249) px, cost 76 px
    assert pg.position(0) == pytest.approx((1.425, 24.375))
    assert pg.position(1) == pytest.approx((1.425, 18.675))
    assert pg.edge_length(0, 1) == pytest.approx(5.7)
    assert networkx.is_connected(pg.nx)


def test_load_an_older_graph_without_the_offset_lines(tmp_path):
    """Older patrolling_sim maps (1r-5-map, cumberland) end the header at the resolution, then a blank line."""
    older = "3\n100\n100\n0.5\n\n0\n10\n10\n1\n1\nE\n20\n\n1\n30\n10\n2\n0\nW\n20\n2\nN\n20\n\n2\n30\n30\n1\n1\nS\n20\n"
    path = tmp_path / "older.graph"
    path.write_text(older)
    pg = PatrolGraph.load(path)
    assert pg.position(0) == pytest.approx((5.0, 5.0)) and pg.position(2) == pytest.approx((15.0, 15.0))
    assert pg.edge_length(1, 2) == pytest.approx(10.0)
    newer = tmp_path / "newer.graph"
    newer.write_text(older.replace("0.5\n\n", "0.5\n1\n2\n\n", 1))  # with an offset of (1, 2) m
    assert PatrolGraph.load(newer).position(0) == pytest.approx((6.0, 7.0))


@pytest.mark.parametrize("path", [EXAMPLE, GRID], ids=["example", "grid"])
def test_patrolling_sim_to_json_round_trip(tmp_path, path):
    pg = PatrolGraph.load(path)
    out = tmp_path / (path.stem + ".json")
    pg.save_json(out)
    assert_same_graph(pg, PatrolGraph.load(out))


@pytest.mark.parametrize("path", [EXAMPLE, GRID], ids=["example", "grid"])
def test_distance_and_path_match_networkx(path):
    pg = PatrolGraph.load(path)
    # independent graph built from the edge list, solved by Floyd-Warshall and Dijkstra
    g = networkx.Graph()
    g.add_weighted_edges_from((u, v, d["length"]) for u, v, d in pg.nx.edges(data=True))
    fw = networkx.floyd_warshall(g)
    for u in pg.nodes:
        lengths = networkx.single_source_dijkstra_path_length(g, u)
        for v in pg.nodes:
            assert pg.distance(u, v) == pytest.approx(lengths[v])
            assert pg.distance(u, v) == pytest.approx(fw[u][v])
            p = pg.path(u, v)
            assert p[0] == u and p[-1] == v
            assert sum(g.edges[a, b]["weight"] for a, b in zip(p, p[1:])) == pytest.approx(lengths[v])
    nodes = [3, 0, 7, 12]
    m = pg.distance_matrix(nodes)
    assert m.shape == (4, 4)
    for i, u in enumerate(nodes):
        for j, v in enumerate(nodes):
            assert m[i, j] == pytest.approx(fw[u][v])


def test_unreachable():
    g = small_graph()
    g.add_node(9, x=50.0, y=50.0)
    pg = PatrolGraph(g)
    assert pg.distance(0, 9) == math.inf
    with pytest.raises(ValueError, match="no path"):
        pg.path(0, 9)


def test_truncated_file(tmp_path):
    lines = file_lines(EXAMPLE)
    # keep the header and vertex 0 and stop inside vertex 1 after its neighbour count
    cut = lines[:19]
    assert cut[-1] == "3"
    path = write(tmp_path, cut)
    message = expect_error(path, 19)
    assert "truncated" in message


def test_header_declares_too_many_vertices(tmp_path):
    lines = file_lines(EXAMPLE)
    while not lines[-1].strip():
        lines.pop()
    lines[0] = "30"
    message = expect_error(write(tmp_path, lines), len(lines))
    assert "truncated" in message


@pytest.mark.parametrize("line_no, token, words", [
    (9, "2x6", "expected a number"),        # x of vertex 0
    (11, "one", "expected an integer"),     # neighbour count of vertex 0
    (4, "res", "expected a number"),        # resolution
    (13, "UP", "unknown direction"),        # direction of vertex 0 -> 1 (was SE)
    (12, "29", "out of range"),             # neighbour id of vertex 0 (ids are 0..28)
    (16, "0", "duplicate vertex id"),       # vertex 1 record claims id 0
])
def test_bad_token_names_line(tmp_path, line_no, token, words):
    lines = file_lines(EXAMPLE)
    original = lines[line_no - 1]
    assert original.strip()
    lines[line_no - 1] = token
    message = expect_error(write(tmp_path, lines), line_no)
    assert words in message and "broken.graph" in message


def test_extra_data_is_count_mismatch(tmp_path):
    lines = file_lines(EXAMPLE)
    while lines and not lines[-1].strip():
        lines.pop()
    lines += ["", "29", "1"]
    message = expect_error(write(tmp_path, lines), len(lines) - 1)
    assert "count mismatch" in message


def test_disagreeing_costs_keep_smaller_with_warning(tmp_path, caplog):
    # two vertices 3 m apart (res 0.1): 0 says 40 px, 1 says 35 px
    text = "2 100 100 0.1 0 0\n0 0 0 1 1 E 40\n1 30 0 1 0 W 35\n"
    path = tmp_path / "pair.graph"
    path.write_text(text)
    with caplog.at_level(logging.WARNING, logger="trustpatrol.common.model.graph"):
        pg = PatrolGraph.load(path)
    assert pg.edge_length(0, 1) == pytest.approx(3.5)
    assert any("different costs" in r.getMessage() for r in caplog.records)


def test_short_cost_is_raised_quietly(tmp_path, caplog):
    # 3-4-5 triangle in px at 1 m/px, stated cost 4 < 5
    path = tmp_path / "short.graph"
    path.write_text("2 10 10 1 0 0\n0 0 0 1 1 NE 4\n1 3 4 1 0 SW 4\n")
    with caplog.at_level(logging.DEBUG, logger="trustpatrol.common.model.graph_formats"):
        pg = PatrolGraph.load(path)
    assert pg.edge_length(0, 1) == pytest.approx(5.0)
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len([r for r in caplog.records if "straight-line" in r.getMessage()]) == 1
