"""RobotCore driven alone by a fake event loop: route order, kinematic timing, reliability, tasks, poor performer."""

from __future__ import annotations

import math
from typing import Any

import msgspec
import numpy as np
import pytest

from trustpatrol.agents.core.robot_core import RobotCore, RobotCoreError
from trustpatrol.common.model.config import RobotsConfig, Scenario, default_scenario_path, load_scenario, override
from trustpatrol.common.wire.messages import Ack, Assignment, Pose, ReassignTask, ReturnAllTasks, RunStart, VisitReport
from trustpatrol.common.model.museum import D_DEFAULT, H_DEFAULT, museum_graph, room_nodes
from trustpatrol.common.model.partition import room_partition
from trustpatrol.common.wire.contract import Send

GRAPH = museum_graph()
PARTITION = room_partition(GRAPH)
BASE = load_scenario(default_scenario_path())
SPEED = 0.25
TURN = 1.5


def scenario(**updates: Any) -> Scenario:
    """The shipped scenario, strategy central; keyword names of ``[robots]`` fields go to that section."""
    robots = set(RobotsConfig.__struct_fields__)
    dotted = {(f"robots.{k}" if k in robots else k): v for k, v in updates.items()}
    return override(BASE, {"strategy": "central", **dotted})


def run_start(duration: float = 600.0, seq: int = 0) -> RunStart:
    return RunStart(sender="authority", seq=seq, t=0.0, run_id="test", epoch_wall=0.0, time_scale=1.0,
                    duration_s=duration, strategy="central")


def drive(core: RobotCore, until: float, ack: bool = True) -> list[tuple[float, Send]]:
    """The fake loop: on_timer(next_deadline()) until ``until``; every visit is acked at once if ``ack``."""
    out: list[tuple[float, Send]] = []
    while (t := core.next_deadline()) is not None and t <= until:
        for action in core.on_timer(t):
            out.append((t, action))
            if ack and action.channel == "visit":
                core.on_message(Ack(sender="authority", seq=0, t=t, of_sender=core.robot_id, of_seq=action.msg.seq), t)
    return out


def started(robot: str = "r1", duration: float = 600.0, **updates: Any) -> RobotCore:
    core = RobotCore(robot, GRAPH, PARTITION, scenario(**updates))
    core.on_message(run_start(duration), 0.0)
    return core


def visits(actions: list[tuple[float, Send]]) -> list[tuple[float, int]]:
    return [(a.msg.t, a.msg.node) for _, a in actions if a.channel == "visit"]


def hand_loop_times() -> list[float]:
    """Leg times of room 1's loop A-B-C-D-A from the room shape of the museum docstring, by hand.

    Room frame: A=(0,0), B=(d,0), C=(t,t), D=(0,d) with t = (d + sqrt(2h^2 - d^2)) / 2 (north rooms are
    not mirrored). The robot starts at A facing B; each leg is |turn| / 1.5 + edge length / 0.25.
    """
    d, h = D_DEFAULT, H_DEFAULT
    t = (d + math.sqrt(2 * h * h - d * d)) / 2
    pts = {"A": (0.0, 0.0), "B": (d, 0.0), "C": (t, t), "D": (0.0, d)}
    lengths = {"AB": d, "BC": h, "CD": h, "DA": d}
    heading = 0.0
    times = []
    for a, b in ["AB", "BC", "CD", "DA"]:
        (xa, ya), (xb, yb) = pts[a], pts[b]
        want = math.atan2(yb - ya, xb - xa)
        turn = abs((want - heading + math.pi) % (2 * math.pi) - math.pi)
        times.append(turn / TURN + lengths[a + b] / SPEED)
        heading = want
    # after the first loop the robot arrives at A facing along D->A and turns to B before the next AB
    first_ab_turn = abs((0.0 - heading + math.pi) % (2 * math.pi) - math.pi)
    return times + [first_ab_turn / TURN + d / SPEED]


def test_idle_before_run_start() -> None:
    core = RobotCore("r1", GRAPH, PARTITION, scenario())
    assert core.next_deadline() is None
    assert core.on_timer(100.0) == []
    with pytest.raises(RobotCoreError):
        RobotCore("r99", GRAPH, PARTITION, scenario())


