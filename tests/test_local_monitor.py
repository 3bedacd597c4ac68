"""The local monitor (paper Fig. 3): neighbour observations, trust queries, assisting and giving back."""

from __future__ import annotations

import math
from typing import Any

import pytest

from trustpatrol.agents.core.local_monitor import LocalMonitor
from trustpatrol.agents.core.robot_core import RobotCore
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.wire.messages import (
    AssistClaim,
    AssistGrant,
    Assignment,
    AssistingNeighbour,
    Heartbeat,
    ReassignTask,
    RunStart,
    TrustAnswer,
    TrustEntry,
    TrustObservation,
    TrustQuery,
    VisitReport,
)
from trustpatrol.common.model.owners import neighbours, owners_of_blocks
from trustpatrol.common.model.world import World
from trustpatrol.common.model.museum import D_DEFAULT, H_DEFAULT, L_DEFAULT, ROOM_GRID, museum_graph, room_nodes
from trustpatrol.common.model.partition import room_partition
from trustpatrol.common.wire.contract import Ask, Send, Stamper
from trustpatrol.common.wire.reliable import ReliableSender
from trustpatrol.common.model.route import plan_route

GRAPH = museum_graph()
PARTITION = room_partition(GRAPH)
BASE = load_scenario(default_scenario_path())
LOOP = 2 * D_DEFAULT + 2 * H_DEFAULT  # the in-room loop, museum docstring
P = LOOP / 0.25 * 1.25  # expected max refresh x patrol_period_factor (museum.toml)
E_CYCLE = LOOP / 0.25 * 1.3  # expected good cycle x expected_cycle_factor
WINDOW = 2.0 * P  # A_k^v window: local.node_window_periods = 2.0 (museum.toml) x P
SPEED = 0.25  # robots.speed (museum.toml)
A3, B3, C3, D3 = room_nodes(3)  # room 3's A, B, C, D; doorways D -> room 1, C -> room 2, B -> room 5


def make(robot: str = "r1", coordination: str = "first", node_choice: str | None = None,
         **updates: Any) -> LocalMonitor:
    """A monitor on ``robot``; ``node_choice`` None keeps the shipped value ("best")."""
    changes: dict[str, Any] = {"strategy": "local", "local.coordination": coordination, **updates}
    if node_choice is not None:
        changes["local.node_choice"] = node_choice
    scenario = override(BASE, changes)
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
    assert set(neighbours(GRAPH, owners_of_blocks(PARTITION.blocks), f"r{room}")) == grid_neighbours(room)
    assert set(World.of(GRAPH, PARTITION, BASE).neighbours[f"r{room}"]) == grid_neighbours(room)


def test_period_and_expected_cycle() -> None:
    monitor = make()
    assert monitor.period == pytest.approx(P)
    assert monitor.expected_cycle(room_nodes(3)) == pytest.approx(E_CYCLE)
    assert monitor.node_window == pytest.approx(WINDOW)
    assert make(**{"local.node_window_periods": 3.0}).node_window == pytest.approx(3 * P)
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
    # like a robot, each report carries its index and promises the robot's next visit (its watermark)
    later = {r: [t for t, who, _ in out if who == r] + [math.inf] for r in ("r8", "r3")}
    index = {r: 0 for r in later}
    reports = []
    for t, r, n in out:
        i = index[r]
        index[r] += 1
        reports.append(VisitReport(sender=r, seq=int(t * 10), t=t, node=n, index=i,
                                   watermark=min(later[r][i + 1], 1e9)))
    return reports


def heard_until(monitor: LocalMonitor, t: float) -> None:
    """Every other robot's heartbeat: no visit of theirs stamped before ``t`` is still to come."""
    for robot in monitor.gate.sources:
        monitor.on_message(Heartbeat(sender=robot, seq=10_000, t=1.0, visits=0, watermark=t), 1.0)


def brute_average(visits: list[VisitReport], node: int, now: float, period: float) -> float:
    """A_k^v by hand: refresh samples of visits in (now - period, now] and the open gap, averaged."""
    times = [0.0] + [v.t for v in visits if v.node == node and v.t <= now]
    samples = [b - a for a, b in zip(times, times[1:]) if now - period < b <= now]
    return (sum(samples) + now - times[-1]) / (len(samples) + 1)


