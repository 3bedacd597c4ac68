"""Event time: the robots' watermarks, the authority's period windows, held and late visits, late moves."""

from __future__ import annotations

import math
from collections import Counter
from typing import Any

import pytest

from trustpatrol.agents.core.local_monitor import LocalMonitor
from trustpatrol.agents.core.robot_core import RobotCore
from trustpatrol.agents.core.tasks import RouteChange, TaskSchedule
from trustpatrol.agents.core.window_push import PUSHES, WindowPush
from trustpatrol.authority.core.authority_core import AuthorityCore
from trustpatrol.authority.core.windows import Closed, PeriodWindows
from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.museum import museum_graph, room_nodes
from trustpatrol.common.model.partition import room_partition
from trustpatrol.common.model.route import plan_route
from trustpatrol.common.model.watermarks import HeldVisits, Watermarks
from trustpatrol.common.wire.contract import Stamper
from trustpatrol.common.wire.messages import (
    Ack,
    Heartbeat,
    ReassignTask,
    ReturnAllTasks,
    RunStart,
    TrustObservation,
    VisitReport,
)
from trustpatrol.common.wire.contract import Send
from trustpatrol.common.wire.reliable import ReliableSender, RetryPolicy

GRAPH = museum_graph()
PARTITION = room_partition(GRAPH)
ROBOTS = PARTITION.robots()


# --- the pure watermark bookkeeping ----------------------------------------------------------------------

def test_in_order_watermark_waits_for_a_missing_visit() -> None:
    marks = Watermarks(["r1"], ordered=True)
    marks.visit("r1", 0, 10.0, 20.0)
    assert marks.mark("r1") == 20.0
    marks.visit("r1", 2, 30.0, 40.0)  # visit 1 (stamped 20) is still on its way
    assert marks.mark("r1") == 20.0 and not marks.passed(25.0, ["r1"])
    marks.heartbeat("r1", 3, 45.0)  # a heartbeat after 3 visits waits for visit 1 too
    assert marks.mark("r1") == 20.0 and marks.laggards(25.0, ["r1"]) == ["r1"]
    marks.visit("r1", 1, 20.0, 30.0)
    assert marks.mark("r1") == 45.0 and marks.passed(44.9, ["r1"]) and not marks.passed(45.0, ["r1"])


def test_unordered_watermark_takes_the_latest_promise() -> None:
    marks = Watermarks(["r1", "r2"], ordered=False)
    marks.visit("r1", 5, 30.0, 40.0)  # visits 0..4 were never heard: a local monitor cannot wait for them
    assert marks.mark("r1") == 40.0 and marks.mark("r2") == 0.0
    assert marks.laggards(35.0, ["r1", "r2"]) == ["r2"]
    marks.heartbeat("r2", 0, 36.0)
    assert marks.passed(35.0, ["r1", "r2"])


def test_a_promise_is_never_below_the_stamp_and_unknown_sources_are_ignored() -> None:
    marks = Watermarks(["r1"])
    marks.visit("r1", 0, 12.0, 0.0)  # an older sender promises nothing: its stamp still counts
    marks.visit("r9", 0, 50.0, 60.0)
    assert marks.mark("r1") == 12.0 and marks.mark("r9") == 0.0


def test_held_visits_come_back_in_stamp_order_up_to_a_time() -> None:
    held = HeldVisits()
    for t in (30.0, 10.0, 20.0):
        held.hold(t, f"v{t:g}")
    assert held.release(20.0) == ["v10", "v20"] and len(held) == 1
    assert held.release(None) == ["v30"] and held.release(None) == []


