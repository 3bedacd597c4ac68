"""A robot core takes up what the authority's Welcome tells it (pure): its sequence base, route, pose and run.

A robot process asks the authority to join (``authority/core/joins.py``) before it builds its core; with
the answer it builds a fresh :class:`~trustpatrol.agents.core.robot_core.RobotCore` and calls :func:`take_up`:

* its stamper jumps to the Welcome's ``first_seq`` (a restarted robot's new messages are new to the
  authority's de-duplication, and its old ones still in flight stay distinct);
* its route becomes its current nodes, and it stands at the node of its latest reported visit, facing the
  node it drives to next (before any visit: the route's first node, facing the second, as at the run start);
* a run already announced starts at once, at ``now``: the core handles the Welcome's RunStart as if it had
  just arrived (and acknowledges it);
* every authority message older than the Welcome counts as seen: a task resent to the robot's previous
  life is acknowledged but not applied again (the Welcome's nodes already reflect it).
"""

from __future__ import annotations

import math

import msgspec

from trustpatrol.agents.core.kinematics import Pose2D
from trustpatrol.agents.core.robot_core import AUTHORITY, RobotCore
from trustpatrol.common.model.route import plan_route
from trustpatrol.common.wire.contract import Action
from trustpatrol.common.wire.messages import Welcome

__all__ = ["take_up"]


def take_up(core: RobotCore, welcome: Welcome, now: float) -> list[Action]:
    """Bring a fresh ``core`` to the state ``welcome`` describes at sim time ``now``; the actions to send.

    Raises:
        ValueError: the Welcome is a refusal, the core already started, or its ``first_seq`` lies behind the
            core's stamper.
    """
    if welcome.error:
        raise ValueError(f"the authority refused {core.robot_id}: {welcome.error}")
    if core.started:
        raise ValueError(f"{core.robot_id}: take_up on a core that already started")
    skip = welcome.first_seq - core.stamper.next_seq
    if skip < 0:
        raise ValueError(f"{core.robot_id}: first_seq {welcome.first_seq} is behind the stamper's "
                         f"{core.stamper.next_seq}")
    core.stamper.skip(skip)
    nodes = [int(v) for v in welcome.nodes]
    if welcome.at_node is not None or sorted(nodes) != sorted(core.patrol.route.order):
        _place(core, nodes, welcome.at_node)
    start = welcome.run_start
    actions = core.on_message(msgspec.structs.replace(start, t=now), now) if start is not None else []  # starts now
    core.dedup.seen_below(AUTHORITY, welcome.seq)
    return actions


def _place(core: RobotCore, nodes: list[int], at_node: int | None) -> None:
    """Give ``core`` the route over ``nodes`` and stand it at ``at_node`` (None: the route's first node)."""
    patrol, graph = core.patrol, core.patrol.graph
    patrol.route = plan_route(graph, nodes)
    order = patrol.route.order
    node = at_node if at_node is not None else (order[0] if order else patrol.node)
    patrol.node = node
    x, y = graph.position(node)
    theta = patrol.pose.theta
    if order:
        ahead = patrol.route.successor(node) if node in patrol.route else min(
            order, key=lambda v: (graph.distance(node, v), order.index(v)))
        if ahead != node:
            x2, y2 = graph.position(ahead)
            theta = math.atan2(y2 - y, x2 - x)
    patrol.pose = Pose2D(x, y, theta)
