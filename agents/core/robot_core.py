"""The pure core of one patrol robot: route, kinematics, visit reports, task handling (and Fig. 3).

The robot does nothing until a ``RunStart``. At the run start (sim time 0, or when the RunStart is
handled if that is later) it stands at its route's first node facing the second, and drives the route
for ever, one *leg* (turn-then-drive motion along ``graph.path``, :mod:`agents.core.kinematics`) per
route node. Motion is computed, never stepped: the only timer events are leg arrivals, pose samples,
local-monitor periods and retransmissions, all handled in time order by :meth:`RobotCore.on_timer`.

Choices where the brief and the paper are silent:

* The start node is not reported as visited at time 0 (every refresh tracker already counts the run
  start as each node's last visit); the first report is the arrival at the route's second node.
* Only the target of a leg counts as a visit; nodes passed through on the way are not reported.
* A one-node route: the robot dwells on its node, turning in place through ``DWELL_ANGLE`` (2 pi) at
  its turn rate, and re-visits the node after each turn (every 2 pi / turn_rate s, 4.2 s at 1.5 rad/s).
* An empty route (every node given away): the robot stands still at its last node; when a node comes
  back it leaves at once for the closest one.
* A node removed while it is the leg's target: the robot still finishes the leg (legs are never cut
  short) and reports the visit, which is true, then continues with the new route's node closest to it.
  After any route change the next target is the successor of the current node in the new route if the
  node is on it, else the new route's node closest to the robot (ties: route order).
* Poor performer (``robot_id in robots.poor``, strategy != "all-perform"): its max speed is resampled
  from N(poor_speed_mean, poor_speed_std) and clipped to [poor_speed_min, poor_speed_max] after each
  visit at ``t >= poor_onset_s``, and once at the start if the onset is 0. Clipping is needed: a normal
  sample is near zero or negative with a few per cent probability, which would stall or reverse the
  robot (see ``deploy/scenarios/museum.toml``). The turn rate is not affected.
* Transient slowdowns (any robot, ``slowdown_rate_per_h`` > 0): a Poisson process of onsets over the run
  is drawn from the robot's generator at the RunStart; each lasts ``slowdown_duration_s``. A leg that
  starts inside a slowdown is driven at ``speed * slowdown_factor`` for its whole length (a leg is one
  node-to-node trip, short against a slowdown). The turn rate is not affected.
* Random streams: ``numpy.random.default_rng([seed, robot index])``, the index being the number in
  ``r<i>``; ``seed`` defaults to ``scenario.seed`` (an explicit 0 is honoured).
* The strategy given to the constructor (default ``scenario.strategy``) wins over a RunStart's (a
  mismatch is logged): the local monitor must exist before the run.
* ``RunStop`` ends the run at the time it is handled (as if ``duration_s`` were reached).
* Visits and poses at exactly ``duration_s`` still happen; nothing later.
* Every task message is acknowledged, also one that does not concern this robot (the sender addressed
  it here and would otherwise retransmit it); those are counted in ``counters["ignored"]``.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import math
import re
from typing import Any

import numpy as np

from trustpatrol.agents.core.kinematics import DWELL_ANGLE, Leg, Pose2D, plan_leg, spin_leg
from trustpatrol.agents.core.local_monitor import LocalMonitor
from trustpatrol.common.wire.messages import (
    Ack,
    AssistGrant,
    Assignment,
    Pose,
    ReassignTask,
    ReturnAllTasks,
    RunStart,
    RunStop,
    TrustAnswer,
    VisitReport,
)
from trustpatrol.common.wire.contract import Action, Send, Stamper
from trustpatrol.common.wire.reliable import Deduplicator, ReliableSender, RetryPolicy
from trustpatrol.common.model.route import Route, add_node, plan_route, remove_node, route_length

logger = logging.getLogger(__name__)

__all__ = ["RobotCore", "RobotCoreError"]

AUTHORITY = "authority"
_ROBOT_ID = re.compile(r"^r(\d+)$")


class RobotCoreError(ValueError):
    """A robot id that the partition does not know."""


class RobotCore:
    """One robot's protocol core (implements :class:`common.wire.contract.Core`)."""

    def __init__(
        self,
        robot_id: str,
        graph: Any,
        partition: Any,
        scenario: Any,
        *,
        strategy: str | None = None,
        seed: int | None = None,
        retry: RetryPolicy | None = None,
    ) -> None:
        """Build robot ``robot_id`` standing idle until a RunStart.

        Args:
            robot_id: ``r<i>``, one of ``partition.robots()``.
            graph: the patrol graph (``PatrolGraph``).
            partition: the initial partition; the robot's block is its initial nodes.
            scenario: the run's ``Scenario`` (robots, monitor, local sections).
            strategy: overrides ``scenario.strategy``.
            seed: overrides ``scenario.seed`` for this robot's random stream.

        Raises:
            RobotCoreError: ``robot_id`` is not in the partition.
        """
        if robot_id not in partition.blocks:
            raise RobotCoreError(f"robot_core.py: robot_id: {robot_id!r} is not in the partition {partition.robots()}")
        self.robot_id = robot_id
        self.graph = graph
        self.partition = partition
        self.scenario = scenario
        self.strategy = strategy or scenario.strategy
        match = _ROBOT_ID.match(robot_id)
        self.index = int(match.group(1)) if match else partition.robots().index(robot_id) + 1
        self.seed = scenario.seed if seed is None else int(seed)
        self.rng = np.random.default_rng([self.seed, self.index])
        rc = scenario.robots
        self.nominal_speed = float(rc.speed)
        self.turn_rate = float(rc.turn_rate)
        self.speed = self.nominal_speed  # current max forward speed
        self.poor = robot_id in rc.poor and self.strategy != "all-perform"
        block = tuple(int(v) for v in partition.blocks[robot_id])
        self.original_nodes: tuple[int, ...] = block
        if partition.strategy == "cyclic":  # keep the evenly spaced start and the shared direction
            self.route = Route(block, route_length(graph, block))
        else:
            self.route = plan_route(graph, block)
        self.stamper = Stamper(robot_id)
        self.reliable = ReliableSender(policy=retry or RetryPolicy())
        self.apply_delay = float(scenario.robots.task_apply_delay_s)
        self._pending: list[tuple[float, int, str, int]] = []  # (effective t, order, change, node)
        self._pending_order = itertools.count()
        self.dedup = Deduplicator()
        self.node: int = self.route.order[0] if self.route.order else graph.nodes[0]
        self.pose = self._initial_pose()
        self.leg: Leg | None = None
        self.target: int | None = None
        self.started = False
        self.stopped = False
        self.t_start = 0.0
        self.duration = float(scenario.duration_s)
        self._pose_dt = 1.0 / rc.pose_rate_hz if rc.pose_rate_hz > 0 else None
        self._pose_k = 0
        #: Set by a driver in which nobody hears poses (the in-process one): pose samples are then no timer
        #: events and no messages; the same samples are written to ``trajectory`` when the robot next runs
        #: (before a message, or in time order with its next arrival), and still take their sequence numbers.
        self.batch_poses = False
        self.poses_batched = 0
        self.slowdowns: list[tuple[float, float]] = []
        self.assignment_version = -1
        self.owners: dict[int, str] = {}
        #: ground truth: (t, node) of every visit
        self.visit_log: list[tuple[float, int]] = []
        #: (t, x, y, theta) of every pose sample
        self.trajectory: list[tuple[float, float, float, float]] = []
        #: (t, node, "add" | "remove") of every route change
        self.assignment_log: list[tuple[float, int, str]] = []
        #: (t, max speed) of every speed change of a poor performer (and the start)
        self.speed_log: list[tuple[float, float]] = []
        self._ignored = 0
        self._rejected = 0  # tasks, owner tables, answers naming a node or robot that is not in this run
        self._node_set = frozenset(int(v) for v in graph.nodes)
        self._team = frozenset(partition.robots())
        self._stale_acks = 0
        self.monitor: LocalMonitor | None = None
        if self.strategy == "local":
            self.monitor = LocalMonitor(
                robot_id, graph, partition, scenario, self.stamper, self.reliable, own_nodes=lambda: self.route.order
            )

    # ------------------------------------------------------------------ Core protocol

    @property
    def node_id(self) -> str:
        return self.robot_id

    @property
    def nodes(self) -> tuple[int, ...]:
        """The robot's current nodes in route order."""
        return self.route.order

    @property
    def counters(self) -> dict[str, int]:
        out = {
            "duplicates_ignored": self.dedup.duplicates,
            "retransmissions": self.reliable.retransmissions,
            "given_up": self.reliable.given_up,
            "ignored": self._ignored,
            "rejected": self._rejected,
            "stale_acks": self._stale_acks,
            "visits": len(self.visit_log),
            "outstanding": self.reliable.outstanding,
        }
        if self.monitor is not None:
            out.update({f"monitor_{k}": v for k, v in self.monitor.counters.items()})
        return out

    def next_deadline(self) -> float | None:
        times = [self.reliable.next_deadline()]
        if self.started and not self.stopped:
            times.append(self.duration)
            if not self.batch_poses:
                times.append(self._next_pose_time())
            if self.leg is not None:
                times.append(self.leg.arrival)
            if self._pending:
                times.append(self._pending[0][0])
            if self.monitor is not None:
                times.append(self.monitor.next_deadline())
        return min((t for t in times if t is not None), default=None)

    def on_timer(self, now: float) -> list[Action]:
        actions: list[Action] = []
        if self.started and not self.stopped:
            actions += self._run_until(min(now, self.duration))
            if now >= self.duration:
                self._stop(self.duration)
        actions += self.reliable.due(now)
        return actions

    def on_message(self, msg: Any, now: float) -> list[Action]:
        if self.batch_poses and self.started and not self.stopped:
            self._batch_poses_before(min(now, self.duration))
        if isinstance(msg, RunStart):
            return self._on_run_start(msg, now)
        if isinstance(msg, RunStop):
            if self.started and not self.stopped:
                out = self._run_until(min(now, self.duration))
                self.duration = min(self.duration, max(now, self.t_start))
                self._stop(self.duration)
                return out
            return []
        if isinstance(msg, Ack):
            if msg.of_sender != self.robot_id:
                self._ignored += 1
            elif not self.reliable.acknowledge(msg.sender, msg.of_seq):
                self._stale_acks += 1
            return []
        if isinstance(msg, (ReassignTask, ReturnAllTasks)):
            return self._on_task(msg, now)
        if isinstance(msg, Assignment):
            if not self._known(msg):
                self._rejected += 1  # an owner table naming nodes or robots of another run
                return []
            if msg.version > self.assignment_version:
                self.assignment_version = msg.version
                self.owners = {int(v): r for v, r in msg.owners}
            return self._to_monitor(msg, now)
        if isinstance(msg, VisitReport):
            if msg.sender != self.robot_id:
                return self._to_monitor(msg, now)
            return []
        if isinstance(msg, (TrustAnswer, AssistGrant)):
            if not self._known(msg):
                self._rejected += 1  # names a robot or node that is not in this run
                return []
            return self._to_monitor(msg, now)
        return []

    # ------------------------------------------------------------------ run lifecycle

    def finished(self, now: float) -> bool:
        """True once the run has started and ``now`` is at or past its end."""
        return self.started and now >= self.duration

    def flush(self, now: float) -> list[Send]:
        """Every still-unacknowledged reliable message, oldest first, for a final send."""
        return self.reliable.pending_actions()

    def _on_run_start(self, msg: RunStart, now: float) -> list[Action]:
        ack = self.stamper.make(Ack, t=max(now, 0.0), of_sender=msg.sender, of_seq=msg.seq)
        actions: list[Action] = [Send("ack", ack, to=msg.sender)]
        first = self.dedup.first_time(msg.sender, msg.seq)
        if not first or self.started:
            return actions
        if msg.strategy != self.strategy:
            logger.warning("%s: RunStart strategy %r differs from mine %r; keeping mine",
                           self.robot_id, msg.strategy, self.strategy)
        self.started = True
        self.duration = float(msg.duration_s)
        self.t_start = max(0.0, float(now))
        self._pose_k = 0
        self.slowdowns = self._sample_slowdowns()
        if self.poor and self.scenario.robots.poor_onset_s <= self.t_start:
            self._resample_speed(self.t_start)
        else:
            self.speed_log.append((self.t_start, self.speed))
        if self.monitor is not None:
            self.monitor.start()
        self._start_leg(self.t_start)
        return actions

    def _stop(self, t: float) -> None:
        if self.leg is not None:
            self.pose = self.leg.pose_at(t)
        self.leg = None
        self.target = None
        self.stopped = True

    # ------------------------------------------------------------------ event loop

    def _next_pose_time(self) -> float | None:
        if self._pose_dt is None:
            return None
        return self.t_start + self._pose_k * self._pose_dt

    def _run_until(self, until: float) -> list[Action]:
        """Handle every arrival, monitor period and pose sample at or before ``until``, in time order."""
        actions: list[Action] = []
        while True:
            events = []
            if self.leg is not None:
                events.append((self.leg.arrival, 0))
            if self._pending:
                events.append((self._pending[0][0], 1))
            if self.monitor is not None and (tm := self.monitor.next_deadline()) is not None:
                events.append((tm, 2))
            if (tp := self._next_pose_time()) is not None:
                events.append((tp, 3))
            if not events:
                return actions
            t, kind = min(events)
            if t > until:
                return actions
            if kind == 0:
                actions += self._arrive(t)
            elif kind == 1:
                self._apply_due_changes(t)
            elif kind == 2:
                actions += self.monitor.on_timer(t)  # type: ignore[union-attr]
                self._apply_monitor_changes(t)
            elif self.batch_poses:  # every sample before the next other event (which wins a tie), or to until
                bound = min((e for e, k in events if k != 3), default=math.inf)
                self._batch_poses_before(bound if bound <= until else until, inclusive=bound > until)
            else:
                actions.append(self._emit_pose(t))
                self._pose_k += 1

    def _batch_poses_before(self, until: float, inclusive: bool = False) -> None:
        """Record the pose samples before ``until`` (or at it) in batch mode; no arrival lies in between."""
        if self._pose_dt is None:
            return
        t_start, dt, k0 = self.t_start, self._pose_dt, self._pose_k
        times = []
        k = k0
        t = t_start + k * dt
        while t < until or (inclusive and t == until):
            times.append(t)
            k += 1
            t = t_start + k * dt
        if not times:
            return
        if self.leg is not None:
            self.trajectory += self.leg.sample(times)
        else:
            p = self.pose
            self.trajectory += [(tk, p.x, p.y, p.theta) for tk in times]
        self.stamper.skip(k - k0)  # the sequence numbers the pose messages would take
        self.poses_batched += k - k0
        self._pose_k = k

    def _emit_pose(self, t: float) -> Send:
        pose = self.leg.pose_at(t) if self.leg is not None else self.pose
        self.trajectory.append((t, pose.x, pose.y, pose.theta))
        return Send("pose", self.stamper.make(Pose, t=t, x=pose.x, y=pose.y, theta=pose.theta))

    def _arrive(self, t: float) -> list[Action]:
        assert self.leg is not None and self.target is not None
        node = self.target
        self.pose = self.leg.end_pose
        self.node = node
        self.leg = None
        self.target = None
        report = self.stamper.make(VisitReport, t=t, node=node)
        send = self.reliable.track(Send("visit", report), t, receiver=AUTHORITY)
        self.visit_log.append((t, node))
        if self.monitor is not None:
            self.monitor.record_visit(self.robot_id, node, t)
        if self.poor and t >= self.scenario.robots.poor_onset_s:
            self._resample_speed(t)
        self._start_leg(t)
        return [send]

    # ------------------------------------------------------------------ motion

    def _initial_pose(self) -> Pose2D:
        x, y = self.graph.position(self.node)
        theta = 0.0
        if len(self.route.order) >= 2:
            x2, y2 = self.graph.position(self.route.order[1])
            theta = math.atan2(y2 - y, x2 - x)
        return Pose2D(x, y, theta)

    def _next_target(self) -> int | None:
        order = self.route.order
        if not order:
            return None
        if self.node in self.route:
            return self.route.successor(self.node)
        return min(order, key=lambda v: (self.graph.distance(self.node, v), order.index(v)))

    def _leg_speed(self, t: float) -> float:
        slowed = any(a <= t < b for a, b in self.slowdowns)
        return self.speed * (self.scenario.robots.slowdown_factor if slowed else 1.0)

    def _start_leg(self, t: float) -> None:
        target = self._next_target()
        self.target = target
        if target is None:
            self.leg = None
            return
        if target == self.node:
            self.leg = spin_leg(self.pose, t, DWELL_ANGLE, self.turn_rate)
            return
        path = self.graph.path(self.node, target)
        waypoints = []
        for a, b in zip(path, path[1:]):
            x, y = self.graph.position(b)
            waypoints.append((x, y, self.graph.edge_length(a, b)))
        self.leg = plan_leg(self.pose, waypoints, t, self._leg_speed(t), self.turn_rate)

    def _resample_speed(self, t: float) -> None:
        rc = self.scenario.robots
        sample = float(self.rng.normal(rc.poor_speed_mean, rc.poor_speed_std))
        self.speed = float(np.clip(sample, rc.poor_speed_min, rc.poor_speed_max))
        self.speed_log.append((t, self.speed))

    def _sample_slowdowns(self) -> list[tuple[float, float]]:
        rc = self.scenario.robots
        if rc.slowdown_rate_per_h <= 0.0 or rc.slowdown_duration_s <= 0.0:
            return []
        mean_gap = 3600.0 / rc.slowdown_rate_per_h
        out: list[tuple[float, float]] = []
        t = self.t_start
        while True:
            t += float(self.rng.exponential(mean_gap))
            if t >= self.duration:
                return out
            out.append((t, t + rc.slowdown_duration_s))

    # ------------------------------------------------------------------ tasks

    def _on_task(self, msg: ReassignTask | ReturnAllTasks, now: float) -> list[Action]:
        ack = self.stamper.make(Ack, t=max(now, 0.0), of_sender=msg.sender, of_seq=msg.seq)
        actions: list[Action] = [Send("ack", ack, to=msg.sender)]
        if not self.dedup.first_time(msg.sender, msg.seq):
            return actions
        if not self._known(msg):
            self._rejected += 1  # acknowledged (a retry could not succeed) but not applied
            return actions
        me = self.robot_id
        changed = False
        if isinstance(msg, ReassignTask):
            if msg.to_robot == me and msg.from_robot != me:
                changed = self._schedule("add", msg.node, msg.t, now)
            elif msg.from_robot == me and msg.to_robot != me:
                changed = self._schedule("remove", msg.node, msg.t, now)
            else:
                self._ignored += 1
                return actions
        else:
            if msg.robot == me:
                for v in msg.nodes:
                    changed = self._schedule("add", v, msg.t, now) or changed
            elif any(v in self.route for v in msg.nodes):
                for v in msg.nodes:
                    changed = self._schedule("remove", v, msg.t, now) or changed
            else:
                self._ignored += 1
                return actions
        if changed:
            self._resume(now)
        return actions

    def _known(self, msg: Any) -> bool:
        """False if a task, owner table, trust answer or grant names a node or robot that is not in this run."""
        if isinstance(msg, ReassignTask):
            robots, nodes = [msg.from_robot, msg.to_robot], [msg.node]
        elif isinstance(msg, ReturnAllTasks):
            robots, nodes = [msg.robot], list(msg.nodes)
        elif isinstance(msg, Assignment):
            robots, nodes = [r for _, r in msg.owners], [v for v, _ in msg.owners]
        elif isinstance(msg, AssistGrant):
            robots, nodes = [msg.assisted], [msg.node]
        elif isinstance(msg, TrustAnswer):
            robots = [e.robot for e in msg.entries] + [r for e in msg.entries for r in e.assisted_by]
            nodes = [v for e in msg.entries for v in e.nodes]
        else:
            return True
        return all(r in self._team for r in robots) and all(int(v) in self._node_set for v in nodes)

    def _add(self, node: int, now: float) -> bool:
        node = int(node)
        if node in self.route:
            return False
        self.route = add_node(self.graph, self.route, node)
        self.assignment_log.append((now, node, "add"))
        return True

    def _remove(self, node: int, now: float) -> bool:
        node = int(node)
        if node not in self.route:
            return False
        self.route = remove_node(self.graph, self.route, node)
        self.assignment_log.append((now, node, "remove"))
        return True

    def _resume(self, now: float) -> None:
        """An idle robot whose route became non-empty leaves at once."""
        if self.started and not self.stopped and self.leg is None and now <= self.duration:
            self._start_leg(max(now, self.t_start))

    # ------------------------------------------------------------------ local monitor

    def _to_monitor(self, msg: Any, now: float) -> list[Action]:
        if self.monitor is None:
            return []
        actions = self.monitor.on_message(msg, now)
        self._apply_monitor_changes(now)
        return actions

    def _apply_monitor_changes(self, now: float) -> None:
        assert self.monitor is not None
        changed = False
        for change, node, decided in self.monitor.pop_route_changes():
            changed = self._schedule(change, node, decided, now) or changed
        if changed:
            self._resume(now)

    def _schedule(self, change: str, node: int, decided: float, now: float) -> bool:
        """Change the route at ``decided`` + the apply delay (at once if that is past); True if done now.

        Every party of a reassignment applies it at the same sim time, whatever the network delay, so the
        robots' paths (and the poor performer's speed draws) do not depend on message timing.
        """
        effective = decided + self.apply_delay
        if effective <= now or not self.started:
            return self._add(node, now) if change == "add" else self._remove(node, now)
        heapq.heappush(self._pending, (effective, next(self._pending_order), change, int(node)))
        return False

    def _apply_due_changes(self, t: float) -> None:
        changed = False
        while self._pending and self._pending[0][0] <= t:
            _, _, change, node = heapq.heappop(self._pending)
            changed = (self._add(node, t) if change == "add" else self._remove(node, t)) or changed
        if changed:
            self._resume(t)
