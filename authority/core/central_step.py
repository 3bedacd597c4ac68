"""The central monitor's period step (paper Fig. 2) as one function, beside the pseudocode it implements.

:func:`central_step` runs lines 3-20 of Fig. 2 for one period: it judges every live robot and applies
the observations to the trust ledger (``UpdateTrustModel``, lines 5 and 8), then decides, for every
robot whose membership changed, the reassignment (lines 13-15) or the return of all tasks (lines 17-18),
and re-plans the robots that stayed untrusted without help (ours, below).
It sends nothing and moves nothing: the core carries the decisions out (``tasks.TaskBoard``), in the
order they are returned. Decisions within one period see the owner table as the earlier ones leave it.
Line 2, "Do Every P Seconds", is ``windows.PeriodWindows`` (in event time).

Choices where the paper is silent (the statistics' own are in ``central_monitor.py``):

* Under the threshold judge (the paper's reference [10], ``threshold.py``) the rule decides membership
  from the same period's M_k^r; the beta model still observes (monitor.csv, trust.csv) but its
  transitions are neither noted nor acted on.
* Strategies that observe but do not act (naive, all-perform) get their transitions noted, nothing else.
* T in line 14 is the judge's trusted set without the robots found dead.
* Re-planning (where ``policy.replan_untrusted``): Fig. 2 plans only at the T -> Upsilon transition, so a
  robot whose first plan moved no node (no improving pair yet, e.g. the threshold rule condemning it at its
  first period) would never be helped. Every later period, each live robot that is still untrusted and has
  no assistor is planned for again by the same rule (line 14), after the period's transitions, in team
  order; a re-plan that finds a move is a decision without a transition, one that finds none decides nothing.
  Once a node has moved the robot is helped and nothing more is planned for it until it is trusted again.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from trustpatrol.authority.core.central_monitor import (
    PeriodReport, ReassignPlan, observe_period, plan_reassignment,
)
from trustpatrol.authority.core.threshold import ThresholdReport, ThresholdTrust
from trustpatrol.common.model.trust import Transition
from trustpatrol.common.model.trust_ledger import TrustLedger

if TYPE_CHECKING:
    from trustpatrol.common.model.config import MonitorConfig
    from trustpatrol.common.model.owners import OwnerTable
    from trustpatrol.common.model.refresh import RefreshTracker
    from trustpatrol.common.model.strategy import StrategyPolicy
    from trustpatrol.common.model.world import World

logger = logging.getLogger(__name__)

__all__ = ["Decision", "PeriodStep", "central_step", "judge_trusted"]


@dataclass(frozen=True, slots=True)
class Decision:
    """Fig. 2 lines 12-20 for one robot whose membership changed, or a re-plan of one that stayed untrusted.

    Attributes:
        transition: the change (``to_trusted`` False: T -> Upsilon); None for a re-plan.
        reassign: lines 14-15, the plan for an untrusted robot (its ``choice`` None: no node moves);
            None when nothing is reassigned (a return, or a strategy that does not act).
        return_all: line 18, the robot gets all its original tasks back.
    """

    transition: Transition | None
    reassign: ReassignPlan | None = None
    return_all: bool = False


@dataclass(frozen=True, slots=True)
class PeriodStep:
    """One period of Fig. 2: the judgements (lines 3-11), the threshold rule's report, the decisions."""

    report: PeriodReport
    threshold: ThresholdReport | None
    decisions: tuple[Decision, ...]


def judge_trusted(ledger: TrustLedger, threshold: ThresholdTrust | None) -> frozenset[str]:
    """T: the trusted set of the run's judge (the threshold rule's when there is one, else the beta model's)."""
    return threshold.trusted() if threshold is not None else ledger.trusted()


