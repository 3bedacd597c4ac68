"""A minimal undirected graph with the part of ``networkx.Graph``'s interface the graph builders use (pure).

The museum generator and the graph file readers build a :class:`PlainGraph`, which
:class:`~trustpatrol.common.model.graph.PatrolGraph` validates and wraps, so that a process that only builds
or loads its map (a robot) never imports networkx (about a third of a second of start-up). Its node and
edge iteration orders are networkx's (insertion order; each undirected edge once, from the end whose
adjacency is walked first), so a graph built either way searches its shortest paths identically.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any


class PlainGraph:
    """Nodes with attribute dicts and undirected edges with attribute dicts (one dict shared by both ends).

    Attributes:
        graph: the graph's own attributes (networkx's ``G.graph``).
        nodes: node -> its attribute dict, in insertion order.
        adj: node -> {neighbour: the edge's attribute dict}, in insertion order.
    """

    def __init__(self, **attrs: Any) -> None:
        self.graph: dict[str, Any] = dict(attrs)
        self.nodes: dict[Any, dict[str, Any]] = {}
        self.adj: dict[Any, dict[Any, dict[str, Any]]] = {}

    def __contains__(self, node: object) -> bool:
        return node in self.nodes

    def add_node(self, node: Any, **attrs: Any) -> None:
        """Add ``node`` (or update its attributes)."""
        if node not in self.nodes:
            self.nodes[node] = {}
            self.adj[node] = {}
        self.nodes[node].update(attrs)

    def add_edge(self, u: Any, v: Any, **attrs: Any) -> None:
        """Add the edge ``u``-``v`` (its ends too if new), or update its attributes."""
        for node in (u, v):
            if node not in self.nodes:
                self.add_node(node)
        data = self.adj[u].get(v)
        if data is None:
            data = self.adj[u][v] = self.adj[v][u] = {}
        data.update(attrs)

    def has_edge(self, u: Any, v: Any) -> bool:
        """Whether ``u`` and ``v`` are joined by an edge."""
        return v in self.adj.get(u, {})

    def edges(self, data: bool = False) -> Iterator[Any]:
        """Every edge once, ``(u, v)`` or ``(u, v, attrs)``, in networkx's order."""
        seen: set[Any] = set()
        for u, nbrs in self.adj.items():
            for v, attrs in nbrs.items():
                if v not in seen:
                    yield (u, v, attrs) if data else (u, v)
            seen.add(u)

    @staticmethod
    def is_directed() -> bool:
        return False

    @staticmethod
    def is_multigraph() -> bool:
        return False
