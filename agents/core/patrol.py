"""Patrol and motion of one robot: its route, the leg under way, arrivals and route edits (pure).

The robot drives its route for ever, one *leg* (turn-then-drive motion along ``graph.path``,
:mod:`agents.core.kinematics`) per route node. Motion is computed, never stepped: a leg knows its
arrival time and the pose at any time in between.

Choices where the brief and the paper are silent:

* The start node is not reported as visited at time 0 (every refresh tracker already counts the run
  start as each node's last visit); the first report is the arrival at the route's second node.
* Only the target of a leg counts as a visit; nodes passed through on the way are not reported.
* A one-node route: the robot dwells on its node, turning in place through ``DWELL_ANGLE`` (2 pi) at
  its turn rate, and re-visits the node after each turn (every 2 pi / turn_rate s, 4.2 s at 1.5 rad/s).
* An empty route (every node given away): the robot stands still at its last node; when a node comes
  back it leaves at once for the closest one.
* A node removed while it is the leg's target: the robot still finishes the leg (legs are never cut
  short) and reports the visit, which is true, then continues with the new route's node closest to it.
  After any route change the next target is the successor of the current node in the new route if the
  node is on it, else the new route's node closest to the robot (ties: route order).
* A shared tour (:meth:`Patrol.follow_tour`, the ``adaptive`` re-planner's cyclic candidate): the robot
  drives to the tour's first node (its entry), turns in place there until its departure time, in full
  turns of at most 2 pi each reported as visits (so waiting never looks like a stall), then follows the
  tour's order. Route edits then edit the tour; :meth:`Patrol.leave_tour` gives it its own nodes again.
"""

from __future__ import annotations

import logging
import math
from typing import Any, Final, Literal, TypeVar

from trustpatrol.agents.core.kinematics import DWELL_ANGLE, Leg, LegShape, Pose2D, leg_shape, spin_shape
from trustpatrol.common.model.route import Route, add_node, plan_route, remove_node, route_length

logger = logging.getLogger(__name__)

__all__ = ["Change", "Patrol"]

#: A route edit: take a node into the route, or drop it.
Change = Literal["add", "remove"]
#: Leg shapes kept per robot; a poor performer draws a new speed per leg, so its shapes rarely repeat.
SHAPE_CACHE_SIZE: Final = 1024
T = TypeVar("T")


def _keep(table: dict[Any, T], key: object, value: T) -> T:
    """Remember ``value`` under ``key`` in a shape cache (emptied first when it holds SHAPE_CACHE_SIZE); returns it."""
    if len(table) >= SHAPE_CACHE_SIZE:
        table.clear()
    table[key] = value
    return value


