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
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final, cast

from trustpatrol.authority.core.central_monitor import (
    CENTRAL_OBSERVER, NEGATIVE, NONE, POSITIVE, PeriodReport, RobotJudgement, period_statistics,
)
from trustpatrol.authority.core.leg_evidence import (
    LegEvidence, alarm_level, alarm_weight, drift_for, slowdown_factor,
)
from trustpatrol.authority.core.replan import best_candidate
from trustpatrol.authority.core.tour_start import TourStarter, route_of
from trustpatrol.common.model.plans import Plan, RouteCache, blocks_of, expected_cycle, make_plan, tour_plan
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
REPLAN_GAIN: Final = 0.10
#: ``_plan``'s memo has no answer for the situation
_UNSEEN: Final = object()


@dataclass(frozen=True, slots=True)
class AdaptiveStep:
    """One period: the judgements, the membership changes, and the plan to carry out (None: keep)."""

    report: PeriodReport
    transitions: tuple[Transition, ...]
    plan: Plan | None


def adaptive_step(
    tracker: RefreshTracker,
    ledger: TrustLedger,
    tasks: TaskBoard,
    evidence: LegEvidence,
    now: float,
    *,
    world: World,
    speed: float,
    turn_rate: float,
    live: Sequence[str],
    memo: dict[Any, Plan | None] | None = None,
    routes: RouteCache | None = None,
    route: Callable[[str], tuple[int, ...]] | None = None,
    watermark: Callable[[str], float] | None = None,
) -> AdaptiveStep:
    """One period of the ``adaptive`` strategy (see the module docstring); updates ``ledger`` only.

    ``memo`` (kept by the caller across periods) remembers the re-planner's answer for the owner table,
    believed speeds and anchors it was computed from: a period in which none of them changed costs no search;
    ``routes`` (likewise kept) remembers the routes of the map the searches planned; ``route``: a robot's route as
    it drives it (default ``route_of``'s). ``watermark``: robot -> its watermark, where each open leg ends at the
    latest (a window closed by lateness: a robot's reports still on their way must not look like a stall, as
    between periods).
    """
    owners, routes = tasks.table, routes or RouteCache(world.graph)
    route = route or (lambda r: route_of(routes, tasks, r))
    m, a = period_statistics(tracker, live, now, world.period)
    judgements: list[RobotJudgement] = []
    transitions: list[Transition] = []
    for r in live:
        until = math.inf if watermark is None else watermark(r)
        evidence.check_open(r, route(r), until)  # a tour robot drives to nodes it does not own
        positive, negative = evidence.take(r)
        relieved = _relieved(owners, r)
        observation = NONE
        for weight, good in ((negative, False), (0.0 if relieved else positive, True)):
            if weight > 0.0:
                change = ledger.observe(r, good, weight=weight, observer=CENTRAL_OBSERVER)
                observation = NEGATIVE if not good else (observation if observation != NONE else POSITIVE)
                if change is not None:
                    transitions.append(change)
                    evidence.judged(change)
        judgements.append(RobotJudgement(r, m[r], a[r], None, None, observation, relieved, ledger.is_trusted(r)))
    report = PeriodReport(t=now, judgements=tuple(judgements), transitions=tuple(transitions))
    plan = _plan(ledger, tasks, evidence, world, speed, turn_rate, live, {} if memo is None else memo, routes)
    return AdaptiveStep(report, tuple(transitions), plan)


def _relieved(owners: OwnerTable, robot: str) -> bool:
    """Some node of ``robot``'s original block is held by another robot."""
    return any(owners.owner(v) != robot for v in owners.original[robot])


def _heading(world: World, routes: RouteCache, tasks: TaskBoard, robot: str, last: int) -> int | None:
    """Where ``robot``, which last reported ``last``, is driving: its successor on its route (:func:`_route`).

    A robot off its route heads for its closest node, as ``agents/core/patrol.py`` does. Keeping that node
    as a slow robot's share saves it the slow drive back to where it was.
    """
    order = route_of(routes, tasks, robot)
    if not order:
        return None
    if last in order:
        return order[(order.index(last) + 1) % len(order)]
    return min(order, key=lambda v: (world.graph.distance(last, v), order.index(v)))


