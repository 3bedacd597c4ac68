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

import hashlib
import json
import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from trustpatrol.common.model.graph_formats import (
    METRIC_TOLERANCE, GraphFileError, PatrollingSimReader, edge_problem, is_int, node_link_graph, node_problem,
)
from trustpatrol.common.model.plain_graph import PlainGraph
from trustpatrol.common.model.shortest import ResumableDijkstra

if TYPE_CHECKING:
    import networkx
    import numpy

logger = logging.getLogger(__name__)

class PatrolGraph:
    """A validated, read-only patrol graph with cached shortest paths."""

    def __init__(self, graph: PlainGraph | networkx.Graph, source: str = "<memory>") -> None:
        """Validate ``graph`` and keep a frozen, normalised copy of it.

        Args:
            graph: undirected simple graph (a :class:`PlainGraph`, or a ``networkx.Graph``); nodes are int
                ids with finite ``x``, ``y`` (metres) and an optional int ``room``; every edge has a positive
                finite ``length`` (metres) not shorter than the Euclidean distance between its ends (minus
                1e-9). Other attributes are kept.
            source: name used in error messages (a file name, or ``<memory>``).

        Raises:
            GraphFileError: naming ``source``, the node or edge, and the problem.
        """
        self._source = str(source)
        self._graph_attrs, self._attrs, self._edges = _normalised(graph, self._source)
        #: node -> {neighbour: edge attributes}, in the order the edges were added (networkx's adjacency order)
        self._nbrs: dict[int, dict[int, dict[str, Any]]] = {node: {} for node in self._attrs}
        for a, b, attrs in self._edges:
            self._nbrs[a][b] = self._nbrs[b][a] = attrs
        self._nodes = list(self._attrs)
        self._node_set = frozenset(self._nodes)
        self._fingerprint: str | None = None
        self._nx: networkx.Graph | None = None
        #: node -> [(neighbour, length), ...] in adjacency order (the searches read it)
        self._adj = {u: [(v, data["length"]) for v, data in nbrs.items()] for u, nbrs in self._nbrs.items()}
        self._sssp: dict[int, ResumableDijkstra] = {}

    def _edge_view(self) -> list[tuple[int, int, dict[str, Any]]]:
        """Every edge once as ``(u, v, attrs)``, in networkx's ``edges(data=True)`` order."""
        seen: set[int] = set()
        view: list[tuple[int, int, dict[str, Any]]] = []
        for u, nbrs in self._nbrs.items():
            view.extend((u, v, data) for v, data in nbrs.items() if v not in seen)
            seen.add(u)
        return view

    # ----------------------------------------------------------------- queries
    @property
    def nx(self) -> networkx.Graph:
        """The graph as a frozen networkx graph (built on first use: networkx is imported only then)."""
        if self._nx is None:
            import networkx

            g = networkx.Graph()
            g.graph.update(self._graph_attrs)
            for node, attrs in self._attrs.items():
                g.add_node(node, **attrs)
            for a, b, attrs in self._edges:
                g.add_edge(a, b, **attrs)
            self._nx = networkx.freeze(g)
        return self._nx

    @property
    def nodes(self) -> list[int]:
        """All node ids, sorted."""
        return list(self._nodes)

    @property
    def fingerprint(self) -> str:
        """A digest of the nodes (id, position, room) and edges (ends, length): equal graphs, equal digests.

        Caches that outlive one graph object key on it (``route.plan_route``).
        """
        if self._fingerprint is None:
            nodes = [(n, a["x"], a["y"], a.get("room")) for n, a in self._attrs.items()]
            edges = sorted((a, b, d["length"]) for a, b, d in self._edges)
            self._fingerprint = hashlib.sha256(repr((nodes, edges)).encode()).hexdigest()
        return self._fingerprint

    @property
    def node_set(self) -> frozenset[int]:
        """All node ids as a set (no copy: membership tests of every robot and route plan read it)."""
        return self._node_set

    @property
    def source(self) -> str:
        """Where the graph came from (file name or ``<memory>``)."""
        return self._source

    def _check(self, node: int) -> None:
        if node not in self._node_set:
            raise KeyError(f"{self._source}: unknown node {node!r}")

    def position(self, node: int) -> tuple[float, float]:
        """Position ``(x, y)`` of ``node`` in metres."""
        self._check(node)
        data = self._attrs[node]
        return (data["x"], data["y"])

    def room(self, node: int) -> int | None:
        """Room id of ``node``, or None if it has none."""
        self._check(node)
        return self._attrs[node].get("room")

    def rooms(self) -> dict[int, list[int]]:
        """Map room id -> sorted node ids of that room (nodes without a room are left out)."""
        result: dict[int, list[int]] = {}
        for node, attrs in self._attrs.items():
            room = attrs.get("room")
            if room is not None:
                result.setdefault(room, []).append(node)
        return dict(sorted(result.items()))

    def room_neighbours(self) -> dict[int, set[int]]:
        """Map every room id -> the other rooms joined to it by at least one edge."""
        result: dict[int, set[int]] = {room: set() for room in self.rooms()}
        for u, v, _ in self._edges:
            ru, rv = self._attrs[u].get("room"), self._attrs[v].get("room")
            if ru is not None and rv is not None and ru != rv:
                result[ru].add(rv)
                result[rv].add(ru)
        return result

    def edge_length(self, u: int, v: int) -> float:
        """Length (metres) of the edge ``u``-``v``; KeyError if there is no such edge."""
        self._check(u)
        self._check(v)
        if v not in self._nbrs[u]:
            raise KeyError(f"{self._source}: no edge ({u}, {v})")
        return self._nbrs[u][v]["length"]

    def neighbors(self, node: int) -> list[int]:
        """Sorted ids of the nodes adjacent to ``node``."""
        self._check(node)
        return sorted(self._nbrs[node])

    def _from(self, u: int) -> ResumableDijkstra:
        self._check(u)
        search = self._sssp.get(u)
        if search is None:
            search = self._sssp[u] = ResumableDijkstra(self._adj, u)
        return search

    def distance(self, u: int, v: int) -> float:
        """Shortest-path length (metres) from ``u`` to ``v``; ``math.inf`` if ``v`` is unreachable."""
        d = self._sssp[u].dist.get(v) if u in self._sssp else None  # a settled distance is final: no checks
        if d is not None:
            return float(d)
        self._check(v)
        return float(self._from(u).distance(v))

    def path(self, u: int, v: int) -> list[int]:
        """Shortest path from ``u`` to ``v`` as a node sequence, both ends included.

        Raises:
            ValueError: if ``v`` cannot be reached from ``u``.
        """
        self._check(v)
        path = self._from(u).path(v)
        if path is None:
            raise ValueError(f"{self._source}: no path from node {u} to node {v}")
        return path

    def distance_matrix(self, nodes: Sequence[int]) -> numpy.ndarray:
        """Matrix ``M[i, j] = distance(nodes[i], nodes[j])`` (float, ``inf`` where unreachable)."""
        import numpy

        nodes = list(nodes)
        rows = [[self.distance(u, v) for v in nodes] for u in nodes]
        return numpy.array(rows, dtype=float).reshape(len(nodes), len(nodes))  # (0, 0) for no node

    def hops(self, u: int, v: int) -> int:
        """``len(path(u, v)) - 1``, the edges on the shortest path, remembered (raises as :meth:`path`)."""
        return self._from(u).hops(v) if v in self._node_set else len(self.path(u, v)) - 1

    def summary(self) -> dict:
        """Counts and extent: ``nodes``, ``edges``, ``rooms``, ``total_length`` (m) and ``bbox``.

        ``bbox`` is ``(xmin, ymin, xmax, ymax)`` in metres (None for an empty graph); ``width`` and
        ``height`` are its sides.
        """
        xs = [a["x"] for a in self._attrs.values()]
        ys = [a["y"] for a in self._attrs.values()]
        bbox = (min(xs), min(ys), max(xs), max(ys)) if xs else None
        return {
            "source": self._source,
            "nodes": len(self._nodes),
            "edges": len(self._edges),
            "rooms": len(self.rooms()),
            "total_length": float(sum(d["length"] for _, _, d in self._edge_view())),
            "bbox": bbox,
            "width": bbox[2] - bbox[0] if bbox else 0.0,
            "height": bbox[3] - bbox[1] if bbox else 0.0,
        }

    def __repr__(self) -> str:
        return f"PatrolGraph({self._source!r}, nodes={len(self._nodes)}, edges={len(self._edges)})"

    # ------------------------------------------------------------------- JSON
    def to_node_link(self) -> dict:
        """The graph as networkx node-link data (``edges`` key), ready for ``json.dump``."""
        import networkx

        return networkx.node_link_data(self.nx, edges="edges")

    @classmethod
    def from_node_link(cls, data: dict, source: str = "<memory>") -> PatrolGraph:
        """Build a graph from node-link data, validating every field (``graph_formats.node_link_graph``).

        Raises:
            GraphFileError: ``"SOURCE: field nodes[3].x: problem"`` style messages.
        """
        return cls(node_link_graph(data, source), source=source)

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
        text = Path(path).read_text(encoding="utf-8")
        return cls(PatrollingSimReader(str(path), text).read(), source=str(path))

    @classmethod
    def load(cls, path: str | Path) -> PatrolGraph:
        """Read ``path`` by its extension: ``.json`` (node-link) or ``.graph`` (patrolling_sim)."""
        suffix = Path(path).suffix.lower()
        if suffix == ".json":
            return cls.load_json(path)
        if suffix == ".graph":
            return cls.load_patrolling_sim(path)
        raise GraphFileError(f"{path}: unknown graph file type {suffix!r} (expected .json or .graph)")


