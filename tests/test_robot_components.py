"""The robot core's components alone: patrol, performance model, task schedule, poses, the name check."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate, stats

from trustpatrol.agents.core.kinematics import DWELL_ANGLE, Pose2D, plan_leg, spin_leg
from trustpatrol.agents.core.patrol import Patrol
from trustpatrol.agents.core.performance import PerformanceModel, robot_index
from trustpatrol.agents.core.poses import PoseSampler
from trustpatrol.agents.core.local_view import read_owners
from trustpatrol.agents.core.robot_core import names_known
from trustpatrol.agents.core.tasks import RouteChange, TaskSchedule, task_changes
from trustpatrol.common.model.config import RobotsConfig, default_scenario_path, load_scenario, override
from trustpatrol.common.model.museum import D_DEFAULT, museum_graph, room_nodes
from trustpatrol.common.model.owners import OwnerTable
from trustpatrol.common.model.route import plan_route
from trustpatrol.common.wire.contract import Stamper
from trustpatrol.common.wire.messages import (
    Assignment,
    AssistGrant,
    ReassignTask,
    ReturnAllTasks,
    TrustAnswer,
    TrustEntry,
)

GRAPH = museum_graph()
BASE = load_scenario(default_scenario_path())
ROOM1 = tuple(room_nodes(1))


def robots(**fields: object) -> RobotsConfig:
    """The shipped ``[robots]`` section with ``fields`` changed."""
    return override(BASE, {f"robots.{k}": v for k, v in fields.items()}).robots


# ------------------------------------------------------------------ patrol


def test_patrol_starts_facing_the_second_node_and_visits_in_route_order() -> None:
    patrol = Patrol(GRAPH, ROOM1, 1.5)
    a, b, c, _ = ROOM1
    assert patrol.node == a and (patrol.pose.x, patrol.pose.y) == GRAPH.position(a)
    assert patrol.pose.theta == pytest.approx(0.0)  # B is due east of A
    patrol.start_leg(0.0, 0.25)
    assert patrol.target == b and patrol.leg.arrival == pytest.approx(D_DEFAULT / 0.25)
    assert patrol.arrive(patrol.leg.arrival) == b and patrol.leg is None and patrol.target is None
    patrol.start_leg(10.0, 0.25)
    assert patrol.target == c
    assert patrol.visit_log == [(pytest.approx(10.0), b)]


def test_patrol_route_edits_are_logged_only_when_they_change_the_route() -> None:
    patrol = Patrol(GRAPH, ROOM1, 1.5)
    assert patrol.apply("add", 8, 5.0) and 8 in patrol.route
    assert not patrol.apply("add", 8, 6.0)
    assert patrol.apply("remove", ROOM1[2], 7.0) and ROOM1[2] not in patrol.route
    assert not patrol.apply("remove", 99, 8.0)
    assert patrol.assignment_log == [(5.0, 8, "add"), (7.0, ROOM1[2], "remove")]
    assert set(patrol.route.order) == {ROOM1[0], ROOM1[1], ROOM1[3], 8}


def test_patrol_one_node_dwells_and_empty_route_stands_still() -> None:
    patrol = Patrol(GRAPH, (ROOM1[0],), 1.5)
    patrol.start_leg(0.0, 0.25)
    assert patrol.target == ROOM1[0] and patrol.leg.arrival == pytest.approx(DWELL_ANGLE / 1.5)
    patrol.apply("remove", ROOM1[0], 1.0)
    patrol.halt(2.0)  # stopped mid-turn: the pose is the turn's at 2 s
    assert patrol.leg is None and patrol.pose.theta == pytest.approx(math.remainder(3.0, 2 * math.pi))
    patrol.start_leg(3.0, 0.25)
    assert patrol.leg is None and patrol.target is None


def test_a_dwelling_robot_turns_as_spin_leg_says_and_reuses_the_turn() -> None:
    patrol = Patrol(GRAPH, (ROOM1[0],), 1.5)
    legs = []
    for t in (0.0, 4.0, 8.0):
        patrol.start_leg(t, 0.25)
        legs.append(patrol.leg)
        expected = spin_leg(patrol.pose, t, DWELL_ANGLE, 1.5)
        assert (patrol.leg.t0, patrol.leg.arrival, patrol.leg.end_pose) == (t, expected.arrival, expected.end_pose)
        assert patrol.leg.shape == expected.shape
        patrol.arrive(patrol.leg.arrival)
    assert legs[1].shape is legs[2].shape  # the second turn ended at the pose it began at: the same shape again


# ------------------------------------------------------------------ performance


def test_performance_draws_slowdowns_first_then_the_start_speed() -> None:
    rc = robots(slowdown_rate_per_h=10.0, slowdown_duration_s=30.0)
    model = PerformanceModel(rc, np.random.default_rng([5, 3]), poor=True)
    model.start(0.0, 3600.0)
    ref = np.random.default_rng([5, 3])
    onsets, t = [], 0.0
    while (t := t + float(ref.exponential(360.0))) < 3600.0:
        onsets.append(t)
    assert model.slowdowns == [(pytest.approx(a), pytest.approx(a + 30.0)) for a in onsets]
    first = float(np.clip(ref.normal(rc.poor_speed_mean, rc.poor_speed_std), rc.poor_speed_min, rc.poor_speed_max))
    assert model.speed_log == [(0.0, first)] and model.speed == first
    a, _ = model.slowdowns[0]
    assert model.leg_speed(a) == pytest.approx(first * rc.slowdown_factor)
    assert a > 0.0 and model.leg_speed(0.0) == first
    for k in range(150):  # after each visit the next draw, one by one (the model takes them in batches)
        model.after_visit(float(k + 1))
        draw = float(ref.normal(rc.poor_speed_mean, rc.poor_speed_std))
        assert model.speed_log[-1] == (k + 1.0, min(max(draw, rc.poor_speed_min), rc.poor_speed_max))


def test_poor_speed_is_the_papers_normal_clipped_to_the_museum_bounds() -> None:
    """40000 draws of the shipped scenario's poor performer against N(0.15, 0.10) clipped to [0.03, 0.25].

    The expected moments come from scipy: a draw is the lower bound with probability Phi((0.03 - 0.15) / 0.1),
    the upper one with 1 - Phi((0.25 - 0.15) / 0.1), and otherwise the normal's value (integrated over the
    interval). Tolerances are 5 standard errors of n draws.
    """
    mu, sd, lo, hi, n = 0.15, 0.10, 0.03, 0.25, 40_000
    normal = stats.norm(mu, sd)
    p_lo, p_hi = normal.cdf(lo), normal.sf(hi)
    assert (p_lo, p_hi) == (pytest.approx(0.11507, abs=1e-5), pytest.approx(0.15866, abs=1e-5))
    inner = [integrate.quad(lambda x, k=k: x**k * normal.pdf(x), lo, hi)[0] for k in (1, 2)]
    mean = lo * p_lo + hi * p_hi + inner[0]
    std = math.sqrt(lo**2 * p_lo + hi**2 * p_hi + inner[1] - mean**2)
    # the closed form, alpha = -1.2, beta = 1: lo Phi(alpha) + hi (1 - Phi(beta)) + mu (Phi(beta) - Phi(alpha))
    # + sd (phi(alpha) - phi(beta)) = 0.003452 + 0.039664 + 0.108941 - 0.004778 = 0.14728
    assert (mean, std) == (pytest.approx(0.14728, abs=1e-5), pytest.approx(0.07582, abs=1e-5))
    model = PerformanceModel(BASE.robots, np.random.default_rng(2024), poor=True)
    model.start(0.0, 3600.0)
    for k in range(n - 1):
        model.after_visit(float(k))
    draws = np.array([v for _, v in model.speed_log])
    assert len(draws) == n
    assert draws.mean() == pytest.approx(mean, abs=5 * std / math.sqrt(n))
    assert draws.std() == pytest.approx(std, abs=5 * std / math.sqrt(2 * n))
    for p, at in ((p_lo, lo), (p_hi, hi)):  # the clip mass sits exactly on the bounds
        assert np.mean(draws == at) == pytest.approx(p, abs=5 * math.sqrt(p * (1 - p) / n))
    inside = draws[(draws > lo) & (draws < hi)]
    assert len(inside) + np.sum(draws == lo) + np.sum(draws == hi) == n  # nothing outside the bounds
    # inside the bounds the draws follow the normal: its quartiles of the interval, by the conditional cdf
    cond = (normal.cdf(inside) - normal.cdf(lo)) / (normal.cdf(hi) - normal.cdf(lo))
    assert stats.kstest(cond, "uniform").pvalue > 1e-3


def test_performance_good_robot_and_onset() -> None:
    good = PerformanceModel(robots(), np.random.default_rng(0), poor=False)
    good.start(0.0, 100.0)
    good.after_visit(50.0)
    assert good.speed_log == [(0.0, 0.25)] and good.leg_speed(10.0) == 0.25
    late = PerformanceModel(robots(poor_onset_s=100.0), np.random.default_rng(0), poor=True)
    late.start(0.0, 1000.0)
    late.after_visit(99.0)
    assert late.speed_log == [(0.0, 0.25)]
    late.after_visit(100.0)
    assert len(late.speed_log) == 2 and late.speed_log[1][0] == 100.0


def test_robot_index() -> None:
    assert robot_index("r7", ["r1"]) == 7
    assert robot_index("scout", ["alpha", "scout"]) == 2


# ------------------------------------------------------------------ task schedule


def test_task_changes() -> None:
    route = plan_route(GRAPH, ROOM1)
    give = ReassignTask(sender="authority", seq=1, t=4.0, node=8, from_robot="r3", to_robot="r1")
    assert task_changes(give, "r1", route) == [RouteChange("add", 8, 4.0)]
    assert task_changes(give, "r3", route) == [RouteChange("remove", 8, 4.0)]
    assert task_changes(give, "r2", route) is None
    home = ReturnAllTasks(sender="authority", seq=2, t=6.0, robot="r3", nodes=[ROOM1[0], 9])
    assert task_changes(home, "r3", route) == [RouteChange("add", ROOM1[0], 6.0), RouteChange("add", 9, 6.0)]
    assert task_changes(home, "r1", route) == [RouteChange("remove", ROOM1[0], 6.0), RouteChange("remove", 9, 6.0)]
    assert task_changes(home, "r5", plan_route(GRAPH, room_nodes(5))) is None


def test_task_schedule_applies_at_decision_plus_delay() -> None:
    schedule = TaskSchedule(10.0)
    assert schedule.apply_at(RouteChange("add", 1, 0.0), 5.0, False, 0.0) == 5.0  # before the run: at once
    assert schedule.apply_at(RouteChange("add", 2, 0.0), 10.0, True, 0.0) == 10.0  # exactly due
    assert schedule.apply_at(RouteChange("remove", 3, 4.0), 5.0, True, 0.0) is None
    assert schedule.apply_at(RouteChange("add", 4, 1.0), 5.0, True, 0.0) is None
    assert schedule.apply_at(RouteChange("add", 5, 1.0), 5.0, True, 0.0) is None
    assert schedule.next_time() == 11.0
    assert schedule.pop_due(10.9) == []
    assert schedule.pop_due(11.0) == [("add", 4), ("add", 5)]  # ties in arrival order
    assert schedule.pop_due(100.0) == [("remove", 3)] and schedule.next_time() is None
    assert (schedule.late, schedule.late_unread) == (0, 0)


def test_a_late_change_applies_as_of_its_effective_time_unless_the_route_was_read_since() -> None:
    schedule = TaskSchedule(10.0)
    # effective at 20, arrived at 30; the robot last chose a leg at 18: nothing read the route in between
    assert schedule.apply_at(RouteChange("add", 1, 10.0), 30.0, True, 18.0) == 20.0
    assert (schedule.late, schedule.late_unread) == (0, 1)
    # the robot arrived (and chose its next leg) at 25, after the effective time: applied now, counted late
    assert schedule.apply_at(RouteChange("add", 2, 10.0), 30.0, True, 25.0) == 30.0
    assert (schedule.late, schedule.late_unread, schedule.late_max_s) == (1, 1, 10.0)


# ------------------------------------------------------------------ poses


def test_record_only_poses_match_sent_ones_and_take_their_numbers() -> None:
    leg = plan_leg(Pose2D(0.0, 0.0, 0.0), [(3.0, 0.0, 3.0), (3.0, 4.0, 4.0)], 0.0, 0.5, 1.5)
    sent, recorded = PoseSampler(2.0, Stamper("r1")), PoseSampler(2.0, Stamper("r1"))
    recorded.record_only = True
    for poses in (sent, recorded):
        poses.start(0.0)
    msgs = []
    while (t := sent.next_time()) <= 5.0:
        msgs += sent.due(t, 5.0, math.inf, leg, leg.start_pose)
    assert recorded.due(0.0, 5.0, math.inf, leg, leg.start_pose) == []  # everything up to and at 5.0 at once
    assert recorded.trajectory == sent.trajectory and len(sent.trajectory) == 11
    assert [m.msg.seq for m in msgs] == list(range(11)) and recorded.stamper.next_seq == 11
    assert recorded.recorded_only == 11 and sent.recorded_only == 0
    recorded.record_before(6.0, None, Pose2D(1.0, 2.0, 0.5))  # exclusive: 5.5 only
    assert recorded.trajectory[-1] == (5.5, 1.0, 2.0, 0.5) and recorded.next_time() == 6.0


def test_no_pose_rate_no_samples() -> None:
    poses = PoseSampler(0.0, Stamper("r1"))
    poses.start(0.0)
    poses.record_only = True
    poses.record_before(100.0, None, Pose2D(0.0, 0.0, 0.0), inclusive=True)
    assert poses.next_time() is None and poses.trajectory == []


# ------------------------------------------------------------------ names


def test_names_known() -> None:
    team, nodes = frozenset({"r1", "r2"}), frozenset({0, 1, 2})
    entry = TrustEntry(robot="r2", alpha=1.0, beta=1.0, tau=0.5, gamma=0.5, trusted=True, assisted_by=["r1"], nodes=[1])
    assert names_known(TrustAnswer(sender="authority", seq=0, t=0.0, entries=[entry]), team, nodes)
    bad = TrustEntry(robot="r2", alpha=1.0, beta=1.0, tau=0.5, gamma=0.5, trusted=True, assisted_by=["r9"])
    assert not names_known(TrustAnswer(sender="authority", seq=0, t=0.0, entries=[bad]), team, nodes)
    assert not names_known(Assignment(sender="authority", seq=0, t=0.0, owners=[(7, "r1")], version=1), team, nodes)
    assert not names_known(AssistGrant(sender="authority", seq=0, t=0.0, assisted="r3", node=1, granted=True),
                           team, nodes)
    assert names_known(ReassignTask(sender="r1", seq=0, t=0.0, node=2, from_robot="r1", to_robot="r2"), team, nodes)
    assert not names_known(ReturnAllTasks(sender="authority", seq=0, t=0.0, robot="r1", nodes=[5]), team, nodes)


def test_one_assignment_object_is_read_once_but_checked_against_each_team() -> None:
    team, nodes = frozenset({"r1", "r2"}), frozenset({0, 1, 2})
    pairs = [(0, "r1"), (1, "r2"), (2, "r2")]
    table = read_owners(pairs, team, nodes)
    assert table == {0: "r1", 1: "r2", 2: "r2"}
    assert read_owners(pairs, frozenset(team), nodes) is table  # an equal team: the same (shared) table
    assert read_owners(pairs, frozenset({"r1"}), nodes) is None  # another team: checked again, r2 unknown
    assert read_owners(pairs, team, frozenset({0, 1})) is None  # other nodes: node 2 unknown
    assert read_owners(list(pairs), team, nodes) == table  # a new message with the same pairs: read anew


def test_tables_sharing_a_dict_copy_it_before_a_move() -> None:
    source = OwnerTable({"r1": [0, 1], "r2": [2]})
    mirror = source.mirror()
    assert mirror.move(1, "r2") == "r1"
    assert source.owner(1) == "r1" and mirror.owner(1) == "r2"
    assert source.move(0, "r2") == "r1"
    assert mirror.owner(0) == "r1"
    shared = {0: "r2", 1: "r2", 2: "r1"}
    one, two = source.mirror(), source.mirror()
    assert one.adopt(shared, 5) and two.adopt(shared, 5)
    one.move(2, "r2")
    assert two.owner(2) == "r1" and shared[2] == "r1"
    assert not two.adopt({0: "r1"}, 5)  # not newer
