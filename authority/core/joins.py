"""The join ask: what a robot process that starts (or restarts) learns from the authority (pure).

A robot is started with its id and the router's endpoint only; it asks the authority of its deployment
(``keys.join``) and gets a :class:`~trustpatrol.common.wire.messages.Welcome`: the run id, the effective
scenario (and the graph file of a ``map.kind = "file"`` scenario), its current nodes and where it was last
reported, the RunStart once the run is announced, and its sequence base.

Choices where the issue is silent:

The Welcome's fields: ``run_id``; ``scenario``, the effective scenario as JSON (what ``OUT/scenario.json``
holds) with ``map_name`` / ``map_file``, the graph file of a ``map.kind = "file"`` scenario; ``incarnation``,
how many times the robot joined the run before, and ``first_seq``, where its stamper starts; ``nodes``, its
nodes in the owner table now; ``at_node``, the node of its latest recorded visit (None before any);
``run_start``, the RunStart once announced (None before); ``error``, why it may not join ("" if it may).

* Incarnations are counted per robot, every join of the run: the first is 0 (sequence numbers from 0, as a
  robot of the launcher always had), the ``i``-th restart stamps from ``i x SEQ_STRIDE``. The authority's
  de-duplication thus never confuses a new message with an old one, and an old message still in flight
  when the robot died is processed once when it arrives. A Welcome lost on the way costs one incarnation.
* Every authority message with a seq below the Welcome's own is reflected in it (the owner table is the
  authority's now): the robot counts those as seen, so a task resent to its previous life is not applied
  twice. What the authority decides about the robot's return (its token coming back: ``RobotBack``, its
  nodes returned) comes after the Welcome, to the new incarnation.
* Messages to the previous life: the authority's reliable messages still outstanding to the robot when it
  rejoins (tasks sent after it died but before its loss was noticed; a loss noticed first cancelled them
  already) are forgotten at the Welcome, which carries their effect (the owner table in ``nodes``, the
  RunStart in ``run_start``), and so are the round trips measured to the dead process (a new process, maybe
  on another path: its timeouts start afresh); the count is ``counters["cancelled_to_previous_life"]``. A
  previous life's message still in flight is processed once and acknowledged like any other; that Ack
  reaches the new life, whose sequence numbers start at ``first_seq``: it can match none of its own
  messages, and the robot counts it as stale (``stale_acks``) and ignores it.
* The robot resumes at the node of its latest reported visit (a rebooted robot stands where it stopped,
  to the precision of the authority's knowledge), facing along its route; before its first visit it starts
  at its route's first node, as at the run start.
* Joins are inputs of the core like the other asks: a resumed authority replays them and keeps counting.
"""

from __future__ import annotations

import logging
from collections import Counter
from typing import TYPE_CHECKING, Any

import msgspec

from trustpatrol.authority.core.announcer import RunAnnouncer
from trustpatrol.authority.core.records import RunRecords
from trustpatrol.common.wire.contract import Stamper
from trustpatrol.common.wire.messages import SEQ_STRIDE, JoinRequest, Welcome

if TYPE_CHECKING:
    from trustpatrol.common.model.config import Scenario
    from trustpatrol.common.model.owners import OwnerTable
    from trustpatrol.common.wire.reliable import ReliableSender

logger = logging.getLogger(__name__)

__all__ = ["Joins"]


class Joins:
    """Answers the join asks of one run (see the module docstring).

    Attributes:
        incarnations: robot -> how many times it joined so far.
        map_name, map_file: the graph file handed to joining robots (``map.kind = "file"``; set by the process,
            which reads it: the core reads no files).
    """

    def __init__(
        self,
        run_id: str,
        scenario: Scenario,
        *,
        team: frozenset[str],
        owners: OwnerTable,
        records: RunRecords,
        announcer: RunAnnouncer,
        stamper: Stamper,
        sender: ReliableSender,
        counters: Counter[str],
    ) -> None:
        self.run_id = run_id
        self._scenario = msgspec.json.encode(scenario)
        self._team = team
        self._owners = owners
        self._records = records
        self._announcer = announcer
        self._stamper = stamper
        self._sender = sender
        self._counters = counters
        self.incarnations: dict[str, int] = {}
        self.map_name = ""
        self.map_file = b""

    @classmethod
    def of(cls, core: Any, run_id: str) -> Joins:
        """The joins of ``core`` (an ``AuthorityCore``) for run ``run_id``, over its owner table and records."""
        return cls(run_id, core.scenario, team=frozenset(core.robots), owners=core.tasks.table, records=core.records,
                   announcer=core.announcer, stamper=core.stamper, sender=core.sender, counters=core.counters)

    @classmethod
    def open(cls, core: Any, run_id: str) -> Joins:
        """From now on ``core`` answers the join ask of run ``run_id`` (``core.joins``); the new Joins."""
        core.joins = cls.of(core, run_id)
        return core.joins

    def answer(self, msg: JoinRequest, now: float) -> Welcome:
        """The Welcome for ``msg.sender``; one with ``error`` set for a robot that is not in the team."""
        robot = msg.sender
        t = max(now, 0.0)
        if robot not in self._team:
            self._counters["join_refused"] += 1
            return self._stamper.make(Welcome, t=t, run_id=self.run_id, incarnation=0, first_seq=0,
                                      scenario=b"", error=f"{robot!r} is not in the team {sorted(self._team)}")
        incarnation = self.incarnations.get(robot, 0)
        self.incarnations[robot] = incarnation + 1
        self._counters["joins" if incarnation == 0 else "rejoins"] += 1
        if incarnation:
            logger.warning("%s rejoins the run (incarnation %d)", robot, incarnation)
            self._counters["cancelled_to_previous_life"] += self._sender.restart(robot)
        return self._stamper.make(
            Welcome, t=t, run_id=self.run_id, incarnation=incarnation, first_seq=incarnation * SEQ_STRIDE,
            scenario=self._scenario, nodes=self._owners.nodes_of(robot), at_node=self._last_node(robot),
            run_start=self._announcer.run_start, map_name=self.map_name, map_file=self.map_file)

    def _last_node(self, robot: str) -> int | None:
        """The node of ``robot``'s latest recorded visit (by visit time), None before its first."""
        best: tuple[float, int] | None = None
        for row in self._records.visits:
            if row.robot == robot and (best is None or row.t >= best[0]):
                best = (row.t, row.node)
        return None if best is None else best[1]
