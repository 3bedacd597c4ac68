"""Who patrols which node: the owner table and the neighbour relation N_r derived from it (pure)."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from trustpatrol.common.model.partition import robot_sort_key


def neighbours(graph: Any, owners: Mapping[int, str], robot: str) -> list[str]:
    """N_r: robots other than ``robot`` owning a node joined by an edge to one of ``robot``'s nodes, natural order."""
    found: set[str] = set()
    for node, owner in owners.items():
        if owner != robot:
            continue
        for other in graph.neighbors(node):
            holder = owners.get(other)
            if holder is not None and holder != robot:
                found.add(holder)
    return sorted(found, key=robot_sort_key)


def all_neighbours(graph: Any, owners: Mapping[int, str], robots: Iterable[str]) -> dict[str, list[str]]:
    """:func:`neighbours` of each of ``robots`` in one pass over the table (not one pass per robot)."""
    found: dict[str, set[str]] = {r: set() for r in robots}
    for node, owner in owners.items():
        mine = found.get(owner)
        if mine is None:
            continue
        for other in graph.neighbors(node):
            holder = owners.get(other)
            if holder is not None and holder != owner:
                mine.add(holder)
    return {r: sorted(f, key=robot_sort_key) for r, f in found.items()}


def owners_of_blocks(blocks: Mapping[str, Iterable[int]]) -> dict[int, str]:
    """node -> robot for disjoint blocks."""
    return {int(v): robot for robot, nodes in blocks.items() for v in nodes}


class OwnerTable:
    """The current owner of every node, with a version that grows on every change.

    The authority keeps the authoritative one; robots mirror it from the authority's ``Assignment``
    broadcasts. ``original`` keeps each robot's initial block (the nodes a ReturnAllTasks gives back).
    """

    def __init__(self, blocks: Mapping[str, Iterable[int]], *, version: int = 0) -> None:
        """The initial partition ``blocks`` at ``version`` (a robot's mirror starts at -1, below the
        authority's first table, so that it adopts that table too)."""
        self.original: dict[str, tuple[int, ...]] = {r: tuple(sorted(int(v) for v in b)) for r, b in blocks.items()}
        self._owners: dict[int, str] = owners_of_blocks(self.original)
        self._shared = False  # _owners is another table's too: copied before a move (copy on write)
        self._by_robot: dict[str, set[int]] | None = None  # built when first read
        self.version = version

    def _index(self) -> dict[str, set[int]]:
        """robot -> its nodes, the inverse of the table (nodes_of and neighbours read it).

        Built on first use: a robot's mirror of the table, replaced at every new Assignment, rarely needs it.
        """
        if self._by_robot is None:
            self._by_robot = {}
            for node, robot in self._owners.items():
                self._by_robot.setdefault(robot, set()).add(node)
        return self._by_robot

    def mirror(self, version: int = -1) -> OwnerTable:
        """A copy at ``version`` for a robot (the same ``original``, read-only; its own table).

        The copy shares this table's dict until either of them moves a node (copy on write): a team of N
        robots on N rooms would otherwise hold N copies of N x nodes entries.
        """
        table = OwnerTable({}, version=version)
        table.original = self.original
        table._owners = self._owners
        table._shared = self._shared = True
        return table

    def owner(self, node: int) -> str | None:
        return self._owners.get(node)

    def as_dict(self) -> dict[int, str]:
        """A copy, node -> robot."""
        return dict(self._owners)

    def view(self) -> Mapping[int, str]:
        """The live table, read-only by convention (no copy; a later move may swap in a new dict)."""
        return self._owners

    def nodes_of(self, robot: str) -> list[int]:
        """The nodes ``robot`` owns now, sorted."""
        return sorted(self._index().get(robot, ()))

    def move(self, node: int, robot: str) -> str | None:
        """Give ``node`` to ``robot``; returns the previous owner, or ``robot`` itself if nothing changed."""
        previous = self._owners.get(node)
        if previous == robot:
            return robot
        if self._shared:
            self._owners, self._shared = dict(self._owners), False
        self._owners[node] = robot
        if self._by_robot is not None:
            if previous is not None:
                self._by_robot[previous].discard(node)
            self._by_robot.setdefault(robot, set()).add(node)
        self.version += 1
        return previous

    def replace(self, owners: Mapping[int, str], version: int) -> bool:
        """Take a newer snapshot (a robot's mirror of an Assignment); False if ``version`` is not newer."""
        return self.adopt(dict(zip(map(int, owners.keys()), owners.values())), version, shared=False)

    def adopt(self, owners: dict[int, str], version: int, *, shared: bool = True) -> bool:
        """:meth:`replace` by ``owners`` itself, not a copy: ``shared`` (the default) if other tables hold it too
        (``agents.core.local_view.read_owners``' table), so that a move copies it first."""
        if version <= self.version:
            return False
        self._owners, self._shared = owners, shared
        self._by_robot = None
        self.version = version
        return True

    def neighbours(self, graph: Any, robot: str) -> list[str]:
        """N_r under the current ownership (the same set as :func:`neighbours`, from the robot's nodes only)."""
        found: set[str] = set()
        for node in self._index().get(robot, ()):
            for other in graph.neighbors(node):
                holder = self._owners.get(other)
                if holder is not None and holder != robot:
                    found.add(holder)
        return sorted(found, key=robot_sort_key)
