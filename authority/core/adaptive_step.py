"""The ``adaptive`` strategy's period step: leg-time evidence into the beta model, then a whole re-plan (pure).

Beyond the paper. Every period P (the ticks of Fig. 2's line 2):

1. Judge: each live robot's pending leg evidence (``leg_evidence.py``) is applied to the trust ledger, the
   beta model with its confidence test deciding membership as in Fig. 2. A robot that is *relieved* (the
   re-planner took nodes of its original block from it while it was untrusted) gets no positive
   evidence, so it cannot drift back into T on the strength of the little it still patrols (hysteresis).
2. Plan: while some live robot is untrusted, the candidate assignments of ``replan.py`` are scored at
   the believed speeds (trusted robots nominal, an untrusted one at its slow tail, the slowest of its
   recent driving legs, since the slowest lap sets M_k^r, not the mean) and the best is carried out when
   its expected max refresh beats the current assignment's by more than :data:`REPLAN_GAIN`. A slow
   robot's share is counted from the node it is driving to (its anchor), so it ends its leg there. This runs
   every period, so a better plan found later (a second slow robot, a tail that turned out slower) is
   taken, and the gain it needs stops plans from flapping between near-equals. When every robot is
   trusted again and the table differs from the initial partition, the initial partition comes back.

An alarm of the leg test is not held back until the next tick: the visit that raised it applies its
negative at once and, if that untrusts the robot, the re-plan runs then (on maps with long loops P is
several minutes, and waiting for the tick cost most of the gap). Positives, the open-leg check and the
re-planning retries stay on the ticks. The leg test needs no start-up grace (no robot's first leg is judged).

The statistics of Fig. 2 (M_k^r, A_k^r) are still computed for monitor.csv, without thresholds.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from trustpatrol.authority.core.central_monitor import (
    CENTRAL_OBSERVER, NEGATIVE, NONE, POSITIVE, PeriodReport, RobotJudgement, period_statistics,
)
from trustpatrol.authority.core.leg_evidence import (
    LegEvidence, alarm_level, alarm_weight, drift_for, longest_leg,
)
from trustpatrol.authority.core.replan import best_plan, candidate_plans
from trustpatrol.common.model.plans import Plan, RouteCache, blocks_of, make_plan
from trustpatrol.common.model.route import plan_route

if TYPE_CHECKING:
    from collections import Counter

    from trustpatrol.authority.core.intake import TrustIntake
    from trustpatrol.authority.core.records import RunRecords
    from trustpatrol.authority.core.tasks import TaskBoard
    from trustpatrol.common.model.config import Scenario
    from trustpatrol.common.model.owners import OwnerTable
    from trustpatrol.common.wire.contract import Action
    from trustpatrol.common.model.refresh import RefreshTracker
    from trustpatrol.common.model.trust import Transition
    from trustpatrol.common.model.trust_ledger import TrustLedger
    from trustpatrol.common.model.world import World

logger = logging.getLogger(__name__)

__all__ = ["REPLAN_GAIN", "AdaptiveMonitor", "AdaptiveStep", "ScheduledPlan", "adaptive_step"]

#: A new plan is carried out only if its expected max refresh is below (1 - gain) x the current one's.
#: Choice: 10 %, the size of the bound's own slack (the turns it assumes at pi against the museum's pi/4 to
#: 3 pi/4) so that a plan no better within the model's accuracy is not worth the robots' transit.
REPLAN_GAIN = 0.10


@dataclass(frozen=True, slots=True)
class AdaptiveStep:
    """One period: the judgements, the membership changes, and the plan to carry out (None: keep)."""

    report: PeriodReport
    transitions: tuple[Transition, ...]
    plan: Plan | None


def adaptive_step(
    tracker: RefreshTracker,
    ledger: TrustLedger,
    owners: OwnerTable,
    evidence: LegEvidence,
    now: float,
    *,
    world: World,
    speed: float,
    turn_rate: float,
    live: Sequence[str],
    memo: dict[Any, Plan | None] | None = None,
    routes: RouteCache | None = None,
) -> AdaptiveStep:
    """One period of the ``adaptive`` strategy (see the module docstring); updates ``ledger`` only.

    ``memo`` (kept by the caller across periods) remembers the re-planner's answer for the owner table,
    believed speeds and anchors it was computed from: a period in which none of them changed costs no search;
    ``routes`` (likewise kept) remembers the routes of the map the searches planned.
    """
    m, a = period_statistics(tracker, live, now, world.period)
    judgements: list[RobotJudgement] = []
    transitions: list[Transition] = []
    for r in live:
        evidence.check_open(r, owners.nodes_of(r))
        positive, negative = evidence.take(r)
        relieved = _relieved(owners, r)
        observation = NONE
        for weight, good in ((negative, False), (0.0 if relieved else positive, True)):
            if weight > 0.0:
                change = ledger.observe(r, good, weight=weight, observer=CENTRAL_OBSERVER)
                observation = NEGATIVE if not good else (observation if observation != NONE else POSITIVE)
                if change is not None:
                    transitions.append(change)
        judgements.append(RobotJudgement(r, m[r], a[r], None, None, observation, relieved, ledger.is_trusted(r)))
    report = PeriodReport(t=now, judgements=tuple(judgements), transitions=tuple(transitions))
    plan = _plan(ledger, owners, evidence, world, speed, turn_rate, live, {} if memo is None else memo,
                 routes or RouteCache(world.graph))
    return AdaptiveStep(report, tuple(transitions), plan)


def _relieved(owners: OwnerTable, robot: str) -> bool:
    """Some node of ``robot``'s original block is held by another robot."""
    return any(owners.owner(v) != robot for v in owners.original[robot])


