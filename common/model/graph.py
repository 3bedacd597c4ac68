"""The patrol graph G(V, E) of the paper (Section III): metric, undirected, weighted by distance.

Nodes are ``int`` ids with a position ``x``, ``y`` in metres and an optional ``room`` (int); edges carry a
``length`` in metres that is never shorter than the straight line between their ends (metric
consistency), so the shortest-path distance is a metric and a robot's travel time is at least
``distance / speed``.

Two file formats are read:

* JSON: networkx node-link data (``networkx.node_link_data(G, edges="edges")``), ``x``/``y``/``room`` on
  the nodes and ``length`` on the edges. Written by :meth:`PatrolGraph.save_json`.
* patrolling_sim ``.graph`` text (davidbsp/patrolling_sim): node count, image width and height (px),
  resolution (m/px), offset x, offset y; then per vertex its id, x px, y px, neighbour count and per
  neighbour its id, a compass direction and the edge cost (px). Positions are ``px * resolution + offset``
  and lengths ``cost * resolution``.

Pure module: no I/O except the explicit load/save functions, no clock.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import networkx
import numpy

logger = logging.getLogger(__name__)

#: Slack allowed when comparing an edge length with the straight-line distance of its ends (metres).
METRIC_TOLERANCE = 1e-9

DIRECTIONS = frozenset({"N", "NE", "E", "SE", "S", "SW", "W", "NW"})


class GraphFileError(ValueError):
    """A patrol graph (file or in-memory) is malformed; the message is one line naming where and what."""


def _finite_number(value: Any) -> float | None:
    """Return ``value`` as a finite float, or None if it is not a finite real number (bools excluded)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    result = float(value)
    return result if math.isfinite(result) else None


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _node_problem(attrs: dict) -> tuple[str, str] | None:
    """``(field, problem)`` for the first bad attribute of a node, or None if it is valid."""
    for key in ("x", "y"):
        if key not in attrs:
            return key, "missing"
        if _finite_number(attrs[key]) is None:
            return key, f"{attrs[key]!r} is not a finite number"
    if attrs.get("room") is not None and not _is_int(attrs["room"]):
        return "room", f"{attrs['room']!r} is not an int"
    return None


def _edge_problem(attrs: dict, pu: tuple[float, float], pv: tuple[float, float]) -> tuple[str, str] | None:
    """``(field, problem)`` if the edge between positions ``pu`` and ``pv`` is bad, else None."""
    if "length" not in attrs:
        return "length", "missing"
    value = _finite_number(attrs["length"])
    if value is None or value <= 0.0:
        return "length", f"{attrs['length']!r} is not a positive finite number"
    straight = math.dist(pu, pv)
    if value < straight - METRIC_TOLERANCE:
        return "length", (f"{value:.6g} m is shorter than the straight-line distance {straight:.6g} m "
                          f"between its ends (the graph must be metric)")
    return None


