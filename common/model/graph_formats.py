"""Reading patrol graphs: node-link JSON validated field by field, and patrolling_sim's ``.graph`` text.

Both build a :class:`~trustpatrol.common.model.plain_graph.PlainGraph` (``x``, ``y``, optional ``room`` on nodes, ``length`` on edges) that
:class:`~trustpatrol.common.model.graph.PatrolGraph` wraps; every problem is one line naming the file, the
line or field, and what is wrong (:class:`GraphFileError`). The formats are described in ``graph.py``.
"""

from __future__ import annotations

import logging
import math
from typing import Any

from trustpatrol.common.model.plain_graph import PlainGraph

logger = logging.getLogger(__name__)


class GraphFileError(ValueError):
    """A patrol graph (file or in-memory) is malformed; the message is one line naming where and what."""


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


def is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def node_problem(attrs: dict) -> tuple[str, str] | None:
    """``(field, problem)`` for the first bad attribute of a node, or None if it is valid."""
    for key in ("x", "y"):
        if key not in attrs:
            return key, "missing"
        if _finite_number(attrs[key]) is None:
            return key, f"{attrs[key]!r} is not a finite number"
    if attrs.get("room") is not None and not is_int(attrs["room"]):
        return "room", f"{attrs['room']!r} is not an int"
    return None


def edge_problem(attrs: dict, pu: tuple[float, float], pv: tuple[float, float]) -> tuple[str, str] | None:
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


def node_link_graph(data: Any, source: str = "<memory>") -> PlainGraph:
    """Validate networkx node-link data field by field and build the graph.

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

    g = PlainGraph()
    g.graph.update(graph_attrs)
    for i, item in enumerate(nodes):
        where = f"nodes[{i}]"
        if not isinstance(item, dict):
            raise fail(where, "expected an object")
        if "id" not in item:
            raise fail(f"{where}.id", "missing")
        node = item["id"]
        if not is_int(node):
            raise fail(f"{where}.id", f"{node!r} is not an int")
        if node in g:
            raise fail(f"{where}.id", f"duplicate node id {node}")
        attrs = {k: v for k, v in item.items() if k != "id"}
        problem = node_problem(attrs)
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
            if not is_int(item[key]) or item[key] not in g:
                raise fail(f"{where}.{key}", f"unknown node {item[key]!r}")
            ends.append(item[key])
        u, v = ends
        if u == v:
            raise fail(where, f"self loop on node {u}")
        if g.has_edge(u, v):
            raise fail(where, f"duplicate edge ({u}, {v})")
        pu = (float(g.nodes[u]["x"]), float(g.nodes[u]["y"]))
        pv = (float(g.nodes[v]["x"]), float(g.nodes[v]["y"]))
        problem = edge_problem(item, pu, pv)
        if problem is not None:
            raise fail(f"{where}.{problem[0]}", problem[1])
        g.add_edge(u, v, **{k: val for k, val in item.items() if k not in ("source", "target")})
    return g


class PatrollingSimReader:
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

    def read(self) -> PlainGraph:
        """The graph of the whole file (positions in metres, edge lengths metric)."""
        count, count_line = self.integer("node count", minimum=1)
        self.integer("image width (px)")
        self.integer("image height (px)")
        resolution, res_line = self.number("resolution (m/px)")
        if resolution <= 0:
            raise self.error(res_line, f"resolution: {resolution} must be positive")
        offset_x = offset_y = 0.0
        if self.pos < len(self.tokens) and self.tokens[self.pos][1] <= res_line + 1:
            offset_x, _ = self.number("offset x")  # newer maps; older ones (1r-5-map, cumberland) have none:
            offset_y, _ = self.number("offset y")  # a blank line follows the resolution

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

        g = PlainGraph()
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
        return g