def test_windows_close_by_watermark_or_after_the_allowed_lateness_in_order() -> None:
    counters: Counter[str] = Counter()
    windows = PeriodWindows(10.0, 45.0, 3.0, counters=counters)
    assert windows.next_deadline() == 10.0 and windows.due(9.9, lambda end: True) == []
    assert windows.due(10.0, lambda end: False) == [] and windows.waiting
    assert windows.next_deadline() == 13.0 and windows.holds(10.5) and not windows.holds(10.0)
    assert windows.due(12.0, lambda end: True) == [Closed(1, 10.0, False)]
    assert windows.is_late(10.0) and not windows.is_late(10.5) and not windows.waiting
    # a late call closes every window that is due, each once: 20 by lateness, 30 by watermark, 40 waits
    assert windows.due(41.0, lambda end: end < 40.0 and end != 20.0) == [Closed(2, 20.0, True), Closed(3, 30.0, False)]
    assert windows.next_deadline() == 43.0
    assert windows.due(43.0, lambda end: False) == [Closed(4, 40.0, True)]
    assert windows.end is None and windows.next_deadline() is None and not windows.holds(1e9)
    assert counters == {"windows_closed_by_watermark": 2, "windows_closed_by_lateness": 2,
                        "window_close_max_s": 21.0}  # period 2 (end 20) closed at 41


# --- the authority ---------------------------------------------------------------------------------------

def authority(**timing: float) -> AuthorityCore:
    return AuthorityCore(GRAPH, PARTITION, Scenario(duration_s=600.0).replace(timing=timing or {}))


def beat_all(core: AuthorityCore, watermark: float, now: float, but: str | None = None) -> None:
    for robot in ROBOTS:
        if robot != but:
            core.on_message(Stamper(robot, 1000).make(Heartbeat, t=now, watermark=watermark), now)


def test_a_period_waits_for_the_last_watermark_and_is_stamped_at_its_end() -> None:
    core = authority()
    end = core.period
    beat_all(core, end + 1.0, 1.0, but="r8")
    assert core.on_timer(end) == [] and core.next_deadline() == pytest.approx(end + 60.0)
    late_beat = Stamper("r8").make(Heartbeat, t=end + 2.0, watermark=end + 2.0)
    actions = core.on_message(late_beat, end + 2.0)  # the last watermark passes: the period closes now
    assignment = [a.msg for a in actions if a.channel == "assignment"]
    assert len(assignment) == 1 and assignment[0].t == end  # stamped at the period's end, not at closing
    assert core.records.team[0].t == end
    assert core.counters["windows_closed_by_watermark"] == 1 and core.counters["windows_closed_by_lateness"] == 0


def test_a_period_closes_after_the_allowed_lateness_without_a_watermark() -> None:
    core = authority(central_lateness_s=2.0, allowed_lateness_s=50.0)  # the local checks' bound is not the authority's
    end = core.period
    beat_all(core, end + 1.0, 1.0, but="r8")
    assert core.on_timer(end) == []
    assert core.on_timer(end + 1.9) == []
    actions = core.on_timer(end + 2.0)
    assert [a.msg.t for a in actions if a.channel == "assignment"] == [end]
    assert core.counters["windows_closed_by_lateness"] == 1


def test_a_visit_stamped_after_the_period_end_does_not_count_in_it_and_a_late_one_is_counted() -> None:
    core = authority()
    end = core.period
    node = room_nodes(1)[1]
    beat_all(core, end + 1.0, 1.0, but="r1")
    early = Stamper("r1").make(VisitReport, t=end + 0.5, node=node, index=0, watermark=end + 10.0)
    core.on_message(early, end + 0.5)  # arrives before the close: held back
    assert core.tracker.last_visit(node) == 0.0 and len(core.intake.held) == 1
    core.on_timer(end + 0.5)  # a late timer; r1's watermark is past the end (the visit promised end + 10)
    # period 1 saw node's open gap since the run start, not the visit after its end
    assert core.records.team[0].running_max_s == pytest.approx(end)
    assert core.tracker.last_visit(node) == end + 0.5 and len(core.intake.held) == 0
    late = Stamper("r2").make(VisitReport, t=end - 1.0, node=room_nodes(2)[1], index=0, watermark=end + 20.0)
    core.on_message(late, end + 3.0)
    assert core.counters["visits_after_close"] == 1 and core.tracker.last_visit(room_nodes(2)[1]) == end - 1.0


# --- the robot -------------------------------------------------------------------------------------------

def robot(robot_id: str = "r1", **robots: Any) -> RobotCore:
    core = RobotCore(robot_id, GRAPH, PARTITION, Scenario(duration_s=400.0).replace(robots=robots or {}))
    core.on_message(RunStart(sender="authority", seq=0, t=0.0, run_id="t", epoch_wall=0.0, time_scale=1.0,
                             duration_s=400.0, strategy="central"), 0.0)
    return core


