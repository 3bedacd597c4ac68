"""The ``adaptive`` strategy's parts: leg bounds, the leg CUSUM, candidate plans, and one in-process run."""

from __future__ import annotations

import math

import networkx as nx
import pytest
from scipy.special import betainc

from trustpatrol.authority.core.leg_evidence import (
    LegEvidence, alarm_level, alarm_weight, drift_for, slowdown_chain,
)
from trustpatrol.authority.core.replan import best_plan, candidate_plans
from trustpatrol.common.model.config import ConfigError, Scenario
from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.plans import Plan, RouteCache, chain_plan, expected_cycle, leg_bound, spacing_needs
from trustpatrol.common.model.strategy import policy_for
from trustpatrol.common.model.trust import TrustParams
from trustpatrol.common.model.world import build_world


def _line(n: int, step: float = 2.5) -> PatrolGraph:
    """Nodes 0..n-1 on a line, ``step`` m apart."""
    g = nx.Graph()
    for i in range(n):
        g.add_node(i, x=i * step, y=0.0)
    for i in range(n - 1):
        g.add_edge(i, i + 1, length=step)
    return PatrolGraph(g)


def test_leg_bound_is_drive_plus_a_half_turn_per_segment() -> None:
    g = _line(3)
    assert leg_bound(g, 0, 1, 0.25, 1.5) == pytest.approx(10.0 + math.pi / 1.5)
    assert leg_bound(g, 0, 2, 0.25, 1.5) == pytest.approx(20.0 + 2 * math.pi / 1.5)  # two segments
    assert leg_bound(g, 1, 1, 0.25, 1.5) == pytest.approx(2 * math.pi / 1.5)  # the dwell
    # a route over 0, 1, 2 is 0-1-2-1(-0): four one-segment legs... planned as the closed tour 0 1 2 (back 2 segments)
    assert expected_cycle(g, [0, 1, 2], 0.25, 1.5) == pytest.approx(40.0 + 4 * math.pi / 1.5)
    assert expected_cycle(g, [], 0.25, 1.5) == 0.0


def test_alarm_weight_is_the_fewest_negatives_that_untrust_after_one_positive() -> None:
    params = TrustParams(eps=0.1, theta_tau=0.5, theta_gamma=0.9)

    def untrusted(a: float, b: float) -> bool:
        tau = a / (a + b)
        gamma = betainc(a, b, min(1.0, tau + 0.1)) - betainc(a, b, max(0.0, tau - 0.1))
        return tau < 0.5 and gamma > 0.9

    n = alarm_weight(params)
    assert untrusted(2.0, 1.0 + n) and not untrusted(2.0, n)
    assert n == 16.0


def test_alarm_level_covers_a_rare_chain_of_known_slowdowns() -> None:
    dwell = 2 * math.pi / 1.5
    assert alarm_level(1.5, 120.0, 0.3, 0.0) == pytest.approx(dwell)  # no noise: the margin, one dwell
    # 4 an hour of 120 s: the next onset comes within 120 s with q = 1 - exp(-4 x 120 / 3600) = 0.125, so
    # k in a row come 4 q^(k-1) times an hour: 4, 0.5, 0.062, 0.0078, 0.00097 (k = 5, below 1e-3)
    q = 1 - math.exp(-4 * 120 / 3600)
    assert 4 * q**3 > 1e-3 >= 4 * q**4
    assert slowdown_chain(4.0, 120.0) == 5
    assert slowdown_chain(0.5, 60.0) < slowdown_chain(4.0, 120.0)  # rarer, shorter slowdowns: a shorter chain
    assert alarm_level(1.5, 120.0, 0.3, 4.0) == pytest.approx(0.7 * 5 * 120.0 + dwell)  # 0.7 S lost per slowdown