def _heading(world: World, routes: RouteCache, nodes: Sequence[int], last: int) -> int | None:
    """Where a robot that last reported ``last`` is driving: its successor on the route over ``nodes``.

    The route is ``plan_route``'s over the robot's nodes, as the robot plans it (exact until its route was
    edited); a robot off its route heads for its closest node, as ``agents/core/patrol.py`` does. Keeping
    that node as a slow robot's share saves it the slow drive back to where it was.
    """
    if not nodes:
        return None
    order = routes.order(nodes)
    if last in order:
        return order[(order.index(last) + 1) % len(order)]
    return min(order, key=lambda v: (world.graph.distance(last, v), order.index(v)))


def _plan(ledger: TrustLedger, owners: OwnerTable, evidence: LegEvidence, world: World, speed: float,
          turn_rate: float, live: Sequence[str], memo: dict[Any, Plan | None], routes: RouteCache) -> Plan | None:
    table = owners.as_dict()
    slow = sorted(r for r in live if not ledger.is_trusted(r))
    original = {v: r for r, nodes in owners.original.items() for v in nodes}
    if not slow:
        if table == original or set(live) != set(owners.original):
            return None
        return make_plan(world.graph, "return", blocks_of(original, live), dict.fromkeys(live, speed), turn_rate,
                         routes=routes)
    speeds = {r: (evidence.tail_speed(r) if r in slow else speed) for r in live}
    anchors = {r: _heading(world, routes, owners.nodes_of(r), evidence.anchor(r)) for r in slow}
    key = (tuple(sorted(table.items())), tuple(sorted(speeds.items())), tuple(sorted(anchors.items())))
    if key in memo:
        return memo[key]
    plans = candidate_plans(world.graph, table, live, speeds, anchors, turn_rate, routes)
    current, best = plans[0], best_plan(plans)
    chosen = best if best.score < current.score * (1.0 - REPLAN_GAIN) else None
    if chosen is not None:
        logger.info("re-plan (%s %s): expected max refresh %.1f s -> %.1f s", best.family, best.note,
                    current.score, best.score)
    memo.clear()  # only the latest situation can recur
    memo[key] = chosen
    return chosen


