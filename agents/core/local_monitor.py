"""Local observation and assignment (paper Fig. 3), the monitor each robot runs on its neighbours.

Neighbours. ``N_r`` is the set of robots whose *initial* partition block has a node joined by a graph edge
to one of r's initial nodes (fixed for the run). ``V_n^r`` is every node currently owned by a neighbour,
where ownership is the authority's latest :class:`~common.wire.messages.Assignment` table (the initial
partition until one arrives), corrected by what this monitor did itself and the authority has not yet
confirmed (a node it took or gave back), and by the robot's own current nodes (always "mine").

Every patrol period ``P`` (the partition's expected max refresh at the nominal speed x
``monitor.patrol_period_factor``), from ``(startup_grace_periods + 1) * P`` on, so that no check looks at
the start-up window:

1. for each ``v`` in ``V_n^r``: ``A_k^v`` (:meth:`RefreshTracker.node_average_refresh` over the last P,
   open gap included) is compared with ``E(MaxCycle)`` of v's owner, the planned closed route over the
   owner's current nodes / nominal speed x ``monitor.expected_cycle_factor`` (a one-node owner: the
   2 pi look-around dwell of :mod:`agents.core.robot_core`). ``A > E`` is a negative observation of the
   owner, otherwise a positive one, with weight ``1 / |observed nodes of that owner|`` so that each
   observer gives each neighbour at most one unit of evidence per period. Each is a reliable
   ``TrustObservation`` to the authority.
2. every ``P * local.query_period_factor`` (first with the first check): ask the authority for the trust
   records of the neighbours. On the answer, first every robot I assist that is trusted again gets its
   node back; then ``u`` = the untrusted neighbour with the lowest tau (ties: natural robot order). If I
   do not assist ``u`` yet: with ``coordination = "first"`` I claim the right (``AssistClaim``) and act on a
   granted ``AssistGrant`` only; with ``"none"`` I act at once. Acting takes ``v`` = u's node closest by
   ``graph.distance`` to any of my nodes (ties: smallest node id) into my route, sends
   ``ReassignTask(v, u -> me, "local")`` to u and ``AssistingNeighbour(u, v)`` to the authority.

The monitor does not touch the robot's route itself: it queues ``("add" | "remove", node)`` changes that
the robot core drains with :meth:`pop_route_changes`. ``local.reporter_weighting`` is the authority's
business (it knows the reporters' trust); observations are sent with the plain weight above. A robot
listed in ``robots.liars`` (experiments only) reports every neighbour negative.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from typing import Any

from trustpatrol.agents.core.kinematics import DWELL_ANGLE
from trustpatrol.common.wire.messages import (
    AssistClaim,
    AssistGrant,
    Assignment,
    AssistingNeighbour,
    ReassignTask,
    TrustAnswer,
    TrustEntry,
    TrustObservation,
    TrustQuery,
    VisitReport,
)
from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.wire.contract import Action, Ask, Send, Stamper
from trustpatrol.common.model.refresh import RefreshError, RefreshTracker
from trustpatrol.common.wire.reliable import Deduplicator, ReliableSender
from trustpatrol.common.model.route import plan_route

logger = logging.getLogger(__name__)

__all__ = ["LocalMonitor", "LocalMonitorError", "neighbours_of"]

AUTHORITY = "authority"


class LocalMonitorError(ValueError):
    """A configuration the local monitor cannot work with (cyclic partition, zero patrol period)."""


def neighbours_of(robot: str, graph: Any, blocks: dict[str, Iterable[int]]) -> list[str]:
    """Robots (other than ``robot``) with a node adjacent to one of ``robot``'s nodes, natural order."""
    owner = {int(v): r for r, nodes in blocks.items() for v in nodes}
    mine = [int(v) for v in blocks.get(robot, ())]
    found = {owner[w] for v in mine for w in graph.neighbors(v) if w in owner and owner[w] != robot}
    return sorted(found, key=robot_sort_key)