def _evidence(alarm_s: float = 10.0, drift: float = 0.5) -> LegEvidence:
    """r1 under test on a line of 4 nodes; r2 only gives the event-time horizon of the open-leg check.

    Both acknowledged the RunStart at t = 0 (their first legs start then).
    """
    ev = LegEvidence(_line(4), {"r1": 0, "r2": 3}, speed=0.25, turn_rate=1.5, period=60.0, alarm_s=alarm_s,
                     alarm_weight=16.0, window=3, drift=drift)
    ev.started("r1", 0.0)
    ev.started("r2", 0.0)
    return ev


def test_the_first_leg_starts_at_the_run_start_acknowledgement() -> None:
    ev = LegEvidence(_line(4), {"r1": 0, "r2": 0}, speed=0.25, turn_rate=1.5, period=60.0, alarm_s=10.0,
                     alarm_weight=16.0, window=3)
    ev.on_visit("r1", 1, 500.0)  # no acknowledgement seen: the robot may have started late, not judged
    assert ev.take("r1") == (0.0, 0.0)
    ev.on_visit("r1", 2, 600.0)  # the second leg is: 100 s for a 12 s leg, 8.8 levels of excess
    assert ev.take("r1") == (0.0, pytest.approx(16.0 * (100.0 - 10.0 - math.pi / 1.5) / 10.0))
    ev.started("r2", 480.0)
    ev.started("r2", 499.0)  # a later copy's acknowledgement does not move the start
    ev.on_visit("r2", 1, 480.0 + 12.1)
    assert ev.take("r2")[1] == 0.0


def test_on_time_legs_are_positive_and_never_alarm() -> None:
    """A robot exactly at its bound earns E/P per leg; a CUSUM drifting down never alarms."""
    ev = _evidence()
    bound = 10.0 + math.pi / 1.5
    t = 0.0
    for node in (1, 2, 3, 2, 1, 0):
        t += bound  # exactly at the bound: no excess
        ev.on_visit("r1", node, t)
    positive, negative = ev.take("r1")
    assert negative == 0.0
    assert positive == pytest.approx(6 * bound / 60.0)
    assert ev.take("r1") == (0.0, 0.0)  # taken once
    assert ev.tail_speed("r1") >= 0.25 - 1e-9  # capped at nominal


def test_slow_legs_alarm_once_the_excess_passes_the_level() -> None:
    ev = _evidence(alarm_s=10.0)
    bound = 10.0 + math.pi / 1.5
    ev.on_visit("r1", 1, 1.5 * bound + 6.0)  # 6 s later than the bound plus the drift E/2: below the level
    assert ev.take("r1") == (0.0, 0.0)
    assert ev.robots["r1"].cusum == pytest.approx(6.0)
    assert ev.pending == 0 and ev.alarmed() == []
    ev.on_visit("r1", 2, 3.0 * bound + 12.0)  # 6 s more: 12 > 10, 1.2 levels
    assert ev.pending == 1 and ev.alarmed() == ["r1"]  # the count on_alarm reads before it asks for the list
    assert ev.take("r1") == (0.0, pytest.approx(16.0 * 1.2))
    assert ev.pending == 0 and ev.alarmed() == []
    assert ev.robots["r1"].cusum == 0.0


def test_without_known_noise_every_second_late_counts() -> None:
    ev = _evidence(alarm_s=10.0, drift=drift_for(0.0, 120.0))
    bound = 10.0 + math.pi / 1.5
    ev.on_visit("r1", 1, bound + 6.0)
    ev.on_visit("r1", 2, 2 * bound + 12.0)  # 6 + 6 > 10: no drift to pull it down
    assert ev.take("r1") == (0.0, pytest.approx(16.0 * 1.2))
    assert drift_for(4.0, 120.0) == 0.5