def run_checks(monitor: LocalMonitor, visits: list[VisitReport],
               until: float) -> list[tuple[float, list[Any], list[Any]]]:
    """Feed ``visits`` (each twice) and fire the monitor's deadlines up to ``until``: (t, actions, details).

    The robots that are not neighbours promise at once that they never visit (the checks wait for them too)."""
    monitor.start()
    for robot in set(monitor.gate.sources) - set(monitor.neighbours):
        monitor.on_message(Heartbeat(sender=robot, seq=10_000, t=1.0, visits=0, watermark=1e9), 1.0)
    checks: list[tuple[float, list[Any], list[Any]]] = []
    i = 0
    while (deadline := monitor.next_deadline()) is not None and deadline <= until:
        while i < len(visits) and visits[i].t <= deadline:
            monitor.on_message(visits[i], visits[i].t)
            monitor.on_message(visits[i], visits[i].t)  # a retransmitted copy is ignored
            i += 1
        actions = monitor.on_timer(deadline)
        if monitor.last_check == deadline:  # a check (queries come at their own, later times)
            checks.append((deadline, actions, list(monitor.last_details)))
    return checks


def test_observations_slow_neighbour_negative_normal_positive() -> None:
    monitor = make()
    visits = synthetic_visits(500.0)
    checks = run_checks(monitor, visits, 500.0)
    assert [t for t, _, _ in checks] == pytest.approx([k * P for k in range(2, 9)])
    assert monitor.counters["visit_duplicates"] == monitor.counters["visits_heard"]
    differs_from_one_period = False
    for now, actions, details in checks:
        sends = [a for a in actions if isinstance(a, Send)]
        assert len(sends) == 1 and sends[0].channel == "observation" and sends[0].to is None  # one per check
        each = sends[0].msg.each()
        assert len(each) == 8 and len(sends[0].msg.more) == 7  # 4 nodes of r3 and 4 of r8
        assert [d[0] for d in details] == room_nodes(3) + room_nodes(8)
        for obs, (node, owner, avg, expected, positive, weight) in zip(each, details):
            hand = brute_average(visits, node, now, WINDOW)
            assert isinstance(obs, TrustObservation) and obs.sender == "r1" and obs.t == now
            assert obs.subject == owner == ("r3" if node in room_nodes(3) else "r8")
            assert obs.weight == pytest.approx(1 / 4) and weight == pytest.approx(1 / 4)
            assert avg == pytest.approx(hand) and expected == pytest.approx(E_CYCLE)
            assert obs.positive == positive == (hand <= E_CYCLE)
            differs_from_one_period |= not math.isclose(hand, brute_average(visits, node, now, P))
    assert differs_from_one_period  # the stream tells a 2 P window from the old one-P window
    assert monitor.last_message is not None
    last = monitor.last_message.each()
    assert [o.positive for o in last if o.subject == "r3"] == [False] * 4
    assert [o.positive for o in last if o.subject == "r8"] == [True] * 4
    assert monitor.reliable.outstanding_to("authority") == len(checks)
    assert monitor.counters["observations_sent"] == 8 * len(checks)


def test_node_window_follows_the_config() -> None:
    visits = synthetic_visits(500.0)
    checks = run_checks(make(**{"local.node_window_periods": 3.0}), visits, 500.0)
    differs_from_default = False
    for now, _, details in checks:
        for node, _, avg, _, _, _ in details:
            assert avg == pytest.approx(brute_average(visits, node, now, 3 * P))
            differs_from_default |= not math.isclose(avg, brute_average(visits, node, now, WINDOW))
    assert differs_from_default


def test_brute_average_by_hand() -> None:
    """The reference itself, on r8's node A (visits 1, 49, 97, ...) at t = 2 P = 120.7 over 2 P."""
    visits = synthetic_visits(500.0)
    node = room_nodes(8)[0]
    now = 2 * P
    # samples completed in (0, 120.7]: 1 (from the start), 48, 48; open gap 120.7 - 97
    assert brute_average(visits, node, now, WINDOW) == pytest.approx((1 + 48 + 48 + now - 97) / 4)
    # over one P, (60.35, 120.7]: only the sample completed at 97
    assert brute_average(visits, node, now, P) == pytest.approx((48 + now - 97) / 2)


