"""The trust authority's pure core: trust ledger, central monitor (Fig. 2), owner table and run records.

Implements :class:`common.wire.contract.Core` for node id ``"authority"``; the shells (``authority/process.py``,
``deploy/inprocess.py``) feed it messages and timer calls with the sim time ``now`` and carry out the
actions it returns. It never reads a clock, never does I/O.

Choices where the brief and the paper are silent (each is also noted where it is implemented):

* Reliable input (VisitReport, TrustObservation, AssistingNeighbour) is acknowledged on every copy, also
  when it is rejected for its content (an unknown node, say): a retry could not succeed, so it is counted
  once and not retried. Two exceptions get no acknowledgement, so that the robot retries: a sender that is
  not a team robot, and a visit more than ``future_tolerance_s`` ahead of ``now`` (a clock out of step).
* Task messages (ReassignTask, ReturnAllTasks) are heard, not received: the receiver robot acknowledges
  them. They are de-duplicated by (sender, seq) and mirrored into the owner table in every strategy. A
  robot handing nodes back to the robot it assisted (ReturnAllTasks from it, or ReassignTask to that robot)
  stops being its assistor once it holds none of that robot's original nodes.
* Trust observations from robots are applied only under the ``local`` strategy (counted and ignored
  otherwise); a robot cannot observe itself.
* The period tick runs at k * P (k = 1, 2, ...) up to ``duration_s``: trust rows, the team's M_k^R and the
  Assignment broadcast every tick, the central monitor (every strategy but local) from tick ``startup_grace_periods``
  on; only ``central`` acts on its transitions. Under ``threshold`` the rule of ``authority/core/threshold.py``
  (reference [10]) decides the transitions instead and the authority acts on them exactly as under central.
  A late timer call runs one tick at ``now`` and counts the ticks it skipped. Statistics are evaluated at ``max(now, latest accepted visit)``.
* Assist claims: "first" grants iff no other robot assists the claimed robot (a repeated claim by the holder
  is granted again); "none" always grants. Either way a granted claimant becomes an assistor at once.
  Trust queries are answered for any sender; assist claims only for team robots.
* A robot whose process dies (the shell feeds ``RobotLost`` when its liveliness token disappears) is marked
  failed, no longer judged nor a reference for thresholds, and messages outstanding to it are cancelled. Under
  central, threshold and local its current nodes are re-partitioned at once among the live robots, minimising
  the team's expected max refresh (``authority/core/failover.py``); each receiver gets ReassignTask(reason
  "failed") and becomes an assistor of the dead robot (excused, as the paper excuses assistors). Local does the
  same as central: Fig. 3 moves one node per assistor and gives it back when the owner is trusted again, which
  never covers all of a dead robot's nodes; only the authority sees every token and holds the owner table.
  Naive and all-perform patrol the initial partition by definition: nothing moves, the nodes' gaps grow.
* A former assistor stays excused from negative observations (like an assistor) until its statistics hold
  no refresh interval that began before its release: every one of its window samples and every open gap of
  its current nodes must start after the release. Otherwise the k-visit window keeps the longer refresh of
  its assisting time for up to k visits, and the helper would be condemned for having helped.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from trustpatrol.authority.core.central_monitor import (
    PeriodReport, ReassignPlan, estimate_speed, observe_period, plan_reassignment, still_tainted,
)
from trustpatrol.authority.core.failover import FailoverPlan, failover_helpers, plan_failover
from trustpatrol.authority.core.records import (
    MonitorRow, ReassignmentRow, RunRecords, TeamRow, TransitionRow, TrustRow, build_summary,
)
from trustpatrol.authority.core.reputation import ReporterCredibility
from trustpatrol.authority.core.threshold import ThresholdReport, ThresholdTrust
from trustpatrol.common.model.config import STRATEGIES
from trustpatrol.common.wire.messages import (
    Ack, AssistClaim, AssistGrant, Assignment, AssistingNeighbour, ReassignTask, ReturnAllTasks, RunStart,
    TrustAnswer, TrustEntry, TrustObservation, TrustQuery, VisitReport,
)
from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.wire.contract import Action, Send, Stamper
from trustpatrol.common.model.refresh import RefreshTracker
from trustpatrol.common.model.route import plan_route
from trustpatrol.common.wire.reliable import Deduplicator, ReliableSender, RetryPolicy
from trustpatrol.common.model.trust import Transition, TrustError, TrustLedger, TrustParams

if TYPE_CHECKING:
    from trustpatrol.common.model.config import Scenario
    from trustpatrol.common.model.graph import PatrolGraph
    from trustpatrol.common.model.partition import Partition

logger = logging.getLogger(__name__)

__all__ = ["AUTHORITY_ID", "ACTING_STRATEGIES", "AuthorityError", "AuthorityCore", "RobotBack", "RobotLost", "poor_performers"]

AUTHORITY_ID = "authority"
#: Strategies in which the central monitor reassigns tasks (in the others it only observes).
ACTING_STRATEGIES = frozenset({"central", "threshold"})
_RELIABLE = (VisitReport, TrustObservation, AssistingNeighbour)
_WHERE = "authority/core/authority_core.py"
#: Strategies in which a failed robot's nodes are re-partitioned among the live robots (naive and all-perform
#: patrol the initial partition by definition: the failed robot's nodes stay uncovered).
FAILOVER_STRATEGIES = ACTING_STRATEGIES | {"local"}


@dataclass(frozen=True, slots=True)
class RobotLost:
    """Not a wire message: the shell saw ``robot``'s liveliness token disappear (fed via ``on_message``)."""

    robot: str