def _plan(ledger: TrustLedger, tasks: TaskBoard, evidence: LegEvidence, world: World, speed: float,
          turn_rate: float, live: Sequence[str], memo: dict[Any, Plan | None], routes: RouteCache) -> Plan | None:
    owners = tasks.table
    table = owners.as_dict()
    slow = sorted(r for r in live if not ledger.is_trusted(r))
    if not slow:
        original = {v: r for r, nodes in owners.original.items() for v in nodes}
        if (table == original and tasks.tour is None) or set(live) != set(owners.original):
            return None
        return make_plan(world.graph, "return", blocks_of(original, live), dict.fromkeys(live, speed), turn_rate,
                         routes=routes)
    speeds = {r: (evidence.tail_speed(r) if r in slow else speed) for r in live}
    anchors = {r: _heading(world, routes, tasks, r, evidence.anchor(r)) for r in slow}
    # frozensets: no sorting, and each hashes once (sorted tuples cost 3 sorts and 2 hashes of 32 pairs: 35 k
    # instructions a period in the museum, compiled, about 1 % of an adaptive run)
    key = (frozenset(table.items()), frozenset(speeds.items()), frozenset(anchors.items()))
    remembered = memo.get(key, _UNSEEN)
    if remembered is not _UNSEEN:
        return cast("Plan | None", remembered)
    positions = {r: _heading(world, routes, tasks, r, evidence.anchor(r)) for r in live}
    if tasks.tour is not None:
        current = _current_tour(tasks.tour, slow, live, world, speeds, turn_rate)
    else:
        current = make_plan(world.graph, "current", blocks_of(table, live), speeds, turn_rate, routes=routes)
    best = best_candidate(current, world.graph, table, live, speeds, anchors, turn_rate, routes,
                          positions={r: v for r, v in positions.items() if v is not None}, speed=speed)
    chosen = best if best.score < current.score * (1.0 - REPLAN_GAIN) else None
    if chosen is not None:
        logger.info("re-plan (%s %s): expected max refresh %.1f s -> %.1f s", best.family, best.note,
                    current.score, best.score)
    memo.clear()  # only the latest situation can recur
    memo[key] = chosen
    return chosen


def _current_tour(tour: Plan, slow: Sequence[str], live: Sequence[str], world: World, speeds: dict[str, float],
                  turn_rate: float) -> Plan:
    """The tour the robots follow, scored now: a slow robot (or a dead one) on it merges two gaps, 2 T / n; a
    robot off the tour is scored on the nodes it keeps at its believed speed now (its tail may have proved
    slower than when the tour was planned)."""
    spoilt = any(r in tour.entries for r in slow) or any(r not in live for r in tour.entries)
    gap = max((tour.expected_s[r] for r in tour.entries), default=0.0)
    expected = {r: (2.0 * gap if spoilt and r in tour.entries else e) for r, e in tour.expected_s.items()}
    for r, nodes in tour.blocks.items():
        if r not in tour.entries and r in speeds and nodes:
            expected[r] = expected_cycle(world.graph, list(nodes), speeds[r], turn_rate)
    return Plan("current", tour.blocks, expected, "tour", tour.tour, tour.entries, tour.travel_s)


