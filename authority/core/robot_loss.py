"""Robots whose process died, and the fail-over of their nodes (pure; the plan itself is ``failover.py``).

Choices where the brief and the paper are silent:

* A robot whose process dies (the shell feeds ``RobotLost`` when its liveliness token disappears) is
  marked failed, no longer judged nor a reference for thresholds, and messages outstanding to it are
  cancelled. Where the policy has fail-over (central, threshold and local) its current nodes are
  re-partitioned at once among the live robots, minimising the team's expected max refresh; each receiver
  gets ReassignTask(reason "failed") and becomes an assistor of the dead robot (excused, as the paper
  excuses assistors). Local does the same as central: Fig. 3 moves one node per assistor and gives it back
  when the owner is trusted again, which never covers all of a dead robot's nodes; only the authority sees
  every token and holds the owner table. Naive and all-perform patrol the initial partition by
  definition: nothing moves, the nodes' gaps grow.
* A loss is ignored before the run start and from ``duration_s`` on (robots leave at the end), and for a
  robot already failed.
* A robot declared failed whose token comes back (a partition longer than the lease ended) was never told
  it had failed, so it kept patrolling its own nodes; it is judged again from then on and, where its nodes
  were handed over, they return to it as on a return to trusted (ReturnAllTasks to it and to the holders),
  so nobody patrols them twice.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING

from trustpatrol.authority.core.announcer import RunAnnouncer
from trustpatrol.authority.core.central_monitor import estimate_speed
from trustpatrol.authority.core.failover import FailoverPlan, failover_helpers, plan_failover
from trustpatrol.authority.core.tasks import TaskBoard
from trustpatrol.common.model.route import plan_route
from trustpatrol.common.wire.contract import Action

if TYPE_CHECKING:
    from trustpatrol.common.model.graph import PatrolGraph
    from trustpatrol.common.model.refresh import RefreshTracker
    from trustpatrol.common.model.strategy import StrategyPolicy
    from trustpatrol.common.model.trust_ledger import TrustLedger
    from trustpatrol.common.wire.reliable import ReliableSender

logger = logging.getLogger(__name__)

__all__ = ["RobotFailures"]


class RobotFailures:
    """Which robots are dead, and what their loss and return change (see the module docstring)."""

    def __init__(
        self,
        robots: list[str],
        graph: PatrolGraph,
        policy: StrategyPolicy,
        *,
        duration_s: float,
        speed: float,
        tasks: TaskBoard,
        announcer: RunAnnouncer,
        tracker: RefreshTracker,
        ledger: TrustLedger,
        sender: ReliableSender,
        trusted: Callable[[], frozenset[str]],
        latest: Callable[[], float],
        counters: Counter[str],
        rejected: Counter[str],
    ) -> None:
        """Nobody has failed yet.

        Args:
            robots: the team, in team order.
            graph: the patrol graph.
            policy: the run's policy (``failover``).
            duration_s: the run's sim duration (losses from then on are robots leaving).
            speed: a good robot's nominal speed.
            tasks: the owner table's board (the hand-over and the return go through it).
            announcer: RunStart (a loss before it is ignored; a dead robot is not waited for).
            tracker: the refresh tracker (helpers' observed speeds).
            ledger: the trust ledger (assistors).
            sender: the authority's reliable sender (messages to a dead robot are cancelled).
            trusted: the judge's trusted set now.
            latest: the latest accepted visit time.
            counters: the core's event counters.
            rejected: the core's rejection counters.
        """
        self.robots = robots
        self._team = frozenset(robots)
        self._graph = graph
        self._policy = policy
        self._duration_s = duration_s
        self._speed = speed
        self._tasks = tasks
        self._announcer = announcer
        self._tracker = tracker
        self._ledger = ledger
        self._sender = sender
        self._trusted = trusted
        self._latest = latest
        self._counters = counters
        self._rejected = rejected
        self.failed: dict[str, float] = {}  # robot -> sim time its process was found dead
        self.failovers: list[FailoverPlan] = []
        self._active = tuple(robots)

    def active(self) -> tuple[str, ...]:
        """The team without the robots found dead, in team order (kept: the authority asks after every visit)."""
        return self._active

    def _failed_changed(self) -> None:
        self._active = tuple(r for r in self.robots if r not in self.failed)

    def lost(self, robot: str, now: float) -> list[Action]:
        """``robot``'s process died: mark it failed and, where the policy has fail-over, hand its nodes over.

        Returns the ReassignTask sends (one per moved node) and the Assignment broadcast, or nothing when
        the loss is ignored.
        """
        if robot not in self._team:
            self._rejected["unknown_robot"] += 1
            return []
        if robot in self.failed or self._announcer.run_start is None or now >= self._duration_s:
            self._counters["lost_ignored"] += 1
            return []
        self.failed[robot] = now
        self._failed_changed()
        self._counters["robots_failed"] += 1
        self._announcer.forget(robot)
        self._counters["cancelled_to_failed"] += self._sender.cancel(robot)
        self._ledger.remove_assistor(robot)
        logger.warning("%s lost at %.1f s", robot, now)
        owners = self._tasks.table
        if not self._policy.failover or not owners.nodes_of(robot):
            return [self._tasks.assignment(now)]
        helpers = failover_helpers(self._graph, owners.view(), robot, self.active(), self._trusted())
        speeds = {h: self._observed_speed(h, now) for h in helpers}
        plan = plan_failover(self._graph, owners.view(), robot, helpers, speeds)
        self.failovers.append(plan)
        actions = self._tasks.hand_over(plan, now)
        logger.warning("nodes of failed %s reassigned (%s): %s", robot, plan.method, plan.moves)
        actions.append(self._tasks.assignment(now))
        return actions

    def back(self, robot: str, now: float) -> list[Action]:
        """A robot declared failed is alive again: judged again, its handed-over nodes returned to it."""
        if robot not in self.failed or now >= self._duration_s:
            self._counters["back_ignored"] += 1
            return []
        del self.failed[robot]
        self._failed_changed()
        self._counters["robots_back"] += 1
        logger.warning("%s is back at %.1f s", robot, now)
        actions: list[Action] = []
        owners = self._tasks.table
        if any(owners.owner(v) != robot for v in owners.original[robot]):
            actions.extend(self._tasks.return_all(robot, now))
        actions.append(self._tasks.assignment(now))
        return actions

    def _observed_speed(self, robot: str, now: float) -> float:
        """The speed ``robot`` shows on its route (``estimate_speed``: length / M_k^r, at most nominal)."""
        length = plan_route(self._graph, self._tasks.table.nodes_of(robot)).length
        return estimate_speed(length, self._tracker.running_max(robot, max(now, self._latest())), self._speed)
