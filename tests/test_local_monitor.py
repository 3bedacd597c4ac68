"""The local monitor (paper Fig. 3): neighbour observations, trust queries, assisting and giving back."""

from __future__ import annotations

import math
from typing import Any

import pytest

from agents.core.local_monitor import LocalMonitor, neighbours_of
from agents.core.robot_core import RobotCore
from common.config import default_scenario_path, load_scenario, override
from common.messages import (
    AssistClaim,
    AssistGrant,
    Assignment,
    AssistingNeighbour,
    ReassignTask,
    RunStart,
    TrustAnswer,
    TrustEntry,
    TrustObservation,
    TrustQuery,
    VisitReport,
)
from common.museum import D_DEFAULT, H_DEFAULT, ROOM_GRID, museum_graph, room_nodes
from common.partition import room_partition
from common.protocol import Ask, Send, Stamper
from common.reliable import ReliableSender

GRAPH = museum_graph()
PARTITION = room_partition(GRAPH)
BASE = load_scenario(default_scenario_path())
LOOP = 2 * D_DEFAULT + 2 * H_DEFAULT  # the in-room loop, museum docstring
P = LOOP / 0.25 * 1.25  # expected max refresh x patrol_period_factor (museum.toml)
E_CYCLE = LOOP / 0.25 * 1.3  # expected good cycle x expected_cycle_factor


def make(robot: str = "r1", coordination: str = "first") -> LocalMonitor:
    scenario = override(BASE, {"strategy": "local", "local.coordination": coordination})
    return LocalMonitor(robot, GRAPH, PARTITION, scenario, Stamper(robot), ReliableSender())


def grid_neighbours(room: int) -> set[str]:
    """Rooms sharing a side in the 2 x 4 grid of museum.py, by hand from ROOM_GRID."""
    cells = {r: (i, j) for i, row in enumerate(ROOM_GRID) for j, r in enumerate(row)}
    i, j = cells[room]
    return {f"r{r}" for r, (a, b) in cells.items() if abs(a - i) + abs(b - j) == 1}


@pytest.mark.parametrize("room", range(1, 9))
def test_neighbours_are_the_adjacent_rooms(room: int) -> None:
    monitor = make(f"r{room}")
    assert set(monitor.neighbours) == grid_neighbours(room)
    assert set(neighbours_of(f"r{room}", GRAPH, dict(PARTITION.blocks))) == grid_neighbours(room)


def test_period_and_expected_cycle() -> None:
    monitor = make()
    assert monitor.period == pytest.approx(P)
    assert monitor.expected_cycle(room_nodes(3)) == pytest.approx(E_CYCLE)
    monitor.start()
    assert monitor.next_deadline() == pytest.approx(2 * P)  # startup_grace_periods = 1: first check after P


def synthetic_visits(until: float) -> list[VisitReport]:
    """r8 loops its room every 48 s (node k at 12 k + 1 + 48 m); r3 is slow: every 400 s (100 k + 5 + 400 m)."""
    out = []
    for robot, room, cycle, step, offset in (("r8", 8, 48.0, 12.0, 1.0), ("r3", 3, 400.0, 100.0, 5.0)):
        for k, node in enumerate(room_nodes(room)):
            t = offset + step * k
            while t <= until:
                out.append((t, robot, node))
                t += cycle
    out.sort()
    return [VisitReport(sender=r, seq=int(t * 10), t=t, node=n) for t, r, n in out]


def brute_average(visits: list[VisitReport], node: int, now: float, period: float) -> float:
    """A_k^v by hand: refresh samples of visits in (now - period, now] and the open gap, averaged."""
    times = [0.0] + [v.t for v in visits if v.node == node and v.t <= now]
    samples = [b - a for a, b in zip(times, times[1:]) if now - period < b <= now]
    return (sum(samples) + now - times[-1]) / (len(samples) + 1)