class LocalMonitor:
    """Fig. 3 on one robot: observes neighbours' nodes, queries trust, assists the most untrusted."""

    def __init__(
        self,
        robot_id: str,
        graph: Any,
        partition: Any,
        scenario: Any,
        stamper: Stamper,
        reliable: ReliableSender,
        *,
        own_nodes: Callable[[], Iterable[int]] | None = None,
    ) -> None:
        """Set up the monitor of ``robot_id``.

        Args:
            robot_id: the robot this monitor runs on.
            graph: the patrol graph (``PatrolGraph``).
            partition: the initial partition (``Partition``); must not be cyclic.
            scenario: the run's ``Scenario``.
            stamper: the robot's stamper (the monitor's messages are the robot's).
            reliable: the robot's reliable sender (observations, tasks and assist messages are tracked).
            own_nodes: returns the robot's current nodes; default: the nodes owned by me in my view.

        Raises:
            LocalMonitorError: a cyclic partition (no node has a single owner) or a patrol period <= 0.
        """
        if partition.strategy == "cyclic":
            raise LocalMonitorError("local_monitor.py: partition: the local monitor needs single owners, got cyclic")
        self.robot_id = robot_id
        self.graph = graph
        self.partition = partition
        self.scenario = scenario
        self.stamper = stamper
        self.reliable = reliable
        self._own_nodes = own_nodes
        self.speed = float(scenario.robots.speed)
        self.turn_rate = float(scenario.robots.turn_rate)
        blocks = {r: tuple(partition.blocks[r]) for r in partition.robots()}
        self.initial_owner: dict[int, str] = {v: r for r, nodes in blocks.items() for v in nodes}
        self.initial_nodes: tuple[int, ...] = blocks.get(robot_id, ())
        self.neighbours: list[str] = neighbours_of(robot_id, graph, blocks)
        speeds = {r: self.speed for r in partition.robots()}
        mon = scenario.monitor
        self.period = float(partition.expected_max_refresh(graph, speeds)) * mon.patrol_period_factor
        self.node_window = self.period * scenario.local.node_window_periods
        if not math.isfinite(self.period) or self.period <= 0.0:
            raise LocalMonitorError(f"local_monitor.py: patrol period P must be > 0, got {self.period!r}")
        self.query_period = self.period * scenario.local.query_period_factor
        # Queries come a little after the check (so this period's observations have reached the authority)
        # and staggered by robot, so "first" coordination has the same winner whatever the network timing.
        team = partition.robots()
        rank = team.index(robot_id) if robot_id in team else 0
        self.query_offset = self.period * (scenario.local.query_offset_periods
                                           + scenario.local.query_stagger_periods * rank / max(1, len(team)))
        self.coordination = scenario.local.coordination
        self.tracker = RefreshTracker(graph.nodes, 0.0, mon.window_visits)
        self._dedup = Deduplicator()
        self._table: dict[int, str] = dict(self.initial_owner)
        self.table_version = -1
        self._overrides: dict[int, str] = {}  # my unconfirmed changes: node -> owner
        self._cycle_cache: dict[frozenset[int], float] = {}
        self._loop_cache: dict[frozenset[int], float] = {}
        self._latest_visit = 0.0
        self._started = False
        self._next_check: float | None = None
        self._next_query: float | None = None
        self._query_t: float | None = None  # sim time of my latest trust query
        self._route_changes: list[tuple[str, int, float]] = []  # (change, node, decision time)
        #: assisted robot -> the node I took from it
        self.assisting: dict[str, int] = {}
        #: assisted robot -> node of my outstanding AssistClaim
        self.pending_claims: dict[str, int] = {}
        #: observations sent by the latest check
        self.last_observations: list[TrustObservation] = []
        #: per node of the latest check: (node, owner, A_k^v, E(MaxCycle), positive, weight)
        self.last_details: list[tuple[int, str, float, float, bool, float]] = []
        self.last_check: float | None = None
        #: (t, event, robot, node): "claim", "granted", "refused", "assist", "return"
        self.decisions: list[tuple[float, str, str, int]] = []
        self.counters: dict[str, int] = {
            "no_improving_node": 0,
            "checks": 0,
            "queries": 0,
            "visits_heard": 0,
            "visit_duplicates": 0,
            "visits_rejected": 0,
            "claims": 0,
            "refused": 0,
            "observations_sent": 0,
        }

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Arm the timers (called by the robot on RunStart; sim time 0 is the run start)."""
        if self._started:
            return
        self._started = True
        first = (self.scenario.monitor.startup_grace_periods + 1) * self.period
        self._next_check = first
        self._next_query = first + self.query_offset

    def next_deadline(self) -> float | None:
        times = [t for t in (self._next_check, self._next_query) if t is not None]
        return min(times, default=None)

    def on_timer(self, now: float) -> list[Action]:
        """Run the checks and queries that are due at ``now`` (each at most once per call)."""
        actions: list[Action] = []
        if self._next_check is not None and self._next_check <= now:
            actions += self.check(max(now, self._latest_visit))
            self._next_check += self.period
            while self._next_check <= now:  # a very late driver: do not replay missed periods
                self._next_check += self.period
        if self._next_query is not None and self._next_query <= now:
            actions += self.query(now)
            self._next_query += self.query_period
            while self._next_query <= now:
                self._next_query += self.query_period
        return actions

    # ------------------------------------------------------------------ ownership view

    def my_nodes(self) -> list[int]:
        """The robot's current nodes."""
        if self._own_nodes is not None:
            return [int(v) for v in self._own_nodes()]
        return sorted(v for v, r in self._owner_view().items() if r == self.robot_id)

    def _owner_view(self) -> dict[int, str]:
        view = dict(self._table)
        view.update(self._overrides)
        if self._own_nodes is not None:
            for v in self._own_nodes():
                view[int(v)] = self.robot_id
        return view

    def owner_of(self, node: int) -> str | None:
        return self._owner_view().get(int(node))

    def observed_nodes(self) -> dict[str, list[int]]:
        """V_n^r grouped by owner: neighbour -> its current nodes (sorted)."""
        groups: dict[str, list[int]] = {}
        for v, r in sorted(self._owner_view().items()):
            if r in self.neighbours:
                groups.setdefault(r, []).append(v)
        return groups

    def nodes_of(self, robot: str) -> list[int]:
        return sorted(v for v, r in self._owner_view().items() if r == robot)

    def expected_cycle(self, nodes: Iterable[int]) -> float:
        """E(MaxCycle) of an owner of ``nodes``: planned route length / nominal speed x expected_cycle_factor."""
        key = frozenset(int(v) for v in nodes)
        if key not in self._cycle_cache:
            if len(key) <= 1:
                base = DWELL_ANGLE / self.turn_rate
            else:
                base = plan_route(self.graph, key).length / self.speed
            self._cycle_cache[key] = base * self.scenario.monitor.expected_cycle_factor
        return self._cycle_cache[key]

    # ------------------------------------------------------------------ inputs

    def record_visit(self, robot: str, node: int, t: float) -> bool:
        """Feed one visit (the robot's own, or a heard one) to the refresh tracker; False if rejected."""
        try:
            self.tracker.record_visit(int(node), robot, float(t))
        except RefreshError as err:  # out of order (late retransmission) or unknown node
            self.counters["visits_rejected"] += 1
            logger.debug("%s: visit of %s by %s at %s rejected: %s", self.robot_id, node, robot, t, err)
            return False
        self._latest_visit = max(self._latest_visit, float(t))
        return True

    def on_message(self, msg: Any, now: float) -> list[Action]:
        """Handle a heard VisitReport, a TrustAnswer, an AssistGrant or an Assignment."""
        if isinstance(msg, VisitReport):
            self.on_visit(msg, now)
            return []
        if isinstance(msg, TrustAnswer):
            return self.on_trust_answer(msg, now)
        if isinstance(msg, AssistGrant):
            return self.on_grant(msg, now)
        if isinstance(msg, Assignment):
            self.on_assignment(msg)
        return []

    def on_visit(self, msg: VisitReport, now: float) -> None:
        """A heard visit report (duplicates dropped; a report stamped after ``now`` counts at ``now``)."""
        if msg.sender == self.robot_id:
            return  # my own visits are fed directly by the robot core
        if not self._dedup.first_time(msg.sender, msg.seq):
            self.counters["visit_duplicates"] += 1
            return
        self.counters["visits_heard"] += 1
        self.record_visit(msg.sender, msg.node, min(float(msg.t), float(now)))

    def on_assignment(self, msg: Assignment) -> None:
        """Adopt a newer owner table; drop my overrides that it confirms."""
        if msg.version <= self.table_version:
            return
        self.table_version = msg.version
        self._table = dict(self.initial_owner)
        self._table.update({int(v): r for v, r in msg.owners})
        for v, r in list(self._overrides.items()):
            if self._table.get(v) == r:
                del self._overrides[v]

    # ------------------------------------------------------------------ step 1: observe

    def check(self, now: float) -> list[Action]:
        """Step 1 of Fig. 3: one observation per neighbouring node, sent reliably to the authority."""
        self.counters["checks"] += 1
        self.last_check = now
        self.last_observations = []
        self.last_details = []
        actions: list[Action] = []
        for owner, nodes in self.observed_nodes().items():
            expected = self.expected_cycle(self.nodes_of(owner))
            weight = 1.0 / len(nodes)
            for v in nodes:
                avg = self.tracker.node_average_refresh(v, now, self.node_window)
                positive = not avg > expected and self.robot_id not in self.scenario.robots.liars  # liar: all negative
                obs = self.stamper.make(
                    TrustObservation, t=now, subject=owner, positive=positive, weight=weight, dimension="refresh"
                )
                actions.append(self.reliable.track(Send("observation", obs), now, receiver=AUTHORITY))
                self.counters["observations_sent"] += 1
                self.last_observations.append(obs)
                self.last_details.append((v, owner, avg, expected, positive, weight))
        return actions

    # ------------------------------------------------------------------ step 2: query and assist

    def query(self, now: float) -> list[Action]:
        """Ask the authority for the neighbours' trust records; forgets claims that were never answered."""
        self.counters["queries"] += 1
        self.pending_claims.clear()
        self._query_t = now
        return [Ask("trust", self.stamper.make(TrustQuery, t=now, subjects=list(self.neighbours)))]

    def closest_node(self, candidates: Iterable[int]) -> int | None:
        """The candidate closest (graph.distance) to any of my nodes; ties to the smallest id."""
        mine = self.my_nodes() or list(self.initial_nodes)
        best: tuple[float, int] | None = None
        for v in sorted(int(c) for c in candidates):
            d = min((self.graph.distance(m, v) for m in mine), default=math.inf)
            if best is None or d < best[0]:
                best = (d, v)
        return None if best is None else best[1]

    def choose_node(self, u: str, candidates: list[int], now: float) -> int | None:
        """The node of ``u`` to take: by ``local.node_choice``.

        ``closest``: the node closest to my own (the paper's literal Fig. 3 rule). ``best``: the node that
        minimises max(my expected refresh with it, u's expected refresh without it), u's speed estimated
        from the refresh I observe on its nodes, and only if that max is below u's current refresh
        (None otherwise: a node u still has to pass through helps nobody) -- in the paper's simulations the local strategy gave away
        the side node that shortens the untrusted robot's loop by h; on our museum only the closest node
        of one of three neighbours is that node, ``best`` finds it from any neighbour.
        """
        if self.scenario.local.node_choice == "closest" or not candidates:
            return self.closest_node(candidates)
        mine = self.my_nodes() or list(self.initial_nodes)
        u_nodes = self.nodes_of(u)
        observed = max((self.tracker.node_average_refresh(v, now, self.node_window) for v in u_nodes),
                       default=0.0)
        u_loop = self._loop_length(u_nodes) if len(u_nodes) > 1 else 0.0
        u_speed = min(self.speed, u_loop / observed) if observed > 0 and u_loop > 0 else self.speed
        current = u_loop / u_speed if u_loop > 0 else 0.0
        best: tuple[float, float, int] | None = None
        for v in sorted(candidates):
            mine_with = self._loop_length([*mine, v]) / self.speed
            rest = [n for n in u_nodes if n != v]
            u_without = self._loop_length(rest) / u_speed if len(rest) > 1 else 0.0
            key = (max(mine_with, u_without), mine_with, v)
            if key[0] < current and (best is None or key < best):  # only a move that lowers the max
                best = key
        if best is None:
            self.counters["no_improving_node"] += 1
        return None if best is None else best[2]

    def _loop_length(self, nodes: Iterable[int]) -> float:
        """``plan_route(graph, nodes).length``, remembered per node set (planning sorts the nodes first)."""
        key = frozenset(int(v) for v in nodes)
        length = self._loop_cache.get(key)
        if length is None:
            length = self._loop_cache[key] = plan_route(self.graph, key).length
        return length

    def on_trust_answer(self, msg: TrustAnswer, now: float) -> list[Action]:
        """Give back nodes of robots trusted again, then assist (or claim) the most untrusted neighbour."""
        actions: list[Action] = []
        entries: dict[str, TrustEntry] = {e.robot: e for e in msg.entries}
        for u in sorted(self.assisting, key=robot_sort_key):
            entry = entries.get(u)
            if entry is not None and entry.trusted:
                actions += self._give_back(u, now)
        untrusted = [e for e in entries.values() if e.robot in self.neighbours and not e.trusted]
        if not untrusted:
            return actions
        u_entry = min(untrusted, key=lambda e: (e.tau, robot_sort_key(e.robot)))
        u = u_entry.robot
        if u in self.assisting or u in self.pending_claims:
            return actions
        mine = set(self.my_nodes())
        candidates = [v for v in (u_entry.nodes or self.nodes_of(u)) if v not in mine]
        # judged as at the query (not at the answer, which comes a network delay later): the same choice in
        # every driver and at every time scale, unless a visit was heard in between
        at = max(self._query_t, self._latest_visit) if self._query_t is not None else now
        v = self.choose_node(u, candidates, at)
        if v is None:
            return actions
        if self.coordination == "first":
            self.pending_claims[u] = v
            self.counters["claims"] += 1
            self.decisions.append((now, "claim", u, v))
            actions.append(Ask("assist", self.stamper.make(AssistClaim, t=now, assisted=u, node=v)))
        else:
            actions += self._assist(u, v, now)
        return actions

    def on_grant(self, msg: AssistGrant, now: float) -> list[Action]:
        """Act on a granted claim (even one answered after its query period); a refusal changes nothing."""
        u = msg.assisted
        self.pending_claims.pop(u, None)
        if not msg.granted:
            self.counters["refused"] += 1
            self.decisions.append((now, "refused", u, msg.node))
            return []
        self.decisions.append((now, "granted", u, msg.node))
        if u in self.assisting or u == self.robot_id or msg.node in set(self.my_nodes()):
            return []
        return self._assist(u, msg.node, now)

    def _assist(self, u: str, v: int, now: float) -> list[Action]:
        self.assisting[u] = v
        self._overrides[v] = self.robot_id
        decided = self._decision_time(now)
        self._route_changes.append(("add", v, decided))
        self.decisions.append((now, "assist", u, v))
        # stamped with the decision (query) time: both robots apply the move at that time + the apply delay
        task = self.stamper.make(ReassignTask, t=decided, node=v, from_robot=u, to_robot=self.robot_id, reason="local")
        note = self.stamper.make(AssistingNeighbour, t=decided, assisted=u, node=v, active=True)
        return [
            self.reliable.track(Send("task", task, to=u), now),
            self.reliable.track(Send("assist", note, to=AUTHORITY), now),
        ]

    def _give_back(self, u: str, now: float) -> list[Action]:
        v = self.assisting.pop(u)
        self._overrides[v] = u
        decided = self._decision_time(now)
        self._route_changes.append(("remove", v, decided))
        self.decisions.append((now, "return", u, v))
        task = self.stamper.make(ReassignTask, t=decided, node=v, from_robot=self.robot_id, to_robot=u, reason="return")
        note = self.stamper.make(AssistingNeighbour, t=decided, assisted=u, node=v, active=False)
        return [
            self.reliable.track(Send("task", task, to=u), now),
            self.reliable.track(Send("assist", note, to=AUTHORITY), now),
        ]

    def _decision_time(self, now: float) -> float:
        """When the current assist decision was taken: the query it answers (not the network's arrival time)."""
        return self._query_t if self._query_t is not None and self._query_t <= now else now

    def pop_route_changes(self) -> list[tuple[str, int, float]]:
        """The ``("add" | "remove", node, decision time)`` changes to my route queued since the last call."""
        changes, self._route_changes = self._route_changes, []
        return changes
