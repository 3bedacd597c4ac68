"""The ``adaptive`` strategy's evidence: a sequential test on each robot's leg times (pure; beyond the paper).

Fig. 2 compares a robot's M_k^r and A_k^r with the leave-one-out statistics of the others, which assumes
equal partitions: on a real map a slow robot on a short loop looks normal and a good robot on a long loop
looks slow. Here every robot is judged against its *own* expectation, leg by leg:

* A leg is the time between two consecutive visit reports of one robot, from node a to node b. Its bound
  ``E = plans.leg_bound(a, b)`` (shortest path at nominal speed plus a turn of at most pi before each path
  segment) is never exceeded by a good robot at nominal speed, whatever its route or partition, so the
  excess ``T - E`` is zero for a healthy robot on any map and needs no statistics of the others.
* The excess enters a one-sided CUSUM, ``D <- max(0, D + T - (1 + DRIFT) E)``: on-time legs pull it
  down, slow legs push it up, and it alarms when D exceeds ``alarm_s`` (then D restarts at 0). The
  reference value :data:`DRIFT` is half the shift the test is designed for, a robot at half nominal speed
  (T = 2E): a slower robot drifts up (the paper's poor robot takes 2.7 E per leg on average, its clipped
  slow tail included), a good one drifts down by E/2 per leg and so forgets a slowdown within minutes.
  Without known transient slowdowns a good robot has no excess to forget and the drift is 0
  (:func:`drift_for`): every second past the bound is evidence, and the alarm level is a margin of one
  dwell (a full turn in place, ``2 pi / turn_rate``: the largest manoeuvre of the kinematic model, for a
  robot that turns around at a node): a slow robot alarms within one or two slow legs, at most 1 P on the
  museum. Visit stamps are leg arrival times computed by the robot's core, so a real process's scheduling
  delays do not enter leg durations; the margin needs no more.
* With known transient slowdowns (``robots.slowdown_*``: duration S, factor f, Poisson onsets) a good
  robot can look like a poor one, and the evidence weighs *magnitude* first and *persistence* second:
  - Magnitude: a good robot, slowed or not, never drives slower than f x nominal, so a leg longer than
    its bound's turns plus ``d / (f v)`` plus the dwell margin (:meth:`LegEvidence.beyond_slowdown`), or an
    open leg already longer than that to every node the robot may drive to, is no slowdown's doing: it
    alarms at once (``legs_beyond_slowdown``). The paper's poor robot draws a speed below 0.3 x nominal
    for about 23 % of its legs (N(0.15, 0.10) m/s below 0.075), so on the museum this test alone detects it
    within a median 2.5 P and at most 5.6 P (noise on, seeds 1-60), with no good robot untrusted.
  - Persistence: the CUSUM stays, as the backstop for a robot that is persistently slow yet never slower
    than a slowdown allows, with its alarm at the cost of a *chain* of slowdowns (each starting before the
    previous one ended) rarer than :data:`CHAIN_RATE` per robot-hour (:func:`slowdown_chain`: 5 of 120 s
    at 4 an hour), ``(1 - f) S`` each, plus the leg started at the chain's very end, ``(1/f - 1) E`` of the
    longest leg of the excursion (a re-plan can give a robot a long transit leg), plus the dwell. A level
    of one slowdown (126 s on the museum) untrusted good robots slowed two or three times in a row: beside
    the magnitude test, a good robot in 3 of 20 museum runs and in 2 of 20 runs on a 2 x 3 room grid
    (seeds 1-20); the chained level none in 60, and it changed no detection time there.
* Evidence for the beta model (whose confidence test stays the decision rule): an alarm is a negative
  observation of ``alarm_weight`` (:func:`alarm_weight`: the fewest unit negatives that take a robot
  with one unit positive from the prior to untrusted, so one alarm against a fresh robot condemns it)
  times the CUSUM's levels of excess when it alarmed (at least 1): the evidence is weighted by how far
  past the level it is. Without known noise the level is one dwell and any excess is proof, so a robot
  slowed after 600 s of on-time driving (10 positives) is untrusted by its first slow leg, not by its
  third alarm (museum, ``poor_onset_s = 600``, seeds 1-5: worst detection 2.95 -> 1.06 P). An on-time
  leg is a positive of weight ``E / P`` (one period of on-time driving weighs one positive, the paper's
  unit), but only while the CUSUM is at 0: a robot under suspicion earns no credit, so the poor robot's
  occasional fast leg (its speed clipped at nominal, 16 % of its draws) does not buy it out of the first
  alarm, while a good robot's credit resumes as soon as it has driven off a slowdown.
* A robot that stalls on a leg reports nothing, so each period (and between periods, every dwell's time of
  visits, ``adaptive_step.AdaptiveMonitor.on_alarm``) also counts the *open* leg: the time since
  its last visit beyond the longest bound of a leg to any node it owns is excess it has certainly
  incurred already (the open gap of a node, counted as Fig. 2's M_k^r counts it). The open leg is
  measured up to the latest visit stamp of the *other* robots, not to the authority's clock: in event
  time, so a run whose reports arrive late (a loaded machine) does not make every robot look stalled;
  also no further than the robot's own watermark (its visits before it have all arrived; at a period closed by
  lateness a robot whose reports are still on their way would look stalled).
  What an alarm charged of an open leg is not charged again when the leg ends.
* A robot's first leg starts at its run start (0, also for a robot that heard the RunStart late; a rejoin's:
  its take-up): its acknowledgement of the RunStart carries that stamp (:meth:`LegEvidence.started`; the first one
  counts, a later copy only makes the leg look shorter). Without it the first leg is not judged. So the
  test needs no start-up grace.
* A dwell (a one-node route: the robot turns in place) says nothing about driving speed: no evidence.
  That is also the hysteresis of the re-planner: a slow robot left with one node cannot be re-trusted
  by it. A visit stamped before the robot's previous one (a late retransmission) is counted and skipped.
* Visits come in each robot's own order (``report_order.py``): one that overtook a missing one waits for it.
"""