def test_a_stalled_leg_alarms_before_it_ends_and_is_not_charged_twice() -> None:
    ev = _evidence(alarm_s=10.0)
    longest = 1.5 * (20.0 + 2 * math.pi / 1.5)  # from node 0 the farthest owned node is 2; with the drift E/2
    ev.on_visit("r2", 3, longest + 5.0)  # r2 dwells: the others' stamps say how late it is
    ev.check_open("r1", [1, 2])
    assert ev.take("r1") == (0.0, 0.0)
    ev.check_open("r1", [1, 2])  # no later stamp yet: nothing more, whatever the authority's clock says
    assert ev.take("r1") == (0.0, 0.0)
    ev.on_visit("r2", 3, longest + 11.0)
    ev.check_open("r1", [1, 2])
    assert ev.take("r1") == (0.0, pytest.approx(16.0 * 1.1))  # 11 s open past the bound: 1.1 levels
    # the leg ends at node 2 at that time: its 11 s of excess were charged already
    ev.on_visit("r1", 2, longest + 11.0)
    assert ev.take("r1") == (0.0, 0.0)
    assert ev.robots["r1"].cusum == pytest.approx(0.0, abs=1e-9)


def _noisy(alarm_s: float = 1000.0) -> LegEvidence:
    """r1 and r2 as in :func:`_evidence`, with known slowdowns at 0.3 of nominal speed."""
    ev = LegEvidence(_line(4), {"r1": 0, "r2": 3}, speed=0.25, turn_rate=1.5, period=60.0, alarm_s=alarm_s,
                     alarm_weight=16.0, window=3, drift=0.5, slowdown_factor=0.3)
    ev.started("r1", 0.0)
    ev.started("r2", 0.0)
    return ev


def test_a_leg_slower_than_any_known_slowdown_alarms_at_once() -> None:
    ev = _noisy()
    turn, dwell = math.pi / 1.5, 2 * math.pi / 1.5
    slowed = turn + 10.0 / 0.3  # the 2.5 m leg driven at 0.3 x 0.25 m/s, with its turn
    assert ev.beyond_slowdown(0, 1) == pytest.approx(slowed + dwell)
    ev.on_visit("r1", 1, slowed + dwell - 0.1)  # a slowdown explains it: far from the CUSUM's level
    assert ev.take("r1") == (0.0, 0.0)
    t = slowed + dwell - 0.1
    ev.on_visit("r1", 2, t + slowed + dwell + 0.1)  # no slowdown explains this one
    assert ev.take("r1") == (0.0, 16.0)
    assert ev.counters["legs_beyond_slowdown"] == 1
    assert _evidence().beyond_slowdown(0, 1) == math.inf  # no slowdowns known: only the CUSUM judges


def test_an_open_leg_beyond_any_slowdown_alarms_once() -> None:
    ev = _noisy()
    beyond = ev.beyond_slowdown(0, 2)  # r1 owns nodes 1 and 2: the longest slowed leg is the one to 2
    ev.on_visit("r2", 3, beyond - 1.0)
    ev.check_open("r1", [1, 2])
    assert ev.take("r1") == (0.0, 0.0)
    ev.on_visit("r2", 3, beyond + 1.0)
    ev.check_open("r1", [1, 2])
    assert ev.take("r1") == (0.0, 16.0)
    ev.check_open("r1", [1, 2])
    ev.on_visit("r1", 2, beyond + 30.0)  # the same leg ends: not charged a second time
    assert ev.take("r1") == (0.0, 0.0)


def test_the_alarm_level_grows_with_the_longest_leg_of_the_excursion() -> None:
    """A slowdown's last leg costs (1/f - 1) E of *that* leg: a long transit leg after a re-plan raises the level."""
    ev = _noisy(alarm_s=20.0)
    line = _line(4)
    short, long = leg_bound(line, 0, 1, 0.25, 1.5), leg_bound(line, 1, 3, 0.25, 1.5)
    first = ev.beyond_slowdown(0, 1) - 0.1  # both legs as slow as a slowdown allows
    second = ev.beyond_slowdown(1, 3) - 0.1
    ev.on_visit("r1", 1, first)
    ev.on_visit("r1", 3, first + second)
    cusum = (first - 1.5 * short) + (second - 1.5 * long)
    assert 20.0 + (1 / 0.3 - 1) * short < cusum < 20.0 + (1 / 0.3 - 1) * long  # over the short leg's level only
    assert ev.take("r1") == (0.0, 0.0)
    assert ev.robots["r1"].cusum == pytest.approx(cusum)