def test_observed_nodes_follow_the_assignment_table() -> None:
    monitor = make()
    owners = [(v, PARTITION.owner(v)) for v in GRAPH.nodes]
    owners = [(v, "r8" if v == room_nodes(3)[0] else r) for v, r in owners]  # r8 took one of r3's nodes
    monitor.on_message(Assignment(sender="authority", seq=1, t=1.0, owners=owners, version=1), 1.0)
    groups = monitor.observed_nodes()
    assert groups["r3"] == room_nodes(3)[1:] and groups["r8"] == sorted(room_nodes(8) + room_nodes(3)[:1])
    monitor.start()
    heard_until(monitor, 3 * P)
    actions = monitor.on_timer(2 * P)
    weights = sorted({(o.subject, round(o.weight, 12)) for a in actions if isinstance(a, Send) for o in a.msg.each()})
    assert weights == [("r3", round(1 / 3, 12)), ("r8", round(1 / 5, 12))]


def test_query_every_period_names_the_neighbours() -> None:
    monitor = make()
    monitor.start()
    heard_until(monitor, 10 * P)
    assert not [a for a in monitor.on_timer(2 * P) if isinstance(a, Ask)]  # the check comes first
    query_at = 2 * P + 0.25 * P  # r1 is rank 0: only the offset, no stagger
    assert monitor.next_deadline() == pytest.approx(query_at)
    asks = [a for a in monitor.on_timer(query_at) if isinstance(a, Ask)]
    assert len(asks) == 1 and asks[0].target == "trust"
    assert isinstance(asks[0].msg, TrustQuery) and asks[0].msg.subjects == ["r3", "r8"]
    assert monitor.next_deadline() == pytest.approx(3 * P)


def test_queries_are_staggered_by_robot_rank() -> None:
    firsts = {}
    for rank, robot in enumerate(f"r{i}" for i in range(1, 9)):
        monitor = make(robot)
        monitor.start()
        heard_until(monitor, 10 * P)
        monitor.on_timer(2 * P)  # the check
        firsts[robot] = monitor.next_deadline()
        assert firsts[robot] == pytest.approx(2 * P + P * (0.25 + 0.5 * rank / 8))
    assert sorted(firsts, key=firsts.get) == [f"r{i}" for i in range(1, 9)]
    flat = make("r5", **{"local.query_offset_periods": 0.0, "local.query_stagger_periods": 0.0})
    flat.start()
    assert flat.next_deadline() == pytest.approx(2 * P)  # check and query together, as in Fig. 3


def entry(robot: str, tau: float, trusted: bool) -> TrustEntry:
    return TrustEntry(robot=robot, alpha=1.0, beta=1.0, tau=tau, gamma=0.95, trusted=trusted)


def answer(*entries: TrustEntry, seq: int = 1) -> TrustAnswer:
    return TrustAnswer(sender="authority", seq=seq, t=10.0, entries=list(entries))


def closest_brute(assisted_room: int, my_room: int) -> int:
    pairs = [(GRAPH.distance(m, v), v) for v in room_nodes(assisted_room) for m in room_nodes(my_room)]
    best = min(d for d, _ in pairs)
    return min(v for d, v in pairs if d == best)


def test_untrusted_neighbour_claim_first_then_act_on_grant() -> None:
    monitor = make(coordination="first", node_choice="closest")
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
    assert [(c, n) for c, n, _ in monitor.pop_route_changes()] == [("add", v)]
    assert monitor.assisting == {"r3": v}
    assert monitor.reliable.outstanding_to("r3") == 1 and monitor.reliable.outstanding_to("authority") == 1


def test_coordination_none_acts_at_once() -> None:
    monitor = make(coordination="none", node_choice="closest")
    v = closest_brute(3, 1)
    acts = monitor.on_message(answer(entry("r3", 0.2, False), entry("r8", 0.6, True)), 10.0)
    check_assist_actions(acts, monitor, v)
    # already assisting r3: nothing new while it stays untrusted
    assert monitor.on_message(answer(entry("r3", 0.1, False), seq=2), 20.0) == []


@pytest.mark.parametrize("me, assisted", [("r5", "r3"), ("r5", "r7"), ("r2", "r4"), ("r6", "r7"), ("r3", "r1")])
def test_closest_node_matches_brute_force(me: str, assisted: str) -> None:
    monitor = make(me, coordination="none", node_choice="closest")
    acts = monitor.on_message(answer(entry(assisted, 0.1, False)), 10.0)
    assert acts[0].msg.node == closest_brute(int(assisted[1:]), int(me[1:]))