class ScheduledPlan:
    """``map.blocks`` that take over at ``map.blocks_from_s`` (the clairvoyant bound's plan): once, whole.

    With ``map.tour_robots`` those robots share one spaced tour over their blocks' nodes (``plans.tour_plan``,
    from where the robots are then), handed out at the run start when ``blocks_from_s`` is 0.
    """

    def __init__(self, world: World, scenario: Scenario, tasks: TaskBoard, records: RunRecords,
                 intake: TrustIntake) -> None:
        """The plan of ``scenario.map.blocks``, due from ``scenario.map.blocks_from_s`` (``records``: where robots are).

        It also tells ``intake`` to give a shared tour's visits to their robots (``TaskBoard.tour_visit``,
        for any tour: this one or the ``adaptive`` re-planner's).
        """
        intake.before_visit = tasks.tour_visit
        rc = scenario.robots
        self._tours = TourStarter(world, tasks, RouteCache(world.graph), speed=rc.speed, turn_rate=rc.turn_rate,
                                   delay=rc.task_apply_delay_s)
        blocks, mp = {r: tuple(nodes) for r, nodes in scenario.map.blocks.items()}, scenario.map
        later = mp.blocks_from_s > 0.0 or bool(mp.tour_robots)  # else the world started from the blocks
        self._plan: Plan | None = Plan("scheduled", blocks, {}) if blocks and later else None
        self._from, self._tasks, self._world, self._records = scenario.map.blocks_from_s, tasks, world, records
        self._tour, rc = frozenset(scenario.map.tour_robots), scenario.robots
        self._speed, self._turn_rate = float(rc.speed), float(rc.turn_rate)

    def start(self, now: float) -> list[Action]:
        """At the run start (stamped ``now``): a tour due from 0 is handed out."""
        return self._apply(0.0, now) if self._plan is not None and self._from <= 0.0 else []

    def due(self, at: float, now: float, sent: float | None = None) -> list[Action]:
        """At a period end ``at``: the plan's moves once ``at`` reached its time (then never again)."""
        if self._plan is None or at < self._from:
            return []
        return self._apply(now, now if sent is None else sent)

    def _last(self) -> dict[str, tuple[int, float]]:
        """robot -> (node, time) of its last report (its start node at 0 before any)."""
        last = {r: (plan_route(self._world.graph, b).order[0], 0.0) for r, b in self._world.partition.blocks.items() if b}
        last.update((row.robot, (row.node, row.t)) for row in self._records.visits)
        return last

    def _apply(self, now: float, sent: float) -> list[Action]:
        plan, self._plan = self._plan, None
        assert plan is not None
        if not self._tour:
            return self._tasks.apply_plan(plan, now, sent)
        robots = list(self._world.robots)
        kept = {r: plan.blocks.get(r, ()) for r in robots if r not in self._tour}
        tour = tour_plan(self._world.graph, robots, dict.fromkeys(robots, self._speed), kept, {}, self._speed,
                         self._turn_rate, self._tours.routes)
        if tour is None:
            return self._tasks.apply_plan(plan, now, sent)
        return self._tours.start(tour, self._last(), now, sent)