from __future__ import annotations

import logging
import math
from collections import Counter, deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

from trustpatrol.common.model.plans import leg_bound
from trustpatrol.common.model.trust import confidence, expected_trust

if TYPE_CHECKING:
    from trustpatrol.common.model.graph import PatrolGraph
    from trustpatrol.common.model.trust import Transition, TrustParams

logger = logging.getLogger(__name__)

#: How rarely a chain of slowdowns may reach the CUSUM's alarm: per robot-hour (8 robots for 30 min: 0.4 %
#: of runs). Choice: below the 1-in-20-runs scale at which the noise experiment (20 seeds) could see it.
CHAIN_RATE: Final = 1e-3

__all__ = [
    "CHAIN_RATE", "DRIFT", "LegEvidence", "RobotLegs", "alarm_level", "alarm_weight", "drift_for", "slowdown_chain",
    "slowdown_factor",
]


def alarm_weight(params: TrustParams, limit: int = 10_000) -> float:
    """The fewest unit negatives that make Beta(2, 1 + n) untrusted under ``params`` (see the module docstring)."""
    for n in range(1, limit):
        alpha, beta = 2.0, 1.0 + n
        if expected_trust(alpha, beta) < params.theta_tau and confidence(alpha, beta, params.eps) > params.theta_gamma:
            return float(n)
    raise ValueError(f"leg_evidence.py: no negative count up to {limit} untrusts a robot under {params}")


def alarm_level(turn_rate: float, slowdown_s: float, slowdown_factor: float, slowdown_rate_per_h: float) -> float:
    """The CUSUM's alarm level (s of excess) before its leg term: a chain of known slowdowns plus one dwell.

    The chain is :func:`slowdown_chain` slowdowns back to back, costing ``(1 - f) S`` each; the leg started at
    the chain's very end, ``(1/f - 1) E``, is added per excursion by :class:`LegEvidence` (it knows E).
    """
    margin = 2.0 * math.pi / turn_rate
    if slowdown_rate_per_h <= 0.0 or slowdown_s <= 0.0 or not 0.0 < slowdown_factor < 1.0:
        return margin
    return (1.0 - slowdown_factor) * slowdown_chain(slowdown_rate_per_h, slowdown_s) * slowdown_s + margin


def slowdown_chain(rate_per_h: float, slowdown_s: float, per_robot_hour: float = CHAIN_RATE) -> int:
    """The fewest slowdowns k in a row (each starting before the previous one ended) that a robot meets less
    often than ``per_robot_hour``: onsets are Poisson, so k in a row come ``rate q^(k-1)`` times an hour,
    q = 1 - exp(-rate S) the chance that the next onset comes within S."""
    q = 1.0 - math.exp(-rate_per_h * slowdown_s / 3600.0)
    k = 1
    while rate_per_h * q ** (k - 1) > per_robot_hour and k < 1000:
        k += 1
    return k


def drift_for(slowdown_rate_per_h: float, slowdown_s: float) -> float:
    """The CUSUM's reference value: :data:`DRIFT` where transient slowdowns are known, else 0."""
    return DRIFT if slowdown_rate_per_h > 0.0 and slowdown_s > 0.0 else 0.0