def test_refused_grant_does_nothing() -> None:
    monitor = make(coordination="first", node_choice="closest")
    v = closest_brute(3, 1)
    claims = monitor.on_message(answer(entry("r3", 0.2, False)), 10.0)
    assert [(a.target, a.msg.node) for a in claims] == [("assist", v)]  # the claim that gets refused
    refused = AssistGrant(sender="authority", seq=2, t=11.0, assisted="r3", node=v, granted=False, holder="r8")
    assert monitor.on_message(refused, 11.0) == []
    assert monitor.assisting == {} and monitor.pop_route_changes() == []
    assert monitor.reliable.outstanding == 0 and monitor.counters["refused"] == 1


def test_trusted_again_returns_the_node() -> None:
    monitor = make(coordination="none", node_choice="closest")
    v = closest_brute(3, 1)
    monitor.on_message(answer(entry("r3", 0.2, False)), 10.0)
    monitor.pop_route_changes()
    acts = monitor.on_message(answer(entry("r3", 0.55, True), seq=2), 100.0)
    assert [(a.channel, a.to) for a in acts] == [("task", "r3"), ("assist", "authority")]
    task, note = acts[0].msg, acts[1].msg
    assert (task.node, task.from_robot, task.to_robot, task.reason) == (v, "r1", "r3", "return")
    assert (note.assisted, note.node, note.active) == ("r3", v, False)
    assert [(c, n) for c, n, _ in monitor.pop_route_changes()] == [("remove", v)]
    assert monitor.assisting == {}


def test_robot_core_applies_local_assistance_to_its_route() -> None:
    scenario = override(BASE, {"strategy": "local", "local.coordination": "none", "local.node_choice": "closest",
                               "robots.task_apply_delay_s": 0.0})  # the delay has its own test in test_robot_core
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


# ------------------------------------------------------------------ node choice: "best" (the default)


def slow_room3_visits(loop: float, until: float) -> list[VisitReport]:
    """r3 loops A, B, C, D of room 3 once every ``loop`` s: node k at 5 + k loop / 4 + m loop."""
    out = []
    for k, node in enumerate(room_nodes(3)):
        t = 5.0 + k * loop / 4
        while t <= until:
            out.append((t, node))
            t += loop
    out.sort()
    return [VisitReport(sender="r3", seq=i, t=t, node=n) for i, (t, n) in enumerate(out)]


def before_a(loop: float) -> float:
    """Just before r3's 11th visit of A: A has the largest open gap, loop - 0.5 s."""
    return 5.0 + 10 * loop - 0.5


def hearing(me: str, loop: float, **kwargs: Any) -> tuple[LocalMonitor, list[VisitReport], float]:
    """A monitor on ``me`` that has heard r3's visits of ``loop`` s up to ``before_a(loop)``."""
    monitor = make(me, **kwargs)
    now = before_a(loop)
    visits = slow_room3_visits(loop, now)
    for visit in visits:
        monitor.on_message(visit, visit.t)
    return monitor, visits, now


def best_brute(me: str, visits: list[VisitReport], now: float) -> int | None:
    """The "best" rule by brute force over r3's nodes, from the hand A_k^v and plan_route lengths.

    r3's speed is its loop over the largest A_k^v of its nodes (at most the nominal speed); its current
    refresh is its loop at that speed. Each node v scores max(my loop with v at the nominal speed, r3's
    loop without v at r3's speed); the lowest score wins (ties: my loop, then the node id), and only a
    score strictly below r3's current refresh counts.
    """
    u_nodes = room_nodes(3)
    observed = max(brute_average(visits, v, now, WINDOW) for v in u_nodes)
    u_loop = plan_route(GRAPH, u_nodes).length
    u_speed = min(SPEED, u_loop / observed)
    current = u_loop / u_speed
    scores = []
    for v in u_nodes:
        mine_with = plan_route(GRAPH, room_nodes(int(me[1:])) + [v]).length / SPEED
        u_without = plan_route(GRAPH, [n for n in u_nodes if n != v]).length / u_speed
        scores.append((max(mine_with, u_without), mine_with, v))
    improving = [s for s in scores if s[0] < current]
    return min(improving)[2] if improving else None