def test_an_alarm_weighs_as_many_alarms_as_levels_of_excess() -> None:
    """Without known noise any second past the bound is proof: a leg 3 levels late weighs 3 alarms, so a robot
    with a history of on-time driving is untrusted as fast as a fresh one."""
    ev = _evidence(alarm_s=10.0, drift=0.0)
    bound = 10.0 + math.pi / 1.5
    ev.on_visit("r1", 1, bound + 30.0)
    assert ev.take("r1") == (0.0, pytest.approx(3 * 16.0))
    ev.on_visit("r1", 2, 2 * bound + 30.0 + 10.5)  # just past the level: one alarm, never less
    assert ev.take("r1") == (0.0, pytest.approx(16.0 * 10.5 / 10.0))


def test_a_robot_just_untrusted_starts_its_slow_tail_afresh() -> None:
    from trustpatrol.common.model.trust import Transition

    ev = _evidence()
    bound = 10.0 + math.pi / 1.5
    for k, node in enumerate((1, 2, 3), 1):
        ev.on_visit("r1", node, k * bound)  # three on-time legs: the window (3) is full, at nominal
    assert ev.tail_speed("r1") == pytest.approx(0.25)
    ev.judged(Transition("r1", True, 0.9, 0.9))  # re-trusted: nothing forgotten
    assert ev.tail_speed("r1") == pytest.approx(0.25)
    ev.judged(Transition("r1", False, 0.1, 0.95))  # the fast legs from before its onset say nothing of its tail
    assert ev.tail_speed("r1") < 0.25 * 0.01


def test_an_open_leg_is_counted_only_up_to_its_robot_s_watermark() -> None:
    """Between periods a visit may still be on its way: the open leg ends at what the robot promised."""
    ev = _evidence(alarm_s=10.0)
    ev.on_visit("r2", 3, 500.0)  # another robot's stamp: r1 looks 500 s into a leg
    ev.check_open("r1", [1, 2], until=20.0)  # but every visit of r1 before 20 s has arrived, no more is known
    assert ev.take("r1") == (0.0, 0.0)
    ev.check_open("r1", [1, 2], until=200.0)  # its watermark says it was still driving at 200 s: a stall
    assert ev.take("r1")[1] > 0.0


def test_a_dwell_is_no_evidence_and_unknown_tail_counts_as_a_stall() -> None:
    ev = _evidence()
    for k in range(1, 20):
        ev.on_visit("r1", 0, k * 100.0)  # one-node route: very "slow" turns, but no driving
    assert ev.take("r1") == (0.0, 0.0)
    assert ev.tail_speed("r1") < 0.25 * 0.01  # no driving leg seen: a stall


def test_replan_relieves_a_slow_robot_to_one_node() -> None:
    world = build_world(Scenario.museum())
    owners = {v: r for r, block in world.partition.blocks.items() for v in block}
    speeds = dict.fromkeys(world.robots, 0.25) | {"r3": 0.03}
    plans = candidate_plans(world.graph, owners, world.robots, speeds, {"r3": world.partition.blocks["r3"][0]},
                            1.5, RouteCache(world.graph))
    current, best = plans[0], best_plan(plans)
    assert current.family == "current"
    # r3's room loop (2d + 2h = 12.07 m) at 0.03 m/s is over 400 s; relieved, the worst is a good robot
    assert current.expected_s["r3"] > 400.0
    assert len(best.blocks["r3"]) == 1
    assert best.score < 120.0
    assert sorted(v for nodes in best.blocks.values() for v in nodes) == sorted(world.graph.nodes)