def test_a_run_start_heard_late_starts_as_of_its_stamp() -> None:
    """A robot whose process was starved at the epoch hears the RunStart 16 s into the run: it starts as of sim
    time 0 and catches up (its visits stamped as a robot's that heard it in time). Started at 16 s, r3 made every
    decision of the run later (museum, adaptive seed 1, r3 0.8 wall s late at 50x: untrusted at 46.0 s, not 18.0)."""
    late = RobotCore("r1", GRAPH, PARTITION, scenario())
    (ack,) = late.on_message(run_start(), 16.0)
    assert late.t_start == 0.0 and ack.msg.t == 0.0  # the authority's leg test starts its first leg there
    late.on_timer(16.0)  # the overdue events, each at its own time
    drive(late, 200.0)
    on_time = started()
    drive(on_time, 200.0)
    assert late.visit_log == on_time.visit_log and late.visit_log[0][0] < 16.0


def test_run_start_is_acked_every_time_and_processed_once() -> None:
    core = RobotCore("r1", GRAPH, PARTITION, scenario())
    first = core.on_message(run_start(), 0.0)
    again = core.on_message(run_start(), 0.5)
    for actions in (first, again):
        assert len(actions) == 1
        ack = actions[0]
        assert ack.channel == "ack" and ack.to == "authority"
        assert (ack.msg.of_sender, ack.msg.of_seq) == ("authority", 0)
    assert core.started and core.counters["duplicates_ignored"] == 1
    assert core.next_deadline() == 0.0  # first pose at the start


def test_visits_room_nodes_in_route_order_with_kinematic_times() -> None:
    core = started("r1", pose_rate_hz=2.0)
    assert core.route.order == tuple(room_nodes(1))  # A, B, C, D (the optimal loop, docstring of museum.py)
    assert (core.pose.x, core.pose.y) == GRAPH.position(room_nodes(1)[0])
    assert math.isclose(core.pose.theta, 0.0, abs_tol=1e-12)  # facing B, due east
    log = visits(drive(core, 200.0))
    a, b, c, d = room_nodes(1)
    assert [n for _, n in log][:9] == [b, c, d, a, b, c, d, a, b]
    ab, bc, cd, da, ab2 = hand_loop_times()
    expected = np.cumsum([ab, bc, cd, da, ab2, bc, cd, da])
    assert np.allclose([t for t, _ in log][:8], expected, atol=1e-9)
    assert core.visit_log == log


def test_visit_reports_are_stamped_at_arrival_and_tracked_until_acked() -> None:
    core = started("r1", pose_rate_hz=0.5)
    actions = drive(core, 11.0, ack=False)
    reports = [(t, a) for t, a in actions if a.channel == "visit"]
    assert len(reports) == 1
    t, report = reports[0]
    assert report.to is None and isinstance(report.msg, VisitReport)
    assert report.msg.sender == "r1" and report.msg.node == room_nodes(1)[1]
    assert math.isclose(report.msg.t, D_DEFAULT / SPEED) and t == report.msg.t  # 10 s: no turn, 2.5 m at 0.25
    assert core.reliable.outstanding_to("authority") == 1
    core.on_message(Ack(sender="authority", seq=5, t=11.0, of_sender="r1", of_seq=report.msg.seq), 11.0)
    assert core.reliable.outstanding == 0


def test_unacked_visit_is_retransmitted_with_backoff() -> None:
    core = started("r1", pose_rate_hz=0.5)
    actions = drive(core, 10.0 + 2 + 4 + 8 + 0.001, ack=False)
    copies = [(t, a) for t, a in actions if a.channel in ("visit", "resend") and a.msg.node == room_nodes(1)[1]]
    times = [t for t, _ in copies]
    assert times == pytest.approx([10.0, 12.0, 16.0, 24.0])  # first timeout 2 s, doubling
    assert [(a.channel, a.to) for _, a in copies] == [("visit", None)] + [("resend", "authority")] * 3
    copies = [(t, a.msg) for t, a in copies]
    assert len({(m.sender, m.seq, m.t) for _, m in copies}) == 1  # the same message each time
    assert core.counters["retransmissions"] >= 3