def test_route_lengths_of_the_brute_force_by_hand() -> None:
    """plan_route, as the brute force uses it, against the room geometry of museum.py."""
    d, h, l = D_DEFAULT, H_DEFAULT, L_DEFAULT
    room3 = room_nodes(3)
    assert plan_route(GRAPH, room3).length == pytest.approx(LOOP)
    without = {v: plan_route(GRAPH, [n for n in room3 if n != v]).length for v in room3}
    assert without[C3] == pytest.approx(2 * d + h)  # the side node: A-B-D-A
    assert without[A3] == pytest.approx(2 * h + math.sqrt(2) * d)  # B-C-D-B over the chord
    assert without[B3] == pytest.approx(LOOP) and without[D3] == pytest.approx(LOOP)  # C-A is h + d
    # my room plus one node of room 3: out along the corridor and back
    assert plan_route(GRAPH, room_nodes(2) + [C3]).length == pytest.approx(LOOP + 2 * l)
    assert plan_route(GRAPH, room_nodes(1) + [D3]).length == pytest.approx(LOOP + 2 * l)
    assert plan_route(GRAPH, room_nodes(5) + [B3]).length == pytest.approx(LOOP + 2 * l)
    assert plan_route(GRAPH, room_nodes(1) + [A3]).length == pytest.approx(LOOP + 2 * (l + d))
    assert plan_route(GRAPH, room_nodes(1) + [C3]).length == pytest.approx(LOOP + 2 * (l + h))


# By hand, with r3's refresh T ~ loop and the lengths above (seconds at 0.25 m/s): r2 takes C3 iff
# T > 88.3 (its own loop + 2 l); r1 / r5 need T > 108.3 (A3) and prefer C3 once 0.879 T > 116.6 (T > 133).
HAND_BEST = {
    50.0: {"r1": None, "r2": None, "r5": None},  # r3 only slightly slow: nothing lowers the max
    60.0: {"r1": None, "r2": None, "r5": None},
    100.0: {"r1": None, "r2": C3, "r5": None},
    120.0: {"r1": A3, "r2": C3, "r5": A3},
    200.0: {"r1": C3, "r2": C3, "r5": C3},  # the side node, from every neighbour
}


@pytest.mark.parametrize("loop", sorted(HAND_BEST))
@pytest.mark.parametrize("me", ["r1", "r2", "r5"])
def test_best_node_matches_brute_force(me: str, loop: float) -> None:
    monitor, visits, now = hearing(me, loop)
    expected = best_brute(me, visits, now)
    assert expected == HAND_BEST[loop][me]
    acts = monitor.on_message(answer(entry("r3", 0.1, False)), now)
    if expected is None:  # the decline only, so that a later claimant need not wait for a claim from me
        assert [(a.target, a.msg.assisted, a.msg.declined) for a in acts] == [("assist", "r3", True)]
        assert monitor.pending_claims == {} and monitor.decisions == []
        assert monitor.counters["claims"] == 0 and monitor.counters["no_improving_node"] == 1
        assert monitor.reliable.outstanding == 0 and monitor.pop_route_changes() == []
    else:
        assert len(acts) == 1 and isinstance(acts[0], Ask) and acts[0].target == "assist"
        claim = acts[0].msg
        assert isinstance(claim, AssistClaim) and (claim.assisted, claim.node) == ("r3", expected)
        assert monitor.pending_claims == {"r3": expected} and monitor.counters["no_improving_node"] == 0


def test_best_speed_estimate_uses_the_node_window() -> None:
    """Just after r3's visit of A (loop 104 s), B has the largest gap, 78.5 s. Over 2 P its last sample
    (104 s, completed 78.5 s ago) counts: A_B = (104 + 78.5) / 2 = 91.25 > 88.3, so r2 takes C3. Over one P
    that sample is out, A_B = 78.5 and the largest average is below 88.3: r2 declines."""
    now = 5.0 + 10 * 104.0 + 0.5
    visits = slow_room3_visits(104.0, now)
    assert max(brute_average(visits, v, now, WINDOW) for v in room_nodes(3)) == pytest.approx((104 + 78.5) / 2)
    assert max(brute_average(visits, v, now, P) for v in room_nodes(3)) < (LOOP + 2 * L_DEFAULT) / SPEED
    assert best_brute("r2", visits, now) == C3
    for periods, expected in ((None, C3), (1.0, None)):
        updates = {} if periods is None else {"local.node_window_periods": periods}
        monitor = make("r2", **updates)
        for visit in visits:
            monitor.on_message(visit, visit.t)
        acts = monitor.on_message(answer(entry("r3", 0.1, False)), now)
        assert [a.msg.node for a in acts if not a.msg.declined] == ([] if expected is None else [expected])


