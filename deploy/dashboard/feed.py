"""The live dashboard's state: what a run's messages say, in bounded histories (pure: no I/O, no clock).

``live.py`` feeds it every message of the run (``on_message``, which dispatches on the message type) and
every liveliness change (``on_alive``), each with its wall arrival time; the server reads a
:meth:`LiveFeed.snapshot` for a new page and then :meth:`LiveFeed.delta` (what came since the page's
cursor) at a bounded rate. The document has the shape of a replay (``replay.py``), so the page plays both
the same way.

One handler per message type:

* ``on_run_start(RunStart)``: sim time 0 in wall time and the time scale (the page's clock, the lag);
* ``on_visit(VisitReport)``: a node's idleness restarts; its refresh is the time since the node's previous
  visit (a retransmitted visit, same sender and seq, counts once);
* ``on_pose(Pose)``: kept at most :data:`POSE_WALL_HZ` per robot per wall second (the page interpolates);
* ``on_assignment(Assignment)``: a new version's owner changes become node moves and events;
* ``on_trust_report(t, entries, transitions, reassignments, running_max_s)``: the authority's
  ``TrustReport`` each patrol period (channel ``trust_report``). Entries have ``robot, alpha, beta, tau,
  gamma, trusted``; transitions ``t, robot, to_trusted, tau, gamma``; reassignments ``t, node, from_robot,
  to_robot, reason``. Once a report carried reassignments, their reasons make the node-move events and the
  assignment diffs only move nodes.

Robot failures come from liveliness: a robot whose token vanishes before the run's end is ``failed``,
``back`` when it returns; tokens that vanish at the end of the run are the processes finishing.
"""

from __future__ import annotations

import statistics
from collections import Counter, deque
from collections.abc import Iterable
from typing import Any, Protocol

from trustpatrol.common.wire import channels
from trustpatrol.common.wire.messages import Assignment, Message, Pose, RunStart, TrustReport, VisitReport
from trustpatrol.deploy.dashboard import events
from trustpatrol.deploy.dashboard.series import ColumnLog

#: Pose samples kept per robot per wall second of the run.
POSE_WALL_HZ = 20.0
#: Rows kept per history (poses: per robot).
HISTORY = {"visits": 200_000, "trust": 100_000, "team": 20_000, "moves": 20_000, "events": 5_000, "pose": 4_000}
#: Width of each series' rows (the columns of a replay document).
WIDTH = {"visits": 4, "trust": 7, "team": 2, "moves": 3}
#: Wall seconds over which rates and lags are measured.
HEALTH_WINDOW_S = 1.0
#: Wall seconds before the run's end after which a vanishing token is a process finishing, not a failure.
END_MARGIN_WALL_S = 0.5
#: (key, seq) pairs remembered to count repeated messages (of reliable channels: only those are resent).
SEEN_WINDOW = 20_000
RELIABLE = frozenset(name for name, chan in channels.CHANNELS.items() if chan.reliable)

Cursor = dict[str, int]


class TrustLike(Protocol):
    """One robot's trust record in a trust report (like ``messages.TrustEntry``)."""

    robot: str
    alpha: float
    beta: float
    tau: float
    gamma: float
    trusted: bool


class TransitionLike(Protocol):
    """A robot entering or leaving T (like a ``transitions.csv`` row)."""

    t: float
    robot: str
    to_trusted: bool
    tau: float
    gamma: float


class ReassignmentLike(Protocol):
    """A node moved, and why (like ``messages.ReassignTask`` with its time)."""

    t: float
    node: int
    from_robot: str
    to_robot: str
    reason: str


