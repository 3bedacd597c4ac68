"""Starting a shared tour (pure; beyond the paper): every robot's entry and the team's departure.

A ``tour`` plan (``common/model/plans.py``) spaces the robots by their departures from their entries,
computed here from where each robot will be free when the plan takes effect (``plans.free_at``). The
spacing then holds only while every robot drives at the pace the plan assumed: a transient slowdown
(noise: 120 s at 30 % costs a robot 84 s) leaves one gap wider. Re-spacing the tour when M_k^R showed it
(M_k^R above 1.25 / 1.5 times the gap, judged 2 to 7 gaps after the departure, waiting or not for slowed
robots) was tried and dropped: museum, noise on, seeds 1-6, adaptive's mean M 181 to 196 s with it
against 169 s without (the team's wait and re-entries cost more than the wider gap; owner-based plans
only, 172 s).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from trustpatrol.common.model.plans import Plan, RouteCache, free_at, tour_plan

if TYPE_CHECKING:
    from trustpatrol.authority.core.tasks import TaskBoard
    from trustpatrol.common.model.world import World
    from trustpatrol.common.wire.contract import Action

logger = logging.getLogger(__name__)

__all__ = ["TourStarter", "route_of", "start_tour"]


def route_of(routes: RouteCache, tasks: TaskBoard, robot: str) -> tuple[int, ...]:
    """``robot``'s route as it drives it: the tour it follows (``tasks.tour``), else ``plan_route``'s over its
    nodes, as the robot plans it (exact until its route was edited)."""
    tour = tasks.tour
    if tour is not None and robot in tour.entries:
        return tour.tour
    nodes = tasks.table.nodes_of(robot)
    return routes.order(nodes) if nodes else ()


def start_tour(plan: Plan, world: World, routes: RouteCache, tasks: TaskBoard, last: dict[str, tuple[int, float]],
               at: float, speed: float, turn_rate: float) -> tuple[Plan, float]:
    """``plan`` (a tour) re-entered from where the robots are free at ``at``, and its departure time.

    ``last``: robot -> (node, time) of its last report; each robot's route is followed to the end of the
    leg under way at ``at`` (``plans.free_at``), so the team departs once the last one can be at its entry.
    """
    robots = list(plan.blocks)
    free = {r: free_at(world.graph, route_of(routes, tasks, r), *last[r], at, speed, turn_rate)
            for r in robots if r in last}
    kept = {r: plan.blocks[r] for r in robots if r not in plan.entries}
    found = tour_plan(world.graph, robots, dict.fromkeys(robots, speed), kept, {r: v for r, (v, _) in free.items()},
                      speed, turn_rate, routes, ready={r: w for r, (_, w) in free.items()})
    found = found or plan
    return found, at + found.travel_s


class TourStarter:
    """Hands out a tour plan from where the robots are (see the module docstring)."""

    def __init__(self, world: World, tasks: TaskBoard, routes: RouteCache, *, speed: float, turn_rate: float,
                 delay: float) -> None:
        """``delay``: the robots' task apply delay (a TourTask takes effect that long after its decision)."""
        self.world, self.tasks, self.routes = world, tasks, routes
        self.speed, self.turn_rate, self.delay = float(speed), float(turn_rate), float(delay)

    def start(self, plan: Plan, last: dict[str, tuple[int, float]], now: float, sent: float | None = None) -> list[Action]:
        """Hand out ``plan`` (a tour) from the robots' last reports ``last`` (robot -> (node, time))."""
        plan, depart = start_tour(plan, self.world, self.routes, self.tasks, last, now + self.delay, self.speed,
                                  self.turn_rate)
        return self.tasks.apply_plan(plan, now, sent, depart=depart)