def test_observations_slow_neighbour_negative_normal_positive() -> None:
    monitor = make()
    monitor.start()
    visits = synthetic_visits(500.0)
    checks: list[tuple[float, list[Any]]] = []
    i = 0
    while (deadline := monitor.next_deadline()) is not None and deadline <= 500.0:
        while i < len(visits) and visits[i].t <= deadline:
            monitor.on_message(visits[i], visits[i].t)
            monitor.on_message(visits[i], visits[i].t)  # a retransmitted copy is ignored
            i += 1
        actions = monitor.on_timer(deadline)
        checks.append((deadline, actions))
    assert [t for t, _ in checks] == pytest.approx([k * P for k in range(2, 9)])
    assert monitor.counters["visit_duplicates"] == monitor.counters["visits_heard"]
    for now, actions in checks:
        sends = [a for a in actions if isinstance(a, Send)]
        assert all(a.channel == "observation" and a.to is None for a in sends)
        assert len(sends) == 8  # 4 nodes of r3 and 4 of r8
        for send, node in zip(sends, room_nodes(3) + room_nodes(8)):
            obs = send.msg
            assert isinstance(obs, TrustObservation) and obs.sender == "r1" and obs.t == now
            assert obs.subject == ("r3" if node in room_nodes(3) else "r8")
            assert obs.weight == pytest.approx(1 / 4)
            assert obs.positive == (brute_average(visits, node, now, P) <= E_CYCLE)
    last = monitor.last_observations
    assert [o.positive for o in last if o.subject == "r3"] == [False] * 4
    assert [o.positive for o in last if o.subject == "r8"] == [True] * 4
    assert monitor.reliable.outstanding_to("authority") == 8 * len(checks)


def test_observed_nodes_follow_the_assignment_table() -> None:
    monitor = make()
    owners = [(v, PARTITION.owner(v)) for v in GRAPH.nodes]
    owners = [(v, "r8" if v == room_nodes(3)[0] else r) for v, r in owners]  # r8 took one of r3's nodes
    monitor.on_message(Assignment(sender="authority", seq=1, t=1.0, owners=owners, version=1), 1.0)
    groups = monitor.observed_nodes()
    assert groups["r3"] == room_nodes(3)[1:] and groups["r8"] == sorted(room_nodes(8) + room_nodes(3)[:1])
    monitor.start()
    actions = monitor.on_timer(2 * P)
    weights = sorted({(a.msg.subject, round(a.msg.weight, 12)) for a in actions if isinstance(a, Send)})
    assert weights == [("r3", round(1 / 3, 12)), ("r8", round(1 / 5, 12))]


def test_query_every_period_names_the_neighbours() -> None:
    monitor = make()
    monitor.start()
    asks = [a for a in monitor.on_timer(2 * P) if isinstance(a, Ask)]
    assert len(asks) == 1 and asks[0].target == "trust"
    assert isinstance(asks[0].msg, TrustQuery) and asks[0].msg.subjects == ["r3", "r8"]
    assert monitor.next_deadline() == pytest.approx(3 * P)


def entry(robot: str, tau: float, trusted: bool) -> TrustEntry:
    return TrustEntry(robot=robot, alpha=1.0, beta=1.0, tau=tau, gamma=0.95, trusted=trusted)


def answer(*entries: TrustEntry, seq: int = 1) -> TrustAnswer:
    return TrustAnswer(sender="authority", seq=seq, t=10.0, entries=list(entries))


def closest_brute(assisted_room: int, my_room: int) -> int:
    pairs = [(GRAPH.distance(m, v), v) for v in room_nodes(assisted_room) for m in room_nodes(my_room)]
    best = min(d for d, _ in pairs)
    return min(v for d, v in pairs if d == best)


def test_untrusted_neighbour_claim_first_then_act_on_grant() -> None:
    monitor = make(coordination="first")
    v = closest_brute(3, 1)
    # r5 is more untrusted but not a neighbour of r1; r8 is untrusted but less so than r3
    actions = monitor.on_message(answer(entry("r3", 0.2, False), entry("r8", 0.3, False), entry("r5", 0.01, False)),
                                 10.0)
    assert len(actions) == 1 and isinstance(actions[0], Ask) and actions[0].target == "assist"
    claim = actions[0].msg
    assert isinstance(claim, AssistClaim) and (claim.assisted, claim.node) == ("r3", v)
    assert monitor.pop_route_changes() == [] and monitor.assisting == {}
    # the same answer again while the claim is pending: no second claim
    assert monitor.on_message(answer(entry("r3", 0.2, False), seq=2), 11.0) == []
    grant = AssistGrant(sender="authority", seq=3, t=12.0, assisted="r3", node=v, granted=True, holder="r1")
    acts = monitor.on_message(grant, 12.0)
    check_assist_actions(acts, monitor, v)


def check_assist_actions(acts: list[Any], monitor: LocalMonitor, v: int) -> None:
    assert [(a.channel, a.to) for a in acts] == [("task", "r3"), ("assist", "authority")]
    task, note = acts[0].msg, acts[1].msg
    assert isinstance(task, ReassignTask)
    assert (task.node, task.from_robot, task.to_robot, task.reason) == (v, "r3", "r1", "local")
    assert isinstance(note, AssistingNeighbour) and (note.assisted, note.node, note.active) == ("r3", v, True)
    assert monitor.pop_route_changes() == [("add", v)]
    assert monitor.assisting == {"r3": v}
    assert monitor.reliable.outstanding_to("r3") == 1 and monitor.reliable.outstanding_to("authority") == 1