class AdaptiveMonitor:
    """The authority's ``adaptive`` component: the leg test, fed by the intake, and the period step."""

    def __init__(self, world: World, scenario: Scenario, ledger: TrustLedger, tasks: TaskBoard,
                 tracker: RefreshTracker, records: RunRecords, counters: Counter[str], intake: TrustIntake) -> None:
        """Build the leg test (told every visit ``intake`` accepts), its alarm level from P, the routes and noise."""
        rc = scenario.robots
        self.speed, self.turn_rate, self.world = float(rc.speed), float(rc.turn_rate), world
        routes = {r: plan_route(world.graph, block).order for r, block in world.partition.blocks.items()}
        level = alarm_level(self.turn_rate, rc.slowdown_duration_s, rc.slowdown_factor, rc.slowdown_rate_per_h)
        self.legs = LegEvidence(world.graph, {r: order[0] for r, order in routes.items() if order}, speed=self.speed,
                                turn_rate=self.turn_rate, period=world.period, alarm_s=level,
                                alarm_weight=alarm_weight(ledger.params), window=scenario.monitor.window_visits,
                                drift=drift_for(rc.slowdown_rate_per_h, rc.slowdown_duration_s),
                                slowdown_factor=slowdown_factor(rc))
        self._ledger, self._tasks, self._tracker, self._records, self._counters = ledger, tasks, tracker, records, counters
        self._memo: dict[Any, Plan | None] = {}
        self._open_checked = 0.0  # the visit time the open legs were last checked at (on_alarm)
        self._route_key: tuple[Any, int, Any] | None = None  # (table, its version, tour) of _route_memo
        self._route_memo: dict[str, tuple[int, ...]] = {}
        self._intake = intake
        self._routes = RouteCache(world.graph)
        self._routes.order(world.graph.nodes)  # the chain candidate's tour, planned before the run, not in its search
        self._tours = TourStarter(world, tasks, self._routes, speed=self.speed, turn_rate=self.turn_rate,
                                   delay=rc.task_apply_delay_s)
        intake.legs = self.legs

    def on_alarm(self, now: float, live: Sequence[str], sent: float | None = None) -> list[Action]:
        """After a visit: an alarm is applied at once, and re-planned on if it untrusted its robot (stamped
        ``now``, the visit's time; its messages sent at ``sent``, the arrival). Every dwell's time (one full
        turn) the open legs are checked too, not only at the period's end: on a map whose period is minutes
        long a robot stalled from the start went unjudged until its first visit (example.graph, P 454 s).
        Each only up to its robot's watermark: a visit still on its way must not look like a stall."""
        if now - self._open_checked >= self.legs.margin:
            self._open_checked = now
            for r in () if self.legs.quiet(self._current_routes(), live) else live:
                self.legs.check_open(r, self._route(r), self._intake.watermark(r))
        if not self.legs.pending:
            return []
        alarmed = [r for r in self.legs.alarmed() if r in live]
        if not alarmed:
            return []
        changes = []
        for r in alarmed:
            change = self._ledger.observe(r, False, weight=self.legs.take_negative(r), observer=CENTRAL_OBSERVER)
            if change is not None:
                changes.append(change)
                self.legs.judged(change)
                self._records.add_transition(change, now)
        if not changes:
            return []
        plan = _plan(self._ledger, self._tasks, self.legs, self.world, self.speed, self.turn_rate, live,
                     self._memo, self._routes)
        return self._carry_out(plan, now, sent)

    def _route(self, robot: str) -> tuple[int, ...]:
        """``route_of`` ``robot``, kept in :meth:`_current_routes`."""
        routes = self._current_routes()
        route = routes.get(robot)
        if route is None:
            route = routes[robot] = route_of(self._routes, self._tasks, robot)
        return route

    def _current_routes(self) -> dict[str, tuple[int, ...]]:
        """robot -> ``route_of`` it, kept while the owner table's version and the tour stay (they change at
        re-plans only; the open legs are checked every dwell's time of visits)."""
        table, tour, kept = self._tasks.table, self._tasks.tour, self._route_key
        if kept is None or kept[0] is not table or kept[1] != table.version or kept[2] is not tour:
            self._route_key, self._route_memo = (table, table.version, tour), {}
        return self._route_memo

    def period(self, at: float, now: float, live: Sequence[str], sent: float | None = None) -> list[Action]:
        """One period at statistics time ``at`` (stamped ``now``, sent at ``sent``): record it, carry out its plan."""
        step = adaptive_step(self._tracker, self._ledger, self._tasks, self.legs, at, world=self.world,
                             speed=self.speed, turn_rate=self.turn_rate, live=live, memo=self._memo,
                             routes=self._routes, route=self._route, watermark=self._intake.watermark)
        self._records.add_monitor(step.report.judgements, now)
        for change in step.transitions:
            self._records.add_transition(change, now)
        return self._carry_out(step.plan, now, sent)

    def _carry_out(self, plan: Plan | None, now: float, sent: float | None = None) -> list[Action]:
        if plan is None:
            return []
        self._counters[f"replan_{plan.family}"] += 1
        if not plan.tour:
            return self._tasks.apply_plan(plan, now, sent)
        return self._tours.start(plan, self._last(), now, sent)  # from where the robots are (not where planned)

    def _last(self) -> dict[str, tuple[int, float]]:
        """robot -> (node, time) of its last report (the leg test's; time 0 before its first leg)."""
        return {r: (legs.node, 0.0 if math.isnan(legs.t) else legs.t) for r, legs in self.legs.robots.items()}