def test_poses_follow_the_motion() -> None:
    core = started("r1", pose_rate_hz=2.0)
    actions = drive(core, 30.0)
    poses = [a.msg for _, a in actions if a.channel == "pose"]
    assert all(isinstance(p, Pose) for p in poses)
    times = [row[0] for row in core.trajectory]
    assert times == pytest.approx([0.5 * k for k in range(len(times))]) and times[-1] == 30.0
    at_b = next(row for row in core.trajectory if row[0] == 10.0)  # arrival at B
    assert (at_b[1], at_b[2]) == pytest.approx(GRAPH.position(room_nodes(1)[1]))
    half_ab = next(row for row in core.trajectory if row[0] == 5.0)
    xa, ya = GRAPH.position(room_nodes(1)[0])
    assert (half_ab[1], half_ab[2]) == pytest.approx((xa + D_DEFAULT / 2, ya))


def test_no_pose_messages_when_disabled() -> None:
    # the config requires pose_rate_hz > 0; the core also accepts 0 (Structs are not validated on construction)
    base = scenario()
    quiet = msgspec.structs.replace(base, robots=msgspec.structs.replace(base.robots, pose_rate_hz=0.0))
    core = RobotCore("r1", GRAPH, PARTITION, quiet)
    core.on_message(run_start(100.0), 0.0)
    actions = drive(core, 100.0)
    assert all(a.channel != "pose" for _, a in actions) and core.trajectory == []
    assert visits(actions)


def task(msg_cls: type, seq: int, **fields: Any) -> Any:
    return msg_cls(sender="authority", seq=seq, t=0.0, **fields)


def test_duplicate_reassign_is_processed_once_but_acked_each_time() -> None:
    core = started("r1")
    msg = task(ReassignTask, 10, node=8, from_robot="r3", to_robot="r1")
    acks = core.on_message(msg, 1.0) + core.on_message(msg, 2.0)
    assert [a.channel for a in acks] == ["ack", "ack"]
    assert all((a.msg.of_sender, a.msg.of_seq) == ("authority", 10) and a.to == "authority" for a in acks)
    drive(core, 10.0)  # decided at t = 0, takes effect after the 10 s apply delay
    assert core.assignment_log == [(10.0, 8, "add")]
    assert core.counters["duplicates_ignored"] == 1
    assert sorted(core.nodes) == sorted(room_nodes(1) + [8])


def test_a_reassignment_takes_effect_at_its_decision_time_plus_the_apply_delay() -> None:
    core = started("r1", duration=2000.0)
    drive(core, 103.0)
    decided = ReassignTask(sender="authority", seq=7, t=100.0, node=8, from_robot="r3", to_robot="r1")
    core.on_message(decided, 103.0)  # arrives 3 s after the decision
    assert 8 not in core.nodes
    assert core.next_deadline() <= 110.0
    drive(core, 109.9)
    assert 8 not in core.nodes
    drive(core, 110.0)
    assert 8 in core.nodes and core.assignment_log[-1] == (110.0, 8, "add")
    drive(core, 140.0)
    assert any(110.0 < t <= 140.0 for t, _ in core.visit_log)  # the robot chose a leg after 110
    late = ReassignTask(sender="authority", seq=8, t=100.0, node=9, from_robot="r3", to_robot="r1")
    core.on_message(late, 140.0)  # past its effective time, and the route was read since: applied on arrival
    assert 9 in core.nodes and core.assignment_log[-1] == (140.0, 9, "add")


def visited_between(core: RobotCore, t0: float, t1: float) -> set[int]:
    return {n for t, n in core.visit_log if t0 <= t <= t1}