def test_coordination_none_acts_at_once() -> None:
    monitor = make(coordination="none")
    v = closest_brute(3, 1)
    acts = monitor.on_message(answer(entry("r3", 0.2, False), entry("r8", 0.6, True)), 10.0)
    check_assist_actions(acts, monitor, v)
    # already assisting r3: nothing new while it stays untrusted
    assert monitor.on_message(answer(entry("r3", 0.1, False), seq=2), 20.0) == []


@pytest.mark.parametrize("me, assisted", [("r5", "r3"), ("r5", "r7"), ("r2", "r4"), ("r6", "r7"), ("r3", "r1")])
def test_closest_node_matches_brute_force(me: str, assisted: str) -> None:
    monitor = make(me, coordination="none")
    acts = monitor.on_message(answer(entry(assisted, 0.1, False)), 10.0)
    assert acts[0].msg.node == closest_brute(int(assisted[1:]), int(me[1:]))


def test_refused_grant_does_nothing() -> None:
    monitor = make(coordination="first")
    v = closest_brute(3, 1)
    monitor.on_message(answer(entry("r3", 0.2, False)), 10.0)
    refused = AssistGrant(sender="authority", seq=2, t=11.0, assisted="r3", node=v, granted=False, holder="r8")
    assert monitor.on_message(refused, 11.0) == []
    assert monitor.assisting == {} and monitor.pop_route_changes() == []
    assert monitor.reliable.outstanding == 0 and monitor.counters["refused"] == 1


def test_trusted_again_returns_the_node() -> None:
    monitor = make(coordination="none")
    v = closest_brute(3, 1)
    monitor.on_message(answer(entry("r3", 0.2, False)), 10.0)
    monitor.pop_route_changes()
    acts = monitor.on_message(answer(entry("r3", 0.55, True), seq=2), 100.0)
    assert [(a.channel, a.to) for a in acts] == [("task", "r3"), ("assist", "authority")]
    task, note = acts[0].msg, acts[1].msg
    assert (task.node, task.from_robot, task.to_robot, task.reason) == (v, "r1", "r3", "return")
    assert (note.assisted, note.node, note.active) == ("r3", v, False)
    assert monitor.pop_route_changes() == [("remove", v)]
    assert monitor.assisting == {}


def test_robot_core_applies_local_assistance_to_its_route() -> None:
    scenario = override(BASE, {"strategy": "local", "local.coordination": "none"})
    core = RobotCore("r1", GRAPH, PARTITION, scenario)
    assert core.monitor is not None
    core.on_message(RunStart(sender="authority", seq=0, t=0.0, run_id="t", epoch_wall=0.0, time_scale=1.0,
                             duration_s=900.0, strategy="local"), 0.0)
    v = closest_brute(3, 1)
    acts = core.on_message(answer(entry("r3", 0.2, False)), 10.0)
    assert [a.channel for a in acts] == ["task", "assist"]
    assert v in core.nodes and core.assignment_log[-1] == (10.0, v, "add")
    # the assisted robot drops the node when it receives the task
    other = RobotCore("r3", GRAPH, PARTITION, scenario)
    other.on_message(acts[0].msg, 10.5)
    assert v not in other.nodes
    # the assisting robot visits the node, then gives it back once r3 is trusted again
    while (t := core.next_deadline()) is not None and t <= 300.0:
        core.on_timer(t)
    assert any(n == v for _, n in core.visit_log)
    back = core.on_message(answer(entry("r3", 0.6, True), seq=2), 300.0)
    assert [a.channel for a in back] == ["task", "assist"] and v not in core.nodes
    other.on_message(back[0].msg, 300.5)
    assert v in other.nodes


def test_robot_core_feeds_heard_visits_to_its_monitor() -> None:
    scenario = override(BASE, {"strategy": "local"})
    core = RobotCore("r1", GRAPH, PARTITION, scenario)
    core.on_message(RunStart(sender="authority", seq=0, t=0.0, run_id="t", epoch_wall=0.0, time_scale=1.0,
                             duration_s=900.0, strategy="local"), 0.0)
    node = room_nodes(3)[0]
    core.on_message(VisitReport(sender="r3", seq=4, t=30.0, node=node), 30.0)
    core.on_message(VisitReport(sender="r3", seq=4, t=30.0, node=node), 31.0)
    assert core.monitor is not None and core.monitor.tracker.last_visit(node) == 30.0
    assert core.counters["monitor_visit_duplicates"] == 1
    assert math.isclose(core.monitor.period, P)
