"""The pure core of one patrol robot: a thin dispatcher over its components.

* :mod:`agents.core.patrol`: route, legs, arrivals, route edits (and the visit ground truth);
* :mod:`agents.core.performance`: the poor performer's speed draws, transient slowdowns, the robot's RNG;
* :mod:`agents.core.tasks`: task messages to route changes, applied at decision time + the apply delay;
* :mod:`agents.core.poses`: pose samples and Pose messages;
* :mod:`agents.core.watermark`: the watermark each visit report promises, the heartbeat of an idle robot;
* :mod:`agents.core.window_push`: at the authority's period ends, the reports its window waits for, again;
* the owner mirror (:class:`~common.model.owners.OwnerTable`) of the authority's Assignments;
* :mod:`agents.core.local_monitor`: Fig. 3, when the strategy policy runs local monitors.

Until a ``RunStart`` the robot does nothing. At the run start (its stamp, 0, also if heard later: the robot catches
up in event time; a rejoin's: its take-up) it stands at its first route node facing the second and drives the route.
The only timer events are leg arrivals, due route changes, local-monitor periods, pose samples,
heartbeats and retransmissions, all handled in time order by :meth:`RobotCore.on_timer` (ties in that
order).

Choices where the brief and the paper are silent:

* The strategy given to the constructor (default ``scenario.strategy``) wins over a RunStart's (a
  mismatch is logged): the local monitor must exist before the run.
* Visits and poses at exactly ``duration_s`` still happen; nothing later.
* Every task message is acknowledged, also one that does not concern this robot (the sender addressed
  it here and would otherwise retransmit it); those are counted in ``counters["ignored"]``.
* A task, owner table, trust answer or grant naming a node or robot that is not in this run is not
  applied; it is counted in ``counters["rejected"]`` (a task is still acknowledged: a retry could not
  succeed).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from typing import Any, Final

import numpy as np

from trustpatrol.agents.core.local_monitor import LocalMonitor, hear_copy
from trustpatrol.agents.core.local_view import owner_mirror, read_owners
from trustpatrol.agents.core.patrol import Patrol
from trustpatrol.agents.core.performance import PerformanceModel, robot_index
from trustpatrol.agents.core.poses import PoseSampler
from trustpatrol.agents.core.robot_view import RobotView
from trustpatrol.agents.core.tasks import RouteChange, TaskSchedule, apply_changes, apply_now, task_changes
from trustpatrol.agents.core.timeline import ARRIVAL, CHANGE, HEARTBEAT, MONITOR, next_event
from trustpatrol.agents.core.watermark import WatermarkBeat
from trustpatrol.agents.core.window_push import WindowPush
from trustpatrol.common.model.strategy import POLICIES, poor_performers, policy_for
from trustpatrol.common.model.world import World
from trustpatrol.common.wire.contract import Action, Send, Stamper
from trustpatrol.common.wire.messages import (
    Ack,
    AssistGrant,
    Assignment,
    Heartbeat,
    ReassignTask,
    ReturnAllTasks,
    RunStart,
    TourTask,
    TrustAnswer,
    VisitReport,
)
from trustpatrol.common.wire.reliable import Deduplicator, ReliableSender, RetryPolicy

logger = logging.getLogger(__name__)

__all__ = ["RobotCore", "RobotCoreError", "hear_visit", "names_known", "take_ack", "take_plain_ack"]

AUTHORITY: Final = "authority"


class RobotCoreError(ValueError):
    """A robot id that the partition does not know."""


def names_known(msg: Any, team: frozenset[str], nodes: frozenset[int]) -> bool:
    """False if a task, owner table, trust answer or grant names a robot not in ``team`` or a node not in ``nodes``."""
    match msg:
        case ReassignTask():
            robots, named = [msg.from_robot, msg.to_robot], [msg.node]
        case ReturnAllTasks():
            robots, named = [msg.robot], list(msg.nodes)
        case TourTask():
            if len(set(msg.tour)) != len(msg.tour):
                return False
            robots, named = [msg.robot], [*msg.tour, *msg.own]
        case Assignment():
            return read_owners(msg.owners, team, nodes) is not None
        case AssistGrant():
            robots, named = [msg.assisted], [msg.node]
        case TrustAnswer():
            robots = [e.robot for e in msg.entries] + [r for e in msg.entries for r in e.assisted_by]
            named = [v for e in msg.entries for v in e.nodes]
        case _:
            return True
    return all(r in team for r in robots) and all(int(v) in nodes for v in named)


class RobotCore(RobotView):
    """One robot's protocol core (implements :class:`common.wire.contract.Core`; what others read: its base)."""

    def __init__(self, robot_id: str, graph: Any, partition: Any, scenario: Any, *, strategy: str | None = None,
                 seed: int | None = None, retry: RetryPolicy | None = None, world: World | None = None) -> None:
        """Build robot ``robot_id`` standing idle until a RunStart.

        Args:
            robot_id: ``r<i>``, one of ``partition.robots()``.
            graph: the patrol graph (``PatrolGraph``).
            partition: the initial partition; the robot's block is its initial nodes.
            scenario: the run's ``Scenario`` (robots, monitor, local sections).
            strategy: overrides ``scenario.strategy``.
            seed: overrides ``scenario.seed`` for this robot's random stream.
            retry: the retransmission policy of the robot's reliable messages.
            world: the run's world of ``graph`` and ``partition`` (the local monitor's N_r and P);
                derived from them when None.

        Raises:
            RobotCoreError: ``robot_id`` is not in the partition.
        """
        if robot_id not in partition.blocks:
            raise RobotCoreError(f"robot_core.py: robot_id: {robot_id!r} is not in the partition {partition.robots()}")
        self.robot_id = robot_id
        self.scenario = scenario
        self.policy = policy_for(strategy) if strategy else scenario.policy
        self.index = robot_index(robot_id, partition.robots())
        self.seed = scenario.seed if seed is None else int(seed)
        rc = scenario.robots
        poor = robot_id in poor_performers(rc.poor, self.policy)
        self.performance = PerformanceModel(rc, np.random.default_rng([self.seed, self.index]), poor=poor)
        block = tuple(int(v) for v in partition.blocks[robot_id])
        self.patrol = Patrol(graph, block, rc.turn_rate, cyclic=partition.strategy == "cyclic")
        self.stamper = Stamper(robot_id)
        self.reliable = ReliableSender(policy=retry or RetryPolicy())
        self.dedup = Deduplicator()
        self.tasks = TaskSchedule(rc.task_apply_delay_s)
        self.poses = PoseSampler(rc.pose_rate_hz, self.stamper)
        self.beat = WatermarkBeat(scenario.timing.heartbeat_interval_s, self.stamper)
        self.push = WindowPush(world.period if world is not None else math.nan, scenario.duration_s, AUTHORITY,
                               scenario.timing.central_lateness_s)
        same = world if world is not None and world.partition is partition else None  # its tables are this run's
        self.owner_table = owner_mirror(partition.blocks, same.initial_owners if same is not None else None)
        self.started = self.stopped = False
        self.t_start = 0.0
        self.monitor_ran = 0.0  # the latest local-monitor step (it reads the route)
        self._next: tuple[float | None, int, float] | None = None  # next_event as last computed (None: not known)
        self.duration = float(scenario.duration_s)
        # ignored: tasks and acks not for me; rejected: messages naming a node or robot not in this run
        self._counts = dict.fromkeys(("ignored", "rejected", "stale_acks"), 0)
        self._node_set = graph.node_set
        self._team = same.team if same is not None else frozenset(partition.robots())
        self.monitor: LocalMonitor | None = None
        if self.policy.local_monitor:
            self.monitor = LocalMonitor(robot_id, graph, partition, scenario, self.stamper, self.reliable,
                                        own_nodes=lambda: self.patrol.route.order, world=world,
                                        owners=self.owner_table)

    @property
    def batch_poses(self) -> bool:
        """Poses are only recorded, as timer events of nobody (:attr:`PoseSampler.record_only`)."""
        return self.poses.record_only

    @batch_poses.setter
    def batch_poses(self, value: bool) -> None:
        self.poses.record_only, self._next = bool(value), None

    @property
    def counters(self) -> dict[str, float]:  # counts, and the timeout towards the authority (sim s)
        return _counters(self)

    # ------------------------------------------------------------------ Core protocol

    def next_deadline(self) -> float | None:  # earliest() of its parts, written out (read after every event)
        best = self.reliable.next_deadline()
        if not self.started:
            return best
        if (push := self.push.at) is not None and (best is None or push < best):  # push.next_time()
            best = push
        if not self.stopped:
            nxt = self._next
            if nxt is None:  # not known: a message came since _run_until
                nxt = self._next = next_event(self.patrol.leg, self.tasks, self.monitor, self.beat,
                                              None if self.poses.record_only else self.poses)
            t = nxt[0]
            t = self.duration if t is None or t > self.duration else t
            if best is None or t < best:
                best = t
        return best

    def on_timer(self, now: float) -> list[Action]:
        actions: list[Action] = []
        if self.started and not self.stopped:
            actions = self._run_until(now if now < self.duration else self.duration)
            if now >= self.duration:
                self.patrol.halt(self.duration)
                self.stopped = True
        actions += self.reliable.due(now)
        push = self.push
        if self.started and push.at is not None and now >= push.at:  # push.due returns nothing before it
            actions += push.due(now, self.reliable)
        return actions

    def on_message(self, msg: Any, now: float) -> list[Action]:
        if self.poses.record_only and self.started and not self.stopped:
            self.poses.record_before(now if now <= self.duration else self.duration, self.patrol.leg, self.patrol.pose)
        handler = _HANDLERS.get(type(msg))  # by exact type: a class pattern costs ~1 us per msgspec type tried
        if handler is not RobotCore._on_ack and (handler is not RobotCore._on_assignment or self.monitor is not None):
            self._next = None  # an Ack, or an owner table with no local monitor to tell, changes no next_event input
        return handler(self, msg, now) if handler is not None else []

    def _on_ack(self, msg: Ack, now: float) -> list[Action]:
        if msg.of_sender != self.robot_id:
            self._counts["ignored"] += 1
            return []
        if not self.reliable.acknowledge(msg.sender, msg.of_seq, now):
            self._counts["stale_acks"] += 1
        if msg.hole and msg.sender == AUTHORITY:
            return self.push.repair(msg.hole - 1, now, self.reliable)  # type: ignore[return-value]  # Sends
        return []

    def _on_assignment(self, msg: Assignment, now: float) -> list[Action]:
        if msg.version <= self.owner_table.version:
            return []  # not newer than my table: not read (a table names every node, a robot hears one per period)
        owners = read_owners(msg.owners, self._team, self._node_set)
        if owners is None:
            self._counts["rejected"] += 1  # names a robot or node that is not in this run
        elif self.owner_table.adopt(owners, msg.version) and self.monitor is not None:
            self.monitor.owners_changed()
        return []

    def _on_answer(self, msg: TrustAnswer | AssistGrant, now: float) -> list[Action]:
        if not names_known(msg, self._team, self._node_set):
            self._counts["rejected"] += 1  # names a robot or node that is not in this run
            return []
        return self._on_heard(msg, now)

    def _on_heard(self, msg: VisitReport | Heartbeat | TrustAnswer | AssistGrant, now: float) -> list[Action]:
        """A neighbour's visit or heartbeat, or an answer to my monitor's ask: for the local monitor."""
        if self.monitor is None or (type(msg) is VisitReport and msg.sender == self.robot_id):
            return []  # my own visits reach my monitor directly (see _arrive)
        actions = self.monitor.on_message(msg, now)
        changes = self.monitor.pop_route_changes()
        if changes:  # rarely: most heard messages are visits that change no route
            apply_changes(self, changes, now)
        return actions

    def finished(self, now: float) -> bool:
        """True once the run has started and ``now`` is at or past its end."""
        return self.started and now >= self.duration

    # ------------------------------------------------------------------ handlers

    def _ack(self, msg: RunStart | ReassignTask | ReturnAllTasks | TourTask, now: float) -> tuple[list[Action], bool]:
        """Acknowledge ``msg`` (every copy of it); True if this is its first copy."""
        ack = self.stamper.make(Ack, t=max(now, 0.0), of_sender=msg.sender, of_seq=msg.seq)
        return [Send("ack", ack, to=msg.sender)], self.dedup.first_time(msg.sender, msg.seq)

    def _on_run_start(self, msg: RunStart, now: float) -> list[Action]:
        actions, first = self._ack(msg, start := max(0.0, min(float(now), float(msg.t))))  # heard late: as of its stamp
        if not first or self.started:
            return actions
        if POLICIES.get(msg.strategy) is not self.policy:
            logger.warning("%s: RunStart strategy %r differs from mine %r; keeping mine",
                           self.robot_id, msg.strategy, self.policy.name)
        self.started = True
        self.duration = float(msg.duration_s)
        self.t_start = start
        self.poses.start(self.t_start)
        self.performance.start(self.t_start, self.duration)
        if self.monitor is not None:
            self.monitor.start()
        self.patrol.start_leg(self.t_start, self.performance.leg_speed(self.t_start))
        return actions

    def _on_task(self, msg: ReassignTask | ReturnAllTasks | TourTask, now: float) -> list[Action]:
        actions, first = self._ack(msg, now)
        if not first:
            return actions
        if not names_known(msg, self._team, self._node_set):
            self._counts["rejected"] += 1  # acknowledged (a retry could not succeed) but not applied
            return actions
        changes = task_changes(msg, self.robot_id, self.patrol.route)
        if changes is None:
            self._counts["ignored"] += 1
        else:
            apply_changes(self, changes, now)
        return actions

    # ------------------------------------------------------------------ event loop

    def _run_until(self, until: float) -> list[Action]:
        """Handle every event at or before ``until``, in time order (the order of ties:
        :func:`agents.core.timeline.next_event`)."""
        actions: list[Action] = []
        patrol, tasks, monitor, poses, beat = self.patrol, self.tasks, self.monitor, self.poses, self.beat
        batch = poses.record_only  # the samples before each event are recorded in one go, not as events
        nxt = self._next  # as last computed: only messages, which forget it, changed its inputs since
        while True:
            if nxt is None:
                nxt = next_event(patrol.leg, tasks, monitor, beat, None if batch else poses)
            t, kind, bound = nxt
            if t is None or t > until:
                self._next = nxt  # what next_deadline asks next (on_timer changes none of its inputs after this)
                break
            nxt = self._next = None
            if batch and poses.next_at < t:  # the samples due before t (t's own comes after: other events win a tie)
                poses.record_before(t, patrol.leg, patrol.pose)
            if kind == ARRIVAL:
                actions += self._arrive(t)
            elif kind == CHANGE:
                apply_now(self, tasks.pop_due(t), t)
            elif kind == MONITOR:
                self.monitor_ran = t
                actions += monitor.on_timer(t)  # type: ignore[union-attr]
                apply_changes(self, monitor.pop_route_changes(), t)  # type: ignore[union-attr]
            elif kind == HEARTBEAT:
                actions.append(beat.beat(t, len(patrol.visit_log), patrol.leg))
            else:
                actions += poses.due(t, until, bound, patrol.leg, patrol.pose)
        if batch and poses.next_at <= until:
            poses.record_before(until, patrol.leg, patrol.pose, inclusive=True)
        return actions

    def _arrive(self, t: float) -> list[Send]:
        node = self.patrol.arrive(t)
        if self.monitor is not None:
            self.monitor.record_visit(self.robot_id, node, t)
        self.performance.after_visit(t)
        self.patrol.start_leg(t, self.performance.leg_speed(t))
        report = self.beat.report(t, node, len(self.patrol.visit_log) - 1, self.patrol.leg)
        sent = self.reliable.track(Send("visit", report), t, receiver=AUTHORITY)
        return [sent, *self.push.second_copy(report, t, self.reliable)] if self.reliable.retransmissions else [sent]


