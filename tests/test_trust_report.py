"""The authority's period TrustReport (channel trust_report) carries what the dashboard shows live."""

from __future__ import annotations

from collections import Counter

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.wire.messages import TrustReport, decode, encode
from trustpatrol.deploy.inprocess import InProcessRun


@pytest.mark.pure_python
def test_reports_every_period_with_every_robot_and_the_new_changes_once() -> None:
    run = InProcessRun(override(load_scenario(default_scenario_path()), {"strategy": "central", "duration_s": 900.0}),
                        seq_only_reports=False)  # built, as the Zenoh authority does
    reports: list[TrustReport] = []
    on_timer = run.authority.on_timer

    def spy(now: float):
        actions = on_timer(now)
        reports.extend(a.msg for a in actions if getattr(a, "channel", None) == "trust_report")
        return actions

    run.authority.on_timer = spy
    run.run()
    ticks = [row[0] for row in run.authority.records.csv_tables()["team.csv"][1:]]
    assert [r.t for r in reports] == ticks  # one report per period tick
    assert all(sorted(e.robot for e in r.entries) == sorted(f"r{i}" for i in range(1, 9)) for r in reports)
    transitions = [x for r in reports for x in r.transitions]
    moves = [x for r in reports for x in r.reassignments]
    recorded = run.authority.records
    assert [(x.t, x.robot, x.to_trusted) for x in transitions] == [
        (x.t, x.robot, x.to_trusted) for x in recorded.transitions]  # each change reported exactly once
    assert [(x.node, x.from_robot, x.to_robot, x.reason) for x in moves] == [
        (x.node, x.from_robot, x.to_robot, x.reason) for x in recorded.reassignments]
    assert any(x.robot == "r3" and not x.to_trusted for x in transitions)
    last = reports[-1]
    r3 = next(e for e in last.entries if e.robot == "r3")
    assert not r3.trusted and r3.tau < 0.5
    assert last.running_max_s == recorded.team[-1].running_max_s
    assert decode(encode(last)) == last


@pytest.mark.parametrize("strategy", ["central", "adaptive"])
def test_unbuilt_trust_reports_change_nothing(strategy: str) -> None:
    scenario = override(load_scenario(default_scenario_path()), {"strategy": strategy, "duration_s": 600.0})
    built = InProcessRun(scenario, seq_only_reports=False).run()
    skipped = InProcessRun(scenario).run()
    assert built.authority.reporter.skipped == 0 and skipped.authority.reporter.skipped > 0
    assert built.authority.records.csv_tables() == skipped.authority.records.csv_tables()
    assert built.authority.stamper.next_seq == skipped.authority.stamper.next_seq  # each still takes its number
    assert dict(built.authority.counters) == dict(skipped.authority.counters)
    for rid, robot in built.robots.items():
        assert robot.visit_log == skipped.robots[rid].visit_log
    assert built.published == skipped.published
    assert built.counters == skipped.counters + Counter(published=skipped.authority.reporter.skipped)
