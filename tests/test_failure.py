"""Robot failure: the re-partition of a dead robot's nodes (against a brute force) and AuthorityCore.on_robot_lost.

The brute force enumerates every assignment of the orphaned nodes to the helpers (itertools.product) and
computes each helper's expected refresh with its own Held-Karp-free route length: the best over every
permutation of the helper's nodes of the closed tour length under ``graph.distance``.
"""

from __future__ import annotations

import itertools
import math

import pytest

from trustpatrol.authority.core import AuthorityCore
from trustpatrol.authority.core.authority_core import RobotBack, RobotLost
from trustpatrol.authority.core.failover import failover_helpers, plan_failover
from trustpatrol.common.model.config import Scenario, default_scenario_path, load_scenario, override
from trustpatrol.common.wire.keys import AUTHORITY_ID
from trustpatrol.common.wire.messages import Ack, Assignment, ReassignTask, ReturnAllTasks, VisitReport
from trustpatrol.common.model.museum import museum_graph
from trustpatrol.common.model.partition import room_partition
from trustpatrol.common.wire.contract import Send
from trustpatrol.deploy.inprocess import InProcessRun

GRAPH = museum_graph()
PARTITION = room_partition(GRAPH)
ROBOTS = [f"r{i}" for i in range(1, 9)]
OWNERS = {n: r for r, block in PARTITION.blocks.items() for n in block}


def tour_length(nodes: list[int]) -> float:
    """Shortest closed tour through ``nodes`` by brute force over permutations (first node fixed)."""
    if len(nodes) <= 1:
        return 0.0
    first, rest = nodes[0], nodes[1:]
    best = math.inf
    for perm in itertools.permutations(rest):
        order = (first, *perm)
        best = min(best, sum(GRAPH.distance(a, b) for a, b in zip(order, order[1:] + (first,))))
    return best


def brute_force(owners: dict[int, str], dead: str, helpers: list[str], speeds: dict[str, float]) -> float:
    orphaned = sorted(n for n, r in owners.items() if r == dead)
    own = {h: [n for n, r in owners.items() if r == h] for h in helpers}
    best = math.inf
    for choice in itertools.product(helpers, repeat=len(orphaned)):
        worst = 0.0
        for h in helpers:
            nodes = own[h] + [v for v, g in zip(orphaned, choice) if g == h]
            worst = max(worst, tour_length(nodes) / speeds[h])
            if worst >= best:
                break
        best = min(best, worst)
    return best


def bordering(owners: dict[int, str], dead: str) -> set[str]:
    return {owners[m] for n, r in owners.items() if r == dead for m in GRAPH.neighbors(n)} - {dead}


@pytest.mark.parametrize("dead", ["r1", "r3", "r6"])
def test_exact_repartition_matches_brute_force(dead: str) -> None:
    helpers = failover_helpers(GRAPH, OWNERS, dead, ROBOTS, ROBOTS)
    assert set(helpers) == bordering(OWNERS, dead)
    speeds = {h: 0.25 for h in helpers}
    plan = plan_failover(GRAPH, OWNERS, dead, helpers, speeds)
    assert plan.method == "exact"
    assert sorted(n for n, _ in plan.moves) == sorted(PARTITION.blocks[dead])
    assert {h for _, h in plan.moves} <= set(helpers)
    assert plan.max_expected_s == pytest.approx(brute_force(OWNERS, dead, helpers, speeds))


def test_exact_repartition_with_unequal_speeds_and_uneven_blocks() -> None:
    owners = dict(OWNERS)
    r2 = sorted(PARTITION.blocks["r2"])
    owners[r2[0]] = "r1"  # r1 (dead) also holds a node of r2's room: five orphaned nodes
    dead = "r1"
    helpers = failover_helpers(GRAPH, owners, dead, ROBOTS, ROBOTS)
    speeds = {h: 0.25 for h in helpers}
    speeds[helpers[0]] = 0.1  # a slow helper should get little or nothing
    plan = plan_failover(GRAPH, owners, dead, helpers, speeds)
    assert len(plan.moves) == 5
    assert plan.max_expected_s == pytest.approx(brute_force(owners, dead, helpers, speeds))


def test_greedy_beyond_the_limit_covers_every_node_and_is_no_better_than_exact() -> None:
    helpers = failover_helpers(GRAPH, OWNERS, "r6", ROBOTS, ROBOTS)
    speeds = {h: 0.25 for h in helpers}
    exact = plan_failover(GRAPH, OWNERS, "r6", helpers, speeds)
    greedy = plan_failover(GRAPH, OWNERS, "r6", helpers, speeds, exact_limit=0)
    assert greedy.method == "greedy"
    assert sorted(n for n, _ in greedy.moves) == sorted(PARTITION.blocks["r6"])
    assert greedy.max_expected_s >= exact.max_expected_s - 1e-9


