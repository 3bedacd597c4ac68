"""The re-planner's search without hopeless candidates (``replan.best_candidate``) against every candidate built."""

from __future__ import annotations

import pytest

from trustpatrol.authority.core.replan import best_candidate, best_plan, candidate_plans
from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.plans import RouteCache
from trustpatrol.common.model.route import plan_route
from trustpatrol.common.model.world import build_world

NOMINAL = 0.25


@pytest.mark.parametrize(("slow", "tail"), [
    ({"r3": 0.00025}, "stall"),  # a tail not seen yet: every share over one node is hopeless
    ({"r3": 0.03}, "poor"),
    ({"r3": 0.08}, "kept"),  # with tours: r3 keeping two nodes wins, its cycle the score
    ({"r3": 0.2}, "mild"),  # shares over one node can win
    ({"r3": 0.22}, "current"),  # nothing beats current
    ({"r3": 0.00025, "r6": 0.1}, "two"),
    ({"r1": 0.01, "r2": 0.01, "r3": 0.01, "r4": 0.01, "r5": 0.01, "r6": 0.01, "r7": 0.01, "r8": 0.01}, "all"),
])
@pytest.mark.parametrize("tours", [False, True])
def test_the_best_is_the_best_of_every_candidate(slow: dict[str, float], tail: str, tours: bool) -> None:
    world = build_world(Scenario.museum())
    owners = {v: r for r, block in world.partition.blocks.items() for v in block}
    speeds = dict.fromkeys(world.robots, NOMINAL) | slow
    starts = {r: plan_route(world.graph, block).order[0] for r, block in world.partition.blocks.items()}
    anchors = {r: starts[r] for r in slow}
    positions = starts if tours else None
    plans = candidate_plans(world.graph, owners, world.robots, speeds, anchors, 1.5, RouteCache(world.graph),
                            positions=positions, speed=NOMINAL)
    found = best_candidate(plans[0], world.graph, owners, world.robots, speeds, anchors, 1.5,
                           RouteCache(world.graph), positions=positions, speed=NOMINAL)
    assert found == best_plan(plans), tail


def test_a_current_plan_that_cannot_be_beaten_is_kept() -> None:
    world = build_world(Scenario.museum())
    owners = {v: r for r, block in world.partition.blocks.items() for v in block}
    speeds = dict.fromkeys(world.robots, NOMINAL) | {"r3": 0.03}
    plans = candidate_plans(world.graph, owners, world.robots, speeds, {"r3": 9}, 1.5, RouteCache(world.graph))
    unbeatable = plans[0].__class__("current", plans[0].blocks, {"r1": 0.0})
    assert best_candidate(unbeatable, world.graph, owners, world.robots, speeds, {"r3": 9}, 1.5,
                          RouteCache(world.graph)) is unbeatable


@pytest.mark.pure_python
def test_a_stalled_robot_keeping_more_than_one_node_is_not_planned(monkeypatch: pytest.MonkeyPatch) -> None:
    from trustpatrol.authority.core import replan

    world = build_world(Scenario.museum())
    owners = {v: r for r, block in world.partition.blocks.items() for v in block}
    speeds = dict.fromkeys(world.robots, NOMINAL) | {"r3": 0.00025}
    starts = {r: plan_route(world.graph, block).order[0] for r, block in world.partition.blocks.items()}
    kept: list[int] = []
    tour_plan = replan.tour_plan
    monkeypatch.setattr(replan, "tour_plan", lambda *a, **k: kept.append(len(a[3]["r3"])) or tour_plan(*a, **k))
    current = candidate_plans(world.graph, owners, world.robots, speeds, {}, 1.5)[0]
    best = best_candidate(current, world.graph, owners, world.robots, speeds, {"r3": starts["r3"]}, 1.5,
                          RouteCache(world.graph), positions=starts, speed=NOMINAL)
    assert (best.family, kept) == ("tour", [1])  # shares 2 to 4 cost r3 hours alone
