"""The authority core's components on their own: run announcer, task board, summary; no strategy name compared.

Import circles and purity of ``authority/core`` are checked for the whole package by tests/test_layers.py.
"""

from __future__ import annotations

import ast
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from trustpatrol.authority.core.announcer import RESEND_WALL_S, RunAnnouncer
from trustpatrol.authority.core.records import RunRecords, SummaryState, build_summary, counter_section
from trustpatrol.authority.core.tasks import TaskBoard
from trustpatrol.common.model.museum import museum_graph
from trustpatrol.common.model.partition import room_partition
from trustpatrol.common.model.refresh import RefreshTracker
from trustpatrol.common.model.strategy import STRATEGY_NAMES
from trustpatrol.common.model.trust_ledger import TrustLedger
from trustpatrol.common.wire.contract import Stamper
from trustpatrol.common.wire.messages import Assignment, ReassignTask, ReturnAllTasks, RunStart
from trustpatrol.common.wire.reliable import Deduplicator, ReliableSender

CORE_DIR = Path(__file__).resolve().parents[1] / "authority" / "core"
GRAPH = museum_graph()
PARTITION = room_partition(GRAPH)
ROBOTS = PARTITION.robots()


# --- the run announcer ----------------------------------------------------------------------------------


def test_announcer_resends_every_interval_from_a_negative_time_until_everyone_acked() -> None:
    counters: Counter[str] = Counter()
    ann = RunAnnouncer(["r1", "r2"], Stamper("authority", first_seq=7), counters, duration_s=60.0, strategy="local")
    assert ann.next_deadline() is None and ann.due(0.0) == [] and ann.run_start is None
    send = ann.announce("run", 123.0, 100.0, now=-30.0)
    start = send.msg
    assert isinstance(start, RunStart) and start.seq == 7 and (start.run_id, start.strategy) == ("run", "local")
    step = RESEND_WALL_S * 100.0
    assert ann.next_deadline() == pytest.approx(-30.0 + step)
    assert ann.due(-30.0 + step / 2) == []
    assert [a.msg for a in ann.due(-10.0)] == [start] and ann.next_deadline() == pytest.approx(-10.0 + step)
    assert not ann.acknowledged("r1", 8)  # another message's ack
    assert ann.acknowledged("r1", 7) and ann.awaiting() == {"r2"}
    ann.forget("r2")
    assert ann.next_deadline() is None and ann.due(100.0) == []
    assert counters["start_resends"] == 1
    with pytest.raises(RuntimeError, match="already announced"):
        ann.announce("run", 0.0, 1.0, now=0.0)


# --- the task board -------------------------------------------------------------------------------------


@dataclass
class Board:
    """A task board and the shared state it writes to."""

    tracker: RefreshTracker = field(default_factory=lambda: RefreshTracker(GRAPH.nodes, 0.0))
    ledger: TrustLedger = field(default_factory=lambda: TrustLedger(ROBOTS))
    records: RunRecords = field(default_factory=RunRecords)
    sender: ReliableSender = field(default_factory=ReliableSender)
    counters: Counter = field(default_factory=Counter)

    def __post_init__(self) -> None:
        self.tasks = TaskBoard(PARTITION.blocks, team=frozenset(ROBOTS), nodes=frozenset(GRAPH.nodes),
                               tracker=self.tracker, ledger=self.ledger, records=self.records, sender=self.sender,
                               stamper=Stamper("authority"), dedup=Deduplicator(), counters=self.counters,
                               rejected=Counter())


def test_moves_keep_table_tracker_and_log_together() -> None:
    b = Board()
    tasks, records = b.tasks, b.records
    node = PARTITION.blocks["r3"][0]
    assert tasks.move(node, "r2", 5.0, "untrusted") and not tasks.move(node, "r2", 6.0, "untrusted")
    assert tasks.table.owner(node) == "r2" and b.tracker.owner(node) == "r2" and tasks.table.version == 1
    assert [(r.node, r.from_robot, r.to_robot) for r in records.reassignments] == [(node, "r3", "r2")]
    snap = tasks.assignment(7.0).msg
    assert isinstance(snap, Assignment) and snap.version == 1 and (node, "r2") in [tuple(p) for p in snap.owners]