def drive(core: RobotCore, until: float) -> list[Any]:
    out = []
    while (t := core.next_deadline()) is not None and t <= until:
        for action in core.on_timer(t):
            out.append(action.msg)
            if action.channel == "visit":
                core.on_message(Ack(sender="authority", seq=0, t=t, of_sender=core.robot_id, of_seq=action.msg.seq), t)
    return out


def test_each_visit_report_promises_the_next_arrival() -> None:
    core = robot()
    sent = drive(core, 200.0)
    reports = [m for m in sent if isinstance(m, VisitReport)]
    assert len(reports) >= 5 and [r.index for r in reports] == list(range(len(reports)))
    for report, following in zip(reports, reports[1:]):
        assert report.watermark == following.t > report.t
    # one heartbeat, just after the start (no visit had promised anything yet); none while moving
    beats = [m for m in sent if isinstance(m, Heartbeat)]
    assert [(b.t, b.visits, b.watermark) for b in beats] == [(2.0, 0, reports[0].t)]


def test_an_idle_robot_sends_heartbeats_that_renew_its_watermark() -> None:
    core = robot(task_apply_delay_s=0.0)
    core.on_message(ReturnAllTasks(sender="authority", seq=1, t=0.0, robot="r3", nodes=list(room_nodes(1))), 0.0)
    sent = drive(core, 60.0)
    (last_visit,) = [m for m in sent if isinstance(m, VisitReport)]  # the leg under way is finished
    beats = [m for m in sent if isinstance(m, Heartbeat) and m.t > last_visit.t]
    assert len(beats) >= 20
    for beat, following in zip(beats, beats[1:]):
        assert following.t - beat.t == pytest.approx(2.0)
    assert all(b.visits == 1 and b.watermark == math.nextafter(b.t, math.inf) for b in beats)


def test_a_move_that_arrives_after_its_effective_time_is_counted_late() -> None:
    core = robot()
    drive(core, 50.0)
    on_time = ReassignTask(sender="authority", seq=5, t=45.0, node=8, from_robot="r3", to_robot="r1")
    core.on_message(on_time, 50.0)  # takes effect at 55
    assert core.counters["late_moves"] == 0 and 0.0 < core.counters["move_room_used"] <= 0.5  # 5 s of >= 10
    late = ReassignTask(sender="authority", seq=6, t=30.0, node=9, from_robot="r3", to_robot="r1")
    core.on_message(late, 50.0)  # should have taken effect at 40
    assert core.counters["late_moves"] == 1 and core.tasks.late_max_s == pytest.approx(10.0)
    assert core.counters["move_room_used"] <= 0.5  # a late move uses no room: it is counted late
    assert any(40.0 < t <= 50.0 for t, _ in core.visit_log)  # it arrived since 40: the route was read without it


def test_a_move_in_time_says_how_much_of_its_room_it_used() -> None:
    # the room: from the decision to the first read of the route at or after the effective time, at least
    # the apply delay (10 s); the lag: from the decision to the arrival
    tasks = TaskSchedule(10.0)
    assert tasks.apply_at(RouteChange("add", 3, 45.0), 50.0, True, 48.0, next_read=52.0) is None  # read before 55
    assert tasks.room_used == pytest.approx(0.5)  # 5 s of 10
    # after its effective time (40) but before the next read (at 60): applied as of 40, 15 s of 30 used
    assert tasks.apply_at(RouteChange("add", 4, 30.0), 45.0, True, 35.0, next_read=60.0) == 40.0
    assert tasks.room_used == pytest.approx(0.5) and tasks.late == 0
    assert tasks.apply_at(RouteChange("add", 5, 44.0), 52.0, True, 50.0, next_read=56.0) is None  # 8 of 12
    assert tasks.room_used == pytest.approx(8.0 / 12.0)


