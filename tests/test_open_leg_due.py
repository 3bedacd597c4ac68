"""The open-leg check skipped before each robot's due time (``LegEvidence.quiet`` and ``check_open``'s due time): whole
runs with the skip and without (``due_times`` off: every check made) give the same records and counters."""

from __future__ import annotations

import math
from typing import Any

import pytest

from trustpatrol.authority.core.leg_evidence import LegEvidence
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.inprocess import InProcessRun

NOISE = {"robots.slowdown_rate_per_h": 4.0, "robots.slowdown_factor": 0.3, "robots.slowdown_duration_s": 120.0}
CASES = {
    "poor from the start": {},
    "poor from 600 s": {"robots.poor_onset_s": 600.0},  # trusted first: its open legs alarm it
    "noise": {"seed": 2, **NOISE},  # slowdowns: legs beyond any slowdown alarm at once
    "two poor": {"seed": 3, "robots.poor": ["r3", "r6"], "robots.poor_onset_s": 300.0},
}


def _run(updates: dict[str, Any], due_times: bool, monkeypatch: pytest.MonkeyPatch) -> tuple[Any, int]:
    checks = []
    check_open = LegEvidence.check_open
    monkeypatch.setattr(LegEvidence, "due_times", due_times)
    monkeypatch.setattr(LegEvidence, "check_open", lambda self, *a, **k: (checks.append(1), check_open(self, *a, **k)))
    scenario = override(load_scenario(default_scenario_path()), {"strategy": "adaptive", **updates})
    run = InProcessRun(scenario).run()
    core = run.authority
    return (core.records, core.counters, core.adaptive.legs.counters, core.tasks.table.as_dict(),
            [r.visit_log for r in run.robots.values()]), len(checks)


@pytest.mark.pure_python
@pytest.mark.parametrize("case", CASES)
def test_skipped_checks_change_nothing(case: str, monkeypatch: pytest.MonkeyPatch) -> None:
    fast, made = _run(CASES[case], True, monkeypatch)
    every, all_made = _run(CASES[case], False, monkeypatch)
    assert fast == every
    assert fast[2]["alarms"] > 0  # the runs judged someone
    assert made < all_made / 2  # most checks were skipped


def _state(ev: LegEvidence) -> tuple:
    return ([(r, x.node, x.t, x.cusum, x.positive, x.negative, x.alarms, x.charged, x.beyond, x.longest)
             for r, x in ev.robots.items()], dict(ev.counters), ev.pending)


@pytest.mark.parametrize(("drift", "factor"), [(0.0, 1.0), (0.5, 0.3)])
@pytest.mark.parametrize("seed", range(3))
def test_a_check_skipped_by_its_due_time_would_have_changed_nothing(drift: float, factor: float, seed: int) -> None:
    """Random visits, checks, route changes and taken alarms, checked with quiet() first and every robot each time."""
    import random

    from trustpatrol.common.model.museum import museum_graph

    rng, graph = random.Random(seed), museum_graph()
    robots, nodes = ["r1", "r2", "r3", "r4"], sorted(graph.nodes)
    made = [LegEvidence(graph, dict.fromkeys(robots, nodes[0]), speed=0.25, turn_rate=1.5, period=70.0, alarm_s=12.0,
                        alarm_weight=3.0, window=5, drift=drift, slowdown_factor=factor) for _ in range(2)]
    fast, every = made
    every.due_times = False
    routes = {r: tuple(rng.sample(nodes, 3)) for r in robots}
    clock, skipped = 0.0, 0
    for r in robots:
        for ev in made:
            ev.started(r, 0.0)
    for _ in range(3000):
        step, r = rng.random(), rng.choice(robots)
        if step < 0.6:
            legs = fast.robots[r]
            node = rng.choice(routes[r] or nodes)
            clock = max(clock, legs.t + fast.bound(legs.node, node) * rng.choice([0.2, 0.9, 1.0, 1.5, 3.0, 8.0]))
            for ev in made:
                ev.on_visit(r, node, clock)
        elif step < 0.9:  # AdaptiveMonitor.on_alarm's
            quiet, until = fast.quiet(routes, robots), rng.choice([math.inf, clock - 10.0])  # until: a watermark
            skipped += quiet
            for ev, check in ((fast, not quiet), (every, True)):
                for other in robots if check else ():
                    ev.check_open(other, routes[other], until)
        elif step < 0.95:
            routes = {**routes, r: tuple(rng.sample(nodes, rng.choice([0, 1, 2, 4])))}  # a re-plan: new objects
        else:
            for ev in made:
                ev.take_negative(r)
        assert _state(fast) == _state(every)
    assert skipped > 100 and fast.counters["alarms"] > 20


def test_a_robot_can_be_due_half_a_dwell_after_its_visit() -> None:
    """The least leg bound, to a neighbour 1 mm away, is a half turn (pi / turn_rate): at an alarm level near 0 quiet() must
    look at a robot that visited that long ago (its due time is not skipped as too recent)."""
    import networkx as nx

    from trustpatrol.common.model.graph import PatrolGraph

    g = nx.Graph()
    for i in range(3):
        g.add_node(i, x=i * 1e-3, y=0.0)
    g.add_edges_from([(0, 1, {"length": 1e-3}), (1, 2, {"length": 1e-3})])
    ev = LegEvidence(PatrolGraph(g), {"r1": 0, "r2": 2}, speed=0.3, turn_rate=1.0, period=60.0, alarm_s=1e-6,
                     alarm_weight=1.0, window=5)
    routes = {"r1": (1,), "r2": (2,)}
    for r in routes:
        ev.started(r, 0.0)
        ev.check_open(r, routes[r])
    ev.on_visit("r1", 0, 10.0)
    ev.on_visit("r2", 2, 10.0 + 0.51 * ev.margin)  # r1's open leg to node 1 is now past its bound, pi + 1 mm / 0.3
    assert not ev.quiet(routes, ["r1", "r2"])
    ev.check_open("r1", routes["r1"])
    assert ev.robots["r1"].alarms == 1