def test_chain_plans_are_kept_per_robots_speeds_and_turn_rate() -> None:
    world = build_world(Scenario.museum())
    routes, speeds = RouteCache(world.graph), dict.fromkeys(world.robots, 0.25) | {"r3": 0.03}
    plan = chain_plan(world.graph, world.robots, speeds, 1.5, routes)
    assert plan == chain_plan(world.graph, world.robots, speeds, 1.5)  # the same as planned afresh
    assert chain_plan(world.graph, list(reversed(world.robots)), dict(speeds), 1.5, routes) is plan  # kept
    for changed in (speeds | {"r3": 0.25}, speeds | {"r5": 0.03}):  # each robot's speed is in the key
        assert chain_plan(world.graph, world.robots, changed, 1.5, routes) == chain_plan(world.graph, world.robots,
                                                                                          changed, 1.5)
    assert chain_plan(world.graph, world.robots, speeds, 3.0, routes) == chain_plan(world.graph, world.robots,
                                                                                    speeds, 3.0)
    assert chain_plan(world.graph, world.robots[:-1], speeds, 1.5, routes) == chain_plan(world.graph,
                                                                                         world.robots[:-1], speeds, 1.5)


@pytest.mark.parametrize("n", [1, 2, 5])
def test_spacing_needs_are_each_rotations_latest_departure(n: int) -> None:
    import random

    rng = random.Random(n)
    size = 9
    drive = [[rng.choice([0.0, 1.5, rng.uniform(0.0, 90.0)]) for _ in range(size)] for _ in range(n)]
    phases = [[(rng.randrange(size), rng.choice([0.0, rng.uniform(0.0, 30.0)])) for _ in range(n)] for _ in range(size)]
    expected = [[max([drive[(k + q) % n][i] - wait for k, (i, wait) in enumerate(slots)]) for q in range(n)]
                for slots in phases]
    assert spacing_needs(drive, phases) == expected


def test_policy_rows() -> None:
    adaptive, clairvoyant = policy_for("adaptive"), policy_for("clairvoyant")
    assert (adaptive.judge, adaptive.planner, adaptive.central_acts) == ("legs", "repartition", True)
    assert clairvoyant.searched_plan and not clairvoyant.central_acts and clairvoyant.poor_active


def test_map_blocks_are_validated() -> None:
    with pytest.raises(ConfigError, match=r"map\.blocks\.r2.*more than one robot"):
        Scenario.museum(map__blocks={"r1": [0, 1], "r2": [1]})
    with pytest.raises(ConfigError, match=r"map\.blocks\.r9"):
        Scenario.museum(map__blocks={"r9": [0]})
    with pytest.raises(ValueError, match=r"map\.blocks: nodes not in any block"):
        build_world(Scenario.museum(map__blocks={f"r{i}": [i] for i in range(1, 9)}))


def test_adaptive_detects_and_relieves_the_poor_robot_in_process() -> None:
    from trustpatrol.deploy.inprocess import InProcessRun

    run = InProcessRun(Scenario.museum(strategy="adaptive", seed=1, duration_s=900.0)).run()
    authority = run.authority
    untrusted = [(row.t, row.robot) for row in authority.records.transitions if not row.to_trusted]
    assert [robot for _, robot in untrusted] == ["r3"]  # nobody else
    assert untrusted[0][0] <= 4 * authority.period
    assert len(authority.nodes_of("r3")) == 1
    assert sorted(v for r in authority.robots for v in authority.nodes_of(r)) == list(range(32))


def test_a_world_starts_from_given_blocks_with_the_default_period() -> None:
    default = build_world(Scenario.museum())
    blocks = {r: list(nodes) for r, nodes in default.partition.blocks.items()}
    blocks["r2"] += blocks["r3"][1:]
    blocks["r3"] = blocks["r3"][:1]
    world = build_world(Scenario.museum(map__blocks=blocks))
    assert world.partition.blocks["r3"] == (default.partition.blocks["r3"][0],)
    assert len(world.partition.blocks["r2"]) == 7
    assert world.period == default.period  # P is the default partition's, not the given one's
    assert "r2" in world.neighbours["r3"]