def test_a_late_move_that_nothing_read_yet_applies_as_of_its_effective_time() -> None:
    core = robot()
    drive(core, 50.0)
    last_arrival = core.visit_log[-1][0]
    decided = last_arrival - 5.0  # effective at last_arrival + 5, before the next arrival
    assert core.patrol.leg is not None and core.patrol.leg.arrival > decided + 11.0
    core.on_message(ReassignTask(sender="authority", seq=5, t=decided, node=8, from_robot="r3", to_robot="r1"),
                    max(50.0, decided + 10.0 + 1.0))
    assert (core.counters["late_moves"], core.counters["late_moves_unread"]) == (0, 1)
    assert core.assignment_log[-1] == (pytest.approx(decided + 10.0), 8, "add")


# --- a local monitor's check -----------------------------------------------------------------------------

def monitor() -> LocalMonitor:
    return LocalMonitor("r1", GRAPH, PARTITION, Scenario(strategy="local"), Stamper("r1"), ReliableSender())


def test_a_local_check_waits_for_every_other_robot_and_ignores_visits_after_its_time() -> None:
    mon = monitor()
    mon.start()
    t_check = mon.clock.next_check
    assert mon.neighbours == ["r3", "r8"]
    node3, node8 = room_nodes(3)[1], room_nodes(8)[1]
    for other in ("r2", "r4", "r6", "r7"):  # not neighbours, but any robot may visit a node r1 observes
        mon.on_message(Stamper(other, 1).make(Heartbeat, t=t_check - 5.0, watermark=t_check + 30.0), t_check - 5.0)
    mon.on_message(VisitReport(sender="r3", seq=1, t=t_check - 10.0, node=node3, index=0, watermark=t_check + 30.0),
                   t_check - 10.0)
    assert mon.on_timer(t_check) == [] and mon.gate.waiting == t_check  # r5 and r8 have promised nothing yet
    assert mon.on_message(Stamper("r5", 1).make(Heartbeat, t=t_check + 0.5, watermark=t_check + 20.0),
                          t_check + 0.5) == [] and mon.gate.waiting == t_check  # r8 still has not
    assert mon.next_deadline() == pytest.approx(t_check + 5.0)
    after = VisitReport(sender="r8", seq=1, t=t_check + 1.0, node=node8, index=0, watermark=t_check + 20.0)
    actions = mon.on_message(after, t_check + 1.5)  # r8's watermark passes: the check runs, at its own time
    assert mon.last_check == t_check and len(actions) == 1 and len(actions[0].msg.each()) == 8
    # the check saw r8's node unvisited since the start (its visit came after the check's time) ...
    r8 = [d for d in mon.last_details if d[0] == node8]
    assert r8[0][2] == pytest.approx(t_check)
    # ... and the visit counts from then on
    assert mon.tracker.last_visit(node8) == t_check + 1.0
    late = VisitReport(sender="r3", seq=2, t=t_check - 1.0, node=room_nodes(3)[2], index=1, watermark=t_check + 40.0)
    mon.on_message(late, t_check + 2.0)
    assert mon.counters["visits_after_check"] == 1 and mon.counters["checks_by_lateness"] == 0


def test_a_local_check_runs_after_the_allowed_lateness_without_watermarks() -> None:
    mon = monitor()
    mon.start()
    t_check = mon.clock.next_check
    assert mon.on_timer(t_check) == [] and mon.on_timer(t_check + 4.9) == []
    assert len(mon.on_timer(t_check + 5.0)[0].msg.each()) == 8 and mon.last_check == t_check
    assert mon.counters["checks_by_lateness"] == 1


def test_a_local_monitor_counts_the_neighbour_visits_it_never_heard() -> None:
    mon = monitor()
    mon.start()
    node = room_nodes(3)[1]
    heard = lambda seq, index: mon.on_message(  # noqa: E731
        VisitReport(sender="r3", seq=seq, t=10.0 * seq, node=node, index=index, watermark=10.0 * seq + 5.0),
        10.0 * seq)
    heard(1, 0)
    heard(2, 3)  # visits 1 and 2 were lost on the way here
    assert mon.counters["visits_missed"] == 2
    heard(3, 1)  # one of them came after all (out of order)
    assert mon.counters["visits_missed"] == 1 and mon.counters["visits_heard"] == 3


