"""The central monitor's period step (Fig. 2, authority/core/central_step.py) and its ticks, on a tiny line graph.

Four robots own two nodes each of an 8-node line (1 m edges): r1 0-1, r2 2-3, r3 4-5, r4 6-7. r1 and r4
visit each node every 10 s, r2 and r3 every 40 s; r2 and r3 start with 10 negative observations, so one
more makes each untrusted (the 11th, as in tests/test_authority_core.py).
"""

from __future__ import annotations

import networkx
import pytest

from trustpatrol.authority.core.central_monitor import plan_reassignment
from trustpatrol.authority.core.central_step import central_step, judge_trusted
from trustpatrol.authority.core.threshold import ThresholdTrust
from trustpatrol.common.model.config import MonitorConfig
from trustpatrol.common.model.graph import PatrolGraph
from trustpatrol.common.model.owners import OwnerTable
from trustpatrol.common.model.partition import Partition
from trustpatrol.common.model.refresh import RefreshTracker
from trustpatrol.common.model.strategy import policy_for
from trustpatrol.common.model.trust_ledger import TrustLedger
from trustpatrol.common.model.world import World

ROBOTS = ["r1", "r2", "r3", "r4"]
BLOCKS = {"r1": (0, 1), "r2": (2, 3), "r3": (4, 5), "r4": (6, 7)}
CYCLE = {"r1": 10.0, "r2": 40.0, "r3": 40.0, "r4": 10.0}
MONITOR = MonitorConfig(rho=1.0)
END = 160.0


def line_graph(n: int) -> PatrolGraph:
    g = networkx.Graph()
    for i in range(n):
        g.add_node(i, x=float(i), y=0.0)
    for i in range(n - 1):
        g.add_edge(i, i + 1, length=1.0)
    return PatrolGraph(g)


GRAPH = line_graph(8)
WORLD = World(GRAPH, Partition("chain", BLOCKS), period=40.0)


def setup(cycle: dict[str, float] = CYCLE) -> tuple[RefreshTracker, TrustLedger, OwnerTable]:
    tracker = RefreshTracker(range(8), 0.0, window_visits=8)
    owners = OwnerTable(BLOCKS)
    for node, robot in owners.view().items():
        tracker.assign(node, robot)
    visits = sorted((t, robot, node) for robot, (a, b) in BLOCKS.items()
                    for k, t in enumerate(_times(cycle[robot] / 2)) for node in [(a, b)[k % 2]])
    for t, robot, node in visits:
        tracker.record_visit(node, robot, t)
    ledger = TrustLedger(ROBOTS)
    for robot in ("r2", "r3"):
        for _ in range(10):
            ledger.observe(robot, False)
    return tracker, ledger, owners


