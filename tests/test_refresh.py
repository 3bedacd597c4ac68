"""Tests of common/refresh.py on hand-computed timelines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trustpatrol.common.model.refresh import (
    OutOfOrderVisitError,
    RefreshError,
    RefreshTracker,
    robot_statistics,
    UnknownNodeError,
)
from trustpatrol.common.model.leave_one_out import leave_one_out_threshold

# Timeline used below (t0 = 0, k = 2; nodes 1, 2 owned by r1, node 3 by r2):
#   t   robot node  sample   r1 window     r2 window
#   4   r1    1     4        [4]
#   5   r2    3     5                      [5]
#   7   r1    2     7        [4, 7]
#   10  r1    1     6        [7, 6]   (4 drops out)
#   12  r2    3     7                      [5, 7]
#   13  r1    3     1        [7, 6]   (r1 does not own 3: node refreshed, window unchanged)
#   20  r1    2     13       [6, 13]
#   22  r1    1     12       [13, 12]
#   24  r1    2     4        [12, 4]  (13 drops out)
VISITS = [(1, "r1", 4.0), (3, "r2", 5.0), (2, "r1", 7.0), (1, "r1", 10.0), (3, "r2", 12.0),
          (3, "r1", 13.0), (2, "r1", 20.0), (1, "r1", 22.0), (2, "r1", 24.0)]  # fmt: skip
SAMPLES = [4.0, 5.0, 7.0, 6.0, 7.0, 1.0, 13.0, 12.0, 4.0]


def make(k: int = 2, upto: int = len(VISITS)) -> RefreshTracker:
    tr = RefreshTracker([1, 2, 3], t0=0.0, window_visits=k)
    tr.assign(1, "r1")
    tr.assign(2, "r1")
    tr.assign(3, "r2")
    for node, robot, t in VISITS[:upto]:
        tr.record_visit(node, robot, t)
    return tr


def test_refresh_samples_returned_and_stored() -> None:
    tr = RefreshTracker([1, 2, 3], t0=0.0, window_visits=2)
    for node in (1, 2):
        tr.assign(node, "r1")
    tr.assign(3, "r2")
    got = [tr.record_visit(node, robot, t) for node, robot, t in VISITS]
    assert got == SAMPLES
    assert tr.node_refresh_samples(1) == [(4.0, 4.0), (10.0, 6.0), (22.0, 12.0)]
    assert tr.node_refresh_samples(2) == [(7.0, 7.0), (20.0, 13.0), (24.0, 4.0)]
    assert tr.node_refresh_samples(3) == [(5.0, 5.0), (12.0, 7.0), (13.0, 1.0)]
    assert [tr.last_visit(v) for v in (1, 2, 3)] == [22.0, 24.0, 13.0]
    assert tr.open_gap(3, 30.0) == 17.0
    assert tr.owner(3) == "r2" and tr.nodes_of("r1") == [1, 2] and tr.nodes_of("r9") == []


def test_unvisited_node_has_open_gap_from_t0() -> None:
    tr = RefreshTracker([5, 6], t0=100.0)
    tr.assign(5, "r1")
    assert tr.last_visit(5) == 100.0
    assert tr.open_gap(5, 130.0) == 30.0
    assert tr.running_max("r1", 130.0) == 30.0
    assert tr.record_visit(5, "r1", 112.0) == 12.0
    assert tr.max_refresh_overall(130.0) == 30.0  # node 6 never visited, owner-less
    assert tr.team_running_max(130.0) == 18.0  # only r1, whose node 5 was visited at 112
    assert tr.node_average_refresh(6, 130.0, 10.0) == 30.0


def test_non_owner_visit_refreshes_node_but_not_window() -> None:
    tr = make(upto=5)
    assert tr.window("r1") == [(7.0, 2, 7.0), (10.0, 1, 6.0)]
    assert tr.open_gap(3, 13.0) == 1.0
    tr.record_visit(3, "r1", 13.0)
    assert tr.window("r1") == [(7.0, 2, 7.0), (10.0, 1, 6.0)]
    assert tr.window("r2") == [(5.0, 3, 5.0), (12.0, 3, 7.0)]
    assert tr.open_gap(3, 13.0) == 0.0


def test_running_max_window_slides() -> None:
    tr = make(upto=8)  # up to t = 22: r1 window [13, 12]
    assert tr.running_max("r1", 23.5) == 13.0  # gaps 1.5 and 3.5
    tr.record_visit(2, "r1", 24.0)  # window [12, 4]: the 13 drops out
    assert tr.running_max("r1", 24.0) == 12.0  # gaps 2 and 0
    # earlier: at t = 10 the window [7, 6] no longer holds the first sample 4, gaps 0 and 3
    early = make(upto=4)
    assert early.running_max("r1", 10.0) == 7.0
    assert make(k=3, upto=4).window("r1") == [(4.0, 1, 4.0), (7.0, 2, 7.0), (10.0, 1, 6.0)]


def test_open_gap_dominates_running_max_and_team_max() -> None:
    tr = make()
    # now 30: r1 window [12, 4], gaps 8 and 6 -> 12; r2 window [5, 7], node 3 gap 30 - 13 = 17 -> 17
    assert tr.running_max("r1", 30.0) == 12.0
    assert tr.running_max("r2", 30.0) == 17.0
    assert tr.team_running_max(30.0) == 17.0
    # r2 not visiting its node: the gap keeps growing
    assert tr.running_max("r2", 50.0) == 37.0
    assert tr.robots() == ["r1", "r2"]


def test_average_refresh_over_period() -> None:
    tr = make()
    # now 30, P 10: window (20, 30]
    #   node 1: sample 12 (t 22) + gap 8 -> 10
    #   node 2: sample 4 (t 24; t 20 is not inside) + gap 6 -> 5
    #   node 3: no sample in the window, gap 17 alone -> 17
    assert tr.node_average_refresh(1, 30.0, 10.0) == 10.0
    assert tr.node_average_refresh(2, 30.0, 10.0) == 5.0
    assert tr.node_average_refresh(3, 30.0, 10.0) == 17.0
    assert tr.average_refresh("r1", 30.0, 10.0) == 7.5
    assert tr.average_refresh("r2", 30.0, 10.0) == 17.0
    # P 11: window (19, 30] now holds node 2's sample 13 at t 20 -> (13 + 4 + 6) / 3
    assert tr.node_average_refresh(2, 30.0, 11.0) == pytest.approx(23 / 3)
    assert tr.average_refresh("r1", 30.0, 11.0) == pytest.approx((10 + 23 / 3) / 2)
    # a robot without nodes
    assert tr.average_refresh("r9", 30.0, 10.0) == 0.0
    with pytest.raises(ValueError):
        tr.average_refresh("r1", 30.0, 0.0)


def test_overall_statistics() -> None:
    tr = make()
    assert tr.max_refresh_overall(24.0) == 13.0  # gaps 2, 0, 11 < sample 13
    assert tr.max_refresh_overall(30.0) == 17.0  # node 3's gap
    # r1 owned samples 4, 7, 6, 13, 12, 4 (the visit to node 3 is not owned); r2: 5, 7
    assert tr.robot_max_refresh_overall("r1", 30.0) == 13.0
    assert tr.robot_max_refresh_overall("r2", 30.0) == 17.0
    assert tr.robot_avg_refresh_overall("r1", 30.0) == pytest.approx(46 / 6)
    assert tr.robot_avg_refresh_overall("r2", 30.0) == 6.0
    lazy = RefreshTracker([1, 2], t0=0.0)
    lazy.assign(1, "r1")
    lazy.assign(2, "r1")
    lazy.record_visit(1, "r2", 4.0)  # not owned by r2
    assert lazy.robot_avg_refresh_overall("r1", 10.0) == pytest.approx((6 + 10) / 2)
    assert math.isnan(lazy.robot_avg_refresh_overall("r2", 10.0))
    assert lazy.robot_max_refresh_overall("r2", 10.0) == 0.0


def test_reassignment_moves_open_gap() -> None:
    tr = make()
    tr.assign(3, "r1")
    assert tr.nodes_of("r1") == [1, 2, 3] and tr.nodes_of("r2") == []
    assert tr.running_max("r1", 30.0) == 17.0
    assert tr.running_max("r2", 30.0) == 7.0  # window [5, 7], no node left
    tr.record_visit(3, "r1", 31.0)  # now owned: enters r1's window
    assert tr.window("r1")[-1] == (31.0, 3, 18.0)


def test_errors() -> None:
    tr = make()
    with pytest.raises(OutOfOrderVisitError):
        tr.record_visit(1, "r1", -1.0)  # before the run start t0 = 0
    assert tr.record_visit(1, "r2", 22.0) == 0.0  # same instant is not out of order
    with pytest.raises(ValueError):
        tr.record_visit(99, "r1", 30.0)
    with pytest.raises(UnknownNodeError) as exc:
        tr.assign(99, "r1")
    assert isinstance(exc.value, ValueError) and "99" in str(exc.value)
    for call in (lambda: tr.owner(99), lambda: tr.last_visit(99), lambda: tr.node_refresh_samples(99)):
        with pytest.raises(ValueError):
            call()
    with pytest.raises(ValueError):
        tr.running_max("r1", 23.0)  # earlier than the latest visit (24)
    with pytest.raises(ValueError):
        tr.record_visit(1, "r1", math.nan)
    with pytest.raises(RefreshError):
        RefreshTracker([1, 1], t0=0.0)
    with pytest.raises(RefreshError):
        RefreshTracker([1], t0=0.0, window_visits=0)


# --- leave_one_out_threshold ---------------------------------------------------------------------

VALUES = {"r1": 10.0, "r2": 12.0, "r3": 11.0, "r4": 40.0}


def test_threshold_leaves_robot_out() -> None:
    # others of r4: 10, 12, 11 -> mean 11, population variance (1 + 1 + 0) / 3
    want = 11 + 3 * math.sqrt(2 / 3)
    got = leave_one_out_threshold(VALUES, "r4", VALUES.keys())
    assert got == pytest.approx(want)
    assert VALUES["r4"] > got  # flagged
    # Had r4 been in its own statistics: mean 18.25, deviations -8.25, -6.25, -7.25, 21.75
    var_in = (8.25**2 + 6.25**2 + 7.25**2 + 21.75**2) / 4
    inclusive = 18.25 + 3 * math.sqrt(var_in)
    assert VALUES["r4"] < inclusive  # the outlier would hide


def test_threshold_uses_only_reference() -> None:
    # judging r3 against the trusted set {r1, r2, r3} (r4 untrusted): others 10, 12 -> 11 + 3 * 1
    assert leave_one_out_threshold(VALUES, "r3", {"r1", "r2", "r3"}) == pytest.approx(14.0)
    # with ddof = 1 over 10, 12, 11: sample std 1 -> 14
    assert leave_one_out_threshold(VALUES, "r4", VALUES, ddof=1) == pytest.approx(14.0)
    assert leave_one_out_threshold(VALUES, "r4", VALUES, rho=0.0) == pytest.approx(11.0)


def test_threshold_needs_two_references() -> None:
    assert leave_one_out_threshold(VALUES, "r1", ["r1", "r2"]) is None
    assert leave_one_out_threshold(VALUES, "r1", ["r2"]) is None
    assert leave_one_out_threshold(VALUES, "r1", []) is None
    assert leave_one_out_threshold(VALUES, "r1", ["r2", "r2", "r1"]) is None  # duplicates count once


def test_threshold_sigma_floor() -> None:
    values = {"r1": 100.0, "r2": 100.0, "r3": 100.0, "r4": 100.1}
    plain = leave_one_out_threshold(values, "r4", values)
    assert plain == pytest.approx(100.0)
    assert values["r4"] > plain  # identical team: a 0.1 % slower robot is flagged
    floored = leave_one_out_threshold(values, "r4", values, sigma_floor=0.05)
    assert floored == pytest.approx(100 + 3 * 5.0)
    # the floor does not lower a larger real spread
    assert leave_one_out_threshold(VALUES, "r4", VALUES, sigma_floor=0.01) == pytest.approx(
        11 + 3 * math.sqrt(2 / 3)
    )


def test_threshold_errors() -> None:
    with pytest.raises(ValueError):
        leave_one_out_threshold({"r1": 1.0, "r2": 2.0}, "r4", ["r1", "r2", "r3"])  # r3 has no value
    with pytest.raises(ValueError):
        leave_one_out_threshold({"r1": 1.0, "r2": math.inf}, "r4", ["r1", "r2"])
    with pytest.raises(ValueError):
        leave_one_out_threshold(VALUES, "r4", VALUES, rho=-1.0)
    with pytest.raises(ValueError):
        leave_one_out_threshold(VALUES, "r4", VALUES, sigma_floor=-0.1)


# --- late visits (inserted in time order), on the timeline above -----------------------------------


def test_late_visit_by_another_robot_splits_the_next_sample() -> None:
    tr = make()  # node 1 visited at 4, 10, 22 (samples 4, 6, 12); r1 window [(22, 1, 12), (24, 2, 4)]
    assert tr.record_visit(1, "r2", 16.0) == 6.0  # 16 - 10; r2 does not own node 1
    assert tr.node_refresh_samples(1) == [(4.0, 4.0), (10.0, 6.0), (16.0, 6.0), (22.0, 6.0)]  # 22 - 16
    assert tr.last_visit(1) == 22.0
    assert tr.window("r1") == [(22.0, 1, 6.0), (24.0, 2, 4.0)]  # r1's visit at 22 now completed 6, not 12
    assert tr.window("r2") == [(5.0, 3, 5.0), (12.0, 3, 7.0)]
    assert tr.running_max("r1", 24.0) == 6.0  # window 6, 4; open gaps 2, 0
    # r1's owned samples: 4, 7, 6, 13, 6 (was 12), 4
    assert tr.robot_max_refresh_overall("r1", 24.0) == 13.0
    assert tr.robot_avg_refresh_overall("r1", 24.0) == pytest.approx(40.0 / 6)


def test_late_owned_visit_older_than_the_window_counts_only_in_run_statistics() -> None:
    tr = make()  # node 2 visited at 7, 20, 24 (samples 7, 13, 4)
    assert tr.record_visit(2, "r1", 15.0) == 8.0  # 15 - 7
    assert tr.node_refresh_samples(2) == [(7.0, 7.0), (15.0, 8.0), (20.0, 5.0), (24.0, 4.0)]
    assert tr.window("r1") == [(22.0, 1, 12.0), (24.0, 2, 4.0)]  # 15 and 20 are older than the last k = 2
    # r1's owned samples: 4, 7, 6, 8, 5 (was 13), 12, 4: the former max 13 is gone
    assert tr.robot_max_refresh_overall("r1", 24.0) == 12.0
    assert tr.robot_avg_refresh_overall("r1", 24.0) == pytest.approx(46.0 / 7)
    assert tr.max_refresh_overall(24.0) == 12.0  # samples max 12 (node 1 at 22); open gaps 2, 0, 11
    # A^v of node 2 over (14, 24]: samples 8, 5, 4 and the open gap 0
    assert tr.node_average_refresh(2, 24.0, 10.0) == pytest.approx(17.0 / 4)


def test_late_owned_visit_enters_the_window_by_time() -> None:
    tr = make(k=3)  # r1 window [(20, 2, 13), (22, 1, 12), (24, 2, 4)]
    assert tr.window("r1") == [(20.0, 2, 13.0), (22.0, 1, 12.0), (24.0, 2, 4.0)]
    assert tr.record_visit(1, "r1", 21.0) == 11.0  # 21 - 10; the visit at 22 now completes 1
    assert tr.window("r1") == [(21.0, 1, 11.0), (22.0, 1, 1.0), (24.0, 2, 4.0)]  # 20 drops out
    assert tr.running_max("r1", 24.0) == 11.0  # window 11, 1, 4; open gaps 2, 0
    assert tr.robot_max_refresh_overall("r1", 24.0) == 13.0  # the sample at 20 still counts for the run


def test_late_visit_before_the_first_visit_and_in_order_afterwards() -> None:
    tr = RefreshTracker([5], t0=100.0, window_visits=2)
    tr.assign(5, "r1")
    assert tr.record_visit(5, "r1", 110.0) == 10.0
    assert tr.record_visit(5, "r2", 104.0) == 4.0  # 104 - t0; the visit at 110 now completes 6
    assert tr.node_refresh_samples(5) == [(104.0, 4.0), (110.0, 6.0)]
    assert tr.window("r1") == [(110.0, 5, 6.0)]
    assert tr.record_visit(5, "r1", 113.0) == 3.0
    assert tr.window("r1") == [(110.0, 5, 6.0), (113.0, 5, 3.0)]
    assert tr.max_refresh_overall(113.0) == 6.0
    with pytest.raises(OutOfOrderVisitError):
        tr.record_visit(5, "r1", 99.0)


def test_a_robot_s_visits_that_arrive_out_of_order_keep_its_window_by_time() -> None:
    def window_after(order: list[int]) -> float:
        tr = RefreshTracker([1, 2, 3], t0=0.0, window_visits=2)
        for node in (1, 2, 3):
            tr.assign(node, "r1")
        visits = [(1, 30.0), (2, 31.0), (3, 32.0)]  # samples 30, 31, 32: each in order for its node
        for i in order:
            tr.record_visit(*visits[i][:1], "r1", visits[i][1])
        tr.record_visit(1, "r1", 40.0)  # sample 10: the window of 2 is now (3 at 32, 1 at 40)
        return tr.running_max("r1", 40.0)

    assert window_after([0, 1, 2]) == 32.0  # the open gap of node 2 is 9 s at 40
    assert window_after([0, 2, 1]) == 32.0  # visit 2 came after visit 3: it still drops out first
    assert window_after([2, 1, 0]) == 32.0


def test_robot_statistics_are_each_robots_running_max_and_average() -> None:
    import random

    rng = random.Random(3)
    nodes = [v * 37 % 101 + 90 for v in range(12)]  # a set of these does not iterate in sorted order
    tracker = RefreshTracker(nodes, 0.0, window_visits=3)
    for k, v in enumerate(nodes):
        tracker.assign(v, f"r{k % 4 + 1}")
    t = 0.0
    for _ in range(80):
        t += rng.choice([0.0, rng.uniform(0.1, 7.3)])
        tracker.record_visit(rng.choice(nodes), f"r{rng.randrange(1, 6)}", t)
    robots = ["r3", "r1", "r5", "r2", "r4"]  # r5 owns no node, has no window
    for now, period in ((t, 10.0), (t + 4.1, 2.5), (t + 30.0, 60.0)):
        m, a = robot_statistics(tracker, robots, now, period)
        assert list(m) == list(a) == robots
        assert m == {r: tracker.running_max(r, now) for r in robots}
        assert a == {r: tracker.average_refresh(r, now, period) for r in robots}
    with pytest.raises(RefreshError):
        robot_statistics(tracker, robots, t - 1.0, 10.0)
    with pytest.raises(RefreshError):
        robot_statistics(tracker, robots, t, 0.0)


def test_robot_statistics_sums_a_robots_node_averages_in_node_order() -> None:
    # A_k^v of nodes 1, 2 is 1.0 and of node 8 is 2**53; a set of {1, 2, 8} iterates 8, 1, 2, and
    # 2**53 + 1.0 rounds back to 2**53, so only the sum in node order (1.0 + 1.0) + 2**53 keeps the 2
    big = 2.0**53
    tracker = RefreshTracker([8, 1, 2], 0.0)
    for v in (8, 1, 2):
        tracker.assign(v, "r1")
    tracker.record_visit(1, "r1", big - 1.0)
    tracker.record_visit(2, "r1", big - 1.0)
    _, a = robot_statistics(tracker, ["r1"], big, 0.5)
    assert a["r1"] == (1.0 + 1.0 + big) / 3 == tracker.average_refresh("r1", big, 0.5)


def test_window_average_counts_the_samples_completed_after_now_minus_period() -> None:
    """A_k^v from its definition (samples at times in (now - period, now], and the open gap), on visit times with
    ties, a visit exactly at now - period (not counted) and none in the window."""
    from trustpatrol.common.model.refresh import window_average

    rng = np.random.default_rng(4)
    for _ in range(300):
        times = sorted(float(x) for x in rng.integers(0, 30, int(rng.integers(0, 12))))
        samples = [float(x) for x in rng.random(len(times))]
        last = times[-1] if times else 0.0
        now, period = last + float(rng.integers(0, 3)), float(rng.integers(1, 20))
        inside = [s for t, s in zip(times, samples) if now - period < t]
        expected = (sum(inside) + (now - last)) / (len(inside) + 1)
        assert window_average(times, samples, last, now, period) == pytest.approx(expected, rel=1e-12)
