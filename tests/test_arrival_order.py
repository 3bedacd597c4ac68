"""The adaptive leg test decides on stamps, not on what has arrived: visits in each robot's own order
(authority/core/report_order.py), open legs up to the robot's watermark also at a period closed by lateness."""

from __future__ import annotations

from trustpatrol.authority.core import AuthorityCore
from trustpatrol.authority.core.report_order import ReportOrder
from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.museum import museum_graph
from trustpatrol.common.model.partition import room_partition
from trustpatrol.common.model.plans import leg_bound
from trustpatrol.common.model.route import plan_route
from trustpatrol.common.wire.contract import Stamper
from trustpatrol.common.wire.messages import Ack, RunStart, VisitReport


def test_a_visit_ahead_of_a_missing_one_waits_for_it() -> None:
    order = ReportOrder()
    assert order.take("r1", 0, "a", 10.0) == (("a", 10.0),)
    assert order.take("r1", 2, "c", 30.0) == ()  # visit 1 is still on its way
    assert order.take("r2", 0, "x", 12.0) == (("x", 12.0),)  # other robots are not held up
    assert order.take("r1", 1, "b", 20.0) == (("b", 20.0), ("c", 30.0))
    assert order.take("r1", 3, "d", 40.0) == (("d", 40.0),)
    assert order.counters["visits_out_of_order"] == 1


def test_a_restarted_robot_counts_afresh_and_an_old_report_passes_at_once() -> None:
    order = ReportOrder()
    for i, t in enumerate((10.0, 20.0, 30.0)):
        order.take("r1", i, i, t)
    assert order.take("r1", 5, "lost", 50.0) == ()  # its previous life's visits 3 and 4 never come
    assert order.take("r1", 0, "new", 60.0) == (("new", 60.0),)  # a new life: stamped after all handed on
    assert order.take("r1", 1, "next", 70.0) == (("next", 70.0),)
    assert order.take("r1", 0, "old", 15.0) == (("old", 15.0),)  # an old report: the leg test counts it late
    assert order.take("r1", 2, "on", 80.0) == (("on", 80.0),)


def test_a_good_robot_whose_report_came_after_its_successor_is_not_alarmed() -> None:
    """A lost and resent report arrives after the next one (in-process museum, adaptive seed 1, a 30 s
    partition of r8 from 20 s: its next visit was judged as one 41.4 s leg against a 12.1 s bound, and r8,
    a good robot, was untrusted). Judged in the robot's order, every leg is on time."""
    graph, partition = museum_graph(), room_partition(museum_graph())
    core = AuthorityCore(graph, partition, Scenario(strategy="adaptive", duration_s=900.0))
    (start,) = [a.msg for a in core.announce("run", 0.0, 50.0) if isinstance(a.msg, RunStart)]
    stampers = {r: Stamper(r) for r in partition.robots()}
    for r, s in stampers.items():
        core.on_message(s.make(Ack, t=0.0, of_sender="authority", of_seq=start.seq), 0.0)
    order = plan_route(graph, partition.blocks["r1"]).order
    t1 = leg_bound(graph, order[0], order[1], 0.25, 1.5)  # on time: exactly at the bound
    t2 = t1 + leg_bound(graph, order[1], order[2], 0.25, 1.5)
    t3 = t2 + leg_bound(graph, order[2], order[3], 0.25, 1.5)
    t4 = t3 + leg_bound(graph, order[3], order[0], 0.25, 1.5)
    reports = [stampers["r1"].make(VisitReport, t=t, node=order[i + 1], index=i, watermark=after)
               for i, (t, after) in enumerate(((t1, t2), (t2, t3), (t3, t4)))]
    core.on_message(reports[2], t3)  # the first copies of visits 0 and 1 were lost: visit 2 comes first
    core.on_message(reports[0], t3 + 5.0)  # then both resent
    core.on_message(reports[1], t3 + 5.0)
    legs = core.adaptive.legs.robots["r1"]
    assert (legs.alarms, legs.node, legs.t) == (0, order[3], t3)
    assert legs.positive > 0.0  # three on-time legs
    assert core.ledger.is_trusted("r1") and not core.records.transitions
    assert core.counters["visits_out_of_order"] == 1


def test_a_period_closed_by_lateness_does_not_judge_a_robot_whose_reports_are_on_their_way() -> None:
    """Period 1 closes by lateness while r2's visits after its first are still on their way (its watermark
    promised them): its open leg ends at its watermark, as between periods, not at the others' latest visit."""
    graph, partition = museum_graph(), room_partition(museum_graph())
    core = AuthorityCore(graph, partition, Scenario(strategy="adaptive", duration_s=900.0))
    (start,) = [a.msg for a in core.announce("run", 0.0, 50.0) if isinstance(a.msg, RunStart)]
    stampers = {r: Stamper(r) for r in partition.robots()}
    for s in stampers.values():
        core.on_message(s.make(Ack, t=0.0, of_sender="authority", of_seq=start.seq), 0.0)
    end = core.period
    reports = []
    for r, s in stampers.items():  # every robot on time, one leg after another, past the period's end
        order = plan_route(graph, partition.blocks[r]).order
        t, i = 0.0, 0
        while t <= end:
            a, b = order[i % len(order)], order[(i + 1) % len(order)]
            arrival = t + leg_bound(graph, a, b, 0.25, 1.5)
            after = arrival + leg_bound(graph, b, order[(i + 2) % len(order)], 0.25, 1.5)
            reports.append(s.make(VisitReport, t=arrival, node=b, index=i, watermark=after))
            t, i = arrival, i + 1
    delayed = [m for m in reports if m.sender == "r2" and m.index > 0]
    for msg in sorted((m for m in reports if m not in delayed), key=lambda m: m.t):
        core.on_message(msg, msg.t)
    assert core.on_timer(end) == [] and core.windows.waiting  # waits for r2's watermark
    core.on_timer(end + core.windows.allowed_lateness_s)
    assert core.counters["windows_closed_by_lateness"] == 1
    assert core.adaptive.legs.robots["r2"].alarms == 0 and not core.records.transitions