def _times(step: float) -> list[float]:
    return [step * i for i in range(1, int(END // step) + 1)]


def step(strategy: str, **kw):
    tracker, ledger, owners = setup()
    before = owners.as_dict()
    threshold = ThresholdTrust(ROBOTS) if strategy == "threshold" else None
    result = central_step(tracker, ledger, owners, policy_for(strategy), END, world=WORLD,
                          monitor=kw.pop("monitor", MONITOR), speed=1.0, live=kw.pop("live", ROBOTS),
                          threshold=threshold, **kw)
    assert owners.as_dict() == before and owners.version == 0  # the step decides, it never moves a node
    return result, ledger, owners, threshold


def test_lines_3_to_11_judge_every_robot_and_update_the_ledger() -> None:
    result, ledger, _, _ = step("central")
    obs = {j.robot: j.observation for j in result.report.judgements}
    assert obs["r2"] == obs["r3"] == "negative"
    assert ledger.record("r2").beta == 12.0 and not ledger.is_trusted("r2") and not ledger.is_trusted("r3")
    assert [(d.transition.robot, d.transition.to_trusted) for d in result.decisions] == [("r2", False), ("r3", False)]
    assert result.threshold is None


def test_lines_13_to_15_each_untrusted_robot_hands_a_node_to_a_trusted_neighbour() -> None:
    result, ledger, owners, _ = step("central")
    first, second = result.decisions
    assert first.reassign is not None and not first.return_all
    # T = {r1, r4}: r2's only trusted neighbour is r1, r3's is r4
    assert (first.reassign.choice.helper, second.reassign.choice.helper) == ("r1", "r4")
    assert (first.reassign.choice.node, second.reassign.choice.node) == (2, 5)
    # the second decision sees the table as the first one leaves it
    working = {**owners.as_dict(), first.reassign.choice.node: "r1"}
    again = plan_reassignment(GRAPH, working, "r3", {"r1", "r4"}, second.reassign.max_refresh_s, 1.0)
    assert again == second.reassign


def test_a_dead_robot_is_not_judged_and_no_helper() -> None:
    # r4 found dead: with it out of the reference, theta = the others' mean (rho 0)
    result, _, _, _ = step("central", live=["r1", "r2", "r3"], monitor=MonitorConfig(rho=0.0))
    assert [j.robot for j in result.report.judgements] == ["r1", "r2", "r3"]
    first, second = result.decisions
    assert first.reassign.choice.helper == "r1"
    # r3 borders r2 (untrusted) and the dead r4 (still owning 6 and 7): nobody to help it
    assert second.reassign.reason == "no trusted neighbour"


def test_strategies_that_do_not_act_only_note_the_transitions() -> None:
    for strategy in ("naive", "all-perform"):
        result, _, _, _ = step(strategy)
        assert [d.transition.robot for d in result.decisions] == ["r2", "r3"]
        assert all(d.reassign is None and not d.return_all for d in result.decisions)


def test_lines_17_18_a_robot_trusted_again_gets_its_tasks_back_before_the_next_decision() -> None:
    tracker, ledger, owners = setup({**CYCLE, "r2": 10.0})  # r2 patrols well again
    for positive in [False] + [True] * 10:  # 11 negatives in all: untrusted; 10 positives: tau 11/23, still not
        ledger.observe("r2", positive)
    assert not ledger.is_trusted("r2")
    owners.move(3, "r1")  # r1 took r2's node 3 when r2 became untrusted
    result = central_step(tracker, ledger, owners, policy_for("central"), END, world=WORLD, monitor=MONITOR,
                          speed=1.0, live=ROBOTS)
    back, down = result.decisions
    assert (back.transition.robot, back.transition.to_trusted, back.return_all, back.reassign) == ("r2", True, True, None)
    assert (down.transition.robot, down.transition.to_trusted) == ("r3", False)
    # r3's neighbour over node 3 is r2 again (returned in this period), no longer r1
    assert {c.helper for c in down.reassign.candidates} == {"r2", "r4"}
    assert owners.owner(3) == "r1"


def test_threshold_judge_decides_membership_and_the_beta_model_only_observes() -> None:
    result, ledger, _, threshold = step("threshold")
    assert result.threshold is not None and result.threshold.threshold_s == pytest.approx(25.0 + 15.0)
    # M: r1, r4 10 s and r2, r3 40 s: mean 25, sd 15, theta 40: nobody is strictly over it
    assert result.decisions == () and threshold.trusted() == frozenset(ROBOTS)
    assert not ledger.is_trusted("r2")  # the beta model observed and condemned, without effect
    assert judge_trusted(ledger, threshold) == frozenset(ROBOTS)
    assert judge_trusted(ledger, None) == frozenset({"r1", "r4"})


def test_threshold_judge_needs_its_rule() -> None:
    tracker, ledger, owners = setup()
    with pytest.raises(ValueError, match="threshold"):
        central_step(tracker, ledger, owners, policy_for("threshold"), END, world=WORLD, monitor=MONITOR,
                     speed=1.0, live=ROBOTS)


def test_a_robot_that_stays_untrusted_without_help_is_planned_for_again() -> None:
    for strategy, replans in (("central", True), ("naive", False)):
        tracker, ledger, owners = setup()
        for robot in ("r2", "r3"):  # the 11th negative before this period: untrusted already, nobody helps yet
            ledger.observe(robot, False)
        ledger.add_assistor("r4", "r3")  # except r3, which r4 already assists
        result = central_step(tracker, ledger, owners, policy_for(strategy), END, world=WORLD, monitor=MONITOR,
                              speed=1.0, live=ROBOTS)
        if not replans:
            assert result.decisions == ()
            continue
        (again,) = result.decisions
        assert again.transition is None and not again.return_all
        assert (again.reassign.robot, again.reassign.choice.helper, again.reassign.choice.node) == ("r2", "r1", 2)
