"""The in-process driver's shortcuts: acknowledgements applied at once, and collections of the run's own objects."""

from __future__ import annotations

import gc

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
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


def test_the_run_freezes_older_objects_only_while_it_runs() -> None:
    run = _short()
    seen: list[int] = []
    on_timer = run.authority.on_timer
    run.authority.on_timer = lambda now: (seen.append(gc.get_freeze_count()), on_timer(now))[1]  # type: ignore[method-assign]
    before = gc.get_freeze_count()
    run.run()
    assert before == 0 and gc.get_freeze_count() == 0
    assert seen and min(seen) > 0  # the imports, the world and the cores were frozen during the run


def test_a_caller_s_frozen_objects_stay_frozen() -> None:
    gc.freeze()
    try:
        frozen = gc.get_freeze_count()
        _short().run()
        assert gc.get_freeze_count() > frozen // 2  # not unfrozen (a few frozen objects may be freed meanwhile)
    finally:
        gc.unfreeze()