def test_helpers_prefer_trusted_bordering_robots() -> None:
    border = sorted(bordering(OWNERS, "r1"))
    trusted = [r for r in ROBOTS if r != border[0]]
    assert failover_helpers(GRAPH, OWNERS, "r1", ROBOTS, trusted) == [r for r in border if r in trusted]
    # nobody trusted borders it: the untrusted bordering robots; nobody alive borders it: anyone alive
    assert failover_helpers(GRAPH, OWNERS, "r1", ROBOTS, []) == border
    assert failover_helpers(GRAPH, OWNERS, "r1", ["r1", "r5"], ROBOTS) == ["r5"]


# ------------------------------------------------------------------------------------ the core


def started_core(strategy: str) -> AuthorityCore:
    core = AuthorityCore(GRAPH, PARTITION, Scenario(strategy=strategy, duration_s=3600.0))
    core.announce("run", 0.0, 1.0)
    return core


@pytest.mark.parametrize("strategy", ["central", "local"])
def test_lost_robot_is_failed_and_its_nodes_reassigned(strategy: str) -> None:
    core = started_core(strategy)
    actions = core.on_robot_lost("r6", 300.0)
    sends = [a for a in actions if isinstance(a, Send)]
    reassigns = [a for a in sends if isinstance(a.msg, ReassignTask)]
    assert {a.msg.node for a in reassigns} == set(PARTITION.blocks["r6"])
    assert all(a.msg.reason == "failed" and a.msg.from_robot == "r6" and a.to == a.msg.to_robot for a in reassigns)
    assert all(a.to != "r6" for a in sends)  # nothing is sent to the dead robot
    assert isinstance(sends[-1].msg, Assignment)
    assert core.nodes_of("r6") == []
    summary = core.summary(300.0)
    assert summary["robots"]["r6"]["failed"] is True and summary["robots"]["r6"]["failed_at"] == 300.0
    assert summary["robots"]["r1"]["failed"] is False and summary["robots"]["r1"]["failed_at"] is None
    assert {x["reason"] for x in summary["reassignments"]} == {"failed"}
    # the receivers are reliable-tracked until they acknowledge
    assert core.sender.outstanding == len(reassigns)
    for a in reassigns:
        core.on_message(Ack(sender=a.to, seq=0, t=301.0, of_sender="authority", of_seq=a.msg.seq), 301.0)
    assert core.sender.outstanding == 0
    # a second report of the same loss changes nothing
    assert core.on_robot_lost("r6", 310.0) == []


@pytest.mark.parametrize("strategy", ["central", "local"])
def test_a_robot_back_from_the_dead_gets_its_nodes_back(strategy: str) -> None:
    core = started_core(strategy)
    core.on_robot_lost("r6", 300.0)
    holders = {core.owners()[v] for v in PARTITION.blocks["r6"]}
    actions = core.on_message(RobotBack("r6"), 400.0)
    returns = [a for a in actions if isinstance(a.msg, ReturnAllTasks)]
    assert {a.to for a in returns} == {"r6", *holders}
    assert all(a.msg.robot == "r6" and sorted(a.msg.nodes) == sorted(PARTITION.blocks["r6"]) for a in returns)
    assert core.nodes_of("r6") == sorted(PARTITION.blocks["r6"])
    assert all(not set(core.nodes_of(h)) & set(PARTITION.blocks["r6"]) for h in holders)
    summary = core.summary(400.0)
    assert summary["robots"]["r6"]["failed"] is False
    assert not core.ledger.assisted_by("r6")
    assert core.on_robot_back("r6", 410.0) == []  # only a failed robot can come back


def test_naive_robot_back_is_judged_again_and_nothing_moves() -> None:
    core = started_core("naive")
    core.on_robot_lost("r2", 200.0)
    core.on_robot_lost("r5", 210.0)
    assert core.active_robots() == tuple(r for r in core.robots if r not in ("r2", "r5"))
    actions = core.on_robot_back("r2", 250.0)
    assert [type(a.msg) for a in actions] == [Assignment]
    assert core.active_robots() == tuple(r for r in core.robots if r != "r5")  # in team order again


