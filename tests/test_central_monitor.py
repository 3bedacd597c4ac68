"""The central monitor of Fig. 2: thresholds, judgements and the reassignment choice, by hand on tiny graphs."""

from __future__ import annotations

import math

import networkx
import pytest

from trustpatrol.authority.core.central_monitor import (
    estimate_speed,
    judge,
    observe_period,
    plan_reassignment,
    thresholds,
)
from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.owners import neighbours
from trustpatrol.common.model.refresh import RefreshTracker
from trustpatrol.common.model.trust_ledger import TrustLedger


def line_graph(n: int) -> PatrolGraph:
    """Nodes 0..n-1 at x = i metres, an edge of 1 m between neighbours."""
    g = networkx.Graph()
    for i in range(n):
        g.add_node(i, x=float(i), y=0.0)
    for i in range(n - 1):
        g.add_edge(i, i + 1, length=1.0)
    return PatrolGraph(g)


def pop_std(xs: list[float]) -> float:
    mean = sum(xs) / len(xs)
    return math.sqrt(sum((x - mean) ** 2 for x in xs) / len(xs))


# --- thresholds (eq. 4/5) ---------------------------------------------------------------------------


def test_leave_one_out_thresholds_by_hand() -> None:
    values = {"r1": 10.0, "r2": 12.0, "r3": 14.0, "r4": 30.0}
    got = thresholds(values, values, rho=3.0, ddof=0, sigma_floor=0.0)
    # r4 judged against r1..r3: mean 12, population std sqrt(8/3)
    assert got["r4"] == pytest.approx(12.0 + 3.0 * math.sqrt(8.0 / 3.0))
    # r1 judged against r2, r3, r4: mean 56/3; deviations -20/3, -14/3, 34/3
    mean = 56.0 / 3.0
    std = math.sqrt(((20 / 3) ** 2 + (14 / 3) ** 2 + (34 / 3) ** 2) / 3.0)
    assert got["r1"] == pytest.approx(mean + 3.0 * std)
    # with r4 in its own statistics the threshold would be far above 30's neighbours: leave-one-out matters
    all_in = sum(values.values()) / 4 + 3 * pop_std(list(values.values()))
    assert got["r4"] < 30.0 < all_in


def test_thresholds_use_only_the_trusted_reference_and_need_two_others() -> None:
    values = {"r1": 10.0, "r2": 12.0, "r3": 50.0, "r4": 14.0}
    got = thresholds(values, {"r1", "r2", "r4"}, rho=3.0, ddof=1, sigma_floor=0.0)
    # r3 (untrusted) is judged against r1, r2, r4 with the sample std (ddof 1): mean 12, std 2
    assert got["r3"] == pytest.approx(12.0 + 3.0 * 2.0)
    # r1 against r2 and r4 only (r3 is not in the reference): mean 13, sample std sqrt(2)
    assert got["r1"] == pytest.approx(13.0 + 3.0 * math.sqrt(2.0))
    few = thresholds(values, {"r1", "r2"}, rho=3.0, ddof=0, sigma_floor=0.0)
    assert few["r1"] is None and few["r2"] is None and few["r3"] == pytest.approx(11.0 + 3.0 * 1.0)


def test_sigma_floor_for_identical_robots() -> None:
    values = {"r1": 40.0, "r2": 40.0, "r3": 40.0, "r4": 45.0}
    got = thresholds(values, values, rho=3.0, ddof=0, sigma_floor=0.05)
    assert got["r4"] == pytest.approx(40.0 + 3.0 * 0.05 * 40.0)  # std 0, floored at 5 % of the mean