@dataclass(frozen=True, slots=True)
class RobotBack:
    """Not a wire message: the liveliness token of a robot declared failed came back (fed via ``on_message``)."""

    robot: str


class AuthorityError(ValueError):
    """A graph, partition or scenario the authority cannot work with."""


def poor_performers(scenario: Scenario, strategy: str) -> frozenset[str]:
    """The robots that perform poorly in this run: ``robots.poor``, none under ``all-perform``."""
    return frozenset() if strategy == "all-perform" else frozenset(scenario.robots.poor)


class AuthorityCore:
    """The trust authority (see the module docstring for the protocol choices)."""

    def __init__(
        self,
        graph: PatrolGraph,
        partition: Partition,
        scenario: Scenario,
        *,
        strategy: str | None = None,
        retry: RetryPolicy | None = None,
        future_tolerance_s: float = 5.0,
    ) -> None:
        """Set up the ledger, the tracker and the owner table from the initial partition.

        Args:
            graph: the patrol graph.
            partition: the initial partition (disjoint blocks; a cyclic partition is refused).
            scenario: the run's configuration.
            strategy: overrides ``scenario.strategy``.
            retry: retransmission policy of the authority's reliable messages.
            future_tolerance_s: visits stamped further than this ahead of ``now`` are refused (not acked).

        Raises:
            AuthorityError: a cyclic partition, a block node not in the graph, or a zero patrol period.
        """
        self.graph = graph
        self.scenario = scenario
        self.strategy = strategy or scenario.strategy
        if self.strategy not in STRATEGIES:
            raise AuthorityError(f"{_WHERE}: strategy: {self.strategy!r} is not one of {', '.join(STRATEGIES)}")
        if partition.strategy == "cyclic":
            raise AuthorityError(f"{_WHERE}: partition: a cyclic partition has no node owners; use room or chain")
        self.robots: list[str] = partition.robots()
        self._team = frozenset(self.robots)
        self._nodes = frozenset(graph.nodes)
        mon = scenario.monitor
        self.tracker = RefreshTracker(graph.nodes, 0.0, window_visits=mon.window_visits)
        self._owners: dict[int, str] = {}
        self._original: dict[str, tuple[int, ...]] = {}
        for robot, block in partition.blocks.items():
            unknown = sorted(set(block) - self._nodes)
            if unknown:
                raise AuthorityError(f"{_WHERE}: partition.blocks[{robot!r}]: nodes {unknown} are not in the graph")
            self._original[robot] = tuple(sorted(block))
            for node in block:
                self._owners[node] = robot
                self.tracker.assign(node, robot)
        t = scenario.trust
        params = TrustParams(eps=t.eps, theta_tau=t.theta_tau, theta_gamma=t.theta_gamma, recover_tau=t.recover_tau)
        self.ledger = TrustLedger(self.robots, params)
        self.reporters = ReporterCredibility()  # used iff local.reporter_weighting
        self.speed = scenario.robots.speed
        expected = partition.expected_max_refresh(graph, {r: self.speed for r in self.robots})
        self.period = expected * mon.patrol_period_factor
        if not self.period > 0.0 or not math.isfinite(self.period):
            raise AuthorityError(f"{_WHERE}: patrol period P = {self.period!r}: every block has at most one node")
        self.poor = poor_performers(scenario, self.strategy)
        # strategy "threshold": the baseline of reference [10] decides membership (authority/core/threshold.py);
        # the beta model still observes (monitor.csv, trust.csv) but its transitions are neither noted nor acted on
        self.threshold = ThresholdTrust(self.robots, ddof=mon.sigma_ddof) if self.strategy == "threshold" else None
        self.future_tolerance_s = future_tolerance_s
        self.dedup = Deduplicator()
        self.sender = ReliableSender(policy=retry or RetryPolicy())
        self.stamper = Stamper(AUTHORITY_ID)
        self.version = 0
        self.records = RunRecords(t0=0.0)
        self.plans: list[ReassignPlan] = []
        self.threshold_reports: list[ThresholdReport] = []
        self.rejected: Counter[str] = Counter()
        self.counters: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        self._latest = 0.0
        self._tick = 1
        self._next_tick: float | None = self.period if self.period <= scenario.duration_s else None
        self._released: dict[str, float] = {}  # former assistor -> time of its last release
        self._start: RunStart | None = None
        self._awaiting: set[str] = set()
        self.failed: dict[str, float] = {}  # robot -> sim time its process was found dead
        self.failovers: list[FailoverPlan] = []

    # ------------------------------------------------------------------------------ state
    @property
    def node_id(self) -> str:
        return AUTHORITY_ID

    def owners(self) -> dict[int, str]:
        """The current owner table, node -> robot (a copy)."""
        return dict(self._owners)

    def nodes_of(self, robot: str) -> list[int]:
        """The nodes ``robot`` owns now, sorted."""
        return sorted(n for n, r in self._owners.items() if r == robot)

    def original_nodes(self, robot: str) -> tuple[int, ...]:
        """The nodes of ``robot`` in the initial partition, sorted."""
        return self._original[robot]

    def next_deadline(self) -> float | None:
        times = [t for t in (self._next_tick, self.sender.next_deadline()) if t is not None]
        return min(times, default=None)

    # ------------------------------------------------------------------------------ run start
    def announce(self, run_id: str, epoch_wall: float, time_scale: float) -> list[Action]:
        """The RunStart broadcast (stamped t = 0); every robot must acknowledge it (see ``awaiting_start``)."""
        if self._start is not None:
            raise RuntimeError(f"{_WHERE}: announce: the run {self._start.run_id!r} was already announced")
        self._start = self.stamper.make(
            RunStart, t=0.0, run_id=run_id, epoch_wall=epoch_wall, time_scale=time_scale,
            duration_s=self.scenario.duration_s, strategy=self.strategy,
        )
        self._awaiting = set(self.robots)
        return [Send("control", self._start)]

    @property
    def run_start(self) -> RunStart | None:
        """The announced RunStart (None before ``announce``)."""
        return self._start

    def awaiting_start(self) -> set[str]:
        """Robots that have not acknowledged RunStart yet."""
        return set(self._awaiting)

    def resend_start(self) -> list[Action]:
        """The same RunStart again (nothing if it was not announced or everyone acknowledged it)."""
        if self._start is None or not self._awaiting:
            return []
        self.counters["start_resends"] += 1
        return [Send("control", self._start)]

    # ------------------------------------------------------------------------------ messages
    def on_message(self, msg: Any, now: float) -> list[Action]:
        if isinstance(msg, RobotLost):
            return self.on_robot_lost(msg.robot, now)
        if isinstance(msg, RobotBack):
            return self.on_robot_back(msg.robot, now)
        sender = getattr(msg, "sender", None)
        if sender == AUTHORITY_ID:
            self.counters["own_echo"] += 1
            return []
        if sender not in self._team:
            self.rejected["unknown_sender"] += 1
            return []
        if isinstance(msg, Ack):
            if msg.of_sender == AUTHORITY_ID:
                if self._start is not None and msg.of_seq == self._start.seq:
                    self._awaiting.discard(sender)  # RunStart is re-sent by the shell, not by the sender
                elif not self.sender.acknowledge(sender, msg.of_seq):
                    self.counters["stale_acks"] += 1
            return []
        if isinstance(msg, _RELIABLE):
            return self._on_reliable(msg, now)
        if isinstance(msg, (ReassignTask, ReturnAllTasks)):
            return self._on_task(msg, now)
        self.ignored[type(msg).__name__] += 1
        return []

    def _on_reliable(self, msg: Any, now: float) -> list[Action]:
        ack = Send("ack", self.stamper.make(Ack, t=now, of_sender=msg.sender, of_seq=msg.seq), to=msg.sender)
        if self.dedup.seen(msg.sender, msg.seq):
            self.dedup.first_time(msg.sender, msg.seq)  # counts the duplicate
            return [ack]
        if isinstance(msg, VisitReport) and msg.t > now + self.future_tolerance_s:
            self.rejected["future_visit"] += 1  # not acknowledged: the robot sends it again later
            return []
        self.dedup.first_time(msg.sender, msg.seq)
        if isinstance(msg, VisitReport):
            self._on_visit(msg)
            return [ack]
        if isinstance(msg, TrustObservation):
            self._on_observation(msg, now)
            return [ack]
        self._on_assisting(msg)
        return [ack]

    def _on_visit(self, msg: VisitReport) -> None:
        if msg.node not in self._nodes:
            self.rejected["unknown_node"] += 1
            return
        if not (math.isfinite(msg.t) and msg.t >= 0.0):
            self.rejected["bad_time"] += 1
            return
        if msg.t < self.tracker.last_visit(msg.node):
            self.counters["late_visits"] += 1  # inserted in time order by the tracker (common/refresh.py)
        self.tracker.record_visit(msg.node, msg.sender, msg.t)
        self.records.add_visit(msg.t, msg.sender, msg.node)
        self._latest = max(self._latest, msg.t)

    def _on_observation(self, msg: TrustObservation, now: float) -> None:
        self.counters["observations_received"] += 1  # once per (sender, seq): duplicates never get here
        if self.strategy != "local":
            self.counters["observations_ignored_strategy"] += 1
            return
        if msg.subject not in self._team:
            self.rejected["unknown_robot"] += 1
            return
        if msg.subject == msg.sender:
            self.rejected["self_observation"] += 1
            return
        if msg.subject in self.failed:
            self.counters["observations_of_failed_ignored"] += 1  # a dead robot is not judged
            return
        if not msg.positive and msg.subject in self.ledger.assistors():
            self.counters["assistor_negatives_ignored"] += 1  # paper: allow for an assistor's decreased performance
            return
        try:
            weight = msg.weight
            if self.scenario.local.reporter_weighting:  # trust-weighted reputation, authority/core/reputation.py
                weight *= self._weigh_reporter(msg)
            change = self.ledger.observe(
                msg.subject, msg.positive, weight=weight, observer=msg.sender, dimension=msg.dimension
            )
        except TrustError:
            self.rejected["bad_observation"] += 1
            return
        if change is not None:
            self._note_transition(change, now, trust_row=True)

    def _weigh_reporter(self, msg: TrustObservation) -> float:
        """The reporter's credibility before this report, then its report judged against the others'."""
        tau = lambda robot: self.ledger.record(robot).tau  # noqa: E731
        weight = self.reporters.credibility(msg.sender, tau(msg.sender))
        subject = self.ledger.record(msg.subject)
        self.reporters.judge(msg.sender, msg.positive, subject.observers(),
                             lambda o: subject.counts(observer=o, dimension=msg.dimension), tau)
        return weight

    def _on_assisting(self, msg: AssistingNeighbour) -> None:
        if msg.assisted not in self._team:
            self.rejected["unknown_robot"] += 1
        elif msg.assisted == msg.sender:
            self.rejected["self_assist"] += 1
        elif msg.node not in self._nodes:
            self.rejected["unknown_node"] += 1
        elif msg.active:
            self.ledger.add_assistor(msg.sender, msg.assisted)
        else:
            self.ledger.remove_assistor(msg.sender, msg.assisted)

    def _on_task(self, msg: ReassignTask | ReturnAllTasks, now: float) -> list[Action]:
        if not self.dedup.first_time(msg.sender, msg.seq):
            return []
        if isinstance(msg, ReassignTask):
            if msg.from_robot not in self._team or msg.to_robot not in self._team:
                self.rejected["unknown_robot"] += 1
                return []
            if msg.node not in self._nodes:
                self.rejected["unknown_node"] += 1
                return []
            if self._owners.get(msg.node) != msg.from_robot:
                self.counters["task_owner_mismatch"] += 1
            changed = self._move(msg.node, msg.to_robot, now, msg.reason or "reassigned")
            returned_to = msg.to_robot
        else:
            if msg.robot not in self._team:
                self.rejected["unknown_robot"] += 1
                return []
            if any(v not in self._nodes for v in msg.nodes):
                self.rejected["unknown_node"] += 1
                return []
            changed = False
            for v in msg.nodes:
                changed = self._move(v, msg.robot, now, "returned") or changed
            returned_to = msg.robot
        self._release_returned(msg.sender, returned_to, now)
        return [self._assignment(now)] if changed else []

    def _release_returned(self, sender: str, robot: str, now: float) -> None:
        """After nodes went back to ``robot``: helpers holding none of its original nodes stop assisting it.

        Only the sender is released when it gave the nodes back; every helper when ``robot`` reclaimed them.
        """
        original = self._original[robot]
        helpers = self.ledger.assisted_by(robot) if sender == robot else {sender} & self.ledger.assisted_by(robot)
        for helper in helpers:
            if not any(self._owners.get(v) == helper for v in original):
                self.ledger.remove_assistor(helper, robot)
                self._released[helper] = now

    # ------------------------------------------------------------------------------ asks
    def on_ask(self, target: str, msg: Any, now: float) -> tuple[Any | None, list[Action]]:
        """Answer a request: ``"trust"`` + TrustQuery -> TrustAnswer, ``"assist"`` + AssistClaim -> AssistGrant."""
        if target == "trust" and isinstance(msg, TrustQuery):
            subjects = list(dict.fromkeys(msg.subjects)) if msg.subjects else self.robots
            entries = []
            for robot in subjects:
                if robot in self._team:
                    entries.append(self._entry(robot))
                else:
                    self.rejected["unknown_robot"] += 1
            return self.stamper.make(TrustAnswer, t=now, entries=entries), []
        if target == "assist" and isinstance(msg, AssistClaim):
            return self._on_claim(msg, now), []
        self.rejected["wrong_ask"] += 1
        return None, []

    def _entry(self, robot: str) -> TrustEntry:
        rec = self.ledger.record(robot)
        snap = rec.snapshot()
        return TrustEntry(
            robot=robot, alpha=snap.alpha, beta=snap.beta, tau=snap.tau, gamma=snap.gamma, trusted=snap.trusted,
            assisted_by=sorted(self.ledger.assisted_by(robot), key=robot_sort_key), nodes=self.nodes_of(robot),
        )

    def _on_claim(self, msg: AssistClaim, now: float) -> AssistGrant | None:
        if msg.sender not in self._team:
            self.rejected["unknown_sender"] += 1
            return None

        def grant(granted: bool, holder: str = "") -> AssistGrant:
            return self.stamper.make(
                AssistGrant, t=now, assisted=msg.assisted, node=msg.node, granted=granted, holder=holder
            )

        if msg.assisted not in self._team:
            self.rejected["unknown_robot"] += 1
            return grant(False)
        if msg.assisted == msg.sender:
            self.rejected["self_assist"] += 1
            return grant(False)
        if msg.node not in self._nodes:
            self.rejected["unknown_node"] += 1
            return grant(False)
        others = sorted(self.ledger.assisted_by(msg.assisted) - {msg.sender}, key=robot_sort_key)
        if self.scenario.local.coordination == "first" and others:
            self.counters["assist_refused"] += 1
            return grant(False, others[0])
        self.ledger.add_assistor(msg.sender, msg.assisted)
        self.counters["assist_granted"] += 1
        return grant(True, msg.sender)

    # ------------------------------------------------------------------------------ robot failure
    def active_robots(self) -> list[str]:
        """The team without the robots found dead, in team order."""
        return [r for r in self.robots if r not in self.failed]

    def on_robot_lost(self, robot: str, now: float) -> list[Action]:
        """``robot``'s process died during the run (its liveliness token disappeared).

        It is marked failed (never judged again, observations of it ignored), messages outstanding to it are
        cancelled (counted in ``counters["cancelled_to_failed"]``), it stops assisting anyone, and under
        central, threshold and local its current nodes are re-partitioned among the live robots
        (``authority/core/failover.py``) with one ``ReassignTask(reason="failed")`` to each receiver; each
        receiver becomes an assistor of the dead robot, so its longer refresh is not held against it (paper IV.D).
        Under naive and all-perform nothing moves. Ignored before the run start and from ``duration_s`` on
        (robots leave at the end), and for a robot already failed.
        """
        if robot not in self._team:
            self.rejected["unknown_robot"] += 1
            return []
        if robot in self.failed or self._start is None or now >= self.scenario.duration_s:
            self.counters["lost_ignored"] += 1
            return []
        self.failed[robot] = now
        self.counters["robots_failed"] += 1
        self._awaiting.discard(robot)
        self.counters["cancelled_to_failed"] += self.sender.cancel(robot)
        self.ledger.remove_assistor(robot)
        logger.warning("%s lost at %.1f s", robot, now)
        if self.strategy not in FAILOVER_STRATEGIES or not self.nodes_of(robot):
            return [self._assignment(now)]
        trusted = self.threshold.trusted() if self.threshold is not None else self.ledger.trusted()
        live = self.active_robots()
        helpers = failover_helpers(self.graph, self._owners, robot, live, trusted)
        speeds = {h: self._observed_speed(h, now) for h in helpers}
        plan = plan_failover(self.graph, self._owners, robot, helpers, speeds)
        self.failovers.append(plan)
        actions: list[Action] = []
        for node, helper in plan.moves:
            msg = self.stamper.make(ReassignTask, t=now, node=node, from_robot=robot, to_robot=helper, reason="failed")
            actions.append(self.sender.track(Send("task", msg, to=helper), now))
            self._move(node, helper, now, "failed")
            self.ledger.add_assistor(helper, robot)
        logger.warning("nodes of failed %s reassigned (%s): %s", robot, plan.method, plan.moves)
        actions.append(self._assignment(now))
        return actions

    def on_robot_back(self, robot: str, now: float) -> list[Action]:
        """A robot declared failed is alive again (a partition longer than the lease ended).

        It was never told it had failed, so it kept patrolling its own nodes; it is judged again from now on
        and, where its nodes were handed over, they return to it as on a return to trusted (ReturnAllTasks to
        it and to the holders), so nobody patrols them twice.
        """
        if robot not in self.failed or now >= self.scenario.duration_s:
            self.counters["back_ignored"] += 1
            return []
        del self.failed[robot]
        self.counters["robots_back"] += 1
        logger.warning("%s is back at %.1f s", robot, now)
        actions: list[Action] = []
        if any(self._owners.get(v) != robot for v in self._original[robot]):
            actions.extend(self._return_all(robot, now))
        actions.append(self._assignment(now))
        return actions

    def _observed_speed(self, robot: str, now: float) -> float:
        """The speed ``robot`` shows on its route (``estimate_speed``: length / M_k^r, at most nominal)."""
        length = plan_route(self.graph, self.nodes_of(robot)).length
        return estimate_speed(length, self.tracker.running_max(robot, max(now, self._latest)), self.speed)

    # ------------------------------------------------------------------------------ timer
    def on_timer(self, now: float) -> list[Action]:
        actions: list[Action] = []
        if self._next_tick is not None and now >= self._next_tick:
            actions.extend(self._period(now))
            tick = self._tick + 1
            while tick * self.period <= now:
                tick += 1
            self.counters["missed_periods"] += tick - self._tick - 1
            self._tick = tick
            self._next_tick = tick * self.period if tick * self.period <= self.scenario.duration_s else None
        actions.extend(self.sender.due(now))
        return actions

    def _period(self, now: float) -> list[Action]:
        actions: list[Action] = []
        at = max(now, self._latest)
        mon = self.scenario.monitor
        if self.strategy != "local" and self._tick >= mon.startup_grace_periods:
            report = observe_period(
                self.tracker, self.ledger, at, self.period,
                rho=mon.rho, ddof=mon.sigma_ddof, sigma_floor=mon.sigma_floor, robots=self.active_robots(),
                excused=self._recently_released(),
            )
            for j in report.judgements:
                self.records.monitor.append(MonitorRow(
                    t=now, robot=j.robot, max_refresh_s=j.max_refresh_s, avg_refresh_s=j.avg_refresh_s,
                    theta_m=j.theta_m, theta_a=j.theta_a, observation=j.observation, excused=j.excused,
                    trusted=j.trusted,
                ))
            changes = report.transitions if self.threshold is None else self._threshold_changes(report)
            for change in changes:
                self._note_transition(change, now, trust_row=False)
                if self.strategy in ACTING_STRATEGIES:
                    if change.to_trusted:
                        actions.extend(self._return_all(change.robot, now))
                    else:
                        actions.extend(self._reassign(change.robot, report.judgement(change.robot).max_refresh_s, now))
        self.records.team.append(TeamRow(now, self.tracker.team_running_max(at)))
        for s in self.ledger.snapshots():
            self.records.trust.append(TrustRow(now, s.robot, s.alpha, s.beta, s.tau, s.gamma, s.trusted))
        actions.append(self._assignment(now))
        return actions

    def _reassign(self, robot: str, max_refresh: float, now: float) -> list[Action]:
        trusted = self.ledger.trusted() if self.threshold is None else self.threshold.trusted()
        trusted = frozenset(trusted) - frozenset(self.failed)
        plan = plan_reassignment(self.graph, self._owners, robot, trusted, max_refresh, self.speed)
        self.plans.append(plan)
        self.counters[f"reassign_{plan.reason.replace(' ', '_')}"] += 1
        if plan.choice is None:
            logger.info("%s untrusted, no reassignment (%s)", robot, plan.reason)
            return []
        g, v = plan.choice.helper, plan.choice.node
        msg = self.stamper.make(ReassignTask, t=now, node=v, from_robot=robot, to_robot=g, reason="untrusted")
        sends = [self.sender.track(Send("task", msg, to=receiver), now) for receiver in (robot, g)]
        self._move(v, g, now, "untrusted")
        self.ledger.add_assistor(g, robot)
        logger.info("node %d of untrusted %s reassigned to %s", v, robot, g)
        return list(sends)

    def _return_all(self, robot: str, now: float) -> list[Action]:
        original = self._original[robot]
        holders = sorted({self._owners[v] for v in original if self._owners.get(v) != robot}, key=robot_sort_key)
        msg = self.stamper.make(ReturnAllTasks, t=now, robot=robot, nodes=list(original))
        sends = [self.sender.track(Send("task", msg, to=receiver), now) for receiver in (robot, *holders)]
        for v in original:
            self._move(v, robot, now, "returned")
        for helper in self.ledger.release_assisted(robot):
            self._released[helper] = now
        logger.info("%s trusted again, original nodes returned (from %s)", robot, holders)
        return list(sends)

    # ------------------------------------------------------------------------------ helpers
    def _threshold_changes(self, report: PeriodReport) -> list[Transition]:
        """Strategy threshold: this period's membership changes by the rule, as ledger-style transitions."""
        assert self.threshold is not None
        m = {j.robot: j.max_refresh_s for j in report.judgements}
        rule = self.threshold.update(m, excused=self.ledger.assistors() | self._recently_released())
        self.threshold_reports.append(rule)
        snaps = {s.robot: s for s in self.ledger.snapshots()}
        return [Transition(c.robot, c.to_trusted, snaps[c.robot].tau, snaps[c.robot].gamma) for c in rule.transitions]

    def _recently_released(self) -> frozenset[str]:
        """Former assistors still tainted by their assisting time (the others are forgotten)."""
        for robot, released in list(self._released.items()):
            if not still_tainted(self.tracker, robot, released):
                del self._released[robot]
        return frozenset(self._released)

    def _move(self, node: int, robot: str, now: float, reason: str) -> bool:
        previous = self._owners.get(node)
        if previous == robot:
            return False
        self._owners[node] = robot
        self.tracker.assign(node, robot)
        self.version += 1
        self.records.reassignments.append(ReassignmentRow(now, node, previous or "", robot, reason))
        return True

    def _assignment(self, now: float) -> Send:
        owners = sorted(self._owners.items())
        return Send("assignment", self.stamper.make(Assignment, t=now, owners=owners, version=self.version))

    def _note_transition(self, change: Transition, now: float, *, trust_row: bool) -> None:
        self.records.transitions.append(TransitionRow(now, change.robot, change.to_trusted, change.tau, change.gamma))
        if trust_row:
            s = self.ledger.record(change.robot).snapshot()
            self.records.trust.append(TrustRow(now, s.robot, s.alpha, s.beta, s.tau, s.gamma, s.trusted))

    # ------------------------------------------------------------------------------ summary
    def summary(self, now: float) -> dict[str, Any]:
        """The run's results as plain JSON-ready values (see ``records.build_summary``)."""
        return build_summary(self, max(now, self._latest))