def test_blocks_from_a_later_time_take_over_at_the_first_period_end_from_then() -> None:
    from trustpatrol.deploy.inprocess import InProcessRun

    default = build_world(Scenario.museum())
    blocks = {r: list(nodes) for r, nodes in default.partition.blocks.items()}
    blocks["r2"] += blocks["r3"][1:]
    blocks["r3"] = blocks["r3"][:1]
    scenario = Scenario.museum(strategy="naive", seed=1, duration_s=600.0, map__blocks=blocks,
                               map__blocks_from_s=300.0)
    assert build_world(scenario).partition.blocks == default.partition.blocks  # the run starts as partitioned
    run = InProcessRun(scenario).run()
    moves = run.authority.records.reassignments
    period = run.authority.period
    first_end = period * math.ceil(300.0 / period)  # 362 s: the period ends are k P
    assert {(m.node, m.from_robot, m.to_robot) for m in moves} == {(v, "r3", "r2") for v in blocks["r2"][-3:]}
    assert all(m.t == pytest.approx(first_end) for m in moves)
    assert run.authority.nodes_of("r3") == blocks["r3"]


def test_the_current_tour_scores_a_robot_off_it_at_its_tail_now() -> None:
    """A tour planned while the slow robot's tail looked 0.14 m/s left it two nodes; its tail proves 0.03 m/s:
    the current plan must show that, or no re-plan could ever beat it by the required gain."""
    from trustpatrol.authority.core.adaptive_step import _current_tour

    world = build_world(Scenario.museum())
    others = [v for v in world.graph.nodes if v not in (8, 9)]
    tour = Plan("tour", {"r1": tuple(others[:15]), "r2": tuple(others[15:]), "r3": (8, 9)},
                {"r1": 60.0, "r2": 60.0, "r3": expected_cycle(world.graph, [8, 9], 0.14, 1.5)}, "tour",
                tuple(others), {"r1": (0, 0.0), "r2": (15, 30.0)})
    now = _current_tour(tour, ["r3"], ["r1", "r2", "r3"], world, {"r1": 0.25, "r2": 0.25, "r3": 0.03}, 1.5)
    assert now.expected_s["r3"] == pytest.approx(expected_cycle(world.graph, [8, 9], 0.03, 1.5))
    assert now.expected_s["r3"] > 4 * tour.expected_s["r3"]
    assert now.expected_s["r1"] == 60.0  # the tour's own gaps are kept


def test_the_clairvoyant_search_picks_by_ten_seeds_among_the_best_of_three(monkeypatch) -> None:
    """The winner's curse: a plan lucky on the first 3 seeds must not win over one better on 10."""
    from trustpatrol.deploy import clairvoyant

    lucky, steady, bad = ({"r1": [0]}, []), ({"r1": [1]}, []), ({"r1": [2]}, [])
    per_seed = {0: [50.0] * 3 + [200.0] * 7, 1: [60.0] * 10, 2: [100.0] * 10}
    monkeypatch.setattr(clairvoyant, "_candidates", lambda scenario: [bad, lucky, steady])
    monkeypatch.setattr(clairvoyant, "FINALISTS", 2)
    asked: list[tuple[int, tuple[int, ...]]] = []

    def score(scenario, candidate, seeds):
        asked.append((candidate[0]["r1"][0], seeds))
        return [per_seed[candidate[0]["r1"][0]][s - 1] for s in seeds]

    monkeypatch.setattr(clairvoyant, "_score", score)
    clairvoyant._search.cache_clear()
    try:
        chosen = clairvoyant.searched_plan(Scenario.museum(strategy="clairvoyant"))
    finally:
        clairvoyant._search.cache_clear()
    assert chosen == steady
    assert (2, tuple(range(4, 11))) not in asked  # only the finalists run the second round
    assert (0, tuple(range(4, 11))) in asked and (1, tuple(range(4, 11))) in asked



