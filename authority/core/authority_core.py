"""The trust authority's pure core: a thin dispatcher over the components of ``authority/core/``.

Implements :class:`common.wire.contract.Core` for node id ``"authority"``; the shells (``authority/process.py``,
``deploy/inprocess.py``) feed it messages and timer calls with the sim time ``now`` and carry out the
actions it returns. It never reads a clock, never does I/O. What each strategy switches on comes from
its :class:`~trustpatrol.common.model.strategy.StrategyPolicy`.

The components, each with the protocol choices it implements in its docstring:

* ``announcer.RunAnnouncer``: RunStart and its resend timer;
* ``intake.TrustIntake``: reliable visits, trust observations and assisting notices (acks, de-duplication,
  refresh tracker, ledger);
* ``tasks.TaskBoard``: the owner table, the task messages that change it, the released assistors;
* ``central_step.central_step``: the central monitor's period (Fig. 2), on each window closed by
  ``windows.PeriodWindows`` from the robots' watermarks (``common/model/watermarks.py``);
* ``robot_loss.RobotFailures``: robots found dead and the fail-over of their nodes (``failover.py``);
* ``ask_order.AskDesk``: trust queries and assist claims (``asks``), in event time where local monitors ask;
* ``records``: the run's rows and its summary.

The dispatcher's own choices: a sender that is not a team robot is refused (no Ack, so a robot retries
a message it may have sent under a wrong name; the authority's own echoes are counted apart). Period k
(k = 1, 2, ... while k * P <= ``duration_s``) closes once every live robot's watermark has passed k * P,
or at k * P + ``timing.central_lateness_s`` (``windows.py``): trust rows, the team's M_k^R and the
Assignment broadcast every period, the central monitor (where the policy observes) from period
``monitor.first_observed_period`` (``startup_grace_periods`` + 1) on; it acts on its decisions only where
the policy acts. A period's statistics are evaluated at k * P and its messages are stamped k * P, whenever
it closes. A message closes a window only after the timer has found it waiting at its end, so that, at
one instant, the messages due then all arrive before a period closes (as the in-process driver orders them).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from typing import TYPE_CHECKING, Any, Final

from trustpatrol.authority.core.announcer import RunAnnouncer
from trustpatrol.authority.core.ask_order import AskDesk
from trustpatrol.authority.core.asks import TrustReporter
from trustpatrol.authority.core.central_monitor import ReassignPlan
from trustpatrol.authority.core.adaptive_step import AdaptiveMonitor, ScheduledPlan
from trustpatrol.authority.core.central_step import Decision, central_step, judge_trusted
from trustpatrol.authority.core.events import AuthorityError, RobotBack, RobotLost
from trustpatrol.authority.core.intake import TrustIntake
from trustpatrol.authority.core.joins import Joins
from trustpatrol.authority.core.records import RunRecords, SummaryState, TeamRow, build_summary, counter_section
from trustpatrol.authority.core.robot_loss import RobotFailures
from trustpatrol.authority.core.tasks import TaskBoard
from trustpatrol.authority.core.threshold import ThresholdReport, ThresholdTrust
from trustpatrol.authority.core.windows import Closed, PeriodWindows
from trustpatrol.common.model.refresh import RefreshTracker
from trustpatrol.common.model.strategy import policy_for, poor_performers
from trustpatrol.common.model.trust import TrustParams
from trustpatrol.common.model.trust_ledger import TrustLedger
from trustpatrol.common.model.watermarks import Watermarks
from trustpatrol.common.model.world import World
from trustpatrol.common.wire.contract import Action, Stamper, earliest
from trustpatrol.common.wire.messages import (
    Ack, AssistClaim, AssistingNeighbour, Heartbeat, JoinRequest, ReassignTask, ReturnAllTasks, RunStart,
    TrustObservation, TrustQuery, VisitReport,
)
from trustpatrol.common.wire.reliable import Deduplicator, ReliableSender, RetryPolicy

if TYPE_CHECKING:
    from trustpatrol.common.model.config import Scenario
    from trustpatrol.common.model.graph import PatrolGraph
    from trustpatrol.common.model.partition import Partition

logger = logging.getLogger(__name__)

__all__ = ["AUTHORITY_ID", "AuthorityError", "AuthorityCore", "RobotBack", "RobotLost"]

AUTHORITY_ID: Final = "authority"
_WHERE: Final = "authority/core/authority_core.py"


class AuthorityCore:
    """The trust authority (see the module docstring)."""

    def __init__(self, graph: PatrolGraph, partition: Partition, scenario: Scenario, *, strategy: str | None = None,
                 retry: RetryPolicy | None = None, future_tolerance_s: float = 5.0, world: World | None = None) -> None:
        """Set up the ledger, the tracker and the owner table from the initial partition.

        Args:
            graph: the patrol graph.
            partition: the initial partition (disjoint blocks; a cyclic partition is refused).
            scenario: the run's configuration.
            strategy: overrides ``scenario.strategy``.
            retry: retransmission policy of the authority's reliable messages.
            future_tolerance_s: visits stamped further than this ahead of ``now`` are refused (not acked).
            world: the run's world (P is taken from it); derived from graph, partition and scenario if None.

        Raises:
            AuthorityError: an unknown strategy, a cyclic partition, a block node not in the graph, or a
                patrol period P that is not finite and > 0.
        """
        try:
            self.policy = policy_for(strategy) if strategy else scenario.policy
        except ValueError as err:
            raise AuthorityError(f"{_WHERE}: {err}") from None
        if partition.strategy == "cyclic":
            raise AuthorityError(f"{_WHERE}: partition: a cyclic partition has no node owners; use room or chain")
        self._nodes = frozenset(graph.nodes)
        for robot, block in partition.blocks.items():
            unknown = sorted(set(block) - self._nodes)
            if unknown:
                raise AuthorityError(f"{_WHERE}: partition.blocks[{robot!r}]: nodes {unknown} are not in the graph")
        self.world = world if world is not None else World.of(graph, partition, scenario)
        self.period = self.world.period
        if not self.period > 0.0 or not math.isfinite(self.period):
            raise AuthorityError(f"{_WHERE}: patrol period P = {self.period!r}: every block has at most one node")
        self.graph, self.scenario, self.strategy = graph, scenario, self.policy.name
        self.robots: list[str] = partition.robots()
        self._team = frozenset(self.robots)
        mon, t = scenario.monitor, scenario.trust
        self.speed = scenario.robots.speed
        self.poor = poor_performers(scenario.robots.poor, self.policy)
        self.tracker = RefreshTracker(graph.nodes, 0.0, window_visits=mon.window_visits)
        self.ledger = TrustLedger(self.robots, TrustParams(
            eps=t.eps, theta_tau=t.theta_tau, theta_gamma=t.theta_gamma, recover_tau=t.recover_tau))
        self.threshold = ThresholdTrust(self.robots, ddof=mon.sigma_ddof) if self.policy.judge == "threshold" else None
        self.dedup = Deduplicator()
        self.sender = ReliableSender(policy=retry or RetryPolicy())
        self.stamper = Stamper(AUTHORITY_ID)
        self.records = RunRecords(t0=0.0)
        self.rejected: Counter[str] = Counter()
        self.counters: Counter[str] = Counter()
        self.ignored: Counter[str] = Counter()
        self.plans: list[ReassignPlan] = []
        self.threshold_reports: list[ThresholdReport] = []
        self.windows = PeriodWindows(self.period, scenario.duration_s, scenario.timing.central_lateness_s,
                                     counters=self.counters)
        self.marks = Watermarks(self.robots, ordered=True)
        self.announcer = RunAnnouncer(self.robots, self.stamper, self.counters,
                                      duration_s=scenario.duration_s, strategy=self.strategy)
        self.tasks = TaskBoard(
            partition.blocks, team=self._team, nodes=self._nodes, tracker=self.tracker, ledger=self.ledger,
            records=self.records, sender=self.sender, stamper=self.stamper, dedup=self.dedup,
            counters=self.counters, rejected=self.rejected, apply_delay=scenario.robots.task_apply_delay_s)
        self.failures = RobotFailures(
            self.robots, graph, self.policy, duration_s=scenario.duration_s, speed=self.speed, tasks=self.tasks,
            announcer=self.announcer, tracker=self.tracker, ledger=self.ledger, sender=self.sender,
            trusted=lambda: judge_trusted(self.ledger, self.threshold), latest=lambda: self.intake.latest,
            counters=self.counters, rejected=self.rejected)
        self.intake = TrustIntake(
            team=self._team, nodes=self._nodes, tracker=self.tracker, ledger=self.ledger, records=self.records,
            policy=self.policy, reporter_weighting=scenario.local.reporter_weighting, failed=self.failures.failed,
            stamper=self.stamper, dedup=self.dedup, counters=self.counters, rejected=self.rejected,
            future_tolerance_s=future_tolerance_s, windows=self.windows, marks=self.marks)
        self.reporters = self.intake.reporters
        self.adaptive = AdaptiveMonitor(self.world, scenario, self.ledger, self.tasks, self.tracker, self.records,
                                        self.counters, self.intake) if self.policy.judge == "legs" else None
        self.scheduled = ScheduledPlan(self.world, scenario, self.tasks, self.records, self.intake)  # later, or a tour
        self.reporter = TrustReporter(self.robots, self.records, self.stamper)  # the dashboard's trust_report
        self.desk = AskDesk(self.world, scenario, event_time=self.policy.local_monitor, ledger=self.ledger,
                            owners=self.tasks.table, nodes=self._nodes, live=self.active_robots, stamper=self.stamper,
                            counters=self.counters, rejected=self.rejected)
        self.joins: Joins | None = None  # the join ask (``Joins.open`` sets it once the run id is known)
        self.failed, self.failovers = self.failures.failed, self.failures.failovers  # robot -> time found dead; plans

    # ------------------------------------------------------------------------------ state
    @property
    def node_id(self) -> str:
        return AUTHORITY_ID

    @property
    def version(self) -> int:
        """The owner table's version (grows on every move)."""
        return self.tasks.table.version

    def owners(self) -> dict[int, str]:
        """The current owner table, node -> robot (a copy)."""
        return self.tasks.table.as_dict()

    def nodes_of(self, robot: str) -> list[int]:
        """The nodes ``robot`` owns now, sorted."""
        return self.tasks.table.nodes_of(robot)

    def original_nodes(self, robot: str) -> tuple[int, ...]:
        """The nodes of ``robot`` in the initial partition, sorted."""
        return self.tasks.table.original[robot]

    def active_robots(self) -> tuple[str, ...]:
        """The team without the robots found dead, in team order."""
        return self.failures.active()

    def next_deadline(self) -> float | None:
        windows, sender = self.windows.next_deadline(), self.sender.next_deadline()
        return earliest(earliest(earliest(windows, sender), self.announcer.next_deadline()), self.desk.next_deadline())

    # ------------------------------------------------------------------------------ run start
    def announce(self, run_id: str, epoch_wall: float, time_scale: float, now: float = 0.0) -> list[Action]:
        """The RunStart broadcast (stamped t = 0), sent again on the timer until every robot acknowledged it.

        Args:
            run_id: the run's id.
            epoch_wall: the wall time of sim time 0.
            time_scale: sim seconds per wall second (the resend interval is 0.2 wall s of it).
            now: the sim time of the announcement (negative when it precedes the epoch).
        """
        return [self.announcer.announce(run_id, epoch_wall, time_scale, now), *self.scheduled.start(0.0)]

    @property
    def run_start(self) -> RunStart | None:
        """The announced RunStart (None before ``announce``)."""
        return self.announcer.run_start

    def awaiting_start(self) -> set[str]:
        """Robots that have not acknowledged RunStart yet."""
        return self.announcer.awaiting()

    # ------------------------------------------------------------------------------ inputs
    def on_message(self, msg: Any, now: float) -> list[Action]:
        kind = type(msg)  # compared by identity: a class pattern costs ~1 us per msgspec type tried
        if kind is RobotLost:
            return self.on_robot_lost(msg.robot, now)
        if kind is RobotBack:
            return self.on_robot_back(msg.robot, now)
        sender = getattr(msg, "sender", None)
        if sender == AUTHORITY_ID:
            self.counters["own_echo"] += 1
            return []
        if sender not in self._team:
            self.rejected["unknown_sender"] += 1
            return []
        if kind is Ack:
            of_sender, seq = msg.of_sender, msg.of_seq
            if of_sender == AUTHORITY_ID and self.announcer.acknowledged(sender, seq):  # RunStart's, stamped
                if self.adaptive is not None: self.adaptive.legs.started(sender, msg.t)  # when the robot started
            elif of_sender == AUTHORITY_ID and not self.sender.acknowledge(sender, seq, now):
                self.counters["stale_acks"] += 1
            return []
        if kind is VisitReport or kind is Heartbeat:  # a watermark may close the window the timer found waiting
            actions = self.intake.on_watermarked(msg, now) + (self._close_windows(now) if self.windows.waiting else [])
            return actions + (self.adaptive.on_alarm(max(msg.t, self.windows.closed), self.active_robots(), now)
                              if self.adaptive else [])  # an alarm is stamped with its visit's time
        if kind is TrustObservation:  # a check's observations: a query waiting for them may be answered
            return self.intake.on_report(msg, now) + self.desk.observed(sender, msg.t, now)
        if kind is AssistingNeighbour:
            return self.intake.on_report(msg, now)
        if kind is ReassignTask or kind is ReturnAllTasks:
            return self.tasks.on_heard(msg, now)
        self.ignored[type(msg).__name__] += 1
        return []

    def on_ask(self, target: str, msg: Any, now: float) -> tuple[Any | None, list[Action]]:
        """Answer a request: trust -> TrustAnswer, assist -> AssistGrant (either may be ``DEFERRED``: ``ask_order.py``),
        join -> Welcome (after ``Joins.open``)."""
        match target, msg:
            case "join", JoinRequest() if self.joins is not None: return self.joins.answer(msg, now), []
            case ("trust", TrustQuery()) | ("assist", AssistClaim()): return self.desk.ask(target, msg, now)  # type: ignore[return-value]
        self.rejected["wrong_ask"] += 1
        return None, []

    def on_robot_lost(self, robot: str, now: float) -> list[Action]:
        """``robot``'s process died during the run (``robot_loss.RobotFailures.lost``)."""
        return self.failures.lost(robot, now)

    def on_robot_back(self, robot: str, now: float) -> list[Action]:
        """A robot declared failed is alive again (``robot_loss.RobotFailures.back``)."""
        return self.failures.back(robot, now)

    # ------------------------------------------------------------------------------ timer
    def on_timer(self, now: float) -> list[Action]:
        actions = self._close_windows(now)
        actions.extend([*self.sender.due(now), *self.announcer.due(now), *self.desk.due(now)])
        return actions

    def _close_windows(self, now: float) -> list[Action]:  # each closed period, then the next one's held visits
        live, actions = self.active_robots(), []
        for closed in self.windows.due(now, lambda end: self.marks.passed(end, live)):
            actions.extend(self._period(closed, now))
            self.intake.release(self.windows.end_of(closed.k + 1))
        return actions

    def _period(self, closed: Closed, sent: float) -> list[Action]:
        """Period ``closed.k``: evaluated, recorded and stamped at its end; sent (and resent from) ``sent``."""
        actions: list[Action] = []
        now = at = closed.end
        actions.extend(self.scheduled.due(at, now, sent))
        if self.adaptive is not None:  # the leg test needs no start-up grace: see leg_evidence.py
            actions.extend(self.adaptive.period(at, now, self.active_robots(), sent))
        elif self.policy.central_observes and closed.k >= self.scenario.monitor.first_observed_period:
            step = central_step(
                self.tracker, self.ledger, self.tasks.table, self.policy, at, world=self.world,
                monitor=self.scenario.monitor, speed=self.speed, live=self.active_robots(),
                excused=self.tasks.excused(), threshold=self.threshold,
            )
            self.records.add_monitor(step.report.judgements, now)
            if step.threshold is not None:
                self.threshold_reports.append(step.threshold)
            for decision in step.decisions:
                if decision.transition is not None:
                    self.records.add_transition(decision.transition, now)
                else:
                    self.counters["replans"] += 1
                actions.extend(self._carry_out(decision, now, sent))
        team_max = self.tracker.team_running_max(at)
        self.records.team.append(TeamRow(now, team_max))
        self.records.add_trust(self.ledger.snapshots(), now)
        actions.append(self.tasks.assignment(now))
        actions.extend(self.reporter.report(now, self.ledger, self.tasks.table, team_max))
        return actions

    def _carry_out(self, decision: Decision, now: float, sent: float) -> list[Action]:
        """Fig. 2 lines 15 and 18: the messages and moves of one decision."""
        if decision.return_all and decision.transition is not None:
            return self.tasks.return_all(decision.transition.robot, now, sent)
        plan = decision.reassign
        if plan is None:
            return []
        self.plans.append(plan)
        self.counters[f"reassign_{plan.reason.replace(' ', '_')}"] += 1
        if plan.choice is None:
            logger.info("%s untrusted, no reassignment (%s)", plan.robot, plan.reason)
        return self.tasks.reassign(plan, now, sent)

    # ------------------------------------------------------------------------------ summary
    def summary(self, now: float) -> dict[str, Any]:
        """The run's results as plain JSON-ready values (see ``records.build_summary``)."""
        counters = counter_section(rejected=self.rejected, ignored=self.ignored, counters=self.counters,
                                   dedup=self.dedup, sender=self.sender)
        state = SummaryState(strategy=self.strategy, period=self.period, robots=self.robots, tracker=self.tracker,
                             ledger=self.ledger, owners=self.tasks.table, poor=self.poor, failed=self.failed,
                             counters=counters)
        return build_summary(self.records, state, max(now, self.intake.latest))



def take_visit(core: AuthorityCore, msg: VisitReport, now: float) -> list[Action] | None:
    """``core.on_message(msg, now)`` of a VisitReport, for a driver that applies Acks at once: None when all it would
    send is a plain Ack of ``msg`` (no hole) and its ``next_deadline()`` stays as it was (no window waits for
    watermarks). The Ack's seq is then taken but nothing built: the driver acknowledges ``msg`` to its sender itself.
    """
    if core.windows.waiting or msg.sender not in core._team:  # not a team robot's: on_message counts it
        return core.on_message(msg, now)
    seq = core.stamper.take()  # the Ack's, taken first as on_report does
    hole = core.intake.take(msg, now)
    more = core.adaptive.on_alarm(max(msg.t, core.windows.closed), core.active_robots(), now) if core.adaptive else []
    if hole == 0 and not more:
        return None
    return ([] if hole is None else [core.intake.ack(seq, msg, now, hole)]) + more
