"""The in-process driver's shortcuts: acknowledgements applied at once, heard visits without a deadline re-read, and
collections of the run's own objects."""

from __future__ import annotations

import gc

import pytest

from trustpatrol.agents.core.local_monitor import hear_copy
from trustpatrol.agents.core.robot_core import RobotCore, hear_visit
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.faults import parse_faults
from trustpatrol.common.wire.messages import VisitReport
from trustpatrol.deploy import inprocess
from trustpatrol.deploy.inprocess import InProcessRun


def _short(strategy: str = "central") -> InProcessRun:
    return InProcessRun(override(load_scenario(default_scenario_path()), {"strategy": strategy, "duration_s": 300.0}))


def test_acks_are_applied_at_once_and_leave_nothing_outstanding() -> None:
    run = _short().run()
    visits = sum(len(r.visit_log) for r in run.robots.values())
    # every visit report and every RunStart is acknowledged, and none of those acks waited in the queue
    assert run.acks_at_once >= visits + len(run.robots)
    assert run.acks_to_authority >= len(run.robots)  # the robots' acks of the RunStart
    assert all(r.reliable.outstanding == 0 for r in run.robots.values())
    assert sum(r.reliable.retransmissions for r in run.robots.values()) == 0
    assert run.counters["delivered"] >= run.acks_at_once + visits  # acks are counted as delivered


@pytest.mark.pure_python
def test_the_run_freezes_older_objects_only_while_it_runs() -> None:
    run = _short()
    seen: list[int] = []
    on_timer = run.authority.on_timer
    run.authority.on_timer = lambda now: (seen.append(gc.get_freeze_count()), on_timer(now))[1]  # type: ignore[method-assign]
    before = gc.get_freeze_count()
    run.run()
    assert before == 0 and gc.get_freeze_count() == 0
    assert seen and min(seen) > 0  # the imports, the world and the cores were frozen during the run


def _thresholds_seen(run: InProcessRun) -> list[tuple[int, int, int]]:
    """The collector's thresholds at each of the authority's timer events of ``run``, once it has run."""
    seen: list[tuple[int, int, int]] = []
    on_timer = run.authority.on_timer
    run.authority.on_timer = lambda now: (seen.append(gc.get_threshold()), on_timer(now))[1]  # type: ignore[method-assign]
    return seen


@pytest.mark.pure_python
def test_the_run_holds_off_full_collections_and_spaces_young_ones_only_while_it_runs() -> None:
    run = _short()
    seen = _thresholds_seen(run)
    before = gc.get_threshold()
    run.run()
    assert gc.get_threshold() == before
    assert before[0] < 10_000  # the interpreter's default, 700
    assert seen and all(t == (10_000, before[1], 2**30) for t in seen)  # young collections every 10,000 allocations


@pytest.mark.pure_python
def test_a_caller_who_turned_collection_off_by_threshold_keeps_it_off() -> None:
    run = _short()
    seen = _thresholds_seen(run)
    before = gc.get_threshold()
    gc.set_threshold(0, before[1], before[2])
    try:
        run.run()
    finally:
        gc.set_threshold(*before)
    assert seen and all(t[0] == 0 for t in seen)


def test_what_a_run_keeps_leaves_it_in_the_old_generation() -> None:
    """No young collection scans the run's rows after it: they are old when it returns (a full one still would)."""
    run = _short("adaptive")
    gc.collect()
    run.run()
    young = gc.get_objects(generation=0) + gc.get_objects(generation=1)
    rows = {id(row) for row in run.authority.records._new_visits}
    assert len(rows) > 100 and not any(id(obj) in rows for obj in young)
    assert any(id(obj) in rows for obj in gc.get_objects(generation=2))


def test_a_caller_s_frozen_objects_stay_frozen() -> None:
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        _short().run()
        assert gc.get_freeze_count() > frozen // 2  # not unfrozen (a few frozen objects may be freed meanwhile)
    finally:
        gc.unfreeze()



@pytest.mark.pure_python
def test_a_heard_visit_that_returns_none_leaves_the_robot_s_deadline_as_it_was(monkeypatch: pytest.MonkeyPatch) -> None:
    fast = slow = 0

    def hear(robot, msg, now):  # type: ignore[no-untyped-def]
        nonlocal fast, slow
        before = robot.next_deadline()
        actions = hear_visit(robot, msg, now)
        if actions is None:
            fast += 1
            assert robot.next_deadline() == before
        else:
            slow += 1
        return actions

    def copy(monitor, msg, now):  # type: ignore[no-untyped-def]
        nonlocal fast
        robot = next(r for r in run.robots.values() if r.monitor is monitor)
        before = robot.next_deadline()
        if not hear_copy(monitor, msg, now):
            return False
        fast += 1
        assert robot.next_deadline() == before
        return True

    monkeypatch.setattr(inprocess, "hear_visit", hear)
    monkeypatch.setattr(inprocess, "hear_copy", copy)
    run = _short("local")
    run.run()
    heard = sum(r.monitor.counters["visits_heard"] for r in run.robots.values())  # type: ignore[union-attr]
    assert fast + slow == heard  # every heard visit went through hear_copy or hear_visit
    assert fast > heard // 2  # most take the fast path (those that let a waiting check run do not)


GENERAL = {"hear_copy": lambda monitor, msg, now: False, "hear_visit": lambda robot, msg, now: robot.on_message(msg, now),
           "take_ack": lambda robot, msg, now: robot.on_message(msg, now)}


