"""AuthorityCore driven by synthetic visit streams on the museum partition (no robots, no clock, no sleeping).

Expected values are computed here independently: trust membership with scipy.stats.beta, route lengths by
brute force over permutations of ``graph.distance``, running max refresh from the test's own visit log.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import msgspec
import numpy as np
import pytest
from scipy import stats

from trustpatrol.agents.core.local_clock import LocalClock
from trustpatrol.authority.core import AuthorityCore, AuthorityError
from trustpatrol.authority.core.records import TRUST_COLUMNS, VISIT_COLUMNS, to_csv_rows
from trustpatrol.common.model.config import LocalConfig, MonitorConfig, Scenario
from trustpatrol.common.wire.messages import (
    Ack,
    Assignment,
    Heartbeat,
    AssistClaim,
    AssistGrant,
    AssistingNeighbour,
    Pose,
    ReassignTask,
    ReturnAllTasks,
    RunStart,
    TrustAnswer,
    Observed,
    TrustObservation,
    TrustQuery,
    VisitReport,
)
from trustpatrol.common.model.museum import ROOM_GRID, museum_graph, room_nodes
from trustpatrol.common.model.partition import cyclic_partition, room_partition
from trustpatrol.common.wire.contract import Send, Stamper

GRAPH = museum_graph()
PARTITION = room_partition(GRAPH)
ROBOTS = [f"r{i}" for i in range(1, 9)]
# Per-robot room cycle (s): good robots about 50 s (the nominal 48.3 s), r3 100 s. (At 90 s the best
# helper's expected refresh, 88.3 s, would be only just below M_r3, so r3 is made a little slower.)
CYCLES = {"r1": 48.0, "r2": 49.0, "r3": 100.0, "r4": 50.0, "r5": 51.0, "r6": 52.0, "r7": 47.0, "r8": 50.0}


END_SLOW = 800.0  # r3 is slow until then (untrusted at tick 12, about 724 s: one period of grace, 11 negatives)
END = 2400.0


def scenario(strategy: str = "central", **local: object) -> Scenario:
    return Scenario(strategy=strategy, duration_s=3600.0, local=LocalConfig(**local))


def core(strategy: str = "central", **local: object) -> AuthorityCore:
    return AuthorityCore(GRAPH, PARTITION, scenario(strategy, **local))


def room_neighbour_robots(room: int) -> set[str]:
    """Rooms next to ``room`` in the museum grid (read from ROOM_GRID), as their robots."""
    cells = {r: (i, j) for i, row in enumerate(ROOM_GRID) for j, r in enumerate(row)}
    i, j = cells[room]
    return {f"r{r}" for r, (a, b) in cells.items() if abs(a - i) + abs(b - j) == 1}


def tour_length(nodes: list[int]) -> float:
    """Shortest closed tour through ``nodes`` by brute force over permutations."""
    if len(nodes) < 2:
        return 0.0
    first, rest = nodes[0], nodes[1:]
    best = math.inf
    for perm in itertools.permutations(rest):
        order = [first, *perm]
        best = min(best, sum(GRAPH.distance(order[i], order[(i + 1) % len(order)]) for i in range(len(order))))
    return best


@dataclass
class Sim:
    """Robots that visit their *current* nodes (the core's owner table) in turn, one node every cycle/4 s."""

    core: AuthorityCore
    cycles: dict[str, float]
    t: float = 0.0
    sends: list[tuple[float, Send]] = field(default_factory=list)
    visits: list[tuple[float, str, int]] = field(default_factory=list)
    ack_tasks: bool = True

    def __post_init__(self) -> None:
        self.stampers = {r: Stamper(r) for r in ROBOTS}
        self.next = {r: c / 4 for r, c in self.cycles.items()}
        self.index = {r: 0 for r in ROBOTS}

    def handle(self, actions: list, t: float) -> None:
        for a in actions:
            self.sends.append((t, a))
            if a.channel == "task" and self.ack_tasks:  # the receiver acknowledges
                ack = self.stampers[a.to].make(Ack, t=t, of_sender="authority", of_seq=a.msg.seq)
                self.core.on_message(ack, t)

    def run_until(self, end: float) -> None:
        while True:
            robot = min(self.next, key=lambda r: (self.next[r], r))
            t_visit = self.next[robot]
            deadline = self.core.next_deadline()
            if deadline is not None and deadline <= t_visit and deadline <= end:
                self.t = deadline
                self.handle(self.core.on_timer(deadline), deadline)
                continue
            if t_visit > end:
                self.t = end
                return
            nodes = self.core.nodes_of(robot)
            index = self.index[robot]
            node = nodes[index % len(nodes)]
            self.index[robot] += 1
            self.visits.append((t_visit, robot, node))
            self.next[robot] = t_visit + self.cycles[robot] / 4
            # like a robot, the report promises its next visit's time (the watermark)
            msg = self.stampers[robot].make(VisitReport, t=t_visit, node=node, index=index,
                                            watermark=self.next[robot])
            self.handle(self.core.on_message(msg, t_visit), t_visit)

    def task_sends(self, cls: type) -> list[tuple[float, Send]]:
        return [(t, a) for t, a in self.sends if a.channel == "task" and isinstance(a.msg, cls)]


def untrusted_after(negatives: int, eps: float = 0.1) -> bool:
    a, b = 1.0, 1.0 + negatives
    tau = a / (a + b)
    gamma = stats.beta.cdf(min(1.0, tau + eps), a, b) - stats.beta.cdf(max(0.0, tau - eps), a, b)
    return tau < 0.5 and gamma > 0.9


def monitor_rows(c: AuthorityCore, robot: str) -> list:
    return [row for row in c.records.monitor if row.robot == robot]


# --- the central strategy end to end -------------------------------------------------------------


@pytest.fixture(scope="module")
def central_run() -> tuple[Sim, float, float]:
    c = core("central")
    sim = Sim(c, dict(CYCLES))
    sim.run_until(END_SLOW)  # r3 slow from the start
    t_fast = sim.t
    sim.cycles["r3"] = 30.0  # r3 recovers: fast visits
    sim.run_until(END)
    return sim, t_fast, c.period


def test_patrol_period_is_expected_max_refresh_times_factor() -> None:
    c = core()
    room = tour_length(room_nodes(1))
    assert room == pytest.approx(2 * 2.5 + 2 * math.sqrt(2) * 2.5)  # 2d + 2h
    assert c.period == pytest.approx(room / 0.25 * 1.25)


def test_r3_gets_negatives_and_turns_untrusted_when_the_beta_rule_first_holds(central_run) -> None:
    sim, t_fast, _ = central_run
    c = sim.core
    first_untrusted = next(n for n in range(1, 100) if untrusted_after(n))
    assert first_untrusted == 11
    change = next(x for x in c.records.transitions if x.robot == "r3")
    assert not change.to_trusted and change.t < t_fast
    rows = [row for row in monitor_rows(c, "r3") if row.t <= change.t]
    assert all(row.observation == "negative" for row in rows)
    assert rows[0].t == pytest.approx(2 * c.period)  # the museum's grace of 1: the first P is not judged
    assert change.t == pytest.approx(rows[first_untrusted - 1].t)
    assert change.t == pytest.approx(12 * c.period)
    assert [row.trusted for row in rows[:first_untrusted]] == [True] * (first_untrusted - 1) + [False]
    for robot in ROBOTS:  # nobody else is ever judged badly or condemned
        if robot != "r3":
            assert all(row.observation != "negative" for row in monitor_rows(c, robot))
    assert {x.robot for x in c.records.transitions} == {"r3"}


def test_exactly_one_reassignment_to_the_best_neighbour(central_run) -> None:
    sim, t_fast, _ = central_run
    c = sim.core
    reassign = sim.task_sends(ReassignTask)
    assert len(reassign) == 2
    (t1, a1), (t2, a2) = reassign
    assert a1.msg == a2.msg and t1 == t2
    msg = a1.msg
    assert {a1.to, a2.to} == {"r3", msg.to_robot}
    assert msg.from_robot == "r3" and msg.reason == "untrusted"
    assert room_neighbour_robots(3) == {"r1", "r2", "r5"}
    assert msg.to_robot in {"r1", "r2", "r5"}
    change = next(x for x in c.records.transitions if x.robot == "r3")
    assert t1 == change.t
    # Brute force of the criterion at the decision time, from the test's own visit log.
    m = _running_max_before(sim, "r3", t1)
    mine = room_nodes(3)
    speed = min(0.25, tour_length(mine) / m)
    best = min(
        max(tour_length(sorted(room_nodes(int(g[1:])) + [v])) / 0.25, tour_length([n for n in mine if n != v]) / speed)
        for g in ("r1", "r2", "r5")
        for v in mine
    )
    chosen_g = tour_length(sorted(room_nodes(int(msg.to_robot[1:])) + [msg.node])) / 0.25
    chosen_r = tour_length([n for n in mine if n != msg.node]) / speed
    assert max(chosen_g, chosen_r) == pytest.approx(best)
    assert chosen_g < m
    assert (msg.to_robot, msg.node) == ("r2", 10)  # room 3's C, the doorway to room 2 (museum.py)


def _running_max_before(sim: Sim, robot: str, now: float) -> float:
    """M_k^r at ``now`` over r's original room (before its node moved)."""
    last: dict[int, float] = {}
    samples = []
    for t, r, node in sim.visits:
        if t > now:
            break
        if r == robot:
            samples.append(t - last.get(node, 0.0))
        last[node] = t
    return max(samples[-8:] + [now - last.get(v, 0.0) for v in room_nodes(int(robot[1:]))])


def test_helper_is_an_assistor_and_never_penalised(central_run) -> None:
    sim, t_fast, _ = central_run
    c = sim.core
    moved = c.records.reassignments[0]
    returned = next(x for x in c.records.reassignments if x.reason == "returned")
    assert (moved.to_robot, returned.from_robot) == ("r2", "r2")
    rows = [row for row in monitor_rows(c, "r2") if moved.t < row.t]
    assert rows and all(row.observation != "negative" for row in rows)
    assisting = [row for row in rows if row.t <= returned.t]
    assert any(row.excused for row in assisting)  # its longer refresh exceeded theta_M but was excused
    assert all(row.max_refresh_s > row.theta_m for row in rows if row.excused)
    # after the return its k-visit window still holds the assisting time's refresh: still excused, then not
    after = [row for row in rows if row.t > returned.t]
    assert after[0].excused and after[0].max_refresh_s > after[0].theta_m
    assert not after[-1].excused and after[-1].max_refresh_s < after[-1].theta_m


def test_r3_recovers_and_all_tasks_return(central_run) -> None:
    sim, t_fast, _ = central_run
    c = sim.core
    back = [x for x in c.records.transitions if x.robot == "r3" and x.to_trusted]
    assert len(back) == 1
    rows = monitor_rows(c, "r3")
    pos = sum(r.observation == "positive" for r in rows if r.t <= back[0].t)
    neg = sum(r.observation == "negative" for r in rows if r.t <= back[0].t)
    # trusted again exactly when tau = (1 + pos) / (2 + pos + neg) first reaches recover_tau 0.5
    assert (1 + pos) / (2 + pos + neg) >= 0.5
    last = rows[[r.t for r in rows].index(back[0].t)]
    assert last.observation == "positive" and (pos) / (1 + pos + neg) < 0.5
    returns = sim.task_sends(ReturnAllTasks)
    assert len(returns) == 2 and returns[0][0] == back[0].t
    assert {a.to for _, a in returns} == {"r3", "r2"}
    assert returns[0][1].msg.robot == "r3" and returns[0][1].msg.nodes == room_nodes(3)
    assert c.nodes_of("r3") == room_nodes(3) and c.nodes_of("r2") == room_nodes(2)
    assert c.ledger.assisted_by("r3") == frozenset()
    assert len(sim.task_sends(ReassignTask)) == 2  # no second reassignment


def test_assignment_broadcast_every_period_with_versions(central_run) -> None:
    sim, _, period = central_run
    snaps = [(t, a.msg) for t, a in sim.sends if a.channel == "assignment"]
    assert len(snaps) == int(END // period)
    versions = [m.version for _, m in snaps]
    assert versions == sorted(versions) and versions[-1] == 2  # one move out, one move back
    t_move = sim.core.records.reassignments[0].t
    after = next(m for t, m in snaps if t >= t_move)
    assert (10, "r2") in [tuple(p) for p in after.owners]


def test_summary_fields(central_run) -> None:
    sim, _, period = central_run
    s = sim.core.summary(sim.t)
    assert s["strategy"] == "central" and s["patrol_period_s"] == pytest.approx(period)
    assert set(s["robots"]) == set(ROBOTS)
    r3 = s["robots"]["r3"]
    assert r3["poor_performer"] and r3["trusted"] and r3["nodes"] == room_nodes(3)
    assert not s["robots"]["r1"]["poor_performer"]
    assert set(r3) >= {"nodes", "max_refresh_s", "avg_refresh_s", "tau", "gamma", "trusted", "poor_performer"}
    assert s["max_refresh_s"] >= r3["max_refresh_s"] >= 100.0 * 0.99
    assert [x["reason"] for x in s["reassignments"]] == ["untrusted", "returned"]
    # the move at r3's transition, tick 12 (1 period of start-up grace, then 11 negatives)
    assert s["reassignments"][0] == {"t": pytest.approx(12 * period), "node": 10, "from": "r3", "to": "r2",
                                     "reason": "untrusted"}
    assert [(x["robot"], x["to_trusted"]) for x in s["transitions"]] == [("r3", False), ("r3", True)]
    assert s["transitions"][0]["t"] == pytest.approx(12 * period)
    counters = s["counters"]
    assert counters["rejected"] == {} and counters["duplicates"] == 0 and counters["late_visits"] == 0
    assert counters["retransmissions"] == 0 and counters["given_up"] == 0
    team = [row.running_max_s for row in sim.core.records.team]
    assert len(team) == int(END // period)
    assert team[3] == pytest.approx(100.0)  # r3's 100 s cycle dominates M_k^R while it is slow
    assert s["running_max_mean_s"] == pytest.approx(sum(team) / len(team))
    assert s["running_max_std_s"] == pytest.approx(float(np.std(team)))
    msgspec.json.encode(s)  # JSON-ready


def test_trust_rows_every_period(central_run) -> None:
    sim, _, period = central_run
    c = sim.core
    assert len(c.records.trust) == 8 * int(END // period)
    rows = list(to_csv_rows(c.records.trust, TRUST_COLUMNS))
    assert rows[0] == list(TRUST_COLUMNS) and len(rows[1]) == 7


def test_naive_observes_but_never_reassigns() -> None:
    c = core("naive")
    sim = Sim(c, dict(CYCLES))
    sim.run_until(END_SLOW)
    assert not c.ledger.is_trusted("r3")
    assert sim.task_sends(ReassignTask) == [] and c.records.reassignments == []
    assert c.owners() == {v: r for r, block in PARTITION.blocks.items() for v in block}
    assert c.version == 0


@pytest.mark.parametrize("grace", [0, 1, 2])
def test_no_observation_from_the_first_grace_periods_central_and_local_alike(grace: int) -> None:
    s = Scenario(strategy="central", duration_s=3600.0, monitor=MonitorConfig(startup_grace_periods=grace))
    c = AuthorityCore(GRAPH, PARTITION, s)
    sim = Sim(c, dict(CYCLES))
    sim.run_until(3.5 * c.period)
    judged = [k * c.period for k in range(grace + 1, 4)]  # grace n: ticks 1..n judge nobody
    assert sorted({row.t for row in c.records.monitor}) == pytest.approx(judged)
    assert sorted({row.t for row in c.records.trust}) == pytest.approx([c.period, 2 * c.period, 3 * c.period])
    r3 = [row.observation for row in monitor_rows(c, "r3")]
    assert r3 == ["negative"] * len(judged) and c.ledger.record("r3").n_observations == len(judged)
    clock = LocalClock(c.period, s, rank=0, team_size=8)  # a local monitor's first check: the same period
    clock.start()
    assert clock.next_check == pytest.approx((grace + 1) * c.period)


def test_local_strategy_runs_no_central_monitor() -> None:
    c = core("local")
    sim = Sim(c, dict(CYCLES))
    sim.run_until(700.0)
    assert c.records.monitor == [] and all(rec.n_observations == 0 for rec in map(c.ledger.record, ROBOTS))
    assert len(c.records.trust) == 8 * int(700.0 // c.period)


# --- message handling ----------------------------------------------------------------------------


def acks(actions: list) -> list[Ack]:
    return [a.msg for a in actions if a.channel == "ack"]


def test_duplicates_are_acked_but_counted_once() -> None:
    c = core()
    msg = Stamper("r1").make(VisitReport, t=5.0, node=0)
    first = c.on_message(msg, 5.0)
    second = c.on_message(msg, 6.0)
    assert [(a.of_sender, a.of_seq) for a in acks(first) + acks(second)] == [("r1", 0), ("r1", 0)]
    assert [a.to for a in first + second] == ["r1", "r1"]
    assert len(c.records.visits) == 1 and c.dedup.duplicates == 1
    assert c.summary(10.0)["counters"]["duplicates"] == 1


def test_unknown_sender_node_and_robot_are_rejected() -> None:
    c = core("local")
    assert c.on_message(Stamper("r99").make(VisitReport, t=1.0, node=0), 1.0) == []  # not acked
    out = c.on_message(Stamper("r1").make(VisitReport, t=1.0, node=999), 1.0)
    assert len(acks(out)) == 1  # acked: a retry could not succeed
    obs = Stamper("r2").make(TrustObservation, t=1.0, subject="r42", positive=False)
    assert len(acks(c.on_message(obs, 1.0))) == 1
    assert c.rejected == {"unknown_sender": 1, "unknown_node": 1, "unknown_robot": 1}
    assert c.records.visits == []


def test_visit_from_the_future_is_not_acked_and_accepted_later() -> None:
    c = core()
    msg = Stamper("r1").make(VisitReport, t=30.0, node=0)
    assert c.period > 30.0
    assert c.on_message(msg, 20.0) == []
    assert c.rejected["future_visit"] == 1
    assert len(acks(c.on_message(msg, 30.0))) == 1 and len(c.records.visits) == 1


def test_late_visit_is_logged_against_the_visit_before_it() -> None:
    c = core()
    s1, s2 = Stamper("r1"), Stamper("r2")
    c.on_message(s1.make(VisitReport, t=10.0, node=0), 10.0)
    c.on_message(s1.make(VisitReport, t=30.0, node=0), 30.0)
    c.on_message(s2.make(VisitReport, t=20.0, node=0), 31.0)  # crossed on the network
    c.on_message(s2.make(VisitReport, t=5.0, node=0), 32.0)
    c.on_message(s1.make(VisitReport, t=40.0, node=0), 40.0)
    assert [(v.t, v.refresh_s, v.late) for v in c.records.visits] == [
        (10.0, 10.0, False), (30.0, 20.0, False), (20.0, 10.0, True), (5.0, 5.0, True), (40.0, 10.0, False)
    ]
    assert c.tracker.last_visit(0) == 40.0 and c.counters["late_visits"] == 2
    # the tracker holds the late visits in time order: visits 5, 10, 20, 30, 40 complete 5, 5, 10, 10, 10
    assert c.tracker.node_refresh_samples(0) == [(5.0, 5.0), (10.0, 5.0), (20.0, 10.0), (30.0, 10.0), (40.0, 10.0)]
    rows = list(to_csv_rows(c.records.visits, VISIT_COLUMNS))
    assert rows[0] == ["t", "robot", "node", "refresh_s"] and rows[3] == [20.0, "r2", 0, 10.0]


def test_trust_query() -> None:
    c = core()
    c.ledger.add_assistor("r2", "r3")
    answer, actions = c.on_ask("trust", Stamper("r1").make(TrustQuery, t=3.0, subjects=["r3", "r77", "r2"]), 3.0)
    assert actions == [] and isinstance(answer, TrustAnswer) and answer.sender == "authority"
    assert [e.robot for e in answer.entries] == ["r3", "r2"]
    r3 = answer.entries[0]
    assert (r3.alpha, r3.beta, r3.tau, r3.trusted) == (1.0, 1.0, 0.5, True)
    assert r3.gamma == pytest.approx(0.2) and r3.assisted_by == ["r2"] and r3.nodes == room_nodes(3)
    assert c.rejected["unknown_robot"] == 1
    everyone, _ = c.on_ask("trust", Stamper("r1").make(TrustQuery, t=3.0), 3.0)
    assert [e.robot for e in everyone.entries] == ROBOTS
    assert c.on_ask("trust", Stamper("r1").make(AssistClaim, t=3.0, assisted="r3", node=8), 3.0) == (None, [])
    assert c.on_ask("weather", Stamper("r1").make(TrustQuery, t=3.0), 3.0) == (None, [])
    assert c.rejected["wrong_ask"] == 2


def test_assist_claims_first_come() -> None:
    c = core("local", coordination="first")
    s1, s5 = Stamper("r1"), Stamper("r5")
    g1, _ = c.on_ask("assist", s1.make(AssistClaim, t=1.0, assisted="r3", node=11), 1.0)
    g5, _ = c.on_ask("assist", s5.make(AssistClaim, t=1.0, assisted="r3", node=8), 1.0)
    again, _ = c.on_ask("assist", s1.make(AssistClaim, t=2.0, assisted="r3", node=11), 2.0)
    assert isinstance(g1, AssistGrant) and g1.granted and g1.holder == "r1"
    assert not g5.granted and g5.holder == "r1"
    assert again.granted
    assert c.ledger.assisted_by("r3") == {"r1"}


def test_assist_claims_without_coordination() -> None:
    c = core("local", coordination="none")
    claims = [Stamper(r).make(AssistClaim, t=1.0, assisted="r3", node=8) for r in ("r1", "r5")]
    grants = [c.on_ask("assist", claim, 1.0)[0] for claim in claims]
    assert all(g.granted for g in grants)
    assert c.ledger.assisted_by("r3") == {"r1", "r5"}


def test_local_observations_assistor_negatives_ignored() -> None:
    c = core("local")
    s = Stamper("r1")
    s2 = Stamper("r2")
    c.on_message(s2.make(AssistingNeighbour, t=1.0, assisted="r3", node=10), 1.0)
    assert c.ledger.assistors() == {"r2"}
    c.on_message(s.make(TrustObservation, t=2.0, subject="r2", positive=False), 2.0)
    c.on_message(s.make(TrustObservation, t=2.0, subject="r2", positive=True, weight=0.5), 2.0)
    assert (c.ledger.record("r2").alpha, c.ledger.record("r2").beta) == (1.5, 1.0)
    assert c.counters["assistor_negatives_ignored"] == 1
    for i in range(11):
        c.on_message(s.make(TrustObservation, t=3.0 + i, subject="r3", positive=False), 3.0 + i)
    assert [(x.robot, x.to_trusted, x.t) for x in c.records.transitions] == [("r3", False, 13.0)]
    assert c.records.trust[-1].robot == "r3" and not c.records.trust[-1].trusted
    assert c.ledger.record("r3").counts(observer="r1") == (0.0, 11.0)
    c.on_message(s2.make(AssistingNeighbour, t=20.0, assisted="r3", node=10, active=False), 20.0)
    assert c.ledger.assistors() == frozenset()


def test_a_check_s_observations_in_one_message_count_as_each_alone_and_once() -> None:
    c = core("local")
    one = Stamper("r1").make(TrustObservation, t=2.0, subject="r2", positive=False,
                             more=[Observed("r3", False, 0.5), Observed("r2", True, 0.25)])
    assert len(acks(c.on_message(one, 2.0))) == 1 and len(acks(c.on_message(one, 3.0))) == 1  # a copy: acked only
    assert (c.ledger.record("r2").alpha, c.ledger.record("r2").beta) == (1.25, 2.0)
    assert (c.ledger.record("r3").alpha, c.ledger.record("r3").beta) == (1.0, 1.5)
    assert c.counters["observations_received"] == 3 and [o.subject for o in one.each()] == ["r2", "r3", "r2"]



def test_a_check_s_message_weighs_its_reporters_as_its_observations_sent_alone() -> None:
    observed = [("r2", False, 1.0), ("r3", True, 0.5), ("r1", False, 0.5), ("r2", True, 0.25), ("r9", False, 1.0)]
    together, alone = core("local"), core("local")  # reporter weighting on (the default)
    for reporter in ("r1", "r4"):  # r4's reports are judged against r1's
        first, *rest = observed
        together.on_message(Stamper(reporter).make(TrustObservation, t=2.0, subject=first[0], positive=first[1],
                                                   weight=first[2], more=[Observed(*o) for o in rest]), 2.0)
        stamper = Stamper(reporter)
        for subject, positive, weight in observed:
            alone.on_message(stamper.make(TrustObservation, t=2.0, subject=subject, positive=positive,
                                          weight=weight), 2.0)
    assert together.reporters.snapshot() == alone.reporters.snapshot() != {}
    assert [(e.alpha, e.beta) for e in together.ledger.snapshots()] == [(e.alpha, e.beta) for e in
                                                                         alone.ledger.snapshots()]
    assert together.counters == alone.counters and together.counters["observations_received"] == 10


def test_observations_outside_local_are_ignored() -> None:
    c = core("central")
    out = c.on_message(Stamper("r1").make(TrustObservation, t=1.0, subject="r3", positive=False), 1.0)
    assert len(acks(out)) == 1 and c.ledger.record("r3").beta == 1.0
    assert c.counters["observations_ignored_strategy"] == 1


def test_heard_task_messages_update_the_owner_table() -> None:
    c = core("local")
    s2 = Stamper("r2")
    take = s2.make(ReassignTask, t=5.0, node=10, from_robot="r3", to_robot="r2", reason="assist")
    out = c.on_message(take, 5.0)
    assert acks(out) == []  # the receiver (r3) acknowledges, not the authority
    assert [a.msg for a in out if a.channel == "assignment"][0].version == 1
    assert c.owners()[10] == "r2" and c.tracker.owner(10) == "r2"
    assert c.on_message(take, 6.0) == [] and c.version == 1  # a retransmission heard again
    c.ledger.add_assistor("r2", "r3")
    back = s2.make(ReturnAllTasks, t=9.0, robot="r3", nodes=[10])
    out = c.on_message(back, 9.0)
    assert c.owners()[10] == "r3" and c.version == 2
    assert c.ledger.assisted_by("r3") == frozenset()  # r2 holds none of r3's nodes any more
    assert [(x.node, x.from_robot, x.to_robot, x.reason) for x in c.records.reassignments] == [
        (10, "r3", "r2", "assist"), (10, "r2", "r3", "returned")
    ]


def test_run_start_until_every_robot_acked() -> None:
    c = core()
    (send,) = c.announce("run-1", 1000.0, 60.0, now=-18.0)  # 0.3 wall s before the epoch at 60x
    assert send.channel == "control" and isinstance(send.msg, RunStart)
    assert (send.msg.t, send.msg.duration_s, send.msg.strategy) == (0.0, 3600.0, "central")
    assert c.awaiting_start() == set(ROBOTS)
    # resent every 0.2 wall s = 12 sim s at this time scale, at negative sim times too
    assert c.next_deadline() == pytest.approx(-6.0)
    assert c.on_timer(-7.0) == []
    assert [a.msg for a in c.on_timer(-6.0)] == [send.msg]
    assert c.next_deadline() == pytest.approx(6.0)
    for r in ROBOTS[:-1]:
        c.on_message(Stamper(r).make(Ack, t=0.0, of_sender="authority", of_seq=send.msg.seq), 0.0)
    assert c.awaiting_start() == {"r8"}
    assert [a.msg for a in c.on_timer(6.5)] == [send.msg]  # a late timer: the next one 12 s after it
    assert c.next_deadline() == pytest.approx(18.5)
    c.on_message(Stamper("r8").make(Ack, t=0.0, of_sender="authority", of_seq=send.msg.seq), 7.0)
    assert c.awaiting_start() == set() and c.next_deadline() == pytest.approx(c.period)
    assert all(not isinstance(a.msg, RunStart) for a in c.on_timer(c.period))
    assert c.counters["stale_acks"] == 0 and c.counters["start_resends"] == 2
    with pytest.raises(RuntimeError):
        c.announce("run-2", 0.0, 1.0)


def test_run_start_is_not_awaited_from_a_dead_robot() -> None:
    c = core()
    (send,) = c.announce("run-1", 1000.0, 1.0)  # the default: announced at sim time 0, resent every 0.2 s
    assert c.next_deadline() == pytest.approx(0.2)
    for r in ROBOTS[:-1]:
        c.on_message(Stamper(r).make(Ack, t=0.0, of_sender="authority", of_seq=send.msg.seq), 0.0)
    c.on_robot_lost("r8", 0.1)
    assert c.awaiting_start() == set()
    assert all(not isinstance(a.msg, RunStart) for a in c.on_timer(0.2))
    assert c.counters["start_resends"] == 0


def test_run_start_needs_a_positive_time_scale() -> None:
    with pytest.raises(ValueError, match="time_scale"):
        core().announce("run-1", 1000.0, 0.0)


def test_unacknowledged_tasks_are_retransmitted() -> None:
    c = core()
    sim = Sim(c, dict(CYCLES), ack_tasks=False)
    end = 12 * c.period + 31.0  # tick 1 is the start-up grace, ticks 2..12 the 11 negatives; 7 copies by +30 s
    sim.run_until(end)
    (t0, first), (_, second) = sim.task_sends(ReassignTask)[:2]
    assert t0 == pytest.approx(12 * c.period)
    again = [(t, a.to) for t, a in sim.task_sends(ReassignTask)[2:]]
    # RetryPolicy defaults: a move is resent every 2 s (its first timeout, under a third of the 10 s to its
    # effective time) until that time, then after waits of 4, 8, 16 s, to each receiver
    want = sorted((t0 + dt, to) for dt in (2.0, 4.0, 6.0, 8.0, 10.0, 14.0, 22.0) for to in ("r3", "r2"))
    assert sorted(again) == [(pytest.approx(t), to) for t, to in want]
    assert c.sender.retransmissions == 14
    c.on_message(Stamper("r3").make(Ack, t=end, of_sender="authority", of_seq=first.msg.seq), end)
    assert c.sender.outstanding_to("r3") == 0 and c.sender.outstanding_to("r2") == 1
    assert c.summary(end)["counters"]["retransmissions"] == 14


def test_own_echoes_and_unreliable_traffic_are_ignored() -> None:
    c = core()
    echo = Stamper("authority").make(ReassignTask, t=1.0, node=1, from_robot="r1", to_robot="r3")
    assert c.on_message(echo, 1.0) == []
    assert c.on_message(Stamper("r1").make(Pose, t=1.0, x=0.0, y=0.0, theta=0.0), 1.0) == []
    assert c.owners()[1] == "r1" and c.ignored["Pose"] == 1 and c.rejected == {}


def test_cyclic_partition_and_unknown_strategy_are_refused() -> None:
    with pytest.raises(AuthorityError):
        AuthorityCore(GRAPH, cyclic_partition(GRAPH, ROBOTS), scenario())
    with pytest.raises(AuthorityError):
        AuthorityCore(GRAPH, PARTITION, scenario(), strategy="telepathy")


def test_assignment_message_lists_every_node() -> None:
    c = core()
    for r in ROBOTS:  # every robot's watermark past the first period's end
        c.on_message(Stamper(r).make(Heartbeat, t=1.0, visits=0, watermark=c.period + 1.0), 1.0)
    out = c.on_timer(c.period)
    (snap,) = [a.msg for a in out if a.channel == "assignment"]
    assert isinstance(snap, Assignment) and len(snap.owners) == 32 and snap.version == 0