class PatrolGraph:
    """A validated, read-only patrol graph with cached shortest paths."""

    def __init__(self, graph: networkx.Graph, source: str = "<memory>") -> None:
        """Validate ``graph`` and keep a frozen, normalised copy of it.

        Args:
            graph: undirected simple graph; nodes are int ids with finite ``x``, ``y`` (metres) and an
                optional int ``room``; every edge has a positive finite ``length`` (metres) not shorter
                than the Euclidean distance between its ends (minus 1e-9). Other attributes are kept.
            source: name used in error messages (a file name, or ``<memory>``).

        Raises:
            GraphFileError: naming ``source``, the node or edge, and the problem.
        """
        self._source = str(source)
        if not isinstance(graph, networkx.Graph) or graph.is_directed() or graph.is_multigraph():
            raise GraphFileError(f"{self._source}: the patrol graph must be an undirected simple networkx.Graph, "
                                 f"got {type(graph).__name__}")
        g = networkx.Graph()
        g.graph.update(graph.graph)
        for node in graph.nodes:
            if not _is_int(node):
                raise GraphFileError(f"{self._source}: node {node!r}: node ids must be int")
        for node in sorted(graph.nodes):
            attrs = dict(graph.nodes[node])
            problem = _node_problem(attrs)
            if problem is not None:
                raise GraphFileError(f"{self._source}: node {node}: field {problem[0]}: {problem[1]}")
            attrs["x"], attrs["y"] = float(attrs["x"]), float(attrs["y"])
            if attrs.get("room", 0) is None:
                del attrs["room"]
            g.add_node(node, **attrs)
        for u, v, data in graph.edges(data=True):
            if u == v:
                raise GraphFileError(f"{self._source}: edge ({u}, {v}): self loops are not allowed")
            a, b = min(u, v), max(u, v)
            attrs = dict(data)
            problem = _edge_problem(attrs, (g.nodes[a]["x"], g.nodes[a]["y"]), (g.nodes[b]["x"], g.nodes[b]["y"]))
            if problem is not None:
                raise GraphFileError(f"{self._source}: edge ({a}, {b}): field {problem[0]}: {problem[1]}")
            attrs["length"] = float(attrs["length"])
            g.add_edge(a, b, **attrs)
        self._g = networkx.freeze(g)
        self._nodes = sorted(g.nodes)
        self._sssp: dict[int, tuple[dict[int, float], dict[int, list[int]]]] = {}

    # ----------------------------------------------------------------- queries
    @property
    def nx(self) -> networkx.Graph:
        """The underlying (frozen) networkx graph; treat it as read-only."""
        return self._g

    @property
    def nodes(self) -> list[int]:
        """All node ids, sorted."""
        return list(self._nodes)

    @property
    def source(self) -> str:
        """Where the graph came from (file name or ``<memory>``)."""
        return self._source

    def _check(self, node: int) -> None:
        if node not in self._g:
            raise KeyError(f"{self._source}: unknown node {node!r}")

    def position(self, node: int) -> tuple[float, float]:
        """Position ``(x, y)`` of ``node`` in metres."""
        self._check(node)
        data = self._g.nodes[node]
        return (data["x"], data["y"])

    def room(self, node: int) -> int | None:
        """Room id of ``node``, or None if it has none."""
        self._check(node)
        return self._g.nodes[node].get("room")

    def rooms(self) -> dict[int, list[int]]:
        """Map room id -> sorted node ids of that room (nodes without a room are left out)."""
        result: dict[int, list[int]] = {}
        for node in self._nodes:
            room = self._g.nodes[node].get("room")
            if room is not None:
                result.setdefault(room, []).append(node)
        return dict(sorted(result.items()))

    def room_neighbours(self) -> dict[int, set[int]]:
        """Map every room id -> the other rooms joined to it by at least one edge."""
        result: dict[int, set[int]] = {room: set() for room in self.rooms()}
        for u, v in self._g.edges:
            ru, rv = self._g.nodes[u].get("room"), self._g.nodes[v].get("room")
            if ru is not None and rv is not None and ru != rv:
                result[ru].add(rv)
                result[rv].add(ru)
        return result

    def edge_length(self, u: int, v: int) -> float:
        """Length (metres) of the edge ``u``-``v``; KeyError if there is no such edge."""
        self._check(u)
        self._check(v)
        if not self._g.has_edge(u, v):
            raise KeyError(f"{self._source}: no edge ({u}, {v})")
        return self._g.edges[u, v]["length"]

    def neighbors(self, node: int) -> list[int]:
        """Sorted ids of the nodes adjacent to ``node``."""
        self._check(node)
        return sorted(self._g.adj[node])

    def _from(self, u: int) -> tuple[dict[int, float], dict[int, list[int]]]:
        self._check(u)
        if u not in self._sssp:
            self._sssp[u] = networkx.single_source_dijkstra(self._g, u, weight="length")
        return self._sssp[u]

    def distance(self, u: int, v: int) -> float:
        """Shortest-path length (metres) from ``u`` to ``v``; ``math.inf`` if ``v`` is unreachable."""
        self._check(v)
        return float(self._from(u)[0].get(v, math.inf))

    def path(self, u: int, v: int) -> list[int]:
        """Shortest path from ``u`` to ``v`` as a node sequence, both ends included.

        Raises:
            ValueError: if ``v`` cannot be reached from ``u``.
        """
        self._check(v)
        paths = self._from(u)[1]
        if v not in paths:
            raise ValueError(f"{self._source}: no path from node {u} to node {v}")
        return list(paths[v])

    def distance_matrix(self, nodes: Sequence[int]) -> numpy.ndarray:
        """Matrix ``M[i, j] = distance(nodes[i], nodes[j])`` (float, ``inf`` where unreachable)."""
        nodes = list(nodes)
        matrix = numpy.zeros((len(nodes), len(nodes)), dtype=float)
        for i, u in enumerate(nodes):
            for j, v in enumerate(nodes):
                matrix[i, j] = self.distance(u, v)
        return matrix

    def summary(self) -> dict:
        """Counts and extent: ``nodes``, ``edges``, ``rooms``, ``total_length`` (m) and ``bbox``.

        ``bbox`` is ``(xmin, ymin, xmax, ymax)`` in metres (None for an empty graph); ``width`` and
        ``height`` are its sides.
        """
        xs = [self._g.nodes[n]["x"] for n in self._nodes]
        ys = [self._g.nodes[n]["y"] for n in self._nodes]
        bbox = (min(xs), min(ys), max(xs), max(ys)) if xs else None
        return {
            "source": self._source,
            "nodes": self._g.number_of_nodes(),
            "edges": self._g.number_of_edges(),
            "rooms": len(self.rooms()),
            "total_length": float(sum(d["length"] for _, _, d in self._g.edges(data=True))),
            "bbox": bbox,
            "width": bbox[2] - bbox[0] if bbox else 0.0,
            "height": bbox[3] - bbox[1] if bbox else 0.0,
        }

    def __repr__(self) -> str:
        return (f"PatrolGraph({self._source!r}, nodes={self._g.number_of_nodes()}, "
                f"edges={self._g.number_of_edges()})")

    # ------------------------------------------------------------------- JSON
    def to_node_link(self) -> dict:
        """The graph as networkx node-link data (``edges`` key), ready for ``json.dump``."""
        return networkx.node_link_data(self._g, edges="edges")

    @classmethod
    def from_node_link(cls, data: dict, source: str = "<memory>") -> PatrolGraph:
        """Build a graph from node-link data, validating every field.

        Raises:
            GraphFileError: ``"SOURCE: field nodes[3].x: problem"`` style messages.
        """
        def fail(field: str, problem: str) -> GraphFileError:
            return GraphFileError(f"{source}: field {field}: {problem}")

        if not isinstance(data, dict):
            raise fail("<root>", f"expected a JSON object, got {type(data).__name__}")
        for flag in ("directed", "multigraph"):
            if data.get(flag, False):
                raise fail(flag, "must be false (a patrol graph is an undirected simple graph)")
        graph_attrs = data.get("graph", {})
        if not isinstance(graph_attrs, dict):
            raise fail("graph", "expected an object")
        nodes = data.get("nodes")
        if not isinstance(nodes, list):
            raise fail("nodes", "missing or not a list")
        edge_key = "edges" if "edges" in data or "links" not in data else "links"
        edges = data.get(edge_key)
        if not isinstance(edges, list):
            raise fail(edge_key, "missing or not a list")

        g = networkx.Graph()
        g.graph.update(graph_attrs)
        for i, item in enumerate(nodes):
            where = f"nodes[{i}]"
            if not isinstance(item, dict):
                raise fail(where, "expected an object")
            if "id" not in item:
                raise fail(f"{where}.id", "missing")
            node = item["id"]
            if not _is_int(node):
                raise fail(f"{where}.id", f"{node!r} is not an int")
            if node in g:
                raise fail(f"{where}.id", f"duplicate node id {node}")
            attrs = {k: v for k, v in item.items() if k != "id"}
            problem = _node_problem(attrs)
            if problem is not None:
                raise fail(f"{where}.{problem[0]}", problem[1])
            g.add_node(node, **attrs)
        for i, item in enumerate(edges):
            where = f"{edge_key}[{i}]"
            if not isinstance(item, dict):
                raise fail(where, "expected an object")
            ends = []
            for key in ("source", "target"):
                if key not in item:
                    raise fail(f"{where}.{key}", "missing")
                if not _is_int(item[key]) or item[key] not in g:
                    raise fail(f"{where}.{key}", f"unknown node {item[key]!r}")
                ends.append(item[key])
            u, v = ends
            if u == v:
                raise fail(where, f"self loop on node {u}")
            if g.has_edge(u, v):
                raise fail(where, f"duplicate edge ({u}, {v})")
            pu = (float(g.nodes[u]["x"]), float(g.nodes[u]["y"]))
            pv = (float(g.nodes[v]["x"]), float(g.nodes[v]["y"]))
            problem = _edge_problem(item, pu, pv)
            if problem is not None:
                raise fail(f"{where}.{problem[0]}", problem[1])
            g.add_edge(u, v, **{k: val for k, val in item.items() if k not in ("source", "target")})
        return cls(g, source=source)

    def save_json(self, path: str | Path) -> None:
        """Write the graph to ``path`` as node-link JSON."""
        text = json.dumps(self.to_node_link(), indent=1)
        Path(path).write_text(text + "\n", encoding="utf-8")

    @classmethod
    def load_json(cls, path: str | Path) -> PatrolGraph:
        """Read a node-link JSON file written by :meth:`save_json` (or by networkx).

        Raises:
            GraphFileError: bad JSON (``FILE:LINE: ...``) or a bad field (``FILE: field X: ...``).
        """
        try:
            data = json.loads(Path(path).read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise GraphFileError(f"{path}:{exc.lineno}: invalid JSON: {exc.msg}") from None
        return cls.from_node_link(data, source=str(path))

    # --------------------------------------------------------- patrolling_sim
    @classmethod
    def load_patrolling_sim(cls, path: str | Path) -> PatrolGraph:
        """Read a patrolling_sim ``.graph`` file (format in the module docstring).

        Both directions of an edge are merged into one undirected edge; if the stated costs differ the
        smaller is kept (with a warning). A cost shorter than the straight line between the vertices
        (the shipped files round costs) is raised to the straight-line distance (one debug message).

        Raises:
            GraphFileError: ``"FILE:LINE: problem"`` for a truncated file, a non-number, an unknown
                direction, a neighbour id out of range, a duplicate vertex id or a count mismatch.
        """
        return _PatrollingSimReader(str(path), Path(path).read_text(encoding="utf-8")).read(cls)

    @classmethod
    def load(cls, path: str | Path) -> PatrolGraph:
        """Read ``path`` by its extension: ``.json`` (node-link) or ``.graph`` (patrolling_sim)."""
        suffix = Path(path).suffix.lower()
        if suffix == ".json":
            return cls.load_json(path)
        if suffix == ".graph":
            return cls.load_patrolling_sim(path)
        raise GraphFileError(f"{path}: unknown graph file type {suffix!r} (expected .json or .graph)")


class _PatrollingSimReader:
    """Token reader for the patrolling_sim ``.graph`` format that remembers each token's line."""

    def __init__(self, name: str, text: str) -> None:
        self.name = name
        lines = text.splitlines()
        self.tokens = [(tok, no) for no, line in enumerate(lines, 1) for tok in line.split()]
        self.last_line = max(len(lines), 1)
        self.pos = 0

    def error(self, line: int, problem: str) -> GraphFileError:
        return GraphFileError(f"{self.name}:{line}: {problem}")

    def next(self, what: str) -> tuple[str, int]:
        if self.pos >= len(self.tokens):
            raise self.error(self.last_line, f"truncated file: expected {what}, reached end of file")
        token = self.tokens[self.pos]
        self.pos += 1
        return token

    def integer(self, what: str, minimum: int = 0) -> tuple[int, int]:
        value, line = self.number(what, int)
        if value < minimum:
            raise self.error(line, f"{what}: {value} is below {minimum}")
        return int(value), line

    def number(self, what: str, kind: type = float) -> tuple[float, int]:
        token, line = self.next(what)
        try:
            value = kind(token)
        except ValueError:
            raise self.error(line, f"{what}: expected {'an integer' if kind is int else 'a number'}, "
                                   f"got {token!r}") from None
        if not math.isfinite(value):
            raise self.error(line, f"{what}: {token!r} is not finite")
        return value, line

    def read(self, cls: type[PatrolGraph]) -> PatrolGraph:
        count, count_line = self.integer("node count", minimum=1)
        self.integer("image width (px)")
        self.integer("image height (px)")
        resolution, res_line = self.number("resolution (m/px)")
        if resolution <= 0:
            raise self.error(res_line, f"resolution: {resolution} must be positive")
        offset_x, _ = self.number("offset x")
        offset_y, _ = self.number("offset y")

        positions: dict[int, tuple[float, float]] = {}
        # (min(u,v), max(u,v)) -> [(cost px, line of the cost token, listing vertex)]
        costs: dict[tuple[int, int], list[tuple[float, int, int]]] = {}
        for index in range(count):
            vid, vline = self.integer(f"id of vertex record {index}")
            if vid >= count:
                raise self.error(vline, f"vertex id {vid} out of range 0..{count - 1}")
            if vid in positions:
                raise self.error(vline, f"duplicate vertex id {vid}")
            x_px, _ = self.number(f"x (px) of vertex {vid}")
            y_px, _ = self.number(f"y (px) of vertex {vid}")
            positions[vid] = (x_px * resolution + offset_x, y_px * resolution + offset_y)
            degree, _ = self.integer(f"neighbour count of vertex {vid}")
            for _ in range(degree):
                nid, nline = self.integer(f"neighbour id of vertex {vid}")
                if nid >= count:
                    raise self.error(nline, f"neighbour id {nid} of vertex {vid} out of range 0..{count - 1}")
                if nid == vid:
                    raise self.error(nline, f"vertex {vid} lists itself as a neighbour")
                direction, dline = self.next(f"direction to neighbour {nid} of vertex {vid}")
                if direction not in DIRECTIONS:
                    raise self.error(dline, f"unknown direction {direction!r} "
                                            f"(expected one of {' '.join(sorted(DIRECTIONS))})")
                cost, cline = self.number(f"cost (px) to neighbour {nid} of vertex {vid}")
                if cost < 0:
                    raise self.error(cline, f"cost {cost:g} px to neighbour {nid} of vertex {vid} is negative")
                costs.setdefault((min(vid, nid), max(vid, nid)), []).append((cost, cline, vid))
        if self.pos < len(self.tokens):
            token, line = self.tokens[self.pos]
            raise self.error(line, f"count mismatch: the header (line {count_line}) declares {count} vertices "
                                   f"but data continues with {token!r}")

        g = networkx.Graph()
        for vid in sorted(positions):
            g.add_node(vid, x=positions[vid][0], y=positions[vid][1])
        raised, worst = 0, 0.0
        for (u, v), stated in sorted(costs.items()):
            values = sorted({c for c, _, _ in stated})
            if len(values) > 1:
                logger.warning("%s:%d: edge (%d, %d) has different costs %s px; keeping the smallest",
                               self.name, stated[-1][1], u, v, values)
            if len({lister for _, _, lister in stated}) == 1:
                logger.warning("%s:%d: edge (%d, %d) is listed by vertex %d only; using it both ways",
                               self.name, stated[0][1], u, v, stated[0][2])
            cost, cline, _ = min(stated)
            length = cost * resolution
            straight = math.dist(positions[u], positions[v])
            if length < straight:  # also absorbs float rounding of cost * resolution
                if straight - length > METRIC_TOLERANCE:
                    raised += 1
                    worst = max(worst, straight - length)
                length = straight
            if length <= 0:
                raise self.error(cline, f"edge ({u}, {v}) has zero length (both vertices at the same position)")
            g.add_edge(u, v, length=length)
        if raised:
            logger.debug("%s: raised %d edge lengths to the straight-line distance of their ends "
                         "(largest shortfall %.3f m)", self.name, raised, worst)
        return cls(g, source=self.name)