def test_reassign_in_and_out_and_return_all_change_the_visited_set() -> None:
    core = started("r1", duration=2000.0)
    a, b, c, d = room_nodes(1)
    drive(core, 100.0)
    core.on_message(task(ReassignTask, 1, node=c, from_robot="r1", to_robot="r3"), 100.0)
    core.on_message(task(ReassignTask, 2, node=8, from_robot="r3", to_robot="r1"), 100.0)
    drive(core, 500.0)
    assert visited_between(core, 200.0, 500.0) == {a, b, d, 8}
    core.on_message(task(ReturnAllTasks, 3, robot="r1", nodes=[c]), 500.0)
    core.on_message(task(ReturnAllTasks, 4, robot="r3", nodes=[8, 9, 10, 11]), 500.0)
    drive(core, 900.0)
    assert visited_between(core, 600.0, 900.0) == {a, b, c, d}
    assert [(n, ch) for _, n, ch in core.assignment_log] == [(c, "remove"), (8, "add"), (c, "add"), (8, "remove")]


def test_task_not_naming_me_is_acked_and_counted() -> None:
    core = started("r1")
    acks = core.on_message(task(ReassignTask, 1, node=20, from_robot="r6", to_robot="r7"), 1.0)
    acks += core.on_message(task(ReturnAllTasks, 2, robot="r6", nodes=[20, 21]), 1.0)
    assert [a.channel for a in acks] == ["ack", "ack"]
    assert core.counters["ignored"] == 2 and core.nodes == tuple(room_nodes(1))


def test_removed_target_leg_is_finished_and_visit_reported() -> None:
    core = started("r1", task_apply_delay_s=0.0)  # applied on arrival of the message
    a, b, c, d = room_nodes(1)
    drive(core, 5.0)  # on the way A -> B (arrival at 10 s)
    assert core.target == b
    core.on_message(task(ReassignTask, 1, node=b, from_robot="r1", to_robot="r3"), 5.0)
    drive(core, 10.0)
    assert core.visit_log[-1] == (10.0, b)  # the leg is finished and the visit is reported
    # next target: the new route's node closest to B: A at d = 2.5 m (C and D are h = sqrt(2) d away)
    assert core.target == a


def test_single_node_route_dwells_and_revisits() -> None:
    core = started("r1", duration=300.0)
    a, b, c, d = room_nodes(1)
    for i, node in enumerate((b, c, d), start=1):  # seq 0 was the RunStart
        core.on_message(task(ReassignTask, i, node=node, from_robot="r1", to_robot="r3"), 0.0)
    drive(core, 300.0)
    log = [t for t, n in core.visit_log if t > 60.0]
    assert {n for t, n in core.visit_log if t > 60.0} == {a}
    assert np.allclose(np.diff(log), 2 * math.pi / TURN)


def test_empty_route_idles_then_resumes() -> None:
    core = started("r1", duration=400.0, task_apply_delay_s=0.0)
    a, b, c, d = room_nodes(1)
    core.on_message(task(ReturnAllTasks, 1, robot="r3", nodes=[a, b, c, d]), 0.0)
    drive(core, 200.0)
    assert core.visit_log == [(10.0, b)]  # only the leg under way
    core.on_message(task(ReassignTask, 2, node=c, from_robot="r3", to_robot="r1"), 200.0)
    drive(core, 400.0)
    assert core.visit_log[1][1] == c and core.visit_log[1][0] > 200.0


def loop_times(log: list[tuple[float, int]]) -> list[float]:
    last: dict[int, float] = {}
    out = []
    for t, n in log:
        if n in last:
            out.append(t - last[n])
        last[n] = t
    return out


def test_poor_performer_samples_in_bounds_and_is_slower() -> None:
    poor = started("r3", duration=6000.0, pose_rate_hz=0.1)
    good = started("r1", duration=6000.0, pose_rate_hz=0.1)
    drive(poor, 6000.0)
    drive(good, 6000.0)
    speeds = [s for _, s in poor.speed_log]
    assert len(speeds) == len(poor.visit_log) + 1  # once at the start, once after each visit
    # the draws are r3's own stream (seed, robot index 3) of the paper's N(0.15, 0.10), clipped to [0.03, 0.25]
    # (the distribution itself: tests/test_robot_components.py)
    ref = np.random.default_rng([BASE.seed, 3])
    assert speeds == [float(np.clip(ref.normal(0.15, 0.10), 0.03, 0.25)) for _ in speeds]
    assert [t for t, _ in poor.speed_log] == [0.0, *(t for t, _ in poor.visit_log)]
    assert [s for _, s in good.speed_log] == [SPEED]
    assert np.mean(loop_times(poor.visit_log)) > 1.2 * np.mean(loop_times(good.visit_log))