class Patrol:
    """Where one robot is, where it goes next, and the ground truth of its visits and route changes."""

    def __init__(self, graph: Any, block: tuple[int, ...], turn_rate: float, *, cyclic: bool = False) -> None:
        """Stand at the first node of the route over ``block``, facing the second.

        Args:
            graph: the patrol graph (``PatrolGraph``).
            block: the robot's initial nodes.
            turn_rate: the robot's max turn rate (rad/s).
            cyclic: the block is a share of a cyclic partition: keep its evenly spaced start and the
                shared direction instead of planning a route over it.
        """
        self.graph = graph
        self.turn_rate = float(turn_rate)
        self.original_nodes: tuple[int, ...] = block
        self.route = Route(block, route_length(graph, block)) if cyclic else plan_route(graph, block)
        self.node: int = self.route.order[0] if self.route.order else graph.nodes[0]
        self.pose = self._initial_pose()
        self.leg: Leg | None = None
        self.target: int | None = None
        #: ground truth: (t, node) of every visit
        self.visit_log: list[tuple[float, int]] = []
        #: (t, node, "add" | "remove") of every route change
        self.assignment_log: list[tuple[float, int, str]] = []
        # a leg's motion depends on (from, to, start pose, speed) only: a robot looping its route reuses them
        self._waypoints: dict[tuple[int, int], list[tuple[float, float, float]]] = {}
        self._shapes: dict[tuple[int, int, float, float, float, float], LegShape] = {}
        self._spins: dict[tuple[float, float, float, float], LegShape] = {}  # (pose, angle): a dwell repeats its turn
        #: (entry node, departure time) of a shared tour not yet departed on
        self.entry: tuple[int, float] | None = None
        self._successors: dict[int, int] = {}  # node -> the next one on _successors_of (a leg starts per visit)
        self._successors_of: Route | None = None

    def _initial_pose(self) -> Pose2D:
        x, y = self.graph.position(self.node)
        theta = 0.0
        if len(self.route.order) >= 2:
            x2, y2 = self.graph.position(self.route.order[1])
            theta = math.atan2(y2 - y, x2 - x)
        return Pose2D(x, y, theta)

    # ------------------------------------------------------------------ motion

    def _next_target(self) -> int | None:
        route = self.route
        order = route.order
        if not order:
            return None
        if self.entry is not None:
            return self.entry[0]
        if route is not self._successors_of:  # a new route (routes are immutable): its successors, once
            self._successors = {v: order[(i + 1) % len(order)] for i, v in enumerate(order)}
            self._successors_of = route
        successor = self._successors.get(self.node)  # route.successor(node) if node is on the route
        if successor is not None:
            return successor
        return min(order, key=lambda v: (self.graph.distance(self.node, v), order.index(v)))

    def start_leg(self, t: float, speed: float) -> None:
        """Leave at ``t`` for the next target at max forward speed ``speed`` (no leg if the route is empty)."""
        target = self._next_target()
        self.target = target
        if target is None:
            self.leg = None
            return
        if target == self.node:
            angle = DWELL_ANGLE
            if self.entry is not None:  # waiting at the tour's entry: turn until the departure, then drive on
                wait = self.entry[1] - t
                if wait <= 1e-6:
                    self.entry = None
                    self.start_leg(t, speed)
                    return
                angle = min(DWELL_ANGLE, wait * self.turn_rate)
            pose = self.pose
            spin = (pose.x, pose.y, pose.theta, angle)
            shape = self._spins.get(spin)
            if shape is None:
                shape = _keep(self._spins, spin, spin_shape(pose, angle, self.turn_rate))
            self.leg = Leg(shape, t)
            return
        pose = self.pose
        key = (self.node, target, pose.x, pose.y, pose.theta, speed)
        shape = self._shapes.get(key)
        if shape is None:
            shape = _keep(self._shapes, key, leg_shape(pose, self._waypoints_to(target), speed, self.turn_rate))
        self.leg = Leg(shape, t)

    def _waypoints_to(self, target: int) -> list[tuple[float, float, float]]:
        """``(x, y, edge length)`` of each node after the current one on the shortest path to ``target``."""
        waypoints = self._waypoints.get((self.node, target))
        if waypoints is None:
            path = self.graph.path(self.node, target)
            waypoints = self._waypoints[(self.node, target)] = [
                (*self.graph.position(b), self.graph.edge_length(a, b)) for a, b in zip(path, path[1:])]
        return waypoints

    def arrive(self, t: float) -> int:
        """Finish the leg under way at its arrival ``t``; logs and returns the visited node."""
        assert self.leg is not None and self.target is not None
        node = self.target
        self.pose = self.leg.end_pose
        self.node = node
        self.leg = None
        self.target = None
        self.visit_log.append((t, node))
        return node

    def halt(self, t: float) -> None:
        """Stop where the robot is at ``t`` (the end of the run)."""
        if self.leg is not None:
            self.pose = self.leg.pose_at(t)
        self.leg = None
        self.target = None

    # ------------------------------------------------------------------ route edits

    def follow_tour(self, tour: tuple[int, ...], depart: float, now: float) -> None:
        """Share the closed ``tour``: drive to ``tour[0]``, leave it at ``depart``, follow the order (logged at ``now``)."""
        tour = tuple(int(v) for v in tour)
        self._log_replace(set(tour), now)
        self.route = Route(tour, route_length(self.graph, tour))
        self.entry = (tour[0], float(depart)) if tour else None

    def leave_tour(self, nodes: tuple[int, ...], now: float) -> None:
        """Patrol ``nodes`` alone again (its own route over them; none: stand still), logged at ``now``."""
        nodes = tuple(sorted(int(v) for v in nodes))
        self._log_replace(set(nodes), now)
        self.route = plan_route(self.graph, nodes)
        self.entry = None

    def _log_replace(self, nodes: set[int], now: float) -> None:
        old = set(self.route.order)
        self.assignment_log.extend((now, v, "remove") for v in sorted(old - nodes))
        self.assignment_log.extend((now, v, "add") for v in sorted(nodes - old))

    def apply(self, change: Change, node: int, now: float) -> bool:
        """Add ``node`` to the route or remove it; True if the route changed (logged at ``now``)."""
        node = int(node)
        if change == "add":
            if node in self.route:
                return False
            self.route = add_node(self.graph, self.route, node)
        else:
            if node not in self.route:
                return False
            self.route = remove_node(self.graph, self.route, node)
        self.assignment_log.append((now, node, change))
        return True