# --- Fig. 2 lines 4-9 --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("m", "a", "assisting", "want"),
    [
        (20.0, 5.0, False, ("negative", False)),  # over the M threshold
        (20.0, 5.0, True, ("positive", True)),  # over, but an assistor: excused, falls to the A test
        (20.0, 50.0, True, ("none", True)),
        (5.0, 5.0, False, ("positive", False)),
        (5.0, 50.0, False, ("none", False)),
        (10.0, 10.0, False, ("none", False)),  # equal to both thresholds: strict comparisons
    ],
)
def test_judge(m: float, a: float, assisting: bool, want: tuple[str, bool]) -> None:
    assert judge(m, a, 10.0, 10.0, assisting) == want


def test_judge_without_thresholds_observes_nothing() -> None:
    assert judge(1e9, 0.0, None, None, False) == ("none", False)


def _four_robot_tracker() -> RefreshTracker:
    tracker = RefreshTracker(range(4), 0.0, window_visits=8)
    for node in range(4):
        tracker.assign(node, f"r{node + 1}")
    for t in range(10, 61, 10):  # r1..r3 visit their node every 10 s
        for node in range(3):
            tracker.record_visit(node, f"r{node + 1}", float(t))
        if t % 30 == 0:  # r4 every 30 s
            tracker.record_visit(3, "r4", float(t))
    return tracker


def test_observe_period_by_hand() -> None:
    tracker = _four_robot_tracker()
    ledger = TrustLedger(["r1", "r2", "r3", "r4"])
    report = observe_period(tracker, ledger, 60.0, 30.0, rho=3.0, ddof=0, sigma_floor=0.05)
    # M: r1..r3 10 s, r4 30 s. A over (30, 60]: r1..r3 (10+10+10+0)/4 = 7.5, r4 (30+0)/2 = 15.
    j4 = report.judgement("r4")
    assert (j4.max_refresh_s, j4.avg_refresh_s) == (pytest.approx(30.0), pytest.approx(15.0))
    assert j4.theta_m == pytest.approx(10.0 + 3 * 0.05 * 10.0)  # std 0: the floor
    assert j4.observation == "negative" and not j4.excused
    j1 = report.judgement("r1")
    assert j1.avg_refresh_s == pytest.approx(7.5)
    assert j1.theta_m == pytest.approx(50 / 3 + 3 * pop_std([10.0, 10.0, 30.0]))
    assert j1.theta_a == pytest.approx(10.0 + 3 * pop_std([7.5, 7.5, 15.0]))
    assert j1.observation == "positive"
    assert ledger.record("r4").beta == 2.0 and ledger.record("r4").alpha == 1.0
    assert ledger.record("r1").alpha == 2.0
    assert report.transitions == ()


def test_assistor_is_excused() -> None:
    tracker = _four_robot_tracker()
    ledger = TrustLedger(["r1", "r2", "r3", "r4"])
    ledger.add_assistor("r4", "r1")
    report = observe_period(tracker, ledger, 60.0, 30.0, rho=3.0, ddof=0, sigma_floor=0.05)
    j4 = report.judgement("r4")
    assert j4.excused and j4.observation == "none"  # A 15 > theta_A 7.5 + 3 * 0.375
    assert ledger.record("r4").beta == 1.0


def test_observe_period_reports_transitions() -> None:
    tracker = _four_robot_tracker()
    ledger = TrustLedger(["r1", "r2", "r3", "r4"])
    for _ in range(10):
        ledger.observe("r4", False)
    report = observe_period(tracker, ledger, 60.0, 30.0, rho=3.0, ddof=0, sigma_floor=0.05)
    assert [(t.robot, t.to_trusted) for t in report.transitions] == [("r4", False)]
    assert not report.judgement("r4").trusted


# --- reassignment ------------------------------------------------------------------------------------


def test_neighbours_through_graph_edges() -> None:
    g = line_graph(6)
    owners = {0: "r3", 1: "r3", 2: "r2", 3: "r2", 4: "r10", 5: "r10"}
    assert neighbours(g, owners, "r2") == ["r3", "r10"]  # N_r in natural robot order
    assert neighbours(g, owners, "r3") == ["r2"]