def test_return_all_goes_to_the_robot_and_every_holder_and_releases_its_helpers() -> None:
    b = Board()
    tasks, ledger, sender = b.tasks, b.ledger, b.sender
    n1, n2 = PARTITION.blocks["r3"][:2]
    tasks.move(n1, "r2", 1.0, "untrusted")
    tasks.move(n2, "r5", 1.0, "untrusted")
    ledger.add_assistor("r2", "r3")
    ledger.add_assistor("r5", "r3")
    sends = tasks.return_all("r3", 10.0)
    assert [s.to for s in sends] == ["r3", "r2", "r5"] and all(isinstance(s.msg, ReturnAllTasks) for s in sends)
    assert sender.outstanding == 3
    assert tasks.table.nodes_of("r3") == sorted(PARTITION.blocks["r3"]) and ledger.assistors() == frozenset()
    assert tasks.excused() == {"r2", "r5"}  # their windows still reach back to the release


def test_a_heard_return_releases_only_a_sender_holding_none_of_the_nodes() -> None:
    b = Board()
    tasks, ledger = b.tasks, b.ledger
    n1, n2 = PARTITION.blocks["r3"][:2]
    tasks.move(n1, "r2", 1.0, "assist")
    tasks.move(n2, "r5", 1.0, "assist")
    ledger.add_assistor("r2", "r3")
    ledger.add_assistor("r5", "r3")
    back = Stamper("r2").make(ReassignTask, t=9.0, node=n1, from_robot="r2", to_robot="r3", reason="returned")
    out = tasks.on_heard(back, 9.0)
    assert [type(x.msg) for x in out] == [Assignment]
    assert ledger.assisted_by("r3") == {"r5"}  # r5 still holds n2
    assert tasks.on_heard(back, 9.5) == []  # a copy heard again


# --- the summary from the records and a snapshot ----------------------------------------------------


def test_summary_is_built_from_records_and_an_explicit_state() -> None:
    b = Board()
    tasks, ledger, records, sender, counters = b.tasks, b.ledger, b.records, b.sender, b.counters
    records.add_visit(3.0, "r1", 0)
    counters["late_visits"] = 2
    counters["zeta"] = 1
    section = counter_section(rejected=Counter(b=1, a=2), ignored=Counter(), counters=counters,
                              dedup=Deduplicator(), sender=sender)
    assert list(section) == ["rejected", "duplicates", "late_visits", "first_sends", "retransmissions", "given_up",
                             "outstanding", "ignored", "zeta"]
    assert section["rejected"] == {"a": 2, "b": 1} and section["late_visits"] == 2
    state = SummaryState(strategy="central", period=60.0, robots=ROBOTS, tracker=b.tracker, ledger=ledger,
                         owners=tasks.table, poor=frozenset({"r3"}), failed={"r6": 5.0}, counters=section)
    s = build_summary(records, state, 10.0)
    assert (s["strategy"], s["patrol_period_s"], s["visits"], s["assignment_version"]) == ("central", 60.0, 1, 0)
    assert s["robots"]["r3"]["poor_performer"] and s["robots"]["r6"]["failed_at"] == 5.0
    assert s["counters"] == section


# --- the policy, not strategy names -----------------------------------------------------------------


def test_no_strategy_name_is_compared_in_the_authority_core() -> None:
    """What a strategy does is asked of its policy (``policy.judge == "threshold"`` names a judge, not a strategy)."""
    names = set(STRATEGY_NAMES)
    found = []
    for path in CORE_DIR.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare):
                sides = [node.left, *node.comparators]
                literals = [c for side in sides for c in ast.walk(side) if isinstance(c, ast.Constant)]
                if any(c.value in names for c in literals) and "strateg" in ast.unparse(node).lower():
                    found.append((path.name, node.lineno, ast.unparse(node)))
            elif isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and "STRATEG" in t.id
                                                      for t in node.targets):
                found.append((path.name, node.lineno, ast.unparse(node)))
    assert found == []
