"""Local observation and assignment (paper Fig. 3), the monitor each robot runs on its neighbours.

This module drives the pure step of :mod:`agents.core.local_step`: its timers, the messages it hears and
the messages its decisions become. ``N_r`` is the set of robots whose *initial* partition block has a
node joined by a graph edge to one of r's initial nodes (fixed for the run, ``World.neighbours``);
``V_n^r`` is :mod:`agents.core.local_view`'s.

Every patrol period ``P`` (``World.period``: the partition's expected max refresh at the nominal speed x
``monitor.patrol_period_factor``), from ``monitor.first_observed_period * P`` on, the same start-up grace as
the central monitor's (the timers: :mod:`agents.core.local_clock`):

1. the check: for each ``v`` in ``V_n^r``, ``A_k^v`` (:meth:`NodeHistory.node_average_refresh` over the
   last ``local.node_window_periods`` x P, open gap included) is compared with ``E(MaxCycle)`` of v's
   owner (:mod:`agents.core.node_choice`); the check's observations go to the authority in one reliable
   ``TrustObservation`` (the others in its ``more``: one message per check, not per node, which made a
   local run's authority take 3,450 inputs where a central one's takes 1,000).
2. every ``P * local.query_period_factor`` (first just after the first check): ask the authority for the trust
   records of the neighbours. On the answer, first every robot I assist that is trusted again gets its
   node back; then ``u`` = the most untrusted neighbour. If I do not assist ``u`` yet: with
   ``coordination = "first"`` I claim the right (``AssistClaim``) and act on a granted ``AssistGrant``
   only; with ``"none"`` I act at once. Acting takes ``v`` (by ``local.node_choice``) into my route,
   sends ``ReassignTask(v, u -> me, "local")`` to u and ``AssistingNeighbour(u, v)`` to the authority.

Checks are taken in event time (:mod:`agents.core.check_gate`): a check due at ``t`` runs once every
neighbour's watermark is past ``t`` or ``timing.allowed_lateness_s`` after it, on the visits stamped up
to ``t``.

The monitor does not touch the robot's route itself: it queues ``("add" | "remove", node, decision
time)`` changes that the robot core drains with :meth:`LocalMonitor.pop_route_changes`.
``local.reporter_weighting`` is the authority's business (it knows the reporters' trust); observations
are sent with the plain weight of the step.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any, Final

from trustpatrol.agents.core.check_gate import CheckGate
from trustpatrol.agents.core.local_clock import LocalClock
from trustpatrol.agents.core.local_step import Observation, StepInput, local_step
from trustpatrol.agents.core.local_view import LocalOwnership, OwnerView
from trustpatrol.agents.core.node_choice import RouteCosts
from trustpatrol.agents.core.node_history import NodeHistory
from trustpatrol.agents.core.tasks import RouteChange
from trustpatrol.common.model.owners import OwnerTable
from trustpatrol.common.model.refresh import RefreshError
from trustpatrol.common.model.world import World
from trustpatrol.common.wire.contract import Action, Ask, Send, Stamper, earliest
from trustpatrol.common.wire.messages import (
    AssistClaim,
    AssistGrant,
    Assignment,
    AssistingNeighbour,
    Heartbeat,
    Observed,
    ReassignTask,
    TrustAnswer,
    TrustEntry,
    TrustObservation,
    TrustQuery,
    VisitReport,
)
from trustpatrol.common.wire.reliable import Deduplicator, ReliableSender

logger = logging.getLogger(__name__)

__all__ = ["LocalMonitor", "LocalMonitorError", "hear_copy"]

AUTHORITY: Final = "authority"


class LocalMonitorError(ValueError):
    """A configuration the local monitor cannot work with (cyclic partition, zero patrol period)."""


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
        world: World | None = None,
        owners: OwnerTable | None = None,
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
            world: the run's world (N_r and P); default: derived from ``graph``, ``partition``, ``scenario``.
            owners: the robot's mirror of the authority's owner table; default: the monitor's own, fed
                by the Assignments it is given.

        Raises:
            LocalMonitorError: a cyclic partition (no node has a single owner) or a patrol period <= 0.
        """
        if partition.strategy == "cyclic":
            raise LocalMonitorError("local_monitor.py: partition: the local monitor needs single owners, got cyclic")
        world = world or World.of(graph, partition, scenario)
        self.robot_id = robot_id
        self.scenario, self._apply_delay = scenario, scenario.robots.task_apply_delay_s
        self.stamper = stamper
        self.reliable = reliable
        self.neighbours: list[str] = list(world.neighbours.get(robot_id, []))
        self.period = float(world.period)
        if not math.isfinite(self.period) or self.period <= 0.0:
            raise LocalMonitorError(f"local_monitor.py: patrol period P must be > 0, got {self.period!r}")
        self.node_window = self.period * scenario.local.node_window_periods
        team = partition.robots()
        self.clock = LocalClock(self.period, scenario, team.index(robot_id) if robot_id in team else 0, len(team))
        self.coordination = scenario.local.coordination
        self.costs = RouteCosts(graph, scenario.robots.speed, scenario.robots.turn_rate,
                                scenario.monitor.expected_cycle_factor)
        self.tracker = NodeHistory(graph.nodes, 0.0)
        self._dedup = Deduplicator()
        self.ownership = LocalOwnership(robot_id, partition.blocks, owners, own_nodes)
        self.initial_nodes: tuple[int, ...] = tuple(partition.blocks[robot_id]) if robot_id in partition.blocks else ()
        self._latest_visit = 0.0
        self._query_t: float | None = None  # sim time of my latest trust query
        self._route_changes: list[RouteChange] = []
        #: assisted robot -> the node I took from it
        self.assisting: dict[str, int] = {}
        #: assisted robot -> node of my outstanding AssistClaim
        self.pending_claims: dict[str, int] = {}
        #: the TrustObservation the latest check sent (its observations: ``each()``); None if it sent none
        self.last_message: TrustObservation | None = None
        #: per node of the latest check: (node, owner, A_k^v, E(MaxCycle), positive, weight), ``local_step``'s
        self.last_details: tuple[Observation, ...] = ()
        self.last_check: float | None = None
        #: (t, event, robot, node): "claim", "granted", "refused", "assist", "return"
        self.decisions: list[tuple[float, str, str, int]] = []
        self.counters: dict[str, int] = dict.fromkeys((
            "no_improving_node", "checks", "queries", "visits_heard", "visit_duplicates", "visits_rejected",
            "claims", "refused", "declines", "observations_sent"), 0)
        self.gate = CheckGate(set(team) - {robot_id}, self.clock, scenario.timing.allowed_lateness_s, self.counters)

    # ------------------------------------------------------------------ timers (Fig. 3 line 2)

    def start(self) -> None:
        """Arm the timers (called by the robot on RunStart; sim time 0 is the run start)."""
        self.clock.start()

    def next_deadline(self) -> float | None:
        """The next check or query, or the lateness bound of a waiting check (None before :meth:`start`)."""
        return earliest(self.clock.next_deadline(), self.gate.deadline())

    def on_timer(self, now: float) -> list[Action]:
        """Run the check (once its watermarks allow) and the query that are due at ``now`` (each at most once)."""
        actions = self._run_check(now)
        if (due := self.clock.query_due(now)) is not None:
            actions += self.query(due)
        return actions

    # ------------------------------------------------------------------ what I know

    def view(self) -> OwnerView:
        """Who owns which node now, in my eyes."""
        return self.ownership.view()

    def observed_nodes(self) -> dict[str, list[int]]:
        """V_n^r grouped by owner: neighbour -> its current nodes (sorted)."""
        return self.view().observed(self.neighbours)

    def expected_cycle(self, nodes: Iterable[int]) -> float:
        """E(MaxCycle) of an owner of ``nodes``."""
        return self.costs.expected_cycle(nodes)

    # ------------------------------------------------------------------ inputs

    def _run_check(self, now: float) -> list[Action]:
        """The waiting check, if its watermarks passed or its lateness is over; then the visits it held."""
        self._feed(self.gate.expire_query(now))  # an answer that never came holds nothing past the next check
        if (t := self.gate.ready(now)) is None:
            return []
        actions = self.check(t)  # evaluated at the check's own time, whenever it runs
        self._feed(self.gate.release())
        return actions

    def _feed(self, visits: Iterable[tuple[str, int, float]]) -> None:
        for visit in visits:
            self.record_visit(*visit)

    def record_visit(self, robot: str, node: int, t: float) -> bool:
        """Feed one visit (mine, or a heard one) to the tracker, or hold it for after the next check; False if rejected."""
        if self.gate.held_back(robot, node, t := float(t)):
            return True
        return self._take(robot, node, t)

    def _take(self, robot: str, node: int, t: float) -> bool:
        """Feed a visit the gate let through to the tracker; False if rejected."""
        try:
            self.tracker.record_visit(int(node), t)
        except RefreshError as err:  # out of order (late retransmission) or unknown node
            self.counters["visits_rejected"] += 1
            logger.debug("%s: visit of %s by %s at %s rejected: %s", self.robot_id, node, robot, t, err)
            return False
        if t > self._latest_visit:
            self._latest_visit = t
        return True

    def on_message(self, msg: Any, now: float) -> list[Action]:
        """Handle a heard VisitReport or Heartbeat, a TrustAnswer, an AssistGrant or an Assignment."""
        kind = type(msg)  # compared by identity: isinstance on a msgspec type costs ~1 us
        if kind is VisitReport or kind is Heartbeat:  # a watermark may let the waiting check run
            self.on_visit(msg, now) if kind is VisitReport else self.gate.heartbeat(msg)
            return self._run_check(now)
        if kind is TrustAnswer:
            return self.on_trust_answer(msg, now)
        if kind is AssistGrant:
            return self.on_grant(msg, now)
        if kind is Assignment:
            self.ownership.adopt(dict(msg.owners), msg.version)
        return []

    def on_visit(self, msg: VisitReport, now: float) -> None:
        """A heard visit report (duplicates dropped; a report stamped after ``now`` counts at ``now``)."""
        hear_copy(self, msg, now, idle_only=False)

    def owners_changed(self) -> None:
        """The robot's owner table took a newer Assignment: drop my overrides that it confirms."""
        self.ownership.confirm()

    # ------------------------------------------------------------------ Fig. 3, lines 3-9: observe

    def check(self, now: float) -> list[Action]:
        """The period's check: one observation per neighbouring node, sent reliably to the authority."""
        self.counters["checks"] += 1
        self.last_check = now
        observations = local_step(_step_input(self, now, observe=True)).observations
        self.last_details = observations
        self.counters["observations_sent"] += len(observations)
        self.last_message = msg = one_message(self.stamper, now, observations)
        return [self.reliable.track(Send("observation", msg), now, receiver=AUTHORITY)] if msg is not None else []

    # ------------------------------------------------------------------ Fig. 3, lines 10-14: assist

    def query(self, at: float) -> list[Action]:
        """Ask the authority for the neighbours' trust records as of ``at`` (the query's scheduled time); forgets
        claims that were never answered. Until the answer, visits stamped after ``at`` are held back."""
        self.counters["queries"] += 1
        self.pending_claims.clear()
        self._query_t = at
        self.gate.query_at = at
        return [Ask("trust", self.stamper.make(TrustQuery, t=at, subjects=list(self.neighbours)))]

    def on_trust_answer(self, msg: TrustAnswer, now: float) -> list[Action]:
        """Give back nodes of robots trusted again, then assist (or claim) the most untrusted neighbour."""
        # judged as at the query (not at the answer, which comes a network delay later), on the visits stamped
        # up to it (the later ones were held back): the same choice in every driver and at every time scale
        at = max(self._query_t, self._latest_visit) if self._query_t is not None else now
        decision = local_step(_step_input(self, at, trust={e.robot: e for e in msg.entries}))
        self.gate.query_at = None
        self._feed(self.gate.release())
        actions: list[Action] = []
        for u in decision.give_back:
            actions += _move(self, u, self.assisting.pop(u), now, taking=False)
        if decision.declined:
            self.counters["no_improving_node"] += 1
        decided = self._query_t if self._query_t is not None else now  # a claim is stamped with its query's time
        if decision.assist is None:
            if decision.target is not None and self.coordination == "first":  # a later claimant need not wait
                self.counters["declines"] += 1
                actions.append(_claim(self.stamper, decided, decision.target, 0, declined=True))
            return actions
        u, v = decision.assist
        if self.coordination == "first":
            self.pending_claims[u] = v
            self.counters["claims"] += 1
            self.decisions.append((now, "claim", u, v))
            actions.append(_claim(self.stamper, decided, u, v))
        else:
            actions += _move(self, u, v, now, taking=True)
        return actions

    def on_grant(self, msg: AssistGrant, now: float) -> list[Action]:
        """Act on a granted claim (even one answered after its query period); a refusal changes nothing."""
        u = msg.assisted
        if not msg.granted and u not in self.pending_claims:
            return []  # the answer to a decline, or a refusal after the next query: nothing to undo
        self.pending_claims.pop(u, None)
        if not msg.granted:
            self.counters["refused"] += 1
            self.decisions.append((now, "refused", u, msg.node))
            return []
        self.decisions.append((now, "granted", u, msg.node))
        if u in self.assisting or u == self.robot_id or msg.node in set(self.view().mine()):
            return []
        return _move(self, u, msg.node, now, taking=True)

    def pop_route_changes(self) -> list[RouteChange]:
        """The ``(change, node, decision time)`` changes to my route queued since the last call."""
        changes, self._route_changes = self._route_changes, []
        return changes