class LiveFeed:
    """The state of one live run (``run_id``) as the dashboard heard it."""

    def __init__(self, scene: dict[str, Any], run_id: str) -> None:
        self.scene = scene
        self.run_id = run_id
        self.robots: list[str] = list(scene["robots"])
        self.duration = float(scene["duration_s"])
        self.time_scale = float(scene["time_scale"])
        self.epoch_wall: float | None = None
        self.latest_t = 0.0
        self.logs = {name: ColumnLog(width, HISTORY[name]) for name, width in WIDTH.items()}
        self.events = ColumnLog(4, HISTORY["events"])
        self.poses: dict[str, ColumnLog] = {r: ColumnLog(4, HISTORY["pose"]) for r in self.robots}
        self.owners: dict[int, str] = {int(v): r for v, r in scene["owners"].items()}
        self.version = -1
        self.alive: set[str] = set()
        self.failed: set[str] = set()
        self.seen_robots: set[str] = set()
        self.ended = False
        self.reasons_on_wire = False
        self._last_visit: dict[int, float] = {}
        self._visit_ids: set[tuple[str, int]] = set()
        self._visit_order: deque[tuple[str, int]] = deque()
        self._pose_t: dict[str, float] = {}
        self._seen: set[tuple[str, int]] = set()
        self._seen_order: deque[tuple[str, int]] = deque()
        self._counts: Counter[str] = Counter()
        self._window_start: Counter[str] = Counter()  # the counts when the health window began
        self._lags: list[float] = []
        self._health: dict[str, Any] = {"rates": {}, "lag_ms": None}
        self._health_wall: float | None = None
        self.received = 0
        self.repeated = 0
        self.events.append(events.run(0.0, f"watching run {run_id}"))

    # ------------------------------------------------------------------------------------------ the clock
    def now(self, wall: float) -> float:
        """The run's sim time at ``wall``: from the RunStart when heard, else the newest message time."""
        if self.epoch_wall is None:
            return self.latest_t
        return min(self.duration, max(0.0, (wall - self.epoch_wall) * self.time_scale))

    @property
    def state(self) -> str:
        """``waiting`` (nothing heard yet), ``live`` or ``ended``."""
        if self.ended:
            return "ended"
        return "live" if self.received else "waiting"

    def _check_end(self, wall: float) -> None:
        if not self.ended and self.epoch_wall is not None and self.now(wall) >= self.duration:
            self.ended = True
            self.events.append(events.run(self.duration, "run end"))

    # --------------------------------------------------------------------------------------- the handlers
    def on_message(self, key: str, msg: Message, wall: float) -> None:
        """One decoded message heard on ``key`` at wall time ``wall``: counted, then handled by its type."""
        kind = key[key.rfind("/") + 1:]
        self.received += 1
        self._counts[kind] += 1
        fresh = True
        if kind in RELIABLE:
            ident = (key, msg.seq)
            if kind == "resend" or ident in self._seen:
                self.repeated += 1  # a retransmission: its lag is the resend timeout, not the network's
                fresh = False
            else:
                _remember(self._seen, self._seen_order, ident)
        if fresh and self.epoch_wall is not None and len(self._lags) < 10_000:
            self._lags.append(wall - self.epoch_wall - msg.t / self.time_scale)
        self.latest_t = max(self.latest_t, min(msg.t, self.duration))
        match msg:
            case VisitReport():
                self.on_visit(msg, wall)
            case Pose():
                self.on_pose(msg, wall)
            case Assignment():
                self.on_assignment(msg, wall)
            case RunStart():
                self.on_run_start(msg, wall)
            case TrustReport():
                self.on_trust_report(msg.t, msg.entries, msg.transitions, msg.reassignments, msg.running_max_s)
        self._check_end(wall)

    def on_run_start(self, msg: RunStart, wall: float) -> None:
        """The run's clock: sim 0 at ``epoch_wall``, ``time_scale`` sim s per wall s (repeats are ignored)."""
        if self.epoch_wall is not None:
            return
        self.epoch_wall = msg.epoch_wall
        self.time_scale = msg.time_scale
        self.duration = msg.duration_s
        self.scene["strategy"] = msg.strategy
        self.scene["duration_s"] = msg.duration_s
        self.scene["time_scale"] = msg.time_scale
        self.events.append(events.run(0.0, f"run start ({msg.strategy}, {msg.duration_s:.0f} sim s at "
                                           f"{msg.time_scale:g}x)"))

    def on_visit(self, msg: VisitReport, wall: float) -> None:
        """``msg.sender`` reached ``msg.node`` at ``msg.t``."""
        ident = (msg.sender, msg.seq)
        if ident in self._visit_ids:
            return
        _remember(self._visit_ids, self._visit_order, ident)
        self._robot(msg.sender)
        last = self._last_visit.get(msg.node, 0.0)
        self._last_visit[msg.node] = max(last, msg.t)
        self.logs["visits"].append((msg.t, msg.sender, msg.node, round(max(0.0, msg.t - last), 3)))

    def on_pose(self, msg: Pose, wall: float) -> None:
        """A pose sample of ``msg.sender`` (thinned to :data:`POSE_WALL_HZ` per wall second)."""
        self._robot(msg.sender)
        last = self._pose_t.get(msg.sender)
        if last is not None and msg.t - last < self.time_scale / POSE_WALL_HZ:
            return
        self._pose_t[msg.sender] = msg.t
        self.poses[msg.sender].append((msg.t, round(msg.x, 3), round(msg.y, 3), round(msg.theta, 3)))

    def on_assignment(self, msg: Assignment, wall: float) -> None:
        """The authority's owner table; a newer version's changes are node moves (and events)."""
        if msg.version <= self.version:
            return
        self.version = msg.version
        for node, robot in msg.owners:
            self._robot(robot)
            before = self.owners.get(node)
            if before == robot:
                continue
            self.owners[node] = robot
            self.logs["moves"].append((msg.t, node, robot))
            if before is not None and not self.reasons_on_wire:
                self.events.append(events.move(msg.t, node, before, robot, ""))

    def on_alive(self, participant: str, alive: bool, wall: float) -> None:
        """A liveliness token of ``participant`` appeared or vanished."""
        if alive:
            self.alive.add(participant)
            if participant in self.failed:
                self.failed.discard(participant)
                self.events.append(events.back(self.now(wall), participant))
            return
        self.alive.discard(participant)
        if participant == "authority" or participant not in self.robots:
            return
        if self.ended or self.epoch_wall is None:
            return
        if self.now(wall) >= self.duration - END_MARGIN_WALL_S * self.time_scale:
            return
        self.failed.add(participant)
        self.events.append(events.failed(self.now(wall), participant))

    def on_trust_report(self, t: float, entries: Iterable[TrustLike], transitions: Iterable[TransitionLike] = (),
                        reassignments: Iterable[ReassignmentLike] = (), running_max_s: float | None = None) -> None:
        """The authority's trust state at ``t``, from its period ``TrustReport`` (channel ``trust_report``)."""
        for e in entries:
            self._robot(e.robot)
            self.logs["trust"].append((t, e.robot, e.alpha, e.beta, round(e.tau, 4), round(e.gamma, 4),
                                       int(bool(e.trusted))))
        for x in transitions:
            self.events.append(events.transition(x.t, x.robot, x.to_trusted, x.tau, x.gamma))
        for m in reassignments:
            self.reasons_on_wire = True
            self.events.append(events.move(m.t, m.node, m.from_robot, m.to_robot, m.reason))
        if running_max_s is not None:
            self.logs["team"].append((t, running_max_s))

    def _robot(self, robot: str) -> None:
        """Note ``robot`` (one outside the scene's team joins it: the scene came from a fallback scenario)."""
        if robot in self.seen_robots:
            return
        self.seen_robots.add(robot)
        if robot not in self.poses:
            self.robots.append(robot)
            self.poses[robot] = ColumnLog(4, HISTORY["pose"])

    # ------------------------------------------------------------------------------------------ the output
    def health(self, wall: float) -> dict[str, Any]:
        """Message rates per channel and delivery lag over the last :data:`HEALTH_WINDOW_S`, and the counts."""
        if self._health_wall is None:
            self._health_wall = wall
        span = wall - self._health_wall
        if span >= HEALTH_WINDOW_S or (not self._health["rates"] and span >= HEALTH_WINDOW_S / 4):
            rates = {kind: round((n - self._window_start[kind]) / span, 1) for kind, n in sorted(self._counts.items())
                     if n > self._window_start[kind]}
            lag = None
            if self._lags:
                lag = {"p50": round(1000 * statistics.median(self._lags), 1),
                       "max": round(1000 * max(self._lags), 1)}
            self._health = {"rates": rates, "lag_ms": lag}
            if span >= HEALTH_WINDOW_S:  # a full window: start the next one (a first, shorter one is provisional)
                self._window_start = Counter(self._counts)
                self._lags = []
                self._health_wall = wall
        return {**self._health, "received": self.received, "repeated": self.repeated,
                "by_channel": dict(self._counts), "alive": sorted(self.alive), "failed": sorted(self.failed)}

    def cursor(self) -> Cursor:
        """The cursor of a reader that has everything up to now."""
        out = {name: table.total for name, table in self.logs.items()}
        out["events"] = self.events.total
        out.update({f"poses/{r}": p.total for r, p in self.poses.items()})
        return out

    def _lost(self, cursor: Cursor) -> bool:
        tables = [*self.logs.items(), ("events", self.events), *((f"poses/{r}", p) for r, p in self.poses.items())]
        return any(table.lost(cursor.get(name, 0)) for name, table in tables)

    def delta(self, cursor: Cursor, wall: float) -> tuple[dict[str, Any] | None, Cursor]:
        """What came after ``cursor``, and the new cursor; None if the reader lost rows (send a snapshot)."""
        self._check_end(wall)
        if self._lost(cursor):
            return None, cursor
        series: dict[str, Any] = {}
        for name, table in self.logs.items():
            if table.total > cursor.get(name, 0):
                series[name] = table.since(cursor.get(name, 0))
        poses = {r: p.since(cursor.get(f"poses/{r}", 0)) for r, p in self.poses.items()
                 if p.total > cursor.get(f"poses/{r}", 0)}
        if poses:
            series["poses"] = poses
        out: dict[str, Any] = {"now": self.now(wall), "state": self.state, "series": series,
                               "events": self.events.rows(cursor.get("events", 0)), "robots": self.robots,
                               "scene_clock": self._clock(), "health": self.health(wall)}
        return out, self.cursor()

    def _clock(self) -> dict[str, Any]:
        return {"epoch_wall": self.epoch_wall, "time_scale": self.time_scale, "duration_s": self.duration,
                "strategy": self.scene["strategy"]}

    def snapshot(self, wall: float) -> dict[str, Any]:
        """The whole document (the page starts from it)."""
        self._check_end(wall)
        series: dict[str, Any] = {name: table.since(0) for name, table in self.logs.items()}
        series["poses"] = {r: p.since(0) for r, p in self.poses.items()}
        return {
            "mode": "live",
            "scene": {**self.scene, "robots": self.robots},
            "run": {"id": self.run_id, "end_s": self.duration},
            "now": self.now(wall),
            "state": self.state,
            "series": series,
            "events": self.events.rows(0),
            "scene_clock": self._clock(),
            "health": self.health(wall),
        }


def _remember(seen: set[tuple[str, int]], order: deque[tuple[str, int]], ident: tuple[str, int]) -> None:
    seen.add(ident)
    order.append(ident)
    if len(order) > SEEN_WINDOW:
        seen.discard(order.popleft())