def _normalised(graph: PlainGraph | networkx.Graph, source: str) -> tuple[
        dict[str, Any], dict[int, dict[str, Any]], list[tuple[int, int, dict[str, Any]]]]:
    """``graph`` validated and normalised: its own attributes, node -> attributes (sorted by id), and its edges
    as ``(min end, max end, attributes)`` in the order given (see :class:`PatrolGraph`).

    Raises:
        GraphFileError: naming ``source``, the node or edge, and the problem.
    """
    if not all(hasattr(graph, a) for a in ("is_directed", "is_multigraph", "nodes", "edges", "graph")) \
            or graph.is_directed() or graph.is_multigraph():
        raise GraphFileError(f"{source}: the patrol graph must be an undirected simple graph, "
                             f"got {type(graph).__name__}")
    for node in graph.nodes:
        if not is_int(node):
            raise GraphFileError(f"{source}: node {node!r}: node ids must be int")
    nodes: dict[int, dict[str, Any]] = {}
    for node in sorted(graph.nodes):
        attrs = dict(graph.nodes[node])
        problem = node_problem(attrs)
        if problem is not None:
            raise GraphFileError(f"{source}: node {node}: field {problem[0]}: {problem[1]}")
        attrs["x"], attrs["y"] = float(attrs["x"]), float(attrs["y"])
        if attrs.get("room", 0) is None:
            del attrs["room"]
        nodes[node] = attrs
    edges = []
    for u, v, data in graph.edges(data=True):
        if u == v:
            raise GraphFileError(f"{source}: edge ({u}, {v}): self loops are not allowed")
        a, b = min(u, v), max(u, v)
        attrs = dict(data)
        pa, pb = nodes[a], nodes[b]
        problem = edge_problem(attrs, (pa["x"], pa["y"]), (pb["x"], pb["y"]))
        if problem is not None:
            raise GraphFileError(f"{source}: edge ({a}, {b}): field {problem[0]}: {problem[1]}")
        attrs["length"] = float(attrs["length"])
        edges.append((a, b, attrs))
    return dict(graph.graph), nodes, edges
