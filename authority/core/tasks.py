"""The task board: who patrols which node, the task messages that change it, and released assistors (pure).

The authority keeps the authoritative :class:`~trustpatrol.common.model.owners.OwnerTable`; every change
goes through :meth:`TaskBoard.move`, which also re-assigns the node in the refresh tracker and logs a
reassignment row. The ``Assignment`` broadcast carries the table and its version.

Choices where the brief and the paper are silent:

* Task messages between robots (ReassignTask, ReturnAllTasks of the local monitors) are heard, not
  received: the receiver robot acknowledges them. They are de-duplicated by (sender, seq) and mirrored
  into the owner table in every strategy. A robot handing nodes back to the robot it assisted
  (ReturnAllTasks from it, or ReassignTask to that robot) stops being its assistor once it holds none of
  that robot's original nodes.
* The authority's own task messages (the central monitor's reassign and return-all, the fail-over's
  hand-over) are reliable: tracked until each receiver acknowledges them.
* A former assistor stays excused from negative observations (like an assistor) until its statistics hold
  no refresh interval that began before its release: every one of its window samples and every open gap of
  its current nodes must start after the release (``central_monitor.still_tainted``). Otherwise the k-visit
  window keeps the longer refresh of its assisting time for up to k visits, and the helper would be
  condemned for having helped.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING

from trustpatrol.authority.core.central_monitor import ReassignPlan, still_tainted
from trustpatrol.authority.core.records import ReassignmentRow, RunRecords
from trustpatrol.common.model.owners import OwnerTable
from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.wire.contract import Action, Send, Stamper
from trustpatrol.common.wire.messages import Assignment, ReassignTask, ReturnAllTasks, TourTask
from trustpatrol.common.wire.reliable import Deduplicator, ReliableSender

if TYPE_CHECKING:
    from trustpatrol.authority.core.failover import FailoverPlan
    from trustpatrol.common.model.plans import Plan
    from trustpatrol.common.model.refresh import RefreshTracker
    from trustpatrol.common.model.trust_ledger import TrustLedger

logger = logging.getLogger(__name__)

__all__ = ["TaskBoard"]


class TaskBoard:
    """The owner table and every move of a node (see the module docstring)."""

    def __init__(
        self,
        blocks: Mapping[str, Iterable[int]],
        *,
        team: frozenset[str],
        nodes: frozenset[int],
        tracker: RefreshTracker,
        ledger: TrustLedger,
        records: RunRecords,
        sender: ReliableSender,
        stamper: Stamper,
        dedup: Deduplicator,
        counters: Counter[str],
        rejected: Counter[str],
        apply_delay: float = 0.0,
    ) -> None:
        """The initial partition ``blocks`` becomes the owner table (and the tracker's ownership); a move's
        messages are due at its stamp + ``apply_delay`` (``robots.task_apply_delay_s``): their retries hurry."""
        self.table = OwnerTable(blocks)
        self._apply_delay = apply_delay
        for robot, block in blocks.items():
            for node in block:
                tracker.assign(node, robot)
        self._team = team
        self._nodes = nodes
        self._tracker = tracker
        self._ledger = ledger
        self._records = records
        self._sender = sender
        self._stamper = stamper
        self._dedup = dedup
        self._counters = counters
        self._rejected = rejected
        self._released: dict[str, float] = {}  # former assistor -> time of its last release
        #: the ``tour`` plan the robots follow (None: every robot patrols its own nodes)
        self.tour: Plan | None = None

    # ------------------------------------------------------------------------------ the table
    def move(self, node: int, robot: str, now: float, reason: str) -> bool:
        """Give ``node`` to ``robot`` (tracker and reassignment log too); False if it was ``robot``'s already."""
        previous = self.table.move(node, robot)
        if previous == robot:
            return False
        self._tracker.assign(node, robot)
        self._records.reassignments.append(ReassignmentRow(now, node, previous or "", robot, reason))
        return True

    def assignment(self, now: float) -> Send:
        """The ``Assignment`` broadcast of the current table."""
        owners = sorted(self.table.view().items())
        return Send("assignment", self._stamper.make(Assignment, t=now, owners=owners, version=self.table.version))

    def tour_visit(self, robot: str, node: int) -> None:
        """Before a visit is recorded: on a shared tour the node is, for M_k^r, the visiting robot's.

        A tour robot owns its arc in the table but visits its own nodes once a lap, so its window of k
        owned visits would span laps and keep the refresh of the hand-over for that long; owned by whoever
        last visited it, a node's samples enter the window of the robot that completed them, and its open
        gap is charged to the robot that left it.
        """
        if self.tour is not None and robot in self.tour.entries:
            self._tracker.assign(node, robot)

    def excused(self) -> frozenset[str]:
        """Former assistors still tainted by their assisting time (the others are forgotten)."""
        for robot, released in list(self._released.items()):
            if not still_tainted(self._tracker, robot, released):
                del self._released[robot]
        return frozenset(self._released)

    def _due(self, msg: ReassignTask | ReturnAllTasks | TourTask) -> float:
        """When a move's message must have reached its robot: its effective time."""
        return msg.t + self._apply_delay

    # ------------------------------------------------------------------------------ the authority's decisions
    def reassign(self, plan: ReassignPlan, now: float, sent: float | None = None) -> list[Action]:
        """Fig. 2 line 15: hand ``plan.choice``'s node to its helper, which becomes an assistor.

        ``now`` is the decision's time (the messages' stamp); ``sent`` the time they leave (the period's
        window may close after its end), from which their retransmission timers count; ``now`` if None.
        """
        if plan.choice is None:
            return []
        robot, g, v = plan.robot, plan.choice.helper, plan.choice.node
        msg = self._stamper.make(ReassignTask, t=now, node=v, from_robot=robot, to_robot=g, reason="untrusted")
        sent = now if sent is None else sent
        sends: list[Action] = [self._sender.track(Send("task", msg, to=receiver), sent, deadline=self._due(msg))
                               for receiver in (robot, g)]
        self.move(v, g, now, "untrusted")
        self._ledger.add_assistor(g, robot)
        logger.info("node %d of untrusted %s reassigned to %s", v, robot, g)
        return sends

    def return_all(self, robot: str, now: float, sent: float | None = None) -> list[Action]:
        """Fig. 2 line 18: every original node back to ``robot``; its helpers are released (``sent``: as in
        :meth:`reassign`)."""
        original, owners = self.table.original[robot], self.table.view()
        holders = sorted({owners[v] for v in original if owners[v] != robot}, key=robot_sort_key)
        msg = self._stamper.make(ReturnAllTasks, t=now, robot=robot, nodes=list(original))
        sent = now if sent is None else sent
        sends: list[Action] = [self._sender.track(Send("task", msg, to=receiver), sent, deadline=self._due(msg))
                               for receiver in (robot, *holders)]
        for v in original:
            self.move(v, robot, now, "returned")
        for helper in self._ledger.release_assisted(robot):
            self._released[helper] = now
        logger.info("%s trusted again, original nodes returned (from %s)", robot, holders)
        return sends

    def apply_plan(self, plan: Plan, now: float, sent: float | None = None, depart: float | None = None) -> list[Action]:
        """A whole new assignment (the ``adaptive`` re-planner): one ReassignTask per node that changes owner.

        Each goes to the node's old and new owner (stamped ``now``, sent at ``sent``, as :meth:`reassign`).
        A ``tour`` plan, and any plan that ends one, instead sends every robot of the plan one TourTask with
        its whole route (the tour rotated to its entry, departing at ``depart`` + its offset; or its own
        nodes). A robot holding another's original node becomes its assistor; one back to holding none is
        released.
        """
        actions: list[Action] = []
        sent = now if sent is None else sent
        whole = bool(plan.tour) or self.tour is not None
        for node, robot in sorted(plan.owners().items()):
            giver = self.table.owner(node)
            if giver == robot:
                continue
            if not whole:
                msg = self._stamper.make(ReassignTask, t=now, node=node, from_robot=giver or robot, to_robot=robot,
                                         reason="replan")
                actions.extend(self._sender.track(Send("task", msg, to=r), sent, deadline=self._due(msg))
                               for r in dict.fromkeys((giver, robot)) if r)
            self.move(node, robot, now, "replan")
        if whole:
            actions.extend(self._tour_tasks(plan, now, sent, now if depart is None else depart))
        if self.tour is not None:  # the tracker's owners followed the visits: back to the table's
            for node, robot in self.table.view().items():
                self._tracker.assign(node, robot)
        self.tour = plan if plan.tour else None
        original = {v: r for r, nodes in self.table.original.items() for v in nodes}
        for helper in sorted(self._team, key=robot_sort_key):
            for assisted in sorted(self._ledger.assisting(helper), key=robot_sort_key):
                if not any(self.table.owner(v) == helper for v in self.table.original[assisted]):
                    self._ledger.remove_assistor(helper, assisted)
                    self._released[helper] = now
        for node, robot in self.table.view().items():
            if original[node] != robot:
                self._ledger.add_assistor(robot, original[node])
        return actions

    def _tour_tasks(self, plan: Plan, now: float, sent: float, depart: float) -> list[Action]:
        """One TourTask per robot of ``plan``: its place on the tour, or its own nodes."""
        actions: list[Action] = []
        for robot in sorted(plan.blocks, key=robot_sort_key):
            own = list(plan.blocks[robot])
            if robot in plan.entries:
                i, offset = plan.entries[robot]
                tour, leave = [*plan.tour[i:], *plan.tour[:i]], depart + offset
            else:
                tour, leave = [], 0.0
            msg = self._stamper.make(TourTask, t=now, robot=robot, tour=tour, own=own, depart=leave)
            actions.append(self._sender.track(Send("task", msg, to=robot), sent, deadline=self._due(msg)))
        return actions

    def hand_over(self, plan: FailoverPlan, now: float) -> list[Action]:
        """The fail-over: each node of the dead robot to its helper, which becomes an assistor of it."""
        actions: list[Action] = []
        for node, helper in plan.moves:
            msg = self._stamper.make(ReassignTask, t=now, node=node, from_robot=plan.robot, to_robot=helper,
                                     reason="failed")
            actions.append(self._sender.track(Send("task", msg, to=helper), now, deadline=self._due(msg)))
            self.move(node, helper, now, "failed")
            self._ledger.add_assistor(helper, plan.robot)
        return actions

    # ------------------------------------------------------------------------------ heard task messages
    def on_heard(self, msg: ReassignTask | ReturnAllTasks, now: float) -> list[Action]:
        """A robot's task message (its receiver acknowledges it): mirrored, then an Assignment if anything moved."""
        if not self._dedup.first_time(msg.sender, msg.seq):
            return []
        match msg:
            case ReassignTask():
                if msg.from_robot not in self._team or msg.to_robot not in self._team:
                    self._rejected["unknown_robot"] += 1
                    return []
                if msg.node not in self._nodes:
                    self._rejected["unknown_node"] += 1
                    return []
                if self.table.owner(msg.node) != msg.from_robot:
                    self._counters["task_owner_mismatch"] += 1
                changed = self.move(msg.node, msg.to_robot, now, msg.reason or "reassigned")
                returned_to = msg.to_robot
            case ReturnAllTasks():
                if msg.robot not in self._team:
                    self._rejected["unknown_robot"] += 1
                    return []
                if any(v not in self._nodes for v in msg.nodes):
                    self._rejected["unknown_node"] += 1
                    return []
                changed = False
                for v in msg.nodes:
                    changed = self.move(v, msg.robot, now, "returned") or changed
                returned_to = msg.robot
        self._release_returned(msg.sender, returned_to, now)
        return [self.assignment(now)] if changed else []

    def _release_returned(self, sender: str, robot: str, now: float) -> None:
        """After nodes went back to ``robot``: helpers holding none of its original nodes stop assisting it.

        Only the sender is released when it gave the nodes back; every helper when ``robot`` reclaimed them.
        """
        original = self.table.original[robot]
        ledger = self._ledger
        helpers = ledger.assisted_by(robot) if sender == robot else {sender} & ledger.assisted_by(robot)
        for helper in helpers:
            if not any(self.table.owner(v) == helper for v in original):
                ledger.remove_assistor(helper, robot)
                self._released[helper] = now
