"""The shared-tour plan family: spacing, entries, where a robot is free, the robot's side, and in-process runs."""

from __future__ import annotations

import math

import networkx as nx
import pytest

from trustpatrol.agents.core.patrol import Patrol
from trustpatrol.common.model.config import ConfigError, Scenario
from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.plans import free_at, tour_plan

SIDE = 2.5
SPEED, TURN = 0.25, 1.5
#: one leg of the hexagon at nominal speed, as driven in steady state: the 60 degree turn, then 2.5 m
LEG = (math.pi / 3) / TURN + SIDE / SPEED
#: the same leg's bound: a turn of pi
BOUND = math.pi / TURN + SIDE / SPEED


def _hexagon() -> PatrolGraph:
    """Six nodes on a regular hexagon of side 2.5 m, joined around it (0-1-2-3-4-5-0)."""
    g = nx.Graph()
    for i in range(6):
        angle = math.pi / 3 * i
        g.add_node(i, x=SIDE * math.cos(angle), y=SIDE * math.sin(angle))
    for i in range(6):
        g.add_edge(i, (i + 1) % 6, length=SIDE)
    return PatrolGraph(g)


def test_three_robots_share_the_hexagon_two_legs_apart() -> None:
    g = _hexagon()
    robots = ["r1", "r2", "r3"]
    plan = tour_plan(g, robots, dict.fromkeys(robots, SPEED), {}, {"r1": 0, "r2": 2, "r3": 4}, SPEED, TURN)
    assert plan is not None and plan.family == "tour"
    assert sorted(plan.tour) == list(range(6))
    for r in robots:
        assert plan.expected_s[r] == pytest.approx(2 * LEG)  # the lap of 6 legs over 3 robots
    entries = {plan.tour[i] for i, _ in plan.entries.values()}
    assert entries == {0, 2, 4}  # each robot where it stands: no drive, no wait
    assert all(offset == pytest.approx(0.0) for _, offset in plan.entries.values())
    assert plan.travel_s == pytest.approx(0.0)
    assert sorted(v for nodes in plan.blocks.values() for v in nodes) == list(range(6))
    assert all(len(nodes) == 2 for nodes in plan.blocks.values())


def test_a_slow_robot_keeps_its_node_and_the_others_share_the_rest() -> None:
    g = _hexagon()
    robots = ["r1", "r2", "r3"]
    plan = tour_plan(g, robots, {"r1": SPEED, "r2": 0.03, "r3": SPEED}, {"r2": [3]}, {"r1": 0, "r3": 1}, SPEED, TURN)
    assert plan is not None
    assert 3 not in plan.tour and plan.blocks["r2"] == (3,)
    assert set(plan.entries) == {"r1", "r3"}
    assert plan.expected_s["r2"] == pytest.approx(2 * math.pi / TURN)  # a one-node share: the dwell


def test_more_robots_than_tour_nodes_is_no_plan() -> None:
    g = _hexagon()
    robots = [f"r{i}" for i in range(1, 8)]
    assert tour_plan(g, robots, dict.fromkeys(robots, SPEED), {}, {}, SPEED, TURN) is None


def test_free_at_follows_the_route_to_the_first_node_not_reached_driving_straight() -> None:
    g = _hexagon()
    order = (0, 1, 2, 3, 4, 5)
    # at 15 s a robot that left node 0 at 0 may have reached node 1 (10 s straight): it is on the way to 2
    node, late = free_at(g, order, 0, 0.0, 15.0, SPEED, TURN)
    assert node == 2 and late == pytest.approx(2 * BOUND - 15.0)
    # arriving exactly when the change takes effect, it has already left again
    assert free_at(g, order, 0, 0.0, 10.0, SPEED, TURN)[0] == 2
    assert free_at(g, order, 0, 0.0, 9.0, SPEED, TURN) == (1, pytest.approx(BOUND - 9.0))
    assert free_at(g, (), 4, 3.0, 50.0, SPEED, TURN) == (4, 0.0)


def test_patrol_drives_to_its_entry_waits_in_full_turns_and_departs_on_time() -> None:
    g = _hexagon()
    patrol = Patrol(g, (0, 1), TURN)
    patrol.follow_tour((3, 4, 5, 0, 1, 2), 100.0, 0.0)
    t = 0.0
    for _ in range(40):
        patrol.start_leg(t, SPEED)
        assert patrol.leg is not None
        t = patrol.leg.arrival
        patrol.arrive(t)
        if patrol.visit_log[-1][1] == 4:
            break
    nodes = [v for _, v in patrol.visit_log]
    assert nodes[0] == 3 and nodes[-1] == 4 and set(nodes[1:-1]) == {3}
    waits = [b - a for (a, _), (b, _) in zip(patrol.visit_log, patrol.visit_log[1:-1])]
    assert all(w <= 2 * math.pi / TURN + 1e-9 for w in waits)  # the wait is reported in full turns at most
    assert patrol.visit_log[-2][0] == pytest.approx(100.0)  # it leaves its entry at the departure
    patrol.leave_tour((5,), t)
    assert patrol.route.order == (5,) and patrol.entry is None