def test_the_open_leg_s_clock_is_the_latest_visit_of_the_other_robots() -> None:
    import random

    from trustpatrol.authority.core.leg_evidence import LegEvidence

    rng = random.Random(7)
    graph = _line(3)
    robots = [f"r{i}" for i in range(1, 6)]
    legs = LegEvidence(graph, dict.fromkeys(robots, 0), speed=0.3, turn_rate=1.0, period=60.0, alarm_s=10.0,
                       alarm_weight=1.0, window=5)
    assert legs._latest_other("r1", -1.0) == -1.0  # nobody has a time yet
    for step in range(300):
        robot = rng.choice(robots)
        t = legs.robots[robot].t
        if math.isnan(t) and step % 3:
            legs.started(robot, rng.choice([0.0, 1.0]))  # the RunStart's acknowledgement: ties at the start
        else:
            legs.on_visit(robot, rng.choice([0, 1, 2]), (0.0 if math.isnan(t) else t) + rng.choice([0.0, 1.0, 2.5]))
        for r in robots:
            others = [x.t for o, x in legs.robots.items() if o != r and not math.isnan(x.t)]
            assert legs._latest_other(r, -1.0) == max(others, default=-1.0)


@pytest.mark.pure_python
def test_the_open_leg_check_follows_a_route_change() -> None:
    """The routes the open-leg check reads are kept between checks, and taken afresh once the table changes."""
    from trustpatrol.authority.core.authority_core import AuthorityCore
    from trustpatrol.common.model.museum import museum_graph
    from trustpatrol.common.model.partition import room_partition

    graph = museum_graph()
    core = AuthorityCore(graph, room_partition(graph), Scenario(strategy="adaptive", duration_s=600.0))
    monitor, seen = core.adaptive, []
    monitor.legs.due_times = False  # every check made (none is due: nobody has started)
    monitor.legs.check_open = lambda robot, nodes, until=math.inf: seen.append((robot, set(nodes)))
    monitor.on_alarm(100.0, ["r1", "r2"])
    monitor.on_alarm(200.0, ["r1", "r2"])
    node = core.tasks.table.nodes_of("r2")[0]
    core.tasks.table.move(node, "r1")
    monitor.on_alarm(300.0, ["r1", "r2"])
    assert [r for r, _ in seen] == ["r1", "r2"] * 3
    assert seen[0] == seen[2] and seen[1] == seen[3]
    assert node in seen[3][1] and node in seen[4][1] and node not in seen[5][1]  # r2 gave it to r1


@pytest.mark.pure_python
def test_a_period_whose_situation_did_not_change_searches_no_plan(monkeypatch: pytest.MonkeyPatch) -> None:
    from trustpatrol.authority.core import adaptive_step
    from trustpatrol.deploy.inprocess import InProcessRun

    searched: list[tuple[dict, dict, dict]] = []
    plans = 0
    search, plan = adaptive_step.best_candidate, adaptive_step._plan

    def counted_search(current, graph, owners, robots, speeds, anchors, *rest, **kw):  # type: ignore[no-untyped-def]
        searched.append((dict(owners), dict(speeds), dict(anchors)))
        return search(current, graph, owners, robots, speeds, anchors, *rest, **kw)

    def counted_plan(*args, **kwargs):  # type: ignore[no-untyped-def]
        nonlocal plans
        plans += 1
        return plan(*args, **kwargs)

    monkeypatch.setattr(adaptive_step, "best_candidate", counted_search)
    monkeypatch.setattr(adaptive_step, "_plan", counted_plan)
    InProcessRun(Scenario.museum(strategy="adaptive", seed=1, duration_s=1800.0)).run()
    assert searched and plans > 3 * len(searched)  # r3 is slow from early on: most periods repeat the last search's
    assert all(a != b for a, b in zip(searched, searched[1:]))  # a search only for a situation not seen just before
