"""The robot's task schedule: which route changes a task message asks for, and when they apply (pure).

A change is decided at some sim time (the authority's or a local monitor's decision, stamped on the
task message) and applied at that time + ``robots.task_apply_delay_s``, or at once if that is already
past. Every party of a reassignment thus applies it at the same sim time, whatever the network delay,
so the robots' paths (and the poor performer's speed draws) do not depend on message timing.

A change whose message came after its effective time: if nothing has read the route since that time
(legs are never cut short, so the route is read only when the robot arrives and chooses its next leg,
and by a local monitor's step), it is applied *as of* its effective time and the path is the reference's
(counted in ``TaskSchedule.late_unread``: a retransmitted move under loss is mostly such). Otherwise it is
applied on arrival (the leg already driven cannot be undone) and counted in ``TaskSchedule.late``: that
robot's path may differ from the reference's.
"""

from __future__ import annotations

import heapq
import itertools
import logging
from collections.abc import Iterable
from typing import Any, Literal, NamedTuple

from trustpatrol.agents.core.patrol import Change, Patrol
from trustpatrol.common.model.route import Route
from trustpatrol.common.wire.messages import ReassignTask, ReturnAllTasks, TourTask

logger = logging.getLogger(__name__)

__all__ = ["RouteChange", "TaskSchedule", "apply_changes", "apply_now", "follow", "task_changes"]


class RouteChange(NamedTuple):
    """Add a node to my route or remove it, as decided at sim time ``decided``; ``("tour", a TourTask)``: a
    whole new route (:func:`follow`), scheduled like any change."""

    change: Change | Literal["tour"]
    node: Any
    decided: float


def follow(patrol: Patrol, msg: TourTask, now: float) -> bool:
    """Apply a TourTask to ``patrol``: a shared tour, or the robot's own nodes again (True: the route changed)."""
    if msg.tour:
        patrol.follow_tour(tuple(msg.tour), msg.depart, now)
    else:
        patrol.leave_tour(tuple(msg.own), now)
    return True


def task_changes(msg: ReassignTask | ReturnAllTasks | TourTask, me: str, route: Route) -> list[RouteChange] | None:
    """The changes to robot ``me``'s route that a task asks for; None if the task does not concern ``me``.

    A ReassignTask moves one node to or from me. A ReturnAllTasks naming me gives me back its nodes; one
    naming another robot takes them from me if I hold any of them (a node I assisted with goes home). A
    TourTask for me replaces my whole route (one ``("tour", msg)`` change).
    """
    match msg:
        case TourTask(robot=robot, t=t):
            if robot == me:
                return [RouteChange("tour", msg, t)]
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


class TaskSchedule:
    """Route changes waiting for their effective time (decision time + the apply delay)."""

    def __init__(self, apply_delay: float) -> None:
        self.apply_delay = float(apply_delay)
        self._pending: list[tuple[float, int, Any, Any]] = []  # (effective t, order, change, node or TourTask)
        self._order = itertools.count()
        #: changes of the running robot applied after their effective time (their message came late) and
        #: after the route was read since
        self.late = 0
        #: changes whose message came late but before the route was read: applied as of their effective time
        self.late_unread = 0
        #: the largest such delay (sim s)
        self.late_max_s = 0.0
        #: the largest share of its room a change that came in time used: its lag (decision to arrival) over
        #: the time from its decision to the first read of the route at or after its effective time (at least
        #: ``apply_delay``): how much faster the run could have gone (``deploy/summary.py``)
        self.room_used = 0.0

    def apply_at(self, change: RouteChange, now: float, started: bool, read_at: float,
                 next_read: float | None = None) -> float | None:
        """When ``change`` applies: its effective time if that is past and the route was last read (``read_at``,
        the robot's latest arrival or monitor step; ``now`` for an idle robot, which would have left at once)
        before it, else ``now`` if it is due or the run has not started; None if it is queued until its
        effective time. ``next_read``: when the route is read next (the current leg's arrival), for
        :attr:`room_used`."""
        effective = change.decided + self.apply_delay
        if not started or effective == now:
            return now
        if effective > now or read_at <= effective:  # in time: how much of its room did it use?
            room = next_read - change.decided if next_read is not None and next_read >= effective else 0.0
            self.room_used = max(self.room_used, (now - change.decided) / max(self.apply_delay, room, 1e-9))
        if effective > now:
            node = change.node if change.change == "tour" else int(change.node)
            heapq.heappush(self._pending, (effective, next(self._order), change.change, node))
            return None
        if read_at <= effective:
            self.late_unread += 1
            return effective
        self.late += 1
        self.late_max_s = max(self.late_max_s, now - effective)
        return now

    def batches(self, changes: Iterable[RouteChange], now: float, started: bool, read_at: float,
                next_read: float | None = None) -> list[tuple[float, list[tuple[Any, Any]]]]:
        """The ``changes`` to apply now, as ``(time, [(change, node), ...])``: each late unread one alone at its
        effective time, then the due ones together at ``now`` (:meth:`apply_at`; the others are queued)."""
        out: list[tuple[float, list[tuple[Any, Any]]]] = []
        due: list[tuple[Any, Any]] = []
        for c in changes:
            at = self.apply_at(c, now, started, read_at, next_read)
            if at == now:
                due.append((c.change, c.node))
            elif at is not None:
                out.append((at, [(c.change, c.node)]))
        return out + [(now, due)]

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


def apply_changes(core: Any, changes: Iterable[RouteChange], now: float) -> None:
    """Apply to the robot ``core`` (``agents/core/robot_core.py``) each change that is due at ``now`` (as of its
    effective time if nothing has read the route since: the module docstring); queue the others until their
    effective time."""
    log, leg = core.patrol.visit_log, core.patrol.leg
    read_at = now if leg is None else max(log[-1][0] if log else core.t_start, core.monitor_ran)
    next_read = None if leg is None else leg.arrival  # the route is read next when the leg arrives
    for at, batch in core.tasks.batches(changes, now, core.started, read_at, next_read):
        apply_now(core, batch, at)


def apply_now(core: Any, changes: Iterable[tuple[Any, Any]], now: float) -> None:
    """Apply ``(change, node)`` pairs (``("tour", msg)``) at ``now``; an idle robot given nodes leaves at once."""
    patrol, changed = core.patrol, False
    for change, item in changes:
        changed = (follow(patrol, item, now) if change == "tour" else patrol.apply(change, item, now)) or changed
    if changed and core.started and not core.stopped and patrol.leg is None and now <= core.duration:
        t = max(now, core.t_start)
        patrol.start_leg(t, core.performance.leg_speed(t))