def test_best_acts_at_once_without_coordination() -> None:
    monitor, visits, now = hearing("r1", 200.0, coordination="none")
    assert best_brute("r1", visits, now) == C3 != closest_brute(3, 1)
    acts = monitor.on_message(answer(entry("r3", 0.1, False)), now)
    check_assist_actions(acts, monitor, C3)


def test_best_without_improving_node_sends_nothing_without_coordination() -> None:
    monitor, visits, now = hearing("r1", 100.0, coordination="none")
    assert best_brute("r1", visits, now) is None
    assert monitor.on_message(answer(entry("r3", 0.1, False)), now) == []
    assert monitor.assisting == {} and monitor.pop_route_changes() == [] and monitor.reliable.outstanding == 0
    # asked again later with r3 still slow, it still declines (and counts it)
    assert monitor.on_message(answer(entry("r3", 0.1, False), seq=2), now) == []
    assert monitor.counters["no_improving_node"] == 2


@pytest.mark.parametrize("me, doorway", [("r1", D3), ("r2", C3), ("r5", B3)])
def test_closest_still_takes_the_closest_node(me: str, doorway: int) -> None:
    """node_choice = "closest" ignores the refresh: each neighbour takes its doorway node of room 3."""
    monitor, visits, now = hearing(me, 200.0, node_choice="closest")
    assert closest_brute(3, int(me[1:])) == doorway
    acts = monitor.on_message(answer(entry("r3", 0.1, False)), now)
    assert [(a.target, a.msg.node) for a in acts] == [("assist", doorway)]
    assert monitor.counters["no_improving_node"] == 0
    # and it takes a node even where "best" would decline
    monitor, visits, now = hearing(me, 50.0, node_choice="closest")
    assert best_brute(me, visits, now) is None
    assert [a.msg.node for a in monitor.on_message(answer(entry("r3", 0.1, False)), now)] == [doorway]


def test_robot_core_adds_the_best_node() -> None:
    scenario = override(BASE, {"strategy": "local", "local.coordination": "none", "robots.task_apply_delay_s": 0.0})
    core = RobotCore("r5", GRAPH, PARTITION, scenario)
    core.on_message(RunStart(sender="authority", seq=0, t=0.0, run_id="t", epoch_wall=0.0, time_scale=1.0,
                             duration_s=3000.0, strategy="local"), 0.0)
    now = before_a(200.0)
    visits = slow_room3_visits(200.0, now)
    for visit in visits:
        core.on_message(visit, visit.t)
    acts = core.on_message(answer(entry("r3", 0.1, False)), now)
    assert [a.channel for a in acts] == ["task", "assist"] and acts[0].msg.node == C3
    assert C3 in core.nodes and core.assignment_log[-1] == (now, C3, "add")


def test_an_assist_is_stamped_with_the_query_time_not_the_answer_time() -> None:
    monitor = make(coordination="none", node_choice="closest")
    monitor.query(100.0)
    acts = monitor.on_trust_answer(answer(entry("r3", 0.2, False)), 103.5)  # the answer took 3.5 s
    task = next(a.msg for a in acts if isinstance(a.msg, ReassignTask))
    assert task.t == 100.0
    assert [t for _, _, t in monitor.pop_route_changes()] == [100.0]


def test_the_step_input_names_what_the_monitor_knows() -> None:
    """_step_input builds StepInput positionally: each field holds what its name says."""
    from trustpatrol.agents.core.local_monitor import _step_input

    m = make("r3")
    m.assisting["r1"], m.pending_claims["r5"] = A3, B3
    trust = {"r1": TrustEntry(robot="r1", alpha=1.0, beta=1.0, tau=0.5, gamma=0.1, trusted=True)}
    s = _step_input(m, 12.5, observe=True, trust=trust)
    assert s._asdict() == {
        "view": m.view(), "neighbours": tuple(m.neighbours), "tracker": m.tracker, "at": 12.5, "window": m.node_window,
        "costs": m.costs, "observe": True, "trust": trust, "assisting": {"r1": A3}, "claimed": frozenset({"r5"}),
        "node_choice": m.scenario.local.node_choice, "fallback_nodes": m.initial_nodes, "liar": False}
    assert _step_input(make("r3", **{"robots.liars": ["r3"]}), 1.0).liar