def test_tour_robots_need_blocks() -> None:
    with pytest.raises(ConfigError, match=r"map\.tour_robots.*r4"):
        Scenario.museum(map__blocks={"r1": [0]}, map__tour_robots=["r4"])


def _even(run, since: float) -> tuple[float, float]:
    """The shortest and longest refresh after ``since`` over the nodes some tour robot visited."""
    tour = run.authority.tasks.tour
    assert tour is not None
    samples = [v.refresh_s for v in run.authority.records.visits if v.t > since and v.robot in tour.entries]
    return min(samples), max(samples)


def test_adaptive_takes_the_tour_and_keeps_the_robots_evenly_spaced() -> None:
    from trustpatrol.deploy.inprocess import InProcessRun

    run = InProcessRun(Scenario.museum(strategy="adaptive", seed=1, duration_s=1200.0)).run()
    assert run.authority.counters["replan_tour"] == 1
    assert len(run.authority.nodes_of("r3")) == 1
    low, high = _even(run, 600.0)
    assert high < 1.1 * low  # every node's refresh the same within 10 %: the robots stay spaced
    naive = InProcessRun(Scenario.museum(strategy="naive", seed=1, duration_s=1200.0)).run()
    assert max(v.refresh_s for v in run.authority.records.visits if v.t > 600.0) < 0.5 * max(
        v.refresh_s for v in naive.authority.records.visits if v.t > 600.0)


def test_a_scheduled_tour_is_handed_out_at_the_run_start() -> None:
    from trustpatrol.deploy.inprocess import InProcessRun

    blocks = {"r3": [8]} | {r: [] for r in ("r1", "r2", "r4", "r5", "r6", "r7", "r8")}
    blocks["r1"] = [v for v in range(32) if v != 8]
    tour = sorted(set(blocks) - {"r3"})
    run = InProcessRun(Scenario.museum(strategy="naive", seed=1, duration_s=900.0, map__blocks=blocks,
                                       map__tour_robots=tour)).run()
    moves = run.authority.records.reassignments
    assert moves and all(m.t == 0.0 for m in moves)  # handed out with the RunStart
    assert set(run.authority.tasks.tour.entries) == set(tour)
    low, high = _even(run, 450.0)
    assert high < 1.1 * low


def test_a_robot_on_a_tour_is_judged_by_its_tour_legs_not_its_arc(tmp_path) -> None:
    from trustpatrol.deploy.inprocess import InProcessRun
    from trustpatrol.experiments.targets import map_scenario

    # a line of four rooms: the tour's legs reach far beyond each robot's arc of the owner table; judged by
    # its arc, r4 looked stalled on its first long tour leg and was untrusted at 121 s
    scenario = map_scenario("rooms-1x4", tmp_path, duration_s=600.0).replace(strategy="adaptive", seed=1)
    run = InProcessRun(scenario).run()
    assert run.authority.counters["replan_tour"] == 1
    assert [t.robot for t in run.authority.records.transitions if not t.to_trusted] == ["r2"]


def test_remembered_slots_plan_the_tours_planned_afresh() -> None:
    """A RouteCache's slots (kept per order, speeds and robot count) give the tours tour_plan finds without one."""
    from trustpatrol.common.model.plans import RouteCache
    from trustpatrol.common.model.world import build_world

    graph = build_world(Scenario.museum()).graph
    routes, robots = RouteCache(graph), [f"r{i}" for i in range(1, 9)]
    for slow, at in ((["r3"], 0), (["r3"], 17), (["r3", "r6"], 5), ([], 9), (["r3"], 30), (["r5"], 2)):
        kept = {r: ([] if r == "r5" else [graph.nodes[4 * int(r[1:]) - 4]]) for r in slow}  # r5: off the tour, no node
        positions = {r: graph.nodes[(at + 3 * k) % len(graph.nodes)] for k, r in enumerate(robots)}
        speeds = dict.fromkeys(robots, SPEED) | dict.fromkeys(slow, 0.03)
        assert tour_plan(graph, robots, speeds, kept, positions, SPEED, TURN, routes) == tour_plan(
            graph, robots, speeds, kept, positions, SPEED, TURN)
    faster = tour_plan(graph, robots, speeds, kept, positions, 2 * SPEED, TURN, routes)  # the last tour, twice as fast
    assert faster == tour_plan(graph, robots, speeds, kept, positions, 2 * SPEED, TURN)
    assert len(routes._slots) == 5  # the tours over 31, 30 and 32 nodes, the last by 8 robots and by 7, and faster