def hear_copy(m: LocalMonitor | None, msg: VisitReport, now: float, *, idle_only: bool = True) -> bool:
    """``m.on_visit(msg, now)``; with ``idle_only``, only if no check of ``m`` waits or is due at ``now`` (then the
    gate's ``ready`` and ``expire_query`` would return nothing and change nothing: ``robot_core.hear_visit``'s fast
    path, and a driver's that delivers a visit's seven copies at once, in this one call). True if done (False: ``m``
    is None, the report is m's own, or a check waits or is due)."""
    if m is None or (sender := msg.sender) == m.robot_id:
        return False
    gate = m.gate
    if idle_only and not (gate.waiting is None and ((check := gate.clock.next_check) is None or check > now)):
        return False
    if not m._dedup.first_time(sender, msg.seq):
        m.counters["visit_duplicates"] += 1
        return True
    t = float(msg.t if msg.t <= now else now)
    if not gate.heard(msg, t):  # counted in visits_heard; else held back
        m._take(sender, msg.node, t)
    return True


def _move(m: LocalMonitor, u: str, v: int, now: float, *, taking: bool) -> list[Action]:
    """Monitor ``m`` takes node ``v`` from ``u`` (``taking``) or gives it back: its route change and the two messages."""
    me = m.robot_id
    if taking:
        m.assisting[u] = v
    m.ownership.overrides[v] = me if taking else u
    # stamped with the decision (query) time: both robots apply the move at that time + the apply delay
    decided = m._query_t if m._query_t is not None and m._query_t <= now else now
    m._route_changes.append(RouteChange("add" if taking else "remove", v, decided))
    m.decisions.append((now, "assist" if taking else "return", u, v))
    giver, taker, reason = (u, me, "local") if taking else (me, u, "return")
    task = m.stamper.make(ReassignTask, t=decided, node=v, from_robot=giver, to_robot=taker, reason=reason)
    note = m.stamper.make(AssistingNeighbour, t=decided, assisted=u, node=v, active=taking)
    return [
        m.reliable.track(Send("task", task, to=u), now, deadline=decided + m._apply_delay),
        m.reliable.track(Send("assist", note, to=AUTHORITY), now),
    ]


