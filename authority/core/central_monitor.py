"""The central observation and assignment of the paper (Fig. 2), as pure functions.

Every patrol period P the monitor judges each robot r:

* ``M = tracker.running_max(r, now)`` (M_k^r) and ``A = tracker.average_refresh(r, now, P)`` (A_k^r);
* ``theta_M`` and ``theta_A`` by :func:`common.model.leave_one_out.leave_one_out_threshold` over the *trusted* robots
  other than r (eq. 4, 5; the paper's eq. 5 keeps r in, a departure explained in docs/architecture.md);
* Fig. 2 lines 4-9: if ``M > theta_M`` and r is not an assistor, a negative observation; otherwise, if
  ``A < theta_A``, a positive one. An assistor whose M exceeds its threshold is *excused* (Fig. 2 falls
  through to the A test, so it can still earn a positive).

Choices where the paper is silent:

* All statistics and thresholds of a period are computed first, against the trusted set as it was at the
  start of the period, and only then are the observations applied. The result does not depend on the order
  in which robots are judged, and a robot condemned in this period does not change its team-mates'
  thresholds until the next one.
* A threshold is None (no judgement on that metric) when fewer than two other trusted robots remain.

The reassignment rule (Fig. 2 line 14, "g <- select in T and N_r", and Section V.C.2: "reassigns tasks
optimally to a neighboring robot if providing assistance would result in an improved max refresh time"):
:func:`plan_reassignment` evaluates every pair (g, v) of a trusted neighbour g of r and a node v of r, and
picks the pair minimising ``max(expected_g, expected_r)``, where

* ``expected_g = plan_route(nodes(g) + v).length / nominal_speed`` (g is a good performer), and
* ``expected_r = plan_route(nodes(r) - v).length / observed_speed(r)`` with the observed speed estimated as
  ``plan_route(nodes(r)).length / M_r``, capped at the nominal speed;

it reassigns only if that pair's ``expected_g < M_r``. A robot keeps at least one node. A neighbour is a
robot owning a node joined by a graph edge to one of r's nodes (N_r: ``common/model/owners.neighbours``).
Ties go to the smaller ``expected_g``, then to the robot and node that come first (natural robot order,
smallest node id).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Final, NamedTuple

from trustpatrol.common.model.owners import neighbours
from trustpatrol.common.model.leave_one_out import leave_one_out_thresholds
from trustpatrol.common.model.refresh import RefreshTracker, robot_statistics
from trustpatrol.common.model.route import plan_route
from trustpatrol.common.model.trust import Transition
from trustpatrol.common.model.trust_ledger import TrustLedger

if TYPE_CHECKING:
    from trustpatrol.common.model.graph import PatrolGraph

logger = logging.getLogger(__name__)

__all__ = [
    "CENTRAL_OBSERVER",
    "RobotJudgement",
    "PeriodReport",
    "period_statistics",
    "thresholds",
    "judge",
    "observe_period",
    "still_tainted",
    "estimate_speed",
    "Candidate",
    "ReassignPlan",
    "plan_reassignment",
]

#: Observer name of the central monitor's observations in the trust ledger.
CENTRAL_OBSERVER: Final = "central"

NEGATIVE: Final = "negative"
POSITIVE: Final = "positive"
NONE: Final = "none"


class RobotJudgement(NamedTuple):
    """One robot's line of one period (a NamedTuple: eight a period, and a frozen dataclass sets each field through
    object.__setattr__).

    Attributes:
        robot: the robot judged.
        max_refresh_s: M_k^r at the period's end.
        avg_refresh_s: A_k^r over the period.
        theta_m: threshold on M (None: not enough other trusted robots).
        theta_a: threshold on A (None likewise).
        observation: ``"negative"``, ``"positive"`` or ``"none"``.
        excused: M exceeded theta_m but the robot is an assistor, so no negative was given.
        trusted: membership after the observation was applied (before it, for an unapplied judgement).
    """

    robot: str
    max_refresh_s: float
    avg_refresh_s: float
    theta_m: float | None
    theta_a: float | None
    observation: str
    excused: bool
    trusted: bool


@dataclass(frozen=True, slots=True)
class PeriodReport:
    """The outcome of one monitor period: a judgement per robot and the membership changes it caused."""

    t: float
    judgements: tuple[RobotJudgement, ...]
    transitions: tuple[Transition, ...]

    def judgement(self, robot: str) -> RobotJudgement:
        """The judgement of ``robot`` (KeyError if it was not judged)."""
        for j in self.judgements:
            if j.robot == robot:
                return j
        raise KeyError(robot)


def period_statistics(
    tracker: RefreshTracker, robots: Iterable[str], now: float, period: float
) -> tuple[dict[str, float], dict[str, float]]:
    """M_k^r and A_k^r of every robot at ``now`` (A over the last ``period`` seconds)."""
    return robot_statistics(tracker, robots, now, period)


def thresholds(
    values: Mapping[str, float],
    reference: Iterable[str],
    *,
    rho: float,
    ddof: int,
    sigma_floor: float,
) -> dict[str, float | None]:
    """The leave-one-out threshold (eq. 4/5) of every robot in ``values`` against the ``reference`` robots."""
    return leave_one_out_thresholds(values, reference, rho=rho, ddof=ddof, sigma_floor=sigma_floor)


def judge(
    m: float, a: float, theta_m: float | None, theta_a: float | None, assisting: bool
) -> tuple[str, bool]:
    """Fig. 2 lines 4-9 for one robot: ``(observation, excused)``."""
    over = theta_m is not None and m > theta_m
    if over and not assisting:
        return NEGATIVE, False
    if theta_a is not None and a < theta_a:
        return POSITIVE, over
    return NONE, over


def observe_period(
    tracker: RefreshTracker,
    ledger: TrustLedger,
    now: float,
    period: float,
    *,
    rho: float,
    ddof: int,
    sigma_floor: float,
    robots: Sequence[str] | None = None,
    observer: str = CENTRAL_OBSERVER,
    excused: Iterable[str] = (),
) -> PeriodReport:
    """Run one period of Fig. 2's observation part and apply it to ``ledger``.

    Args:
        tracker: visit history and ownership.
        ledger: the trust ledger (updated in place) and its Assistors.
        now: the period's end.
        period: P, the window of A_k^r.
        rho, ddof, sigma_floor: threshold parameters (see ``leave_one_out_threshold``).
        robots: robots to judge, in this order; default: every robot of the ledger.
        observer: observer name of the observations.
        excused: robots treated like assistors in addition to ``ledger.assistors()`` (the authority passes
            former assistors whose statistics still hold refresh intervals from their assisting time).

    Returns:
        The judgements and the transitions, both in ``robots`` order.
    """
    robots = list(ledger.robots if robots is None else robots)
    m, a = period_statistics(tracker, robots, now, period)
    reference = ledger.trusted() & frozenset(robots)  # a robot left out (found dead) is no reference either
    theta_m = thresholds(m, reference, rho=rho, ddof=ddof, sigma_floor=sigma_floor)
    theta_a = thresholds(a, reference, rho=rho, ddof=ddof, sigma_floor=sigma_floor)
    assistors = ledger.assistors() | frozenset(excused)
    judgements: list[RobotJudgement] = []
    transitions: list[Transition] = []
    for r in robots:
        observation, is_excused = judge(m[r], a[r], theta_m[r], theta_a[r], r in assistors)
        if observation != NONE:
            change = ledger.observe(r, observation == POSITIVE, observer=observer)
            if change is not None:
                transitions.append(change)
        judgements.append(RobotJudgement(r, m[r], a[r], theta_m[r], theta_a[r], observation, is_excused,
                                         ledger.is_trusted(r)))
    return PeriodReport(t=now, judgements=tuple(judgements), transitions=tuple(transitions))


def still_tainted(tracker: RefreshTracker, robot: str, released: float) -> bool:
    """Whether ``robot``'s M_k^r can still reach back to time ``released``.

    True while a refresh interval of its window, or the open gap of one of its current nodes, began at or
    before ``released`` (the authority keeps a former assistor excused until this turns False).
    """
    if any(t - sample <= released for t, _, sample in tracker.window(robot)):
        return True
    return any(tracker.last_visit(v) <= released for v in tracker.nodes_of(robot))


# ----------------------------------------------------------------------------------- reassignment


def estimate_speed(route_length: float, max_refresh: float, nominal_speed: float) -> float:
    """Observed speed of a robot looping a route: ``route_length / max_refresh``, capped at ``nominal_speed``.

    A robot with no refresh yet (``max_refresh <= 0``) or an empty route is assumed nominal.
    """
    if max_refresh <= 0.0 or route_length <= 0.0:
        return nominal_speed
    return min(nominal_speed, route_length / max_refresh)


@dataclass(frozen=True, slots=True)
class Candidate:
    """One (helper, node) pair and the expected refresh (s) of helper and assisted robot afterwards."""

    helper: str
    node: int
    expected_helper_s: float
    expected_robot_s: float

    @property
    def criterion(self) -> float:
        """The expected max refresh of the two robots: ``max(expected_helper_s, expected_robot_s)``."""
        return max(self.expected_helper_s, self.expected_robot_s)


@dataclass(frozen=True, slots=True)
class ReassignPlan:
    """The outcome of :func:`plan_reassignment`.

    Attributes:
        robot: the untrusted robot.
        max_refresh_s: its M_r at decision time.
        choice: the pair to reassign, or None.
        reason: ``"ok"``, ``"single node"`` (r keeps its last node), ``"no trusted neighbour"``, or
            ``"no improvement"`` (the best pair's ``expected_helper_s >= max_refresh_s``).
        best: the best pair even when it is not chosen (None if there was no candidate).
        candidates: every pair evaluated, in evaluation order (natural robot order, then node id).
    """

    robot: str
    max_refresh_s: float
    choice: Candidate | None
    reason: str
    best: Candidate | None
    candidates: tuple[Candidate, ...]


def plan_reassignment(
    graph: PatrolGraph,
    owners: Mapping[int, str],
    robot: str,
    trusted: Iterable[str],
    max_refresh: float,
    nominal_speed: float,
) -> ReassignPlan:
    """Choose the node of ``robot`` to hand to a trusted neighbour (see the module docstring for the rule).

    Args:
        graph: the patrol graph.
        owners: the current owner table, node -> robot.
        robot: the robot that just became untrusted.
        trusted: the trusted set T.
        max_refresh: M_r, the robot's running max refresh now (s).
        nominal_speed: a good robot's speed (m/s).
    """
    if nominal_speed <= 0.0 or not math.isfinite(nominal_speed):
        raise ValueError(f"central_monitor.py: nominal_speed must be finite and > 0, got {nominal_speed!r}")
    mine = sorted(n for n, r in owners.items() if r == robot)
    if len(mine) <= 1:
        return ReassignPlan(robot, max_refresh, None, "single node", None, ())
    trusted_set = frozenset(trusted)
    helpers = [g for g in neighbours(graph, owners, robot) if g in trusted_set]  # N_r in natural robot order
    if not helpers:
        return ReassignPlan(robot, max_refresh, None, "no trusted neighbour", None, ())
    speed = estimate_speed(plan_route(graph, mine).length, max_refresh, nominal_speed)
    remaining = {v: plan_route(graph, [n for n in mine if n != v]).length / speed for v in mine}
    candidates: list[Candidate] = []
    for g in helpers:
        theirs = [n for n, r in owners.items() if r == g]
        for v in mine:
            expected_g = plan_route(graph, [*theirs, v]).length / nominal_speed
            candidates.append(Candidate(g, v, expected_g, remaining[v]))
    best = min(candidates, key=lambda c: (c.criterion, c.expected_helper_s))  # min keeps the first of ties
    if best.expected_helper_s < max_refresh:
        return ReassignPlan(robot, max_refresh, best, "ok", best, tuple(candidates))
    return ReassignPlan(robot, max_refresh, None, "no improvement", best, tuple(candidates))