# --- the push at the authority's period ends -------------------------------------------------------------

def _visit(seq: int, t: float) -> Send:
    return Send("visit", Stamper("r1", seq).make(VisitReport, t=t, node=1, index=seq, watermark=t + 10.0))


def test_hurry_resends_only_what_is_stamped_by_the_end_and_not_just_sent_or_about_to_be() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=20.0, min_timeout=2.0, max_timeout=100.0))
    sender.track(_visit(0, 50.0), 50.0, receiver="authority")  # due at 70
    sender.track(_visit(1, 59.0), 59.0, receiver="authority")  # sent 1 s ago
    sender.track(_visit(2, 61.0), 61.0, receiver="authority")  # stamped after the end
    copies = sender.hurry("authority", 60.0, 60.0, within=2.0)
    assert [c.msg.seq for c in copies] == [0] and copies[0].to == "authority"
    assert (sender.retransmissions, sender.hurried) == (1, 1)
    assert sender.next_deadline() == 70.0  # the regular timers are left as they were
    assert [c.msg.seq for c in sender.hurry("authority", 61.0, 60.0, within=2.0)] == [1]  # seq 0 went 1 s ago
    assert [c.msg.seq for c in sender.hurry("authority", 62.0, 60.0, within=2.0)] == [0]
    assert [c.msg.seq for c in sender.hurry("authority", 69.0, 60.0, within=2.0)] == [1]  # seq 0's timer: 70
    assert sender.acknowledge("authority", 0, 69.5)
    assert sender.estimator("authority").samples == 0  # a hurried copy's acknowledgement is no sample (Karn)
    assert sender.outstanding_to("authority", stamped_until=60.0) == 1


def test_the_push_repeats_a_few_round_trips_until_the_end_is_acknowledged_then_waits_for_the_next_end() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=50.0, min_timeout=40.0, max_timeout=100.0))
    push = WindowPush(60.0, 200.0, "authority")
    sender.track(_visit(99, 0.0), 0.0, receiver="authority")
    assert sender.acknowledge("authority", 99, 1.0)  # a round trip of 1 s: pushes 2 s apart
    assert push.next_time() == 60.0
    assert push.due(60.0, sender) == [] and push.next_time() == 120.0  # nothing outstanding
    sender.track(_visit(0, 110.0), 110.0, receiver="authority")
    assert [c.msg.seq for c in push.due(120.0, sender)] == [0] and push.next_time() == 122.0
    assert [c.msg.seq for c in push.due(122.0, sender)] == [0] and push.next_time() == 124.0
    sender.acknowledge("authority", 0, 123.0)
    assert push.due(124.0, sender) == [] and push.next_time() == 180.0 and push.pushes == 2
    sender.track(_visit(1, 170.0), 170.0, receiver="authority")
    assert [len(push.due(180.0 + 2 * k, sender)) for k in range(PUSHES)] == [1] * PUSHES  # PUSHES rounds
    assert push.next_time() is None  # 240 is past the run's end
    assert WindowPush(math.nan, 200.0, "authority").next_time() is None


def test_the_push_sends_the_latest_few_of_a_backlog_and_leaves_other_messages_to_the_regular_timers() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=50.0, min_timeout=2.0, max_timeout=100.0))
    push = WindowPush(60.0, 600.0, "authority", lateness_s=60.0)
    other = Send("observation", Stamper("r1", 100).make(TrustObservation, t=50.0, subject="r2", positive=False))
    sender.track(other, 50.0, receiver="authority")
    assert push.due(60.0, sender) == []  # not a visit report: it gates no window
    for seq in range(5):  # more than BACKLOG visit reports outstanding (some delivered, their Acks lost)
        sender.track(_visit(seq, 100.0 + seq), 100.0 + seq, receiver="authority")
    sender.track(_visit(5, 121.0), 121.0, receiver="authority")  # stamped after the end
    assert sorted(c.msg.seq for c in push.due(120.0, sender)) == [2, 3, 4]  # the latest BACKLOG up to the end


