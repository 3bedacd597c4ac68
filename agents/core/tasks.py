"""The robot's task schedule: which route changes a task message asks for, and when they apply (pure).

A change is decided at some sim time (the authority's or a local monitor's decision, stamped on the
task message) and applied at that time + ``robots.task_apply_delay_s``, or at once if that is already
past. Every party of a reassignment thus applies it at the same sim time, whatever the network delay,
so the robots' paths (and the poor performer's speed draws) do not depend on message timing. A change
whose message came after its effective time is applied on arrival (the leg already driven cannot be
undone) and counted in ``TaskSchedule.late``: that robot's path may differ from the reference's.
"""

from __future__ import annotations

import heapq
import itertools
import logging
from typing import Any, Literal, NamedTuple

from trustpatrol.agents.core.patrol import Change, Patrol
from trustpatrol.common.model.route import Route
from trustpatrol.common.wire.messages import ReassignTask, ReturnAllTasks, TourTask

logger = logging.getLogger(__name__)

__all__ = ["RouteChange", "TaskSchedule", "follow", "task_changes"]


class RouteChange(NamedTuple):
    """Add a node to my route or remove it, as decided at sim time ``decided``."""

    change: Change
    node: int
    decided: float


def task_changes(msg: ReassignTask | ReturnAllTasks, me: str, route: Route) -> list[RouteChange] | None:
    """The changes to robot ``me``'s route that a task asks for; None if the task does not concern ``me``.

    A ReassignTask moves one node to or from me. A ReturnAllTasks naming me gives me back its nodes; one
    naming another robot takes them from me if I hold any of them (a node I assisted with goes home).
    """
    match msg:
        case ReassignTask(node=node, from_robot=giver, to_robot=taker, t=t):
            if taker == me and giver != me:
                return [RouteChange("add", node, t)]
            if giver == me and taker != me:
                return [RouteChange("remove", node, t)]
        case ReturnAllTasks(robot=robot, nodes=nodes, t=t):
            if robot == me:
                return [RouteChange("add", v, t) for v in nodes]
            if any(v in route for v in nodes):
                return [RouteChange("remove", v, t) for v in nodes]
    return None


def follow(patrol: Patrol, msg: TourTask, now: float) -> bool:
    """Apply a TourTask to ``patrol``: a shared tour, or the robot's own nodes again (True: the route changed)."""
    if msg.tour:
        patrol.follow_tour(tuple(msg.tour), msg.depart, now)
    else:
        patrol.leave_tour(tuple(msg.own), now)
    return True


class TaskSchedule:
    """Route changes waiting for their effective time (decision time + the apply delay)."""

    def __init__(self, apply_delay: float) -> None:
        self.apply_delay = float(apply_delay)
        # (effective t, order, change, node); a TourTask is queued whole as ("tour", its message)
        self._pending: list[tuple[float, int, Change | Literal["tour"], Any]] = []
        self._order = itertools.count()
        #: changes of the running robot applied after their effective time (their message came late)
        self.late = 0
        #: the largest such delay (sim s)
        self.late_max_s = 0.0

    def due_now(self, change: RouteChange, now: float, started: bool) -> bool:
        """True if ``change`` applies at ``now`` (its effective time is past, or the run has not started);
        otherwise it is queued until its effective time."""
        effective = change.decided + self.apply_delay
        if effective <= now or not started:
            if started and effective < now:
                self.late += 1
                self.late_max_s = max(self.late_max_s, now - effective)
            return True
        heapq.heappush(self._pending, (effective, next(self._order), change.change, int(change.node)))
        return False

    def due_tour(self, msg: TourTask, now: float, started: bool) -> bool:
        """As :meth:`due_now` for a whole TourTask (decided at ``msg.t``); queued as ``("tour", msg)``."""
        effective = msg.t + self.apply_delay
        if effective <= now or not started:
            return True
        heapq.heappush(self._pending, (effective, next(self._order), "tour", msg))
        return False

    def next_time(self) -> float | None:
        """The effective time of the earliest queued change (None: nothing queued)."""
        return self._pending[0][0] if self._pending else None

    def pop_due(self, t: float) -> list[tuple[Any, Any]]:
        """The queued ``(change, node)`` pairs (``("tour", msg)``) effective at or before ``t``, in time order."""
        out: list[tuple[Any, Any]] = []
        while self._pending and self._pending[0][0] <= t:
            _, _, change, node = heapq.heappop(self._pending)
            out.append((change, node))
        return out