def test_messages_outstanding_to_a_dead_robot_are_cancelled() -> None:
    core = started_core("central")
    core.on_robot_lost("r6", 100.0)  # r4 and r7 now hold r6's nodes, tasks outstanding to them
    receiver = sorted({a.to_robot for a in core.records.reassignments})[0]
    before = core.sender.outstanding_to(receiver)
    assert before >= 1
    core.on_robot_lost(receiver, 120.0)
    assert core.sender.outstanding_to(receiver) == 0
    assert core.sender.cancelled == before
    assert core.summary(120.0)["counters"]["cancelled_to_failed"] == core.sender.cancelled


def test_naive_marks_the_failure_and_moves_nothing() -> None:
    core = started_core("naive")
    actions = core.on_message(RobotLost("r2"), 200.0)
    assert [type(a.msg) for a in actions] == [Assignment]
    assert core.nodes_of("r2") == sorted(PARTITION.blocks["r2"])
    assert core.summary(200.0)["robots"]["r2"]["failed"] is True


def test_loss_before_the_start_or_after_the_end_is_ignored() -> None:
    core = AuthorityCore(GRAPH, PARTITION, Scenario(strategy="central", duration_s=600.0))
    assert core.on_robot_lost("r1", 0.0) == []
    core.announce("run", 0.0, 1.0)
    assert core.on_robot_lost("r1", 600.0) == []
    assert core.failed == {}


def test_a_dead_robot_is_not_judged_and_the_periods_go_on() -> None:
    core = started_core("central")
    seq = {r: 0 for r in ROBOTS}
    for k in range(1, 6):  # every live robot visits its nodes every 40 s
        t = 40.0 * k
        for r in ROBOTS:
            if r == "r6" and t > 60.0:
                continue
            for v in core.nodes_of(r):
                core.on_message(VisitReport(sender=r, seq=seq[r], t=t, node=v), t)
                seq[r] += 1
        if t > 60.0 and "r6" not in core.failed:
            core.on_robot_lost("r6", 70.0)
        core.on_timer(t)
    judged = {row.robot for row in core.records.monitor if row.t > 70.0}
    assert "r6" not in judged and judged == set(ROBOTS) - {"r6"}


# ------------------------------------------------------------------------------------ in virtual time


class Dying:
    """A robot core that dies at ``t_kill``: from then on it is silent and the authority hears of the loss."""

    def __init__(self, core, run: InProcessRun, t_kill: float) -> None:
        self.core, self.run, self.t_kill, self.dead = core, run, t_kill, False

    def __getattr__(self, name: str):
        return getattr(self.core, name)

    def next_deadline(self):
        if self.dead:
            return None
        deadline = self.core.next_deadline()
        return self.t_kill if deadline is None else min(deadline, self.t_kill)

    def on_timer(self, now: float):
        if self.dead:
            return []
        if now >= self.t_kill:
            self.dead = True
            lost = self.run.authority.on_message(RobotLost(self.core.robot_id), now)
            self.run._dispatch(AUTHORITY_ID, lost)
            return []
        return self.core.on_timer(now)

    def on_message(self, msg, now: float):
        return [] if self.dead or now >= self.t_kill else self.core.on_message(msg, now)


@pytest.mark.parametrize("strategy", ["central", "local"])
def test_in_virtual_time_the_dead_robots_nodes_are_visited_within_two_periods(strategy: str) -> None:
    scenario = override(load_scenario(default_scenario_path()), {"strategy": strategy, "duration_s": 900.0})
    run = InProcessRun(scenario)
    t_kill = 300.0
    run.cores["r6"] = Dying(run.robots["r6"], run, t_kill)
    run.run()
    authority = run.authority
    assert authority.failed == {"r6": t_kill}
    for node in PARTITION.blocks["r6"]:
        after = [v.t for v in authority.records.visits if v.node == node and v.t > t_kill]
        assert after and after[0] - t_kill <= 2 * authority.period, (node, after[:1])
        assert all(v.robot != "r6" for v in authority.records.visits if v.node == node and v.t > t_kill)


def test_in_virtual_time_naive_leaves_the_gap_growing() -> None:
    scenario = override(load_scenario(default_scenario_path()), {"strategy": "naive", "duration_s": 900.0})
    run = InProcessRun(scenario)
    run.cores["r6"] = Dying(run.robots["r6"], run, 300.0)
    run.run()
    summary = run.authority.summary(900.0)
    last = max(v.t for v in run.authority.records.visits if v.robot == "r6")
    # the open gap of r6's nodes runs to the end of the run and is the team's max refresh
    assert summary["max_refresh_s"] >= 900.0 - last - 1e-6 and last <= 300.0
    assert summary["robots"]["r6"]["nodes"] == sorted(PARTITION.blocks["r6"])
