"""A local monitor's check gate: a heard visit is held exactly as ``held_back`` holds, its watermark as Watermarks'."""

from __future__ import annotations

import itertools

import pytest

from trustpatrol.agents.core.check_gate import CheckGate
from trustpatrol.agents.core.local_clock import LocalClock
from trustpatrol.common.model.config import default_scenario_path, load_scenario
from trustpatrol.common.model.watermarks import Watermarks
from trustpatrol.common.wire.messages import Heartbeat, VisitReport

SCENARIO = load_scenario(default_scenario_path())
SOURCES = ("r2", "r3")


def gate() -> CheckGate:
    return CheckGate(SOURCES, LocalClock(100.0, SCENARIO, 0, 3), 5.0, {"visits_heard": 0})


def set_times(g: CheckGate, waiting: float | None, next_check: float | None, query_at: float | None) -> None:
    g.waiting, g.clock.next_check, g.query_at = waiting, next_check, query_at


TIMES = (None, 40.0, 60.0)


@pytest.mark.parametrize(("waiting", "next_check", "query_at"), list(itertools.product(TIMES, TIMES, TIMES)))
def test_heard_holds_what_held_back_holds(waiting: float | None, next_check: float | None,
                                          query_at: float | None) -> None:
    heard, direct = gate(), gate()
    for g in (heard, direct):
        set_times(g, waiting, next_check, query_at)
    for index, t in enumerate((30.0, 40.0, 50.0, 60.0, 70.0)):
        msg = VisitReport(sender="r2", seq=10 + 2 * index, t=t, node=index, index=index)
        assert heard.heard(msg, t) == direct.held_back("r2", index, t)
    assert heard.held.release(None) == direct.held.release(None)
    assert heard.counts == {**direct.counts, "visits_heard": 5}


def test_marks_are_the_unordered_watermarks() -> None:
    g, marks = gate(), Watermarks(SOURCES, ordered=False)
    set_times(g, None, None, None)
    heard = [VisitReport(sender="r2", seq=1, t=10.0, node=1, index=3, watermark=25.0),
             VisitReport(sender="r3", seq=2, t=12.0, node=2, index=0, watermark=0.0),
             VisitReport(sender="r2", seq=3, t=8.0, node=3, index=1, watermark=9.0),
             VisitReport(sender="r9", seq=4, t=90.0, node=4, index=0, watermark=95.0)]
    for msg in heard:
        g.heard(msg, msg.t)
        marks.visit(msg.sender, msg.index, msg.t, msg.watermark)
        assert g.marks == {s: marks.mark(s) for s in SOURCES}
    for beat in (Heartbeat(sender="r3", seq=5, t=20.0, visits=1, watermark=30.0),
                 Heartbeat(sender="r3", seq=6, t=15.0, visits=1, watermark=18.0)):
        g.heartbeat(beat)
        marks.heartbeat(beat.sender, beat.visits, max(beat.t, beat.watermark))
        assert g.marks == {s: marks.mark(s) for s in SOURCES}
    assert g.marks == {"r2": 25.0, "r3": 30.0}
    assert g.counts["visits_missed"] == 2  # r2's visits 0 and 2 (1 came after 3)
