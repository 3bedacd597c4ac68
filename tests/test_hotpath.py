"""The in-process hot path's shortcuts keep their slow paths' answers (issue 14): dispatch by exact type,
remembered Send checks, the deduplicator's fast path, ``earliest``."""

from __future__ import annotations

import pytest

from trustpatrol.agents.core.robot_core import RobotCore
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.museum import museum_graph
from trustpatrol.common.model.partition import room_partition
from trustpatrol.common.wire.contract import Send, earliest
from trustpatrol.common.wire.messages import Ack, Pose, TrustAnswer, TrustEntry, VisitReport
from trustpatrol.common.wire.reliable import Deduplicator

GRAPH = museum_graph()
PARTITION = room_partition(GRAPH)


def robot(strategy: str) -> RobotCore:
    return RobotCore("r1", GRAPH, PARTITION, override(load_scenario(default_scenario_path()), {"strategy": strategy}))


def test_earliest_ignores_none_and_takes_the_smaller() -> None:
    assert earliest(None, None) is None
    assert earliest(4.0, None) == 4.0
    assert earliest(None, 2.5) == 2.5
    assert earliest(3.0, 2.0) == 2.0
    assert earliest(2.0, 3.0) == 2.0


def test_a_remembered_send_check_still_rejects_other_receivers_on_the_same_channel() -> None:
    msg = Ack(sender="authority", seq=0, t=0.0, of_sender="r1", of_seq=0)
    assert Send("ack", msg, to="r1").to == "r1"
    assert Send("ack", msg, to="r1").to == "r1"  # the second one is answered from the remembered pairs
    with pytest.raises(ValueError, match="needs a receiver"):
        Send("ack", msg)
    with pytest.raises(ValueError, match="is a broadcast"):
        Send("visit", VisitReport(sender="r1", seq=1, t=0.0, node=3), to="authority")


def test_deduplicator_counts_repeats_with_gaps_and_out_of_order_seqs() -> None:
    dedup = Deduplicator()
    offered = [("r1", 0), ("r1", 2), ("r1", 2), ("r1", 1), ("r1", 0), ("r2", 5), ("r1", 3), ("r2", 5)]
    assert [dedup.first_time(s, q) for s, q in offered] == [True, True, False, True, False, True, True, False]
    assert dedup.duplicates == 3
    assert dedup.state() == {"r1": (3, []), "r2": (-1, [5])}


def test_a_trust_answer_naming_a_stranger_is_rejected_also_by_a_robot_without_a_monitor() -> None:
    core = robot("central")
    assert core.monitor is None
    stranger = TrustEntry(robot="r99", alpha=1.0, beta=1.0, tau=0.5, gamma=0.1, trusted=True)
    assert core.on_message(TrustAnswer(sender="authority", seq=0, t=0.0, entries=[stranger]), 0.0) == []
    assert core.counters["rejected"] == 1


def test_a_message_type_a_robot_has_no_handler_for_changes_nothing() -> None:
    core = robot("local")
    before = dict(core.counters)
    assert core.on_message(Pose(sender="r2", seq=0, t=0.0, x=0.0, y=0.0, theta=0.0), 0.0) == []
    assert core.counters == before
