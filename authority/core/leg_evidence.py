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
  (:func:`drift_for`): every second past the bound is evidence. The alarm level is what one
  known transient slowdown can cost (``robots.slowdown_*``: a slowdown of duration S at factor f costs
  ``(1 - f) S`` plus the leg started at its very end, ``(1/f - 1) E_max``), plus a margin of one dwell
  (a full turn in place, ``2 pi / turn_rate``: the largest manoeuvre of the kinematic model, for a
  robot that turns around at a node). Visit stamps are leg arrival times computed by the robot's core,
  so a real process's scheduling delays do not enter leg durations; the margin needs no more.
  Persistence is what tells a poor robot from a transient slowdown: a slowdown alone can never reach
  the alarm; a robot that stays slow reaches it after about ``alarm_s / (T/E - 1 - DRIFT)`` legs' worth
  of bound (museum, noise on: the alarm is 126 s, reached by the paper's poor robot, at 2.7 E per leg on
  average, after a median 5.1 P over seeds 1-20, at most 11.2 P; noise off: the margin alone, within one
  or two slow legs, at most 1 P).
* Evidence for the beta model (whose confidence test stays the decision rule): an alarm is one negative
  observation of weight ``alarm_weight`` (:func:`alarm_weight`: the fewest unit negatives that take a
  robot with one unit positive from the prior to untrusted, so an alarm against a fresh robot condemns it
  and one against a robot with a history of on-time driving does not); an on-time leg is a positive of
  weight ``E / P`` (one period of on-time driving weighs one positive, the paper's unit), but only while
  the CUSUM is at 0: a robot under suspicion earns no credit, so the poor robot's occasional fast leg
  (its speed clipped at nominal, 16 % of its draws) does not buy it out of the first alarm, while a good
  robot's credit resumes as soon as it has driven off a slowdown.
* A robot that stalls on a leg reports nothing, so each period also counts the *open* leg: the time since
  its last visit beyond the longest bound of a leg to any node it owns is excess it has certainly
  incurred already (the open gap of a node, counted as Fig. 2's M_k^r counts it). The open leg is
  measured up to the latest visit stamp of the *other* robots, not to the authority's clock: in event
  time, so a run whose reports arrive late (a loaded machine) does not make every robot look stalled.
  What an alarm charged of an open leg is not charged again when the leg ends.
* A robot's first leg starts when the robot heard the RunStart (a real process may start seconds late):
  its acknowledgement of the RunStart carries that stamp (:meth:`LegEvidence.started`; the first one
  counts, a later copy only makes the leg look shorter). Without it the first leg is not judged. So the
  test needs no start-up grace.
* A dwell (a one-node route: the robot turns in place) says nothing about driving speed: no evidence.
  That is also the hysteresis of the re-planner: a slow robot left with one node cannot be re-trusted
  by it. A visit stamped before the robot's previous one (a late retransmission) is counted and skipped.
"""

from __future__ import annotations

import logging
import math
from collections import Counter, deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

from trustpatrol.common.model.plans import leg_bound
from trustpatrol.common.model.trust import confidence, expected_trust

if TYPE_CHECKING:
    from trustpatrol.common.model.graph import PatrolGraph
    from trustpatrol.common.model.trust import TrustParams

logger = logging.getLogger(__name__)

__all__ = ["DRIFT", "LegEvidence", "RobotLegs", "alarm_level", "alarm_weight", "drift_for", "longest_leg"]


def alarm_weight(params: TrustParams, limit: int = 10_000) -> float:
    """The fewest unit negatives that make Beta(2, 1 + n) untrusted under ``params`` (see the module docstring)."""
    for n in range(1, limit):
        alpha, beta = 2.0, 1.0 + n
        if expected_trust(alpha, beta) < params.theta_tau and confidence(alpha, beta, params.eps) > params.theta_gamma:
            return float(n)
    raise ValueError(f"leg_evidence.py: no negative count up to {limit} untrusts a robot under {params}")


def alarm_level(turn_rate: float, longest_leg_s: float, slowdown_s: float, slowdown_factor: float,
                slowdown_rate_per_h: float) -> float:
    """The CUSUM's alarm level (s of excess): one known slowdown's worst cost plus one dwell of margin."""
    margin = 2.0 * math.pi / turn_rate
    if slowdown_rate_per_h <= 0.0 or slowdown_s <= 0.0 or not 0.0 < slowdown_factor < 1.0:
        return margin
    return (1.0 - slowdown_factor) * slowdown_s + (1.0 / slowdown_factor - 1.0) * longest_leg_s + margin


def drift_for(slowdown_rate_per_h: float, slowdown_s: float) -> float:
    """The CUSUM's reference value: :data:`DRIFT` where transient slowdowns are known, else 0."""
    return DRIFT if slowdown_rate_per_h > 0.0 and slowdown_s > 0.0 else 0.0


def longest_leg(graph: PatrolGraph, routes: Mapping[str, tuple[int, ...]], speed: float, turn_rate: float) -> float:
    """The longest leg bound of ``routes`` (robot -> route order) at ``speed`` (a dwell when none has two nodes)."""
    legs = [leg_bound(graph, a, b, speed, turn_rate)
            for order in routes.values() if len(order) > 1 for a, b in zip(order, (*order[1:], order[0]))]
    return max(legs, default=2.0 * math.pi / turn_rate)


#: The CUSUM's reference value, in units of a leg's bound (see the module docstring).
DRIFT = 0.5
#: The speed, as a share of nominal, assumed for a leg not seen yet when a robot's slow tail is estimated.
STALL = 1e-3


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


class LegEvidence:
    """Leg-time evidence of every robot (see the module docstring)."""

    def __init__(self, graph: PatrolGraph, starts: Mapping[str, int], *, speed: float, turn_rate: float,
                 period: float, alarm_s: float, alarm_weight: float, window: int, drift: float = 0.0) -> None:
        """Every robot starts at its start node at t = 0.

        Args:
            graph: the patrol graph.
            starts: robot -> the node it starts at (its first route node).
            speed: the nominal speed (m/s).
            turn_rate: the robots' turn rate (rad/s).
            period: P (s): an on-time leg of bound E weighs E / P.
            alarm_s: the CUSUM's alarm level (:func:`alarm_level`).
            alarm_weight: an alarm's negative weight (:func:`alarm_weight`).
            window: how many recent driving legs a robot's slow tail is taken over (k of M_k^r).
            drift: the CUSUM's reference value in units of a leg's bound (:func:`drift_for`).
        """
        self.graph, self.speed, self.turn_rate = graph, float(speed), float(turn_rate)
        self.period, self.alarm_s, self.weight = float(period), float(alarm_s), float(alarm_weight)
        self.window, self.drift = window, float(drift)
        self.robots = {r: RobotLegs(v, math.nan, speeds=deque(maxlen=window)) for r, v in starts.items()}
        self.counters: Counter[str] = Counter()

    def started(self, robot: str, t: float) -> None:
        """``robot`` acknowledged the RunStart at its time ``t``: its first leg starts then."""
        legs = self.robots.get(robot)
        if legs is not None and math.isnan(legs.t) and math.isfinite(t):
            legs.t = max(0.0, float(t))

    def on_visit(self, robot: str, node: int, t: float) -> None:
        """An accepted visit report: close the robot's leg and test it."""
        legs = self.robots.get(robot)
        if legs is None:
            return
        if t < legs.t:
            self.counters["late_legs"] += 1
            return
        a, duration = legs.node, t - legs.t
        legs.node, legs.t = node, t
        if a == node or math.isnan(duration):
            return  # a dwell: no evidence about driving; the first leg: its start time is the robot's own
        bound = leg_bound(self.graph, a, node, self.speed, self.turn_rate)
        turns = bound - self.graph.distance(a, node) / self.speed
        legs.speeds.append(self.graph.distance(a, node) / max(duration - turns, 1e-9))  # type: ignore[union-attr]
        excess = duration - bound
        legs.cusum = max(0.0, legs.cusum + excess - self.drift * bound - legs.charged)
        legs.charged = 0.0
        if excess <= 1e-9 * bound and legs.cusum == 0.0:  # on time (up to rounding), and not under suspicion
            legs.positive += bound / self.period
        if legs.cusum > self.alarm_s:
            self._alarm(robot, legs, t)

    def check_open(self, robot: str, nodes: Iterable[int]) -> None:
        """Count the open leg of ``robot``, which owns ``nodes`` (see the module docstring)."""
        legs = self.robots.get(robot)
        nodes = list(nodes)
        if legs is None or not nodes or math.isnan(legs.t):
            return
        now = max((other.t for r, other in self.robots.items() if r != robot and not math.isnan(other.t)),
                  default=legs.t)
        longest = (1.0 + self.drift) * max(leg_bound(self.graph, legs.node, v, self.speed, self.turn_rate) for v in nodes)
        pending = now - legs.t - longest - legs.charged
        if pending > 0.0 and legs.cusum + pending > self.alarm_s:
            legs.charged += pending
            self._alarm(robot, legs, now)

    def _alarm(self, robot: str, legs: RobotLegs, t: float) -> None:
        legs.negative += self.weight
        legs.alarms += 1
        legs.cusum = 0.0
        self.counters["alarms"] += 1
        logger.info("%s: leg CUSUM alarm at t=%.1f (alarm %d)", robot, t, legs.alarms)

    def alarmed(self) -> list[str]:
        """The robots with an alarm not taken yet."""
        return [r for r, legs in self.robots.items() if legs.negative > 0.0]

    def take_negative(self, robot: str) -> float:
        """The robot's pending negative weight (its alarms), cleared; its positives stay for the tick."""
        legs = self.robots[robot]
        negative, legs.negative = legs.negative, 0.0
        return negative

    def take(self, robot: str) -> tuple[float, float]:
        """The robot's pending (positive, negative) evidence weight, cleared."""
        legs = self.robots[robot]
        out = (legs.positive, legs.negative)
        legs.positive = legs.negative = 0.0
        return out

    def anchor(self, robot: str) -> int:
        """The node the robot last reported (where it is, or the start of the leg it drives)."""
        return self.robots[robot].node

    def tail_speed(self, robot: str) -> float:
        """The robot's slow tail: the slowest of its last k driving legs' speeds, capped at nominal.

        Until k legs were seen the legs not seen yet count as stalls (:data:`STALL`): k is the window of
        M_k^r, and a robot whose slowest of k legs is unknown cannot be given a loop it may not drive.
        """
        speeds = self.robots[robot].speeds
        assert speeds is not None
        if len(speeds) < self.window:
            return self.speed * STALL
        return min(self.speed, min(speeds))