def central_step(
    tracker: RefreshTracker,
    ledger: TrustLedger,
    owners: OwnerTable,
    policy: StrategyPolicy,
    now: float,
    *,
    world: World,
    monitor: MonitorConfig,
    speed: float,
    live: Sequence[str],
    excused: Iterable[str] = (),
    threshold: ThresholdTrust | None = None,
) -> PeriodStep:
    """One period of Fig. 2 (see the module docstring); updates ``ledger`` (and ``threshold``) only.

    Args:
        tracker: visit history and ownership (read).
        ledger: the trust ledger; this period's observations are applied to it.
        owners: the owner table (read; the decisions say how it should change).
        policy: the run's strategy policy (its judge, and whether the monitor acts).
        now: the statistics' time (the period's end, or the latest accepted visit if later).
        world: the graph and P (the window of A_k^r).
        monitor: rho, sigma_ddof and sigma_floor of the thresholds.
        speed: a good robot's nominal speed (m/s).
        live: the robots to judge, in team order (the ones found dead are left out).
        excused: former assistors treated like assistors (``TaskBoard.excused``).
        threshold: the threshold rule; required under ``policy.judge == "threshold"``.

    Raises:
        ValueError: a threshold judge without its rule.
    """
    excused = frozenset(excused)
    # 2: Do Every P Seconds                                 (the caller's tick; A_k^r over the last P)
    # 3: for all r : Robots do
    # 4:   if (M_k^r > theta_M_r) and (r not in Assistors) then
    # 5:     UpdateTrustModel(r, beta)
    # 6:   else
    # 7:     if A_k^r < theta_A_r then
    # 8:       UpdateTrustModel(r, alpha)
    report = observe_period(
        tracker, ledger, now, world.period, rho=monitor.rho, ddof=monitor.sigma_ddof,
        sigma_floor=monitor.sigma_floor, robots=live, excused=excused,
    )
    rule: ThresholdReport | None = None
    changes = report.transitions
    if policy.judge == "threshold":  # ref. [10] decides T -> Upsilon and back on the same M_k^r
        if threshold is None:
            raise ValueError("authority/core/central_step.py: central_step: the threshold judge needs its rule")
        rule, changes = _threshold_changes(threshold, report, ledger, excused)
    trusted = judge_trusted(ledger, threshold) & frozenset(live)
    working = dict(owners.view())  # the table as the decisions so far leave it
    decisions: list[Decision] = []
    # 12: for all r : Robots do
    for change in changes:
        r = change.robot
        if not policy.central_acts:  # observed and noted, never acted on
            decisions.append(Decision(change))
        elif not change.to_trusted:
            # 13: if r in T -> r in Upsilon then
            # 14:   g <- select in T and N_r                (the best (g, v) pair: central_monitor.py)
            plan = plan_reassignment(world.graph, working, r, trusted, report.judgement(r).max_refresh_s, speed)
            if plan.choice is not None:
                working[plan.choice.node] = plan.choice.helper
            # 15:   SendReassignTaskMessage(r, g)
            decisions.append(Decision(change, reassign=plan))
        else:
            # 17: if r in Upsilon -> r in T then
            # 18:   SendReturnAllTasksMessage(r)
            working.update(dict.fromkeys(owners.original[r], r))
            decisions.append(Decision(change, return_all=True))
    if policy.central_acts and policy.replan_untrusted:
        changed = {change.robot for change in changes}
        for r in live:  # still untrusted, not helped yet: plan again (see the module docstring)
            if r in trusted or r in changed or ledger.assisted_by(r):
                continue
            plan = plan_reassignment(world.graph, working, r, trusted, report.judgement(r).max_refresh_s, speed)
            if plan.choice is not None:
                working[plan.choice.node] = plan.choice.helper
                decisions.append(Decision(None, reassign=plan))
    return PeriodStep(report, rule, tuple(decisions))


def _threshold_changes(
    threshold: ThresholdTrust, report: PeriodReport, ledger: TrustLedger, excused: frozenset[str]
) -> tuple[ThresholdReport, tuple[Transition, ...]]:
    """The threshold rule's membership changes this period, as ledger-style transitions."""
    m = {j.robot: j.max_refresh_s for j in report.judgements}
    rule = threshold.update(m, excused=ledger.assistors() | excused)
    snaps = {s.robot: s for s in ledger.snapshots()}
    changes = tuple(Transition(c.robot, c.to_trusted, snaps[c.robot].tau, snaps[c.robot].gamma)
                    for c in rule.transitions)
    return rule, changes