class ScheduledPlan:
    """``map.blocks`` that take over at ``map.blocks_from_s`` > 0 (the clairvoyant bound's onset): once, whole."""

    def __init__(self, world: World, scenario: Scenario, tasks: TaskBoard) -> None:
        """The plan of ``scenario.map.blocks``, due from ``scenario.map.blocks_from_s``."""
        blocks = {r: tuple(nodes) for r, nodes in scenario.map.blocks.items()}
        self._plan: Plan | None = Plan("scheduled", blocks, {}) if blocks else None
        self._from, self._tasks = scenario.map.blocks_from_s, tasks

    @classmethod
    def of(cls, world: World, scenario: Scenario, tasks: TaskBoard) -> ScheduledPlan | None:
        """The scheduled plan of ``scenario``, None when there is none (no blocks, or blocks from the start)."""
        return cls(world, scenario, tasks) if scenario.map.blocks and scenario.map.blocks_from_s > 0.0 else None

    def due(self, at: float, now: float, sent: float | None = None) -> list[Action]:
        """At a period end ``at``: the plan's moves once ``at`` reached its time (then never again)."""
        if self._plan is None or at < self._from:
            return []
        plan, self._plan = self._plan, None
        return self._tasks.apply_plan(plan, now, sent)


class AdaptiveMonitor:
    """The authority's ``adaptive`` component: the leg test, fed by the intake, and the period step."""

    def __init__(self, world: World, scenario: Scenario, ledger: TrustLedger, tasks: TaskBoard,
                 tracker: RefreshTracker, records: RunRecords, counters: Counter[str], intake: TrustIntake) -> None:
        """Build the leg test (told every visit ``intake`` accepts), its alarm level from P, the routes and noise."""
        rc = scenario.robots
        self.speed, self.turn_rate, self.world = float(rc.speed), float(rc.turn_rate), world
        routes = {r: plan_route(world.graph, block).order for r, block in world.partition.blocks.items()}
        level = alarm_level(self.turn_rate, longest_leg(world.graph, routes, self.speed, self.turn_rate),
                            rc.slowdown_duration_s, rc.slowdown_factor, rc.slowdown_rate_per_h)
        self.legs = LegEvidence(world.graph, {r: order[0] for r, order in routes.items() if order}, speed=self.speed,
                                turn_rate=self.turn_rate, period=world.period, alarm_s=level,
                                alarm_weight=alarm_weight(ledger.params), window=scenario.monitor.window_visits,
                                drift=drift_for(rc.slowdown_rate_per_h, rc.slowdown_duration_s))
        self._ledger, self._tasks, self._tracker, self._records, self._counters = ledger, tasks, tracker, records, counters
        self._memo: dict[Any, Plan | None] = {}
        self._routes = RouteCache(world.graph)
        intake.legs = self.legs

    def on_alarm(self, now: float, live: Sequence[str]) -> list[Action]:
        """After a visit: an alarm is applied at once, and re-planned on if it untrusted its robot."""
        alarmed = [r for r in self.legs.alarmed() if r in live]
        if not alarmed:
            return []
        changes = []
        for r in alarmed:
            change = self._ledger.observe(r, False, weight=self.legs.take_negative(r), observer=CENTRAL_OBSERVER)
            if change is not None:
                changes.append(change)
                self._records.add_transition(change, now)
        if not changes:
            return []
        plan = _plan(self._ledger, self._tasks.table, self.legs, self.world, self.speed, self.turn_rate, live,
                     self._memo, self._routes)
        return self._carry_out(plan, now)

    def period(self, at: float, now: float, live: Sequence[str], sent: float | None = None) -> list[Action]:
        """One period at statistics time ``at`` (stamped ``now``, sent at ``sent``): record it, carry out its plan."""
        step = adaptive_step(self._tracker, self._ledger, self._tasks.table, self.legs, at, world=self.world,
                             speed=self.speed, turn_rate=self.turn_rate, live=live, memo=self._memo,
                             routes=self._routes)
        self._records.add_monitor(step.report.judgements, now)
        for change in step.transitions:
            self._records.add_transition(change, now)
        return self._carry_out(step.plan, now, sent)

    def _carry_out(self, plan: Plan | None, now: float, sent: float | None = None) -> list[Action]:
        if plan is None:
            return []
        self._counters[f"replan_{plan.family}"] += 1
        return self._tasks.apply_plan(plan, now, sent)