def test_over_a_lossy_link_the_report_that_crosses_a_period_end_goes_out_twice() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=5.0, min_timeout=2.0, max_timeout=100.0))
    push = WindowPush(60.0, 600.0, "authority", lateness_s=60.0)

    def visit(seq: int, t: float, watermark: float) -> tuple[VisitReport, Send]:
        msg = Stamper("r1", seq).make(VisitReport, t=t, node=1, index=seq, watermark=watermark)
        return msg, sender.track(Send("visit", msg), t, receiver="authority")

    report, _ = visit(0, 55.0, 66.0)
    assert push.second_copy(report, 55.0, sender) == []  # a clean link so far: one copy
    sender.due(60.0)  # a timeout ran out: the link loses messages
    report, _ = visit(1, 56.0, 67.0)  # its leg crosses 60: the window of period 1 waits for it
    copies = push.second_copy(report, 56.0, sender)
    assert [(c.channel, c.msg.seq) for c in copies] == [("resend", 1)] and push.copies == 1
    report, _ = visit(2, 67.0, 80.0)  # within period 2, its leg ends before 120
    assert push.second_copy(report, 67.0, sender) == [] and push.crossed(report, sender) is None


def test_push_rounds_fit_in_the_allowed_lateness_before_the_first_round_trip_sample() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=100.0, min_timeout=2.0, max_timeout=200.0))
    push = WindowPush(60.0, 600.0, "authority", lateness_s=60.0)
    sender.track(_visit(0, 50.0), 50.0, receiver="authority")  # no sample yet: the timeout is 100 s
    times = [60.0]
    for _ in range(PUSHES):
        assert len(push.due(times[-1], sender)) == 1
        times.append(push.next_time())
    assert times[PUSHES - 1] < 120.0  # every round before the window closes by lateness (at 120)
    assert times[1] - times[0] == pytest.approx(60.0 / (PUSHES + 1))  # not twice the 100 s timeout


def test_push_rounds_are_never_closer_than_one_round_trip() -> None:
    # a loaded receiver's round trip past the spacing that fits the rounds in the lateness: the rounds follow
    # the round trip (copies sooner would resend what is only on its way, and delay the Acks further)
    sender = ReliableSender(RetryPolicy(first_timeout=100.0, min_timeout=2.0, max_timeout=200.0))
    sender.estimator("authority").sample(30.0)  # the cap is 60 / (PUSHES + 1), under 6 s
    push = WindowPush(60.0, 600.0, "authority", lateness_s=60.0)
    sender.track(_visit(0, 20.0), 20.0, receiver="authority")
    assert len(push.due(60.0, sender)) == 1
    assert push.next_time() - 60.0 == pytest.approx(30.0)
    assert push.due(80.0, sender) == []  # not yet due


# --- the hole an Ack names, and its repair ----------------------------------------------------------------

def test_the_ack_of_a_visit_that_overtook_a_lost_one_names_the_lost_one() -> None:
    core = authority()
    node = room_nodes(1)[1]

    def visit(index: int, now: float) -> Ack:
        msg = Stamper("r1", index).make(VisitReport, t=10.0 * index, node=node, index=index, watermark=10.0 * index + 9)
        return core.on_message(msg, now)[0].msg

    acks = [visit(0, 1.0), visit(2, 21.0), visit(3, 31.0)]  # visit 1 was lost on the way
    assert [a.hole for a in acks] == [0, 2, 2] and [a.of_seq for a in acks] == [0, 2, 3]
    assert visit(1, 35.0).hole == 0 and visit(3, 36.0).hole == 0  # it came: nothing is missing any more


def test_the_robot_resends_the_visit_an_ack_names_once_per_two_round_trips() -> None:
    sender = ReliableSender(RetryPolicy(first_timeout=50.0, min_timeout=40.0, max_timeout=100.0))
    push = WindowPush(60.0, 600.0, "authority")
    sender.track(_visit(99, 0.0), 0.0, receiver="authority")
    assert sender.acknowledge("authority", 99, 1.0)  # a round trip of 1 s: repairs 2 s apart at most
    for seq in range(3):
        sender.track(_visit(seq, 10.0 * seq), 10.0 * seq, receiver="authority")
    assert [c.msg.seq for c in push.repair(1, 20.5, sender)] == [1] and push.repairs == 1
    assert push.repair(1, 21.0, sender) == []  # resent half a second ago: still on its way
    assert [c.msg.seq for c in push.repair(1, 22.5, sender)] == [1] and push.repair(7, 23.0, sender) == []
    assert sender.next_deadline() == 40.0  # visit 0's timer is left as it was