def slowdown_factor(robots: Any) -> float:
    """The speed factor of the known transient slowdowns of ``robots`` (``RobotsConfig``); 1 when none are known."""
    known = robots.slowdown_rate_per_h > 0.0 and robots.slowdown_duration_s > 0.0
    return float(robots.slowdown_factor) if known else 1.0


#: The CUSUM's reference value, in units of a leg's bound (see the module docstring).
DRIFT: Final = 0.5
#: The speed, as a share of nominal, assumed for a leg not seen yet when a robot's slow tail is estimated.
STALL: Final = 1e-3


@dataclass
class RobotLegs:
    """One robot's test state: its last visit, the CUSUM, pending evidence and its recent leg speeds."""

    node: int
    t: float
    cusum: float = 0.0
    positive: float = 0.0
    negative: float = 0.0
    alarms: int = 0
    speeds: deque[float] | None = None
    charged: float = 0.0  # excess of the open leg already charged by an alarm
    beyond: bool = False  # the open leg already alarmed as slower than any known slowdown explains
    longest: float = 0.0  # the longest leg bound of the CUSUM's current excursion (the alarm's leg term)
    due: float | None = None  # before it no open-leg check on the route last checked can alarm (None: not known)


class LegEvidence:
    """Leg-time evidence of every robot (see the module docstring)."""
    due_times = True  # open-leg checks skipped before a robot's due time (off: every check made, for tests)

    def __init__(self, graph: PatrolGraph, starts: Mapping[str, int], *, speed: float, turn_rate: float,
                 period: float, alarm_s: float, alarm_weight: float, window: int, drift: float = 0.0,
                 slowdown_factor: float = 1.0) -> None:
        """Every robot starts at its start node at t = 0.

        Args:
            graph: the patrol graph.
            starts: robot -> the node it starts at (its first route node).
            speed: the nominal speed (m/s).
            turn_rate: the robots' turn rate (rad/s).
            period: P (s): an on-time leg of bound E weighs E / P.
            alarm_s: the CUSUM's alarm level before its leg term (:func:`alarm_level`).
            alarm_weight: an alarm's negative weight (:func:`alarm_weight`).
            window: how many recent driving legs a robot's slow tail is taken over (k of M_k^r).
            drift: the CUSUM's reference value in units of a leg's bound (:func:`drift_for`).
            slowdown_factor: the speed factor of the known transient slowdowns (1: none known); a leg slower
                than a slowdown at this factor explains alarms at once (:meth:`beyond_slowdown`).
        """
        self.graph, self.speed, self.turn_rate = graph, float(speed), float(turn_rate)
        self.period, self.alarm_s, self.weight = float(period), float(alarm_s), float(alarm_weight)
        self.window, self.drift, self.factor = window, float(drift), float(slowdown_factor)
        self.margin = 2.0 * math.pi / self.turn_rate
        self.leg_term = 1.0 / self.factor - 1.0  # x the excursion's longest leg: the last leg of a slowdown
        self.robots = {r: RobotLegs(v, math.nan, speeds=deque(maxlen=window)) for r, v in starts.items()}
        self.counters: Counter[str] = Counter()
        self._bounds: dict[tuple[int, int], float] = {}
        self._legs: dict[tuple[int, int], tuple[float, float]] = {}
        self._open: dict[tuple[int, tuple[int, ...]], tuple[float, float]] = {}  # (a, nodes) -> _open_bounds
        #: robot -> (its route as last checked, start node -> _open_bounds of it)
        self._route_open: dict[str, tuple[tuple[int, ...], dict[int, tuple[float, float]]]] = {}
        self._first: str | None = None  # the robot of the latest last visit (None: none yet), and the runner-up's
        self._second: str | None = None
        self._first_t = self._second_t = -math.inf  # their times: fields, not a list of pairs rebuilt per visit
        #: how many robots have an alarm not taken yet (``alarmed()`` is empty at 0: asked after every visit)
        self.pending = 0

    def started(self, robot: str, t: float) -> None:
        """``robot`` acknowledged the RunStart at its time ``t``: its first leg starts then."""
        legs = self.robots.get(robot)
        if legs is not None and math.isnan(legs.t) and math.isfinite(t):
            legs.t = max(0.0, float(t))
            self._raised(robot, legs.t)

    def on_visit(self, robot: str, node: int, t: float) -> None:
        """An accepted visit report: close the robot's leg and test it."""
        legs = self.robots.get(robot)
        if legs is None:
            return
        if t < legs.t:
            self.counters["late_legs"] += 1
            return
        a, duration = legs.node, t - legs.t
        legs.node, legs.t, legs.due = node, t, None
        self._raised(robot, t)
        if a == node or math.isnan(duration):
            return  # a dwell: no evidence about driving; the first leg: its start time is the robot's own
        bound, distance = self._leg(a, node)
        turns = bound - distance / self.speed
        legs.speeds.append(distance / max(duration - turns, 1e-9))  # type: ignore[union-attr]
        excess = duration - bound
        legs.longest = max(legs.longest, bound)
        legs.cusum = max(0.0, legs.cusum + excess - self.drift * bound - legs.charged)
        legs.charged = 0.0
        if excess <= 1e-9 * bound and legs.cusum == 0.0:  # on time (up to rounding), and not under suspicion
            legs.positive += bound / self.period
        beyond = not legs.beyond and self.factor < 1.0 and duration > self.beyond_slowdown(a, node)
        legs.beyond = False
        if beyond:
            self.counters["legs_beyond_slowdown"] += 1
        level = self.alarm_s + self.leg_term * legs.longest
        if legs.cusum > level or beyond:
            self._alarm(robot, legs, t, legs.cusum / level)
        elif legs.cusum == 0.0:
            legs.longest = 0.0

    def bound(self, a: int, b: int) -> float:
        """``plans.leg_bound`` of a -> b at nominal speed, remembered per pair (periods ask for every node of a
        tour)."""
        bound = self._bounds.get((a, b))
        if bound is None:
            bound = self._bounds[(a, b)] = leg_bound(self.graph, a, b, self.speed, self.turn_rate)
        return bound

    def _leg(self, a: int, b: int) -> tuple[float, float]:
        """(bound, graph distance) of a -> b, remembered per pair (every visit closes a leg)."""
        leg = self._legs.get((a, b))
        if leg is None:
            leg = self._legs[(a, b)] = (self.bound(a, b), self.graph.distance(a, b))
        return leg

    def beyond_slowdown(self, a: int, b: int) -> float:
        """The longest leg a -> b a good robot can drive in a known slowdown, plus one dwell (inf: none known)."""
        if self.factor >= 1.0:
            return math.inf
        bound = self.bound(a, b)
        driving = self.graph.distance(a, b) / self.speed
        return bound - driving + driving / self.factor + self.margin

    def check_open(self, robot: str, nodes: Iterable[int], until: float = math.inf) -> None:
        """Count the open leg of ``robot``, which owns ``nodes``, up to ``until`` at most (see the module
        docstring: the robot's watermark, before which every visit of it has arrived)."""
        legs = self.robots.get(robot)
        nodes = nodes if type(nodes) is tuple else tuple(nodes)
        if legs is None or math.isnan(legs.t):
            return
        now = min(self._latest_other(robot, legs.t), until)
        route = self._route_open.get(robot)  # per route object (kept between re-plans): no hash of a tour's nodes
        if route is None or route[0] is not nodes:
            route = self._route_open[robot] = (nodes, {})
            legs.due = None if nodes else math.inf  # no node: nothing to check
        if not nodes or legs.due is not None and now < legs.due and self.due_times:
            return
        found = route[1].get(legs.node)
        if found is None:
            found = route[1][legs.node] = self._open_bounds(legs.node, nodes)
        bound, beyond = found
        pending = now - legs.t - (1.0 + self.drift) * bound - legs.charged
        level = self.alarm_s + self.leg_term * max(legs.longest, bound)
        if pending > 0.0 and legs.cusum + pending > level:
            legs.charged += pending
            self._alarm(robot, legs, now, (legs.cusum + pending) / level)
        elif not legs.beyond and now - legs.t > beyond:
            legs.beyond = True
            self.counters["legs_beyond_slowdown"] += 1
            self._alarm(robot, legs, now)
        legs.due = self._due(legs, bound, beyond)

    def _due(self, legs: RobotLegs, bound: float, beyond: float) -> float:
        """When :meth:`check_open` can first alarm in this state on this route: its tests solved for now, less 1e-9."""
        level = self.alarm_s + self.leg_term * max(legs.longest, bound)
        wait = (1.0 + self.drift) * bound + legs.charged + max(0.0, level - legs.cusum)
        wait = wait if legs.beyond else min(wait, beyond)
        return legs.t + wait - 1e-9 * (1.0 + abs(legs.t) + wait)

    def quiet(self, routes: dict[str, tuple[int, ...]], robots: Iterable[str]) -> bool:
        """No :meth:`check_open` of ``robots`` on ``routes`` (objects last checked on) can alarm by the latest visit."""
        if not self.due_times:
            return False
        latest = self._first_t
        for r in robots:
            legs = self.robots.get(r)
            if legs is None or math.isnan(legs.t):
                continue  # not judged until it started
            kept, route = self._route_open.get(r), routes.get(r)
            if kept is None or route is None or kept[0] is not route:
                return False
            if legs.due is None and not route:
                legs.due = math.inf  # no node: nothing to check
            elif legs.due is None and latest - legs.t >= 0.49 * self.margin - 1e-9 * (1.0 + abs(legs.t)):
                found = kept[1].get(legs.node) or kept[1].setdefault(legs.node, self._open_bounds(legs.node, route))
                legs.due = self._due(legs, found[0], found[1])  # else visited within half a dwell (the least bound)
            if legs.due is not None and latest >= legs.due:
                return False
        return True

    def _latest_other(self, robot: str, default: float) -> float:
        """The latest last-visit time of the robots other than ``robot`` (``default``: none has one yet)."""
        if self._first is not None and self._first != robot:
            return self._first_t
        return self._second_t if self._second is not None else default

    def _raised(self, robot: str, t: float) -> None:
        """``robot``'s last visit time rose to ``t`` (it never falls): the two latest kept for :meth:`_latest_other`, not
        found by a scan of the team per robot checked (quadratic: 30 % of an adaptive museum run's CPU went to it)."""
        if self._first == robot:
            self._first_t = t
        elif self._first is None or t >= self._first_t:
            self._second, self._second_t = self._first, self._first_t
            self._first, self._first_t = robot, t
        elif self._second is None or t >= self._second_t:  # a rise of the runner-up too
            self._second, self._second_t = robot, t

    def _open_bounds(self, a: int, nodes: tuple[int, ...]) -> tuple[float, float]:
        """The longest leg bound and slowdown limit (:meth:`beyond_slowdown`) from ``a`` to any of ``nodes``,
        remembered per (a, nodes): a route changes at re-plans only."""
        key = (a, nodes)
        found = self._open.get(key)
        if found is None:
            found = self._open[key] = (max(self.bound(a, v) for v in nodes), math.inf if self.factor >= 1.0 else
                                       max(self.beyond_slowdown(a, v) for v in nodes))
        return found

    def _alarm(self, robot: str, legs: RobotLegs, t: float, excess: float = 1.0) -> None:
        """An alarm: ``excess`` levels' worth of CUSUM (at least one) weighs that many alarms."""
        if legs.negative == 0.0:
            self.pending += 1
        legs.negative += self.weight * max(1.0, excess)
        legs.alarms += 1
        legs.cusum, legs.longest = 0.0, 0.0
        self.counters["alarms"] += 1
        logger.info("%s: leg CUSUM alarm at t=%.1f (alarm %d)", robot, t, legs.alarms)

    def alarmed(self) -> list[str]:
        """The robots with an alarm not taken yet."""
        return [r for r, legs in self.robots.items() if legs.negative > 0.0]

    def take_negative(self, robot: str) -> float:
        """The robot's pending negative weight (its alarms), cleared; its positives stay for the tick."""
        legs = self.robots[robot]
        negative, legs.negative = legs.negative, 0.0
        self.pending -= negative > 0.0
        return negative

    def take(self, robot: str) -> tuple[float, float]:
        """The robot's pending (positive, negative) evidence weight, cleared."""
        legs = self.robots[robot]
        out = (legs.positive, legs.negative)
        legs.positive = legs.negative = 0.0
        self.pending -= out[1] > 0.0
        return out

    def judged(self, change: Transition) -> None:
        """A membership change: a robot just untrusted starts its slow tail afresh (:meth:`tail_speed`)."""
        legs = self.robots.get(change.robot)
        if legs is not None and not change.to_trusted and legs.speeds is not None:
            legs.speeds.clear()

    def anchor(self, robot: str) -> int:
        """The node the robot last reported (where it is, or the start of the leg it drives)."""
        return self.robots[robot].node

    def tail_speed(self, robot: str) -> float:
        """The robot's slow tail: the slowest of its last k driving legs' speeds, capped at nominal.

        Until k legs were seen the legs not seen yet count as stalls (:data:`STALL`): k is the window of
        M_k^r, and a robot whose slowest of k legs is unknown cannot be given a loop it may not drive. The
        window starts afresh when the robot is untrusted (:meth:`judged`): legs driven before its onset
        said its tail was nominal (museum, onset 600: a tail of 0.14 m/s from one slow leg left r3 two
        nodes, the team's max refresh 100-112 s against the bound's 70).
        """
        speeds = self.robots[robot].speeds
        assert speeds is not None
        if len(speeds) < self.window:
            return self.speed * STALL
        return min(self.speed, min(speeds))
