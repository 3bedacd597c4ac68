"""A local monitor's view of who patrols which node, as one immutable snapshot (pure).

``V_n^r`` is every node currently owned by a neighbour (a robot of ``N_r``), where ownership is the
authority's latest :class:`~common.wire.messages.Assignment` table over the initial partition (the
initial partition until one arrives), corrected by what the monitor did itself and the authority has not
yet confirmed (a node it took or gave back), and by the robot's own current nodes (always "mine").
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from operator import itemgetter
from typing import Any

from trustpatrol.common.model.owners import OwnerTable, owners_of_blocks

logger = logging.getLogger(__name__)

__all__ = ["LocalOwnership", "OwnerView", "owner_mirror", "read_owners"]


@dataclass(frozen=True)
class OwnerView:
    """Who owns which node in the eyes of robot ``me``.

    Attributes:
        me: the robot whose view this is.
        table: node -> owner, the authority's latest table over the initial partition.
        overrides: node -> owner, my own changes the table does not show yet.
        own: the robot's current nodes in route order (always mine); None: mine are read off the view.
    """

    me: str
    table: Mapping[int, str]
    overrides: Mapping[int, str] = field(default_factory=dict)
    own: tuple[int, ...] | None = None

    @cached_property
    def owners(self) -> dict[int, str]:
        """node -> owner: the table, then my overrides, then my own nodes."""
        view = dict(self.table)
        view.update(self.overrides)
        if self.own is not None:
            for v in self.own:
                view[v] = self.me
        return view

    @cached_property
    def by_owner(self) -> dict[str, tuple[int, ...]]:
        """owner -> its nodes, sorted (one pass over the view for every question below: a check asks for V_n^r and
        each of its owners' nodes)."""
        found: dict[str, list[int]] = {}
        for v, r in self.owners.items():
            found.setdefault(r, []).append(v)
        return {r: tuple(sorted(nodes)) for r, nodes in found.items()}

    def mine(self) -> list[int]:
        """My current nodes (route order if the robot's are known, else sorted)."""
        if self.own is not None:
            return list(self.own)
        return list(self.by_owner.get(self.me, ()))

    def nodes_of(self, robot: str) -> list[int]:
        """The nodes ``robot`` owns, sorted."""
        return list(self.by_owner.get(robot, ()))

    def observed(self, neighbours: Iterable[str]) -> dict[str, list[int]]:
        """V_n^r grouped by owner: neighbour -> its current nodes (sorted), in the order of their first node."""
        return {r: list(nodes) for r, nodes in self.groups(tuple(neighbours))}

    def groups(self, neighbours: Sequence[str]) -> tuple[tuple[str, tuple[int, ...]], ...]:
        """:meth:`observed` as (neighbour, nodes) pairs, kept per ``neighbours`` in the view (which serves every
        check while ownership stands, as ``by_owner`` is kept)."""
        neighbours = neighbours if type(neighbours) is tuple else tuple(neighbours)
        kept = self.__dict__.setdefault("_groups", {})  # beside cached_property's values: the dataclass is frozen
        found = kept.get(neighbours)
        if found is None:
            by_owner = self.by_owner
            pairs = sorted((nodes, r) for r in set(neighbours) if (nodes := by_owner.get(r)))
            found = kept[neighbours] = tuple((r, nodes) for nodes, r in pairs)  # disjoint: by their first node
        return found

    def with_overrides(self, changes: Mapping[int, str]) -> OwnerView:
        """This view after my further changes ``changes`` (node -> new owner)."""
        return replace(self, overrides={**self.overrides, **changes})


def owner_mirror(blocks: Mapping[str, Iterable[int]], template: OwnerTable | None = None) -> OwnerTable:
    """A robot's mirror of the authority's owner table: the initial partition until an Assignment comes.

    It starts at version -1, so the authority's first table (version 0) is adopted too. ``template``, the
    table of the same ``blocks`` (``World.initial_owners``), is copied instead of building a new one.
    """
    return template.mirror(-1) if template is not None else OwnerTable(blocks, version=-1)


#: The pairs last read by :func:`read_owners`, the team and nodes they were checked against, and the result.
_last_read: list[Any] = [None, None, None, None]


def read_owners(pairs: Sequence[tuple[int, str]], team: frozenset[str], nodes: frozenset[int]) -> dict[int, str] | None:
    """An Assignment's (node, robot) ``pairs`` as a table node -> robot, or None if they name a robot not in
    ``team`` or a node not in ``nodes``. The table may be shared: take it with :meth:`OwnerTable.adopt`.

    In-process one broadcast object reaches every robot, so the last pairs read are remembered (by identity):
    a team of N robots reads a table once, not N times (N x nodes was 18 % of a 1,000-robot run's CPU).
    """
    last = _last_read
    if pairs is last[0] and (team is last[1] or team == last[1]) and (nodes is last[2] or nodes == last[2]):
        return last[3]
    table = dict(zip(map(int, map(itemgetter(0), pairs)), map(itemgetter(1), pairs)))
    read = table if set(map(itemgetter(1), pairs)) <= team and table.keys() <= nodes else None
    last[:] = [pairs, team, nodes, read]
    return read


class LocalOwnership:
    """What a monitor knows of ownership as it changes; :meth:`view` is an immutable snapshot of it."""

    def __init__(self, me: str, blocks: Mapping[str, Iterable[int]], owners: OwnerTable | None = None,
                 own_nodes: Callable[[], Iterable[int]] | None = None) -> None:
        """Ownership in the eyes of ``me``.

        Args:
            me: the monitor's robot.
            blocks: the initial partition's blocks.
            owners: the robot's mirror of the authority's table; default: a mirror of my own.
            own_nodes: returns the robot's current nodes; default: read off the view.
        """
        self.me = me
        self.table = owners if owners is not None else owner_mirror(blocks)
        self._initial = owners_of_blocks(blocks)
        self._merged: tuple[int, dict[int, str]] | None = None  # (table.version, initial | table)
        self._own_nodes = own_nodes
        #: my unconfirmed changes: node -> owner
        self.overrides: dict[int, str] = {}
        self._last_view: OwnerView | None = None

    def _merged_table(self) -> dict[int, str]:
        if self._merged is None or self._merged[0] != self.table.version:
            self._merged = (self.table.version, {**self._initial, **self.table.view()})
        return self._merged[1]

    def view(self) -> OwnerView:
        """Who owns which node now (the same snapshot again while nothing it holds changed: a check and the answer
        to the query after it read one, and what a view computes is kept in it)."""
        own = tuple(int(v) for v in self._own_nodes()) if self._own_nodes is not None else None
        table, last = self._merged_table(), self._last_view
        if last is None or last.table is not table or last.own != own or last.overrides != self.overrides:
            last = self._last_view = OwnerView(self.me, table, dict(self.overrides), own)
        return last

    def adopt(self, owners: Mapping[int, str], version: int) -> None:
        """Take the authority's table ``owners`` if ``version`` is newer than the mirror's."""
        if self.table.replace(owners, version):
            self.confirm()

    def confirm(self) -> None:
        """The table changed: drop my overrides that it confirms."""
        table = self._merged_table()
        for v, r in list(self.overrides.items()):
            if table.get(v) == r:
                del self.overrides[v]