def test_a_robot_answers_an_ack_that_names_a_hole_with_the_visit() -> None:
    core = RobotCore("r1", GRAPH, PARTITION, Scenario(duration_s=600.0),
                     retry=RetryPolicy(first_timeout=50.0, min_timeout=40.0, max_timeout=100.0))
    core.reliable.estimator("authority").sample(1.0)  # a round trip of 1 s
    visit = Stamper("r1", 5).make(VisitReport, t=10.0, node=1, index=4, watermark=20.0)
    core.reliable.track(Send("visit", visit), 10.0, receiver="authority")
    ack = Stamper("authority", 7).make(Ack, t=20.0, of_sender="r1", of_seq=6, hole=5)
    assert [(a.channel, a.to, a.msg.seq) for a in core.on_message(ack, 20.0)] == [("resend", "authority", 5)]
    assert core.on_message(Stamper("r2", 7).make(Ack, t=25.0, of_sender="r1", of_seq=6, hole=5), 25.0) == []


def test_an_adaptive_alarm_is_stamped_with_its_visit_s_time_not_its_arrival() -> None:
    core = AuthorityCore(GRAPH, PARTITION, Scenario.museum(strategy="adaptive"))
    start = core.announce("run", 0.0, 100.0)[0].msg
    for robot in ROBOTS:
        core.on_message(Stamper(robot, 0).make(Ack, t=0.0, of_sender="authority", of_seq=start.seq), 0.1)
    first = plan_route(GRAPH, PARTITION.blocks["r3"]).order[1]
    slow = Stamper("r3", 1).make(VisitReport, t=40.0, node=first, index=0, watermark=55.0)  # a 40 s first leg
    tasks = [a.msg for a in core.on_message(slow, 43.0) if a.channel == "task"]  # it came 3 s late
    assert [(row.t, row.robot, row.to_trusted) for row in core.records.transitions] == [(40.0, "r3", False)]
    assert tasks and {m.t for m in tasks} == {40.0}  # they take effect at 50, as in the reference



class _OfferAlways(Watermarks):
    """Watermarks.visit as it was before its in-order shortcut: every promise goes through _offer."""

    def visit(self, source: str, index: int, stamp: float, promise: float) -> int:
        entry = self._sources[source]
        if self.ordered and index >= entry.received:
            entry.ahead.add(index)
            while entry.received in entry.ahead:
                entry.ahead.discard(entry.received)
                entry.received += 1
        self._offer(entry, index + 1, max(stamp, promise))
        return 0


@pytest.mark.pure_python
def test_a_visit_returns_the_hole_it_leaves_and_moves_the_mark_as_offer_does() -> None:
    import random

    rng = random.Random(11)
    for ordered in (True, False):
        fast, slow = Watermarks(["r1"], ordered=ordered), _OfferAlways(["r1"], ordered=ordered)
        order = [i for start in range(0, 300, 6)  # in order but in every third block of six, which is shuffled
                 for i in (rng.sample(range(start, start + 6), 6) if start % 18 == 0 else range(start, start + 6))]
        for n, index in enumerate(order + rng.sample(range(300), 20)):  # and some come twice
            stamp, promise = index * 1.0, index * 1.0 + rng.choice([-1.0, 0.5, 5.0, 12.0])
            if n % 20 == 0:  # a heartbeat that needs visits still to come, promising past the next ones
                needs = index + rng.choice([0, 2, 4])
                fast.heartbeat("r1", needs, stamp + 30.0), slow.heartbeat("r1", needs, stamp + 30.0)
            assert fast.visit("r1", index, stamp, promise) == fast.hole("r1")
            slow.visit("r1", index, stamp, promise)
            assert (fast.mark("r1"), fast.hole("r1")) == (slow.mark("r1"), slow.hole("r1"))
        assert fast.mark("r1") > 290.0