def test_estimate_speed() -> None:
    assert estimate_speed(12.0, 96.0, 0.25) == pytest.approx(0.125)
    assert estimate_speed(12.0, 24.0, 0.25) == 0.25  # capped at nominal
    assert estimate_speed(12.0, 0.0, 0.25) == 0.25


def test_plan_reassignment_by_hand() -> None:
    g = line_graph(6)
    owners = {0: "r1", 1: "r1", 2: "r2", 3: "r2", 4: "r3", 5: "r3"}
    # r2 untrusted with M = 10 s; its route 2-3-2 is 2 m: observed speed 0.2 m/s; one node left: 0 s.
    # r1 + node 2: tour 0-1-2-0 = 4 m -> 4 s; r1 + 3: 6 s; r3 + 2: 6 s; r3 + 3: 4 s (nominal 1 m/s).
    plan = plan_reassignment(g, owners, "r2", {"r1", "r3"}, 10.0, 1.0)
    assert plan.reason == "ok"
    expected = {("r1", 2): 4.0, ("r1", 3): 6.0, ("r3", 2): 6.0, ("r3", 3): 4.0}
    assert {(c.helper, c.node): c.expected_helper_s for c in plan.candidates} == pytest.approx(expected)
    assert all(c.expected_robot_s == 0.0 for c in plan.candidates)
    assert plan.choice is not None and (plan.choice.helper, plan.choice.node) == ("r1", 2)  # tie with (r3, 3): r1 first
    assert (plan.choice.expected_helper_s, plan.choice.expected_robot_s) == (pytest.approx(4.0), 0.0)
    only_r3 = plan_reassignment(g, owners, "r2", {"r3"}, 10.0, 1.0)
    assert (only_r3.choice.helper, only_r3.choice.node) == ("r3", 3)


def test_plan_reassignment_balances_both_robots() -> None:
    g = line_graph(6)
    owners = {0: "r1", 1: "r2", 2: "r2", 3: "r2", 4: "r3", 5: "r3"}
    # r2 owns 1, 2, 3 (route 4 m), M = 8 s -> 0.5 m/s. Giving 1 to r1: r1 tour 0-1 = 2 m (2 s); r2 keeps 2, 3
    # (2 m at 0.5 -> 4 s): max 4. Giving 3 to r3: r3 tour 3-4-5 = 4 m (4 s), r2 keeps 1, 2 (4 s): max 4 but its
    # helper value 4 > 2 loses the tie. Giving 2 (middle) leaves r2 the 4 m tour 1-3-1: 8 s.
    plan = plan_reassignment(g, owners, "r2", {"r1", "r3"}, 8.0, 1.0)
    by_pair = {(c.helper, c.node): (c.expected_helper_s, c.expected_robot_s) for c in plan.candidates}
    assert by_pair[("r1", 1)] == pytest.approx((2.0, 4.0))
    assert by_pair[("r3", 3)] == pytest.approx((4.0, 4.0))
    assert by_pair[("r1", 2)] == pytest.approx((4.0, 8.0))
    assert (plan.choice.helper, plan.choice.node) == ("r1", 1)


def test_plan_reassignment_refusals() -> None:
    g = line_graph(6)
    owners = {0: "r1", 1: "r1", 2: "r2", 3: "r2", 4: "r3", 5: "r3"}
    assert plan_reassignment(g, owners, "r2", {"r1", "r3"}, 3.0, 1.0).reason == "no improvement"  # 4 s >= 3 s
    assert plan_reassignment(g, owners, "r2", {"r2"}, 10.0, 1.0).reason == "no trusted neighbour"
    single = {**owners, 3: "r3"}
    assert plan_reassignment(g, single, "r2", {"r1", "r3"}, 10.0, 1.0).reason == "single node"
    with pytest.raises(ValueError):
        plan_reassignment(g, owners, "r2", {"r1"}, 10.0, 0.0)
