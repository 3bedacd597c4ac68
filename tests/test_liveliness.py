"""The authority's liveliness view (authority/core/liveliness.py): dead robots, router restarts, comebacks."""

from __future__ import annotations

from trustpatrol.authority.core.authority_core import RobotBack, RobotLost
from trustpatrol.authority.core.liveliness import LOST_WINDOW_S, Liveliness

ROBOTS = ["r1", "r2", "r3"]
GRACE = 3.0


def team(*, armed: bool = True) -> Liveliness:
    """Every robot's token present at t = 0."""
    live = Liveliness(ROBOTS, grace=GRACE)
    for rid in ROBOTS:
        assert live.on_token(rid, True, 0.0) == []
    if armed:
        live.arm()
    return live


def test_tokens_are_tracked_and_others_ignored() -> None:
    live = Liveliness(ROBOTS)
    assert not live.everyone_alive() and live.alive == frozenset()
    live.on_token("r1", True, 0.0)
    live.on_token("authority", True, 0.0)
    live.on_token("r9", True, 0.0)
    assert live.alive == {"r1"}
    live.on_token("r2", True, 0.1)
    live.on_token("r3", True, 0.2)
    assert live.everyone_alive()
    assert live.next_deadline() is None  # not armed: nothing to check


def test_a_robot_whose_token_vanishes_is_lost_after_the_window() -> None:
    live = team()
    assert live.on_token("r2", False, 10.0) == []
    assert live.next_deadline() == 10.0 + LOST_WINDOW_S
    assert live.on_timer(10.0 + LOST_WINDOW_S / 2) == []  # not due yet
    assert live.on_timer(10.0 + LOST_WINDOW_S) == [RobotLost("r2")]
    assert live.next_deadline() is None
    assert live.on_timer(20.0) == []  # reported once


def test_robots_gone_in_one_window_are_reported_together_in_order() -> None:
    live = team()
    live.on_token("r3", False, 10.0)
    live.on_token("r1", False, 10.01)  # same window: no second check
    assert live.next_deadline() == 10.0 + LOST_WINDOW_S
    assert live.on_timer(10.1) == [RobotLost("r1"), RobotLost("r3")]


def test_a_token_back_within_the_window_is_no_loss() -> None:
    live = team()
    live.on_token("r1", False, 10.0)
    live.on_token("r1", True, 10.02)
    assert live.on_timer(10.1) == []
    assert live.everyone_alive()


def test_a_lost_robot_whose_token_returns_is_back_once() -> None:
    live = team()
    live.on_token("r2", False, 10.0)
    assert live.on_timer(11.0) == [RobotLost("r2")]
    assert live.on_token("r2", True, 30.0) == [RobotBack("r2")]
    assert live.on_token("r2", True, 30.5) == []  # a repeated event: nothing new


def test_every_token_gone_at_once_is_the_router_not_the_robots() -> None:
    live = team()
    for rid in ROBOTS:
        live.on_token(rid, False, 10.0)
    assert live.on_timer(10.0 + LOST_WINDOW_S) == []  # suspects only
    assert live.next_deadline() is None  # waits for the tokens to come back
    live.on_token("r1", True, 12.0)  # the link is back: the others have GRACE s
    assert live.next_deadline() == 12.0 + GRACE
    live.on_token("r3", True, 12.5)
    assert live.on_timer(12.0 + GRACE) == [RobotLost("r2")]  # r2 did not come back: it is dead
    assert live.on_token("r2", True, 20.0) == [RobotBack("r2")]


def test_router_restart_with_every_robot_back_loses_nobody() -> None:
    live = team()
    for rid in ROBOTS:
        live.on_token(rid, False, 10.0)
    live.on_timer(11.0)
    for rid in ROBOTS:
        live.on_token(rid, True, 12.0)
    assert live.on_timer(12.0 + GRACE) == []
    assert live.next_deadline() is None


def test_unarmed_tokens_report_nothing_and_disarm_silences_pending_checks() -> None:
    live = team(armed=False)
    live.on_token("r1", False, 1.0)
    assert live.next_deadline() is None and live.alive == {"r2", "r3"}
    live.on_token("r1", True, 2.0)
    live.arm()
    live.on_token("r2", False, 10.0)
    live.disarm()  # the run is over: robots leave on purpose
    assert live.on_timer(11.0) == [] and live.next_deadline() is None


def test_resume_reports_the_robots_that_died_while_the_authority_was_away() -> None:
    live = Liveliness(ROBOTS, grace=GRACE)
    live.on_token("r1", True, 0.0)  # r2 was failed before the crash, r3 died meanwhile
    assert live.resume(failed=["r2"]) == [RobotLost("r3")]
    assert live.armed
    assert live.on_token("r2", True, 5.0) == [RobotBack("r2")]  # a failed robot back
    assert live.on_token("r3", True, 6.0) == [RobotBack("r3")]


def test_checks_due_together_run_earliest_first() -> None:
    live = team()
    for rid in ROBOTS:
        live.on_token(rid, False, 10.0)
    live.on_timer(10.1)  # all suspects
    live.on_token("r1", True, 11.0)  # suspect check at 11 + GRACE
    live.on_token("r1", False, 11.5)  # window check at 11.5 + LOST_WINDOW_S
    out = live.on_timer(100.0)
    # the window check finds every token gone again (r1 too: a suspect); the suspect check then reports all
    assert out == [RobotLost("r1"), RobotLost("r2"), RobotLost("r3")]