def _step_input(m: LocalMonitor, at: float, *, observe: bool = False,
                trust: dict[str, TrustEntry] | None = None) -> StepInput:
    """What monitor ``m`` knows, as the input of one :func:`local_step` at ``at`` (StepInput's fields in order: its
    keyword __new__, a Python call that maps 13 arguments, was half the cost; tests/test_local_step.py checks it)."""
    return tuple.__new__(StepInput, (
        m.view(), tuple(m.neighbours), m.tracker, at, m.node_window, m.costs, observe, trust, dict(m.assisting),
        frozenset(m.pending_claims), m.scenario.local.node_choice, m.initial_nodes, m.robot_id in m.scenario.robots.liars,
    ))


def _claim(stamper: Stamper, at: float, u: str, node: int, *, declined: bool = False) -> Ask:
    """The assist claim (or decline) for ``u`` that follows the query stamped ``at``."""
    return Ask("assist", stamper.make(AssistClaim, t=at, assisted=u, node=node, declined=declined))


def one_message(stamper: Stamper, now: float, observations: Sequence[Any]) -> TrustObservation | None:
    """A check's observations as one TrustObservation: the first, the others in ``more`` (None without any)."""
    if not observations:
        return None
    first, *rest = observations
    return stamper.make(TrustObservation, t=now, subject=first.owner, positive=first.positive, weight=first.weight,
                        dimension="refresh", more=[Observed(o.owner, o.positive, o.weight) for o in rest])