def hear_visit(core: RobotCore, msg: VisitReport, now: float) -> list[Action] | None:
    """``core.on_message(msg, now)`` of a VisitReport, for a driver that re-reads ``core.next_deadline()`` only
    when this returns a list: None when only the local monitor's records changed, as no check waits or is due
    (``local_monitor.hear_copy``: most heard visits; the check and route changes that on_message would then look
    for). The pose samples due are left to the robot's next event: this stamps nothing and leaves the leg as it is."""
    if hear_copy(core.monitor, msg, now):
        return None
    return core.on_message(msg, now)


def take_ack(core: RobotCore, ack: Ack, now: float) -> list[Action]:
    """``core.on_message(ack, now)`` of an Ack without a hole, for a driver that applies acks at once: the pose
    samples due are left to the robot's next event (an Ack stamps nothing and leaves the leg)."""
    return core._on_ack(ack, now)


def take_plain_ack(core: RobotCore, of_sender: str, of_seq: int, now: float) -> None:
    """:func:`take_ack` of the authority's Ack without a hole of ``(of_sender, of_seq)``, which a driver did not build."""
    if of_sender != core.robot_id:
        core._counts["ignored"] += 1
    elif not core.reliable.acknowledge(AUTHORITY, of_seq, now):
        core._counts["stale_acks"] += 1