def test_all_perform_has_no_poor_performer() -> None:
    core = RobotCore("r3", GRAPH, PARTITION, scenario(), strategy="all-perform")
    core.on_message(run_start(300.0), 0.0)
    drive(core, 300.0)
    assert [s for _, s in core.speed_log] == [SPEED]


def test_poor_onset_delays_resampling() -> None:
    core = started("r3", duration=600.0, poor_onset_s=200.0)
    drive(core, 600.0)
    assert all(t >= 200.0 for t, _ in core.speed_log[1:])
    assert core.speed_log[0] == (0.0, SPEED)


def test_same_seed_same_visit_log() -> None:
    def log(seed: int) -> list[tuple[float, int]]:
        core = RobotCore("r3", GRAPH, PARTITION, scenario(), seed=seed)
        core.on_message(run_start(1500.0), 0.0)
        drive(core, 1500.0)
        return core.visit_log

    assert log(7) == log(7)
    assert log(7) != log(8)


def test_robots_have_distinct_streams() -> None:
    a = RobotCore("r1", GRAPH, PARTITION, scenario())
    b = RobotCore("r2", GRAPH, PARTITION, scenario())
    assert a.performance.rng.random() != b.performance.rng.random()


def test_slowdowns_stretch_some_legs() -> None:
    core = started("r1", duration=3600.0, slowdown_rate_per_h=20.0, slowdown_duration_s=60.0)
    drive(core, 3600.0)
    slowdowns = core.performance.slowdowns
    assert slowdowns and all(b - a == pytest.approx(60.0) for a, b in slowdowns)
    steady = started("r1", duration=3600.0)
    drive(steady, 3600.0)
    assert len(core.visit_log) < len(steady.visit_log)


def test_no_visit_after_duration() -> None:
    core = started("r1", duration=100.0)
    actions = drive(core, 1e9, ack=False)
    assert core.visit_log and all(t <= 100.0 for t, _ in core.visit_log)
    assert all(a.msg.t <= 100.0 for _, a in actions if a.channel in ("visit", "pose"))
    assert core.finished(100.0) and not core.finished(99.0)
    assert core.on_timer(2e9) == [] and core.next_deadline() is None  # retransmissions gave up by now
    fresh = started("r1", duration=100.0)
    drive(fresh, 100.0, ack=False)
    pending = fresh.reliable.pending_actions()  # what the final flush resends
    assert pending and {(a.channel, a.to) for a in pending} == {("resend", "authority")}
    assert {type(a.msg) for a in pending} == {VisitReport}
    assert [a.msg.seq for a in pending] == sorted(a.msg.seq for a in pending)


def test_assignment_table_keeps_latest_version() -> None:
    core = started("r1")
    core.on_message(Assignment(sender="authority", seq=1, t=1.0, owners=[(0, "r1"), (8, "r1")], version=3), 1.0)
    core.on_message(Assignment(sender="authority", seq=2, t=1.0, owners=[(0, "r2")], version=2), 1.0)
    assert core.assignment_version == 3 and core.owner_table.as_dict() == {0: "r1", 8: "r1"}


def test_stale_and_foreign_acks() -> None:
    core = started("r1")
    core.on_message(Ack(sender="authority", seq=1, t=1.0, of_sender="r1", of_seq=999), 1.0)
    core.on_message(Ack(sender="authority", seq=2, t=1.0, of_sender="r2", of_seq=0), 1.0)
    assert core.counters["stale_acks"] == 1 and core.counters["ignored"] == 1


def test_the_cores_of_one_world_share_its_team_set() -> None:
    """One set of the team for every robot of a world (a set per robot grows with the team squared), and a core
    built without the world still knows the same team."""
    from trustpatrol.common.model.world import build_world

    world = build_world(scenario())
    cores = [RobotCore(r, world.graph, world.partition, scenario(), world=world) for r in ("r1", "r2")]
    alone = RobotCore("r1", world.graph, world.partition, scenario())
    assert cores[0]._team is cores[1]._team is world.team
    assert alone._team == world.team == frozenset(world.partition.robots())