@pytest.mark.pure_python
@pytest.mark.parametrize("shortcuts", [("hear_copy",), ("hear_copy", "hear_visit"), ("take_ack",)])
def test_the_robots_fast_paths_give_the_same_run_as_on_message(shortcuts: tuple[str, ...],
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    fast = _short("local").run()
    for shortcut in shortcuts:  # the general path instead: hear_copy's copies go to hear_visit, its to on_message
        monkeypatch.setattr(inprocess, shortcut, GENERAL[shortcut])
    slow = _short("local").run()
    assert [r.visit_log for r in fast.robots.values()] == [r.visit_log for r in slow.robots.values()]
    assert [r.counters for r in fast.robots.values()] == [r.counters for r in slow.robots.values()]
    assert [r.trajectory for r in fast.robots.values()] == [r.trajectory for r in slow.robots.values()]
    assert fast.published == slow.published  # the pose samples the fast path left to the next event included
    assert fast.authority.records.visits == slow.authority.records.visits
    assert _fingerprint(fast) == _fingerprint(slow)


def test_a_heard_visit_takes_the_full_path_while_a_check_waits_for_watermarks() -> None:
    run = _short("local")
    robot, node = run.robots["r1"], run.robots["r2"].nodes[0]
    monitor = robot.monitor
    assert monitor is not None
    visit = VisitReport(sender="r2", seq=1, t=5.0, node=node, index=0, watermark=5.0)
    assert hear_visit(robot, visit, 5.0) is None and monitor.counters["visits_heard"] == 1  # no check waits: fast
    again = VisitReport(sender="r3", seq=1, t=5.0, node=node, index=0, watermark=5.0)
    assert hear_copy(monitor, again, 5.0) and monitor.counters["visits_heard"] == 2  # the driver's one-call path
    monitor.gate.waiting = 5.0  # a check due at 5 s waits for the others' watermarks, until its lateness is over
    late = 5.0 + monitor.gate.allowed_lateness_s + 1.0
    later = VisitReport(sender="r2", seq=2, t=late, node=node, index=1, watermark=late)
    assert not hear_copy(monitor, later, late) and monitor.counters["visits_heard"] == 2  # left to hear_visit
    assert hear_visit(robot, later, late) is not None  # the driver re-reads the deadline: the check ran
    assert monitor.counters["checks"] == 1 and monitor.gate.waiting is None


@pytest.mark.pure_python
@pytest.mark.parametrize("strategy", ["central", "local", "adaptive"])
def test_the_robot_s_remembered_next_event_is_the_one_it_would_compute(strategy: str,
                                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    compared = 0

    def check(robot: RobotCore) -> None:  # what next_deadline and _run_until would take from robot._next
        nonlocal compared
        remembered = robot._next
        if remembered is not None and robot.started and not robot.stopped:
            robot._next = None  # forget it: computed afresh
            next_deadline(robot)
            assert robot._next == remembered
            compared += 1

    def checked_deadline(robot: RobotCore) -> float | None:
        check(robot)
        return next_deadline(robot)

    def checked_timer(robot: RobotCore, now: float) -> list:  # type: ignore[type-arg]
        check(robot)  # heard visits that took hear_visit's fast path came since the last deadline read
        return on_timer(robot, now)

    next_deadline, on_timer = RobotCore.next_deadline, RobotCore.on_timer
    monkeypatch.setattr(RobotCore, "next_deadline", checked_deadline)
    monkeypatch.setattr(RobotCore, "on_timer", checked_timer)
    run = _short(strategy).run()
    assert compared > 2 * sum(len(r.visit_log) for r in run.robots.values())


def _fingerprint(run: InProcessRun) -> dict[str, object]:
    """What a run decided and logged, and every counter of its cores and of the driver."""
    authority = run.authority
    return {"visit_logs": [r.visit_log for r in run.robots.values()], "robots": [r.counters for r in run.robots.values()],
            "trajectories": [r.trajectory for r in run.robots.values()], "seqs": [r.stamper.next_seq for r in run.robots.values()],
            "published": run.published, "driver": dict(run.counters), "authority": dict(authority.counters),
            "authority_seq": authority.stamper.next_seq, "visits": authority.records.visits,
            "trust": authority.records.trust, "summary": authority.summary(run.now)}


def _queued(run: InProcessRun, sender: str, msg: VisitReport, route: list[str]) -> None:
    for receiver in route:  # what _dispatch does with any other message
        run._messages.append((receiver, msg))


@pytest.mark.pure_python
@pytest.mark.parametrize("strategy,faults", [("central", []), ("local", []), ("adaptive", []),
                                             ("central", ["r2:partition@60+90", "r5:restart@200"]),
                                             ("local", ["r2:partition@60+90", "r5:restart@200"])])
def test_visits_delivered_at_once_give_the_same_run_as_queued_ones(strategy: str, faults: list[str],
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    def run() -> InProcessRun:  # the whole museum run: with faults, a delivered visit closes a waiting window
        scenario = override(load_scenario(default_scenario_path()), {"strategy": strategy})
        robots = [f"r{i}" for i in range(1, 9)]
        return InProcessRun(scenario, faults=parse_faults(faults, robots, scenario.duration_s, driver="inprocess"))

    fast = run().run()
    visits = sum(len(r.visit_log) for r in fast.robots.values())
    assert fast.visits_at_once > visits // 2  # most reports took the fast path (all of them without faults)
    monkeypatch.setattr(InProcessRun, "_visit_at_once", _queued)
    slow = run().run()
    assert slow.visits_at_once == 0
    assert _fingerprint(fast) == _fingerprint(slow)


@pytest.mark.pure_python
def test_the_authority_s_visit_shortcut_gives_the_same_run_as_on_message(monkeypatch: pytest.MonkeyPatch) -> None:
    fast = _short("adaptive").run()
    monkeypatch.setattr(inprocess, "take_visit", lambda core, msg, now: core.on_message(msg, now))
    slow = _short("adaptive").run()  # the Ack built, and applied at once through take_ack
    assert _fingerprint(fast) == _fingerprint(slow)
