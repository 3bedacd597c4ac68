"""The strategies as data: what each one switches on, in one table (pure).

Runtime code (cores, drivers, launcher, CLI) never compares a strategy name: it asks the run's
:class:`StrategyPolicy`. Adding a strategy is adding one row here (and the module that implements any
new behaviour it switches on); the scenario's ``strategy`` field, the CLI's choices and the
experiment's list all come from :data:`POLICIES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Judge = Literal["beta", "threshold", "legs"]
Planner = Literal["paper", "repartition"]


@dataclass(frozen=True, slots=True)
class StrategyPolicy:
    """What one strategy does.

    Attributes:
        name: the strategy's name in scenarios and on the command line.
        summary: one line for help texts.
        central_observes: the authority's central monitor (Fig. 2) judges every robot each period.
        central_acts: the authority moves tasks on the central monitor's transitions (reassign / return).
        local_monitor: every robot runs a local monitor (Fig. 3): it hears its neighbours' visits, reports
            trust observations to the authority (which applies them) and assists untrusted neighbours.
        judge: who decides trusted / untrusted on the central monitor's statistics: the beta model with
            its confidence test, or the running-max threshold of the paper's reference [10]; ``legs``: the
            beta model fed by a sequential test on each robot's leg times against its own kinematic bound
            (``authority/core/leg_evidence.py``, beyond the paper).
        failover: a robot found dead has its nodes re-partitioned among the live robots.
        poor_active: the scenario's poor performers perform poorly (False: every robot is nominal).
        planner: what the central monitor does when it acts: ``paper`` moves one node to a neighbour
            (Fig. 2 line 14); ``repartition`` re-plans the whole assignment over the trusted robots and the
            slow ones' shares (``authority/core/adaptive_step.py``, beyond the paper).
        searched_plan: the run starts from the best static assignment a search finds by simulating
            candidate plans with the poor performers known at t = 0 (``deploy/clairvoyant.py``): a bound,
            not a strategy to deploy.
        replan_untrusted: where the central monitor acts, a robot that stays untrusted and has no helper yet
            (its transition's plan moved no node) is planned for again every period, not only at the
            transition (``authority/core/central_step.py``).
    """

    name: str
    summary: str
    central_observes: bool
    central_acts: bool
    local_monitor: bool
    judge: Judge
    failover: bool
    poor_active: bool
    planner: Planner = "paper"
    searched_plan: bool = False
    replan_untrusted: bool = False

    @property
    def applies_observations(self) -> bool:
        """The authority applies the trust observations robots report (only local monitors send them)."""
        return self.local_monitor

    @property
    def decides_on_arrival(self) -> bool:
        """Some decision still depends on when a message arrives, not only on its stamp: the leg test raises
        its alarms on the visit that arrives, planned from the other robots' reports that have arrived
        (``common/runtime/timing.py`` judges such runs on timer lateness and delivery lag as well). Local
        monitors do not: their checks wait for watermarks, and the authority answers their trust queries and
        assist claims as of their stamps (``authority/core/ask_order.py``)."""
        return self.judge == "legs"

    @property
    def robots_hear_visits(self) -> bool:
        """Robots subscribe to each other's visit reports (their local monitors watch neighbour nodes)."""
        return self.local_monitor


POLICIES: dict[str, StrategyPolicy] = {p.name: p for p in (
    StrategyPolicy("naive", "trust is observed and reported, no task ever moves",
                   central_observes=True, central_acts=False, local_monitor=False, judge="beta",
                   failover=False, poor_active=True),
    StrategyPolicy("central", "the authority's monitor judges every robot and moves tasks (paper Fig. 2)",
                   central_observes=True, central_acts=True, local_monitor=False, judge="beta",
                   failover=True, poor_active=True, replan_untrusted=True),
    StrategyPolicy("local", "each robot's monitor judges its neighbours and assists them (paper Fig. 3)",
                   central_observes=False, central_acts=False, local_monitor=True, judge="beta",
                   failover=True, poor_active=True),
    StrategyPolicy("all-perform", "no poor performer: the reference of a healthy team",
                   central_observes=True, central_acts=False, local_monitor=False, judge="beta",
                   failover=False, poor_active=False),
    StrategyPolicy("threshold", "the baseline of the paper's ref. [10]: untrusted above mean + 1 sd, acts as central",
                   central_observes=True, central_acts=True, local_monitor=False, judge="threshold",
                   failover=True, poor_active=True, replan_untrusted=True),
    StrategyPolicy("adaptive", "beyond the paper: leg-time evidence per robot, whole re-partition around the untrusted",
                   central_observes=True, central_acts=True, local_monitor=False, judge="legs",
                   failover=True, poor_active=True, planner="repartition"),
    StrategyPolicy("clairvoyant", "a bound, not for deployment: the best static plan for the poor robots known at t=0",
                   central_observes=True, central_acts=False, local_monitor=False, judge="beta",
                   failover=False, poor_active=True, searched_plan=True),
)}

#: Every strategy name, in the paper's order then the baselines.
STRATEGY_NAMES: tuple[str, ...] = tuple(POLICIES)


def policy_for(name: str) -> StrategyPolicy:
    """The policy of strategy ``name``.

    Raises:
        ValueError: ``name`` is not a strategy (the message lists the strategies).
    """
    try:
        return POLICIES[name]
    except KeyError:
        raise ValueError(f"strategy: {name!r} is not one of {', '.join(STRATEGY_NAMES)}") from None


def poor_performers(poor: list[str] | tuple[str, ...] | frozenset[str], policy: StrategyPolicy) -> frozenset[str]:
    """The robots that really perform poorly in a run: the scenario's ``robots.poor`` where the policy lets them."""
    return frozenset(poor) if policy.poor_active else frozenset()
