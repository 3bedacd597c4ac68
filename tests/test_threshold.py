"""The threshold-trust baseline (reference [10]): the rule by hand, and the authority acting on it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from trustpatrol.authority.core import AuthorityCore
from trustpatrol.authority.core.threshold import ThresholdTrust, team_threshold
from trustpatrol.common.model.config import MonitorConfig, Scenario
from trustpatrol.common.wire.messages import Ack, ReassignTask, ReturnAllTasks, VisitReport
from trustpatrol.common.model.museum import museum_graph
from trustpatrol.common.model.partition import room_partition
from trustpatrol.common.wire.contract import Stamper

GOOD7 = {f"r{i}": 50.0 for i in range(1, 8)}


def test_team_threshold_by_hand() -> None:
    # 7 x 50 and 250: mean 75, deviations -25 (x7) and 175: variance (7*625 + 30625)/8 = 4375
    mean, std, theta = team_threshold([*GOOD7.values(), 250.0])
    assert mean == pytest.approx(75.0)
    assert std == pytest.approx(math.sqrt(4375.0))
    assert theta == pytest.approx(75.0 + 66.14378277661477)
    # [1, 3]: population std 1 (theta 3), sample std sqrt(2) (theta 3.414...)
    assert team_threshold([1.0, 3.0]) == pytest.approx((2.0, 1.0, 3.0))
    assert team_threshold([1.0, 3.0], ddof=1) == pytest.approx((2.0, math.sqrt(2.0), 2.0 + math.sqrt(2.0)))
    assert team_threshold([5.0]) is None
    assert team_threshold([]) is None


def test_untrusted_when_over_mean_plus_sd_and_trusted_again_when_below() -> None:
    rule = ThresholdTrust([*GOOD7, "r8"])
    report = rule.update({**GOOD7, "r8": 250.0})  # theta 141.14
    assert [(c.robot, c.to_trusted) for c in report.transitions] == [("r8", False)]
    assert report.transitions[0].threshold_s == pytest.approx(141.14378277661477)
    assert rule.trusted() == frozenset(GOOD7)
    # 7 x 50 and 100: mean 56.25, variance (7 * 6.25^2 + 43.75^2) / 8 = 273.4375 -> theta 72.79: still over
    report = rule.update({**GOOD7, "r8": 100.0})
    assert report.threshold_s == pytest.approx(56.25 + math.sqrt(273.4375))
    assert report.transitions == () and not rule.is_trusted("r8")
    # all equal: theta = 50 and M = theta keeps the state
    report = rule.update({**GOOD7, "r8": 50.0})
    assert report.threshold_s == pytest.approx(50.0) and report.transitions == () and not rule.is_trusted("r8")
    # 7 x 50 and 49: mean 49.875, variance (7 * 0.125^2 + 0.875^2) / 8 = 0.109375 -> theta 50.2057: below
    report = rule.update({**GOOD7, "r8": 49.0})
    assert report.threshold_s == pytest.approx(49.875 + math.sqrt(0.109375))
    assert [(c.robot, c.to_trusted) for c in report.transitions] == [("r8", True)]
    assert rule.trusted() == frozenset([*GOOD7, "r8"])


def test_one_noisy_period_is_enough() -> None:
    rule = ThresholdTrust([*GOOD7, "r8"])
    # r1 a little slower once: 7 values and 56: mean 50.75, std sqrt(7*0.5625 + 27.5625)/sqrt(8) = 1.984
    report = rule.update({**GOOD7, "r1": 56.0, "r8": 50.0})
    assert [(c.robot, c.to_trusted) for c in report.transitions] == [("r1", False)]


def test_excused_robot_is_not_made_untrusted_but_may_recover() -> None:
    rule = ThresholdTrust([*GOOD7, "r8"])
    report = rule.update({**GOOD7, "r8": 250.0}, excused={"r8"})
    assert report.transitions == () and rule.is_trusted("r8")
    assert report.judgements[-1].excused and report.judgements[-1].over
    rule.update({**GOOD7, "r8": 250.0})
    assert not rule.is_trusted("r8")
    report = rule.update({**GOOD7, "r1": 60.0, "r8": 40.0}, excused={"r8"})
    assert ("r8", True) in [(c.robot, c.to_trusted) for c in report.transitions]


def test_bad_ddof_is_refused() -> None:
    with pytest.raises(ValueError, match="ddof"):
        ThresholdTrust(["r1"], ddof=2)


# --- the authority under strategy "threshold" ---------------------------------------------------------

GRAPH = museum_graph()
PARTITION = room_partition(GRAPH)
ROBOTS = [f"r{i}" for i in range(1, 9)]
CYCLES = {"r1": 48.0, "r2": 49.0, "r3": 100.0, "r4": 50.0, "r5": 51.0, "r6": 52.0, "r7": 47.0, "r8": 50.0}


def drive(core: AuthorityCore, cycles: dict[str, float], end: float, state: dict) -> list:
    """Robots visit their current nodes in turn, one node every cycle/4 s; task messages are acknowledged."""
    stampers = state.setdefault("stampers", {r: Stamper(r) for r in ROBOTS})
    nxt = state.setdefault("next", {r: c / 4 for r, c in cycles.items()})
    index = state.setdefault("index", {r: 0 for r in ROBOTS})
    sends = state.setdefault("sends", [])

    def handle(actions: list, t: float) -> None:
        for a in actions:
            sends.append((t, a))
            if a.channel == "task":
                core.on_message(stampers[a.to].make(Ack, t=t, of_sender="authority", of_seq=a.msg.seq), t)

    while True:
        robot = min(nxt, key=lambda r: (nxt[r], r))
        t = nxt[robot]
        deadline = core.next_deadline()
        if deadline is not None and deadline <= t and deadline <= end:
            handle(core.on_timer(deadline), deadline)
            continue
        if t > end:
            return sends
        nodes = core.nodes_of(robot)
        node = nodes[index[robot] % len(nodes)]
        index[robot] += 1
        handle(core.on_message(stampers[robot].make(VisitReport, t=t, node=node), t), t)
        nxt[robot] = t + cycles[robot] / 4


def test_authority_acts_on_threshold_transitions_like_central() -> None:
    scenario = Scenario(strategy="threshold", duration_s=3600.0)  # the museum's grace: first judged at 2 P
    core = AuthorityCore(GRAPH, PARTITION, scenario)
    state: dict = {}
    cycles = dict(CYCLES)
    sends = drive(core, cycles, 800.0, state)
    # the first judged period: the monitor rows hold every robot's M; the threshold by numpy
    first_t = min(row.t for row in core.records.monitor)
    m = {row.robot: row.max_refresh_s for row in core.records.monitor if row.t == first_t}
    theta = np.mean(list(m.values())) + np.std(list(m.values()))
    over = sorted(r for r, v in m.items() if v > theta)
    assert over == ["r3"]
    assert core.records.transitions[0].robot == "r3" and core.records.transitions[0].t == first_t
    assert not core.records.transitions[0].to_trusted
    tasks = [(t, a.msg) for t, a in sends if isinstance(a.msg, ReassignTask)]
    assert tasks and tasks[0][1].t == first_t  # stamped at the period's end (sent when its window closed)
    helper = tasks[0][1].to_robot
    assert tasks[0][1].from_robot == "r3" and helper != "r3"
    assert core.owners()[tasks[0][1].node] == helper
    assert not core.threshold.is_trusted("r3")
    # the beta model only observes: its transitions are not in the run's transitions
    assert all(t.t == first_t or t.to_trusted for t in core.records.transitions if t.robot == "r3")
    # r3 becomes fast: its M drops below the team's mean + sd and all its nodes come back
    cycles["r3"] = 30.0
    sends = drive(core, cycles, 2400.0, state)
    returns = [(t, a.msg) for t, a in sends if isinstance(a.msg, ReturnAllTasks)]
    assert returns and returns[0][1].robot == "r3"
    assert core.nodes_of("r3") == sorted(PARTITION.blocks["r3"])
    assert core.threshold.is_trusted("r3")
    assert [(t.robot, t.to_trusted) for t in core.records.transitions][:2] == [("r3", False), ("r3", True)]


def test_threshold_replans_every_period_until_a_move_helps() -> None:
    """Grace 0: r3 is condemned at the first tick, where no move beats its M yet; the next tick's re-plan moves."""
    scenario = Scenario(strategy="threshold", duration_s=3600.0, monitor=MonitorConfig(startup_grace_periods=0))
    core = AuthorityCore(GRAPH, PARTITION, scenario)
    sends = drive(core, dict(CYCLES), 800.0, {})
    p = core.period
    assert [(x.robot, x.to_trusted, x.t) for x in core.records.transitions] == [("r3", False, pytest.approx(p))]
    # tick 1: r3 has visited 2 of its 4 nodes (one every 25 s), the other two are open since 0: M = P
    first = core.plans[0]
    assert first.max_refresh_s == pytest.approx(p) and first.reason == "no improvement"
    assert first.best is not None and first.best.expected_helper_s >= p
    # tick 2: its slowest interval so far is the 4th node's first visit, 0 -> 100 s; the re-plan helps
    tasks = [(t, a.msg) for t, a in sends if isinstance(a.msg, ReassignTask)]
    assert [m.t for _, m in tasks] == [pytest.approx(2 * p)] * 2  # to r3 and to the helper, and never again
    assert len(core.plans) == 2 and core.plans[1].max_refresh_s == pytest.approx(100.0)
    assert core.plans[1].reason == "ok" and core.counters["replans"] == 1
    (msg,) = {m for _, m in tasks}
    assert msg.from_robot == "r3" and core.owners()[msg.node] == msg.to_robot != "r3"
    assert core.ledger.assisted_by("r3") == frozenset({msg.to_robot})