def _counters(core: RobotCore) -> dict[str, float]:
    sender = core.reliable
    out = {"duplicates_ignored": core.dedup.duplicates, "first_sends": sender.first_sends,
           "retransmissions": sender.retransmissions, "given_up": sender.given_up, **core._counts,
           "visits": len(core.patrol.visit_log), "outstanding": sender.outstanding, "late_moves": core.tasks.late,
           "late_moves_unread": core.tasks.late_unread, "late_moves_max_s": core.tasks.late_max_s,
           "move_room_used": core.tasks.room_used,
           "move_apply_delay_s": core.tasks.apply_delay, "heartbeats": core.beat.heartbeats,
           "window_pushes": core.push.pushes, "hole_repairs": core.push.repairs, "second_copies": core.push.copies,
           "rto_authority_s": sender.estimator(AUTHORITY).rto}
    if core.monitor is not None:
        out.update({f"monitor_{k}": v for k, v in core.monitor.counters.items()})
    return out


#: RobotCore.on_message's handler of each message type (any other type is not for a robot)
_HANDLERS: Final[dict[type, Callable[[RobotCore, Any, float], list[Action]]]] = {
    RunStart: RobotCore._on_run_start, Ack: RobotCore._on_ack, ReassignTask: RobotCore._on_task,
    ReturnAllTasks: RobotCore._on_task, TourTask: RobotCore._on_task, Assignment: RobotCore._on_assignment,
    VisitReport: RobotCore._on_heard, Heartbeat: RobotCore._on_heard, TrustAnswer: RobotCore._on_answer,
    AssistGrant: RobotCore._on_answer,
}
