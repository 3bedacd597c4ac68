"""Lateness telemetry (common/runtime/timing.py), the shell's measurements, and the faithful verdict.

The histogram is checked against numpy's nearest-rank percentiles on known samples; the shell is driven
over a fake bus on a fake wall clock (no sleeping: the times are set by hand); the verdict of
deploy/summary.py is fed hand-made per-process parts; the ``faithful`` column (experiments/rows.py) and
its mark in summary.md (experiments/stats.py) are checked on hand-made rows.
"""

from __future__ import annotations

import json
import math
import random
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from trustpatrol.common.model.config import Scenario
from trustpatrol.common.runtime import timing
from trustpatrol.common.runtime.core_shell import CoreShell
from trustpatrol.common.runtime.inbox import Inbox
from trustpatrol.common.runtime.message_bus import MessageBus
from trustpatrol.common.runtime.sim_clock import SimClock
from trustpatrol.common.runtime.subscriptions import SENT, Sample, Subscription, sent_attachment
from trustpatrol.common.runtime.timing import Bounds, LogHistogram, Timing, breaches
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.contract import Send
from trustpatrol.common.wire.messages import RunStart, VisitReport, encode
from trustpatrol.deploy.summary import VIRTUAL_TIME, build_summary, faithful_warning, judge_timing
from trustpatrol.experiments import stats
from trustpatrol.experiments.rows import COLUMNS, read_rows, row_from_summary, write_rows

RUN = "run1"


# ------------------------------------------------------------------------------------------- histogram

def _samples(kind: str, n: int, rng: random.Random) -> list[float]:
    if kind == "lognormal":  # scheduling delays: mostly small, a long tail
        return [rng.lognormvariate(-2.0, 1.5) for _ in range(n)]
    if kind == "uniform":
        return [rng.uniform(0.0, 10.0) for _ in range(n)]
    if kind == "tiny":  # under the floor, and zeros
        return [rng.choice((0.0, 1e-5, 5e-4)) for _ in range(n)]
    return [rng.expovariate(0.01) for _ in range(n)]  # large values, some beyond a few hundred sim s


@pytest.mark.parametrize("kind", ["lognormal", "uniform", "tiny", "exponential"])
@pytest.mark.parametrize("n", [1, 7, 100, 5000])
def test_percentiles_match_numpy_within_one_bucket(kind: str, n: int) -> None:
    values = _samples(kind, n, random.Random(f"{kind}{n}"))
    hist = LogHistogram()
    for v in values:
        hist.add(v)
    assert hist.count == n and hist.max == max(values)
    for q in (1, 50, 90, 99, 100):
        exact = float(np.percentile(values, q, method="inverted_cdf"))  # nearest rank
        got = hist.percentile(q)
        assert got is not None
        assert exact <= got <= max(exact * timing.RATIO, timing.FLOOR_S) * (1 + 1e-12), (q, exact, got)
    assert hist.percentile(100) == max(values)


@pytest.mark.parametrize("n", [1, 2, 26, 99, 100, 150, 1234])
def test_p99_leaves_out_the_top_percent_and_at_least_one_sample(n: int) -> None:
    values = _samples("lognormal", n, random.Random(n))
    hist = LogHistogram()
    for v in values:
        hist.add(v)
    ordered = sorted(values)
    exact = ordered[max(0, n - 1 - max(1, n // 100))] if n > 1 else ordered[0]
    if n >= 100:  # the usual nearest-rank p99
        assert exact == float(np.percentile(values, 99, method="inverted_cdf"))
    got = hist.p99()
    assert got is not None and exact <= got <= max(exact * timing.RATIO, timing.FLOOR_S) * (1 + 1e-12)


def test_memory_is_bounded_by_the_bucket_count_whatever_the_run_length() -> None:
    rng = random.Random(3)
    hist = LogHistogram()
    for _ in range(50_000):
        hist.add(10.0 ** rng.uniform(-5.0, 8.0))  # beyond both ends of the bucket range
    first = hist.buckets
    for _ in range(50_000):
        hist.add(10.0 ** rng.uniform(-5.0, 8.0))
    assert hist.count == 100_000
    assert first <= hist.buckets <= timing._TOP + 1  # only hit buckets are kept, never more than the table
    assert hist.buckets - first < 10  # doubling the samples adds (almost) nothing


def test_edge_values_land_in_the_bucket_whose_upper_edge_bounds_them() -> None:
    for index in (1, 2, 100, 1000, timing._TOP - 1):
        edge = timing._upper_edge(index)
        assert timing._index(edge) == index
        assert timing._index(math.nextafter(edge, math.inf)) == index + 1
    assert timing._index(-3.0) == 0 and timing._index(timing.FLOOR_S) == 0
    assert timing._index(1e12) == timing._TOP


def test_an_empty_histogram_has_no_percentiles_and_q_is_checked() -> None:
    hist = LogHistogram()
    assert hist.percentile(50) is None
    hist.add(float("nan"))
    assert hist.count == 0
    with pytest.raises(ValueError):
        hist.percentile(0)
    with pytest.raises(ValueError):
        hist.percentile(101)


# ------------------------------------------------------------------------------------------- accumulator

def test_timing_counts_lateness_lag_and_late_messages() -> None:
    t = Timing(Bounds(p99_s=1.0, max_s=5.0))
    t.timer(10.0, 10.25)
    t.timer(20.0, 19.999)  # a timer that fired a hair early counts as on time
    for stamp, now in ((5.0, 5.5), (6.0, 8.0), (7.0, 7.0)):
        t.arrival(stamp, now)
    r = t.report()
    assert r["lateness_samples"] == 2 and r["lag_samples"] == 3 and r["late_messages"] == 1
    assert r["lateness_max_s"] == 0.25 and r["lag_max_s"] == 2.0
    assert r["lateness_p50_s"] == pytest.approx(0.0, abs=timing.FLOOR_S)
    assert 0.5 <= r["lag_p50_s"] <= 0.5 * timing.RATIO
    assert 0.5 <= r["lag_p99_s"] <= 0.5 * timing.RATIO  # 3 samples: the largest (2.0) is left out
    assert (r["allowed_p99_s"], r["allowed_max_s"]) == (1.0, 5.0)
    empty = Timing().report()
    assert empty["lag_p99_s"] is None and empty["lateness_max_s"] is None and empty["lag_samples"] == 0


def test_copies_of_recent_messages_are_counted_not_measured_and_memory_stays_bounded() -> None:
    t = Timing()
    assert t.heard("r1", 0) and t.heard("r2", 0) and t.heard("r1", 1)
    assert not t.heard("r1", 0)
    for seq in range(2, 3 * timing.RECENT_KEYS):
        t.heard("r1", seq)
    assert len(t._recent) == timing.RECENT_KEYS  # only the last RECENT_KEYS are remembered
    assert t.heard("r2", 0)  # long forgotten: measured again (the conservative side)
    assert t.report()["duplicate_arrivals"] == 1


def test_bounds_follow_the_scenarios_node_move_delay() -> None:
    # task_apply_delay_s 10, timing.allowed_lateness_s 5 (local checks), timing.central_lateness_s 60 (periods)
    # central and local decide nothing on arrival (local's queries and claims are answered as of their stamps):
    # their timer lateness is telemetry; the adaptive strategy's leg alarms are not
    assert Bounds.for_scenario(Scenario.museum()) == Bounds(p99_s=1.0, max_s=5.0, lag_p99_s=60.0, timer=False)
    assert Bounds.for_scenario(Scenario.museum(strategy="local")) == Bounds.for_scenario(Scenario.museum())
    assert Bounds.for_scenario(Scenario.museum(strategy="adaptive")) == Bounds(p99_s=1.0, max_s=5.0, lag_p99_s=5.0)
    assert Bounds.for_scenario(Scenario.museum(strategy="adaptive", timing__allowed_lateness_s=0.5)).lag_p99_s == 1.0
    assert Bounds.for_scenario(Scenario.museum(timing__central_lateness_s=20.0)).lag_p99_s == 20.0
    assert Bounds.for_scenario(Scenario.museum(robots__task_apply_delay_s=30.0)).max_s == 15.0
    assert Bounds.for_scenario(Scenario.museum(robots__task_apply_delay_s=0.0)).max_s == 1.0  # never below p99


def _report(lateness_p99: float = 0.2, lateness_max: float = 0.5, lag_p99: float = 0.3,
            lag_max: float = 0.8, **extra: Any) -> dict[str, Any]:
    return {"lateness_p50_s": 0.05, "lateness_p99_s": lateness_p99, "lateness_max_s": lateness_max,
            "lateness_samples": 300, "lag_p50_s": 0.1, "lag_p99_s": lag_p99, "lag_max_s": lag_max,
            "lag_samples": 40, "late_messages": 0, "allowed_p99_s": 1.0, "allowed_max_s": 5.0, **extra}


def test_breaches_are_sorted_worst_first_and_read_as_one_line() -> None:
    assert breaches(_report()) == []
    found = breaches(_report(lateness_p99=4.2, lag_max=6.0))
    assert [(b.what, b.statistic) for b in found] == [("timer lateness", "p99"), ("delivery lag", "max")]
    assert found[0].describe() == "timer lateness p99 4.2 sim s > 1 sim s allowed"
    assert found[1].ratio == pytest.approx(1.2)


# ------------------------------------------------------------------------------------------- the shell

class FakeBus:
    """What CoreShell and MessageBus use of a Bus, in memory."""

    name = "fake"

    def __init__(self) -> None:
        self.counters: Counter[str] = Counter()
        self.sent: list[float | None] = []  # each publication's send time

    def subscribe(self, key_expr: str, *, inbox: Inbox) -> Subscription[Sample]:
        return Subscription(key_expr, self.counters, lambda _s: None, inbox=inbox)

    async def publish(self, key: str, payload: bytes, sent: float | None = None) -> None:
        self.sent.append(sent)


class TimerCore:
    """Asks for one timer at ``deadline``; records what it is given."""

    node_id = "r1"

    def __init__(self, deadline: float | None) -> None:
        self.deadline = deadline
        self.calls: list[tuple[str, float]] = []

    def on_message(self, msg: Any, now: float) -> list[Any]:
        self.calls.append((type(msg).__name__, now))
        return []

    def on_timer(self, now: float) -> list[Any]:
        self.calls.append(("timer", now))
        self.deadline = None
        return []

    def next_deadline(self) -> float | None:
        return self.deadline


class Wall:
    """A wall clock set by hand (unix seconds)."""

    def __init__(self, now: float) -> None:
        self.now = now

    def __call__(self) -> float:
        return self.now


def _sample(msg: Any, key: str) -> Sample:
    return Sample(key, encode(msg))


async def test_the_shell_measures_timer_lateness_and_delivery_lag_once_the_clock_exists() -> None:
    core = TimerCore(deadline=5.0)
    shell = CoreShell(core, MessageBus(FakeBus()), RUN, timing=Timing(Bounds(1.0, 5.0)))  # type: ignore[arg-type]
    visits = shell.listen(keys.all_from(RUN, "visit"))
    control = shell.listen(keys.control(RUN))
    visits._push(_sample(VisitReport(sender="r2", seq=0, t=0.0, node=1), keys.visit(RUN, "r2")))
    assert await shell.drain_step(1.0)  # before the run's clock: not measured
    assert shell.timing.lag.count == 0
    wall = Wall(1000.0)
    start = RunStart(sender="authority", seq=0, t=0.0, run_id=RUN, epoch_wall=1000.0 - 0.075, time_scale=100.0,
                     duration_s=100.0, strategy="central")
    control._push(_sample(start, keys.control(RUN)))
    assert await shell.drain_step(1.0)  # the RunStart that makes the clock is not measured either
    assert shell.clock is not None and shell.timing.lag.count == 0
    shell.clock = SimClock(start.epoch_wall, start.time_scale, wall=wall)  # the same clock on the hand-set wall
    shell._deadline = (None, 0.0)  # what the RunStart's call saw on the real clock (years of sim time) is gone
    assert shell.now() == pytest.approx(7.5)
    assert await shell.step()  # the deadline (5.0) has passed: the timer runs 2.5 sim s late
    assert core.calls[-1] == ("timer", pytest.approx(7.5))
    visits._push(_sample(VisitReport(sender="r2", seq=1, t=4.0, node=1), keys.visit(RUN, "r2")))
    assert await shell.drain_step(1.0)  # 3.5 sim s after its stamp: a late message
    control._push(_sample(start, keys.control(RUN)))  # a resent RunStart: a copy, not a delivery
    visits._push(_sample(VisitReport(sender="r2", seq=1, t=4.0, node=1), keys.visit(RUN, "r2")))
    assert await shell.drain_step(1.0) and await shell.drain_step(1.0)
    report = shell.counters["timing"]
    assert report["duplicate_arrivals"] == 2
    assert report["lateness_samples"] == 1 and report["lateness_max_s"] == pytest.approx(2.5)
    assert report["lag_samples"] == 1 and report["lag_max_s"] == pytest.approx(3.5)
    assert report["late_messages"] == 1


async def test_a_publication_s_lag_counts_from_its_send_time_and_the_shell_sends_its_own() -> None:
    core = TimerCore(deadline=50.0)
    bus = FakeBus()
    shell = CoreShell(core, MessageBus(bus), RUN)  # type: ignore[arg-type]
    shell.clock = SimClock(1000.0 - 0.1, 100.0, wall=Wall(1000.0))  # sim time 10
    visits = shell.listen(keys.all_from(RUN, "visit"))
    resent = VisitReport(sender="r2", seq=1, t=4.0, node=1)  # stamped 4, published at 9.5: 0.5 s on the way
    visits._push(Sample(keys.visit(RUN, "r2"), encode(resent), 9.5))
    visits._push(Sample(keys.visit(RUN, "r2"), encode(VisitReport(sender="r2", seq=2, t=7.0, node=1))))
    assert await shell.drain_step(1.0) and await shell.drain_step(1.0)
    assert shell.timing.lag.max == pytest.approx(3.0)  # the second: no send time, from its stamp
    assert shell.timing.lag.percentile(50) == pytest.approx(0.5, rel=0.02) and shell.timing.late_messages == 1
    await shell.execute([Send("visit", VisitReport(sender="r1", seq=0, t=1.0, node=1))])
    assert bus.sent == [pytest.approx(10.0)]  # the sender's sim time at the put, not the stamp


async def test_the_shell_counts_how_long_each_core_call_held_the_loop(monkeypatch: pytest.MonkeyPatch) -> None:
    core = TimerCore(deadline=5.0)
    shell = CoreShell(core, MessageBus(FakeBus()), RUN)  # type: ignore[arg-type]
    shell.clock = SimClock(1000.0 - 0.1, 100.0, wall=Wall(1000.0))  # sim time 10: the timer is due
    ticks = iter([3.0, 3.05])  # the timer call took 50 ms of wall time
    monkeypatch.setattr("trustpatrol.common.runtime.core_shell.time.perf_counter", lambda: next(ticks))
    assert await shell.step()
    report = shell.counters["timing"]
    assert report["step_max_s"] == pytest.approx(5.0) and report["step_p99_s"] == pytest.approx(5.0, rel=0.02)


async def test_a_deadline_a_core_call_leaves_already_past_is_late_only_from_the_call_s_end() -> None:
    core = TimerCore(deadline=50.0)
    wall = Wall(1000.0)
    shell = CoreShell(core, MessageBus(FakeBus()), RUN)  # type: ignore[arg-type]
    shell.clock = SimClock(1000.0 - 0.1, 100.0, wall=wall)  # sim time 10
    core.deadline = 8.0  # the call (a long search) ends at 12 with a resend due at 8
    wall.now += 0.02
    await shell._feed(VisitReport(sender="r2", seq=1, t=9.0, node=1))
    wall.now += 0.01  # the loop runs the timer at 13: 1 s after the call, not 5 s after the deadline
    assert await shell.step()
    assert shell.timing.lateness.max == pytest.approx(1.0)


def test_a_send_time_attachment_is_read_back_and_a_foreign_one_ignored() -> None:
    assert sent_attachment(SENT.pack(12.25)) == 12.25
    assert sent_attachment(None) is None and sent_attachment(b"\x00\x01") is None
    assert sent_attachment(SENT.pack(math.nan)) is None


async def test_a_step_that_only_reaches_until_is_no_timer() -> None:
    core = TimerCore(deadline=50.0)
    shell = CoreShell(core, MessageBus(FakeBus()), RUN)  # type: ignore[arg-type]
    shell.clock = SimClock(1000.0 - 0.1, 100.0, wall=Wall(1000.0))  # sim time 10
    assert not await shell.step(until=5.0)
    assert core.calls == [] and shell.timing.lateness.count == 0


# ------------------------------------------------------------------------------------------- the verdict

AUTHORITY = {"strategy": "central", "max_refresh_s": 200.0, "reassignments": [],
             "robots": {r: {"nodes": [i], "tau": 0.9, "trusted": True} for i, r in enumerate(("r1", "r2"))}}


def _parts(authority_timing: dict[str, Any] | None, **robot_timing: dict[str, Any] | None) -> tuple[dict, dict]:
    authority = {**AUTHORITY, "bus": {"published": 1, "timing": authority_timing}}
    robots = {rid: {"pid": 1, "visits": 1, "bus": {"published": 1, "timing": t}} for rid, t in robot_timing.items()}
    return authority, robots


def test_a_run_within_the_bounds_is_faithful() -> None:
    summary = build_summary(*_parts(_report(), r1=_report(), r2=_report(lag_max=1.5)),
                            {"driver": "zenoh", "time_scale": 100.0})
    assert summary["faithful"] is True
    assert summary["faithful_reason"].startswith("every process within p99 1 sim s and max 5 sim s")
    assert summary["fitting_time_scale"] == 100.0
    assert list(summary["timing"]["processes"]) == ["authority", "r1", "r2"]
    run = summary["timing"]["run"]
    assert run["lag_max_s"] == 1.5 and run["lateness_p99_s"] == 0.2  # the worst of each
    assert run["lateness_samples"] == 900 and run["lag_samples"] == 120  # summed
    assert faithful_warning(summary) is None


def test_the_worst_breach_names_the_process_and_a_scale_that_fits() -> None:
    summary = build_summary(*_parts(_report(lag_p99=2.0), r1=_report(), r2=_report(lateness_p99=4.2)),
                            {"driver": "zenoh", "time_scale": 100.0})
    assert summary["faithful"] is False
    assert summary["faithful_reason"] == ("r2: timer lateness p99 4.2 sim s > 1 sim s allowed "
                                          "(2 of 3 processes out of bounds)")
    assert summary["fitting_time_scale"] == 23.0  # 100 x 1 / 4.2 = 23.8, rounded down
    assert faithful_warning(summary) == (
        "run not faithful to its time scale: r2: timer lateness p99 4.2 sim s > 1 sim s allowed "
        "(2 of 3 processes out of bounds); a time scale of 23x would have fitted (this run: 100x)")


def test_a_max_breach_is_judged_against_the_processes_own_bound() -> None:
    verdict = judge_timing({"r1": _report(lag_max=6.0), "r2": _report(lag_max=6.0, allowed_max_s=10.0)},
                           time_scale=450.0)
    assert verdict["faithful"] is False and verdict["faithful_reason"].startswith("r1: delivery lag max 6 sim s")
    assert verdict["fitting_time_scale"] == 370.0  # 450 x 5 / 6 = 375, two significant digits: 370


def test_event_time_counts_judge_a_run_and_replace_the_lag_maximum() -> None:
    # with event-time counts, a retransmitted message's lag (its maximum) is no breach, its p99 is judged
    # against the allowed lateness, and late data or a late move is a breach of its own
    ok = _report(lag_p99=3.0, lag_max=25.0, allowed_lag_p99_s=5.0, late_data=0, late_moves=0)
    assert breaches(ok) == []
    assert [(b.what, b.statistic) for b in breaches({**ok, "lag_p99_s": 6.0})] == [("delivery lag", "p99")]
    (late,) = breaches({**ok, "late_moves": 2})
    assert late.describe() == "late moves (node moves after their effective time): 2"
    verdict = judge_timing({"authority": {**ok, "late_data": 3}, "r1": ok}, time_scale=100.0)
    assert verdict["faithful"] is False and verdict["faithful_reason"].startswith("authority: late data")
    assert verdict["timing"]["run"]["late_data"] == 3 and verdict["fitting_time_scale"] == 50.0


def test_a_late_move_proposes_the_scale_its_lateness_fitted() -> None:
    # a move with 10 sim s to take effect that came 2.5 s after that had 1.25 times the lag it had room for
    ok = _report(lag_p99=3.0, lag_max=25.0, allowed_lag_p99_s=5.0, late_data=0, late_moves=0)
    late = {**ok, "late_moves": 1, "late_moves_max_s": 2.5, "move_apply_delay_s": 10.0}
    (breach,) = breaches(late)
    assert breach.ratio == pytest.approx(1.25)
    verdict = judge_timing({"authority": ok, "r1": late}, time_scale=800.0)
    assert verdict["faithful"] is False and verdict["fitting_time_scale"] == 640.0
    # a faithful run's slowest move says how much faster it could have gone: 60 % of its room at 400x: 660x
    roomy = {**ok, "move_room_used": 0.6, "move_apply_delay_s": 10.0}
    verdict = judge_timing({"authority": ok, "r1": roomy, "r2": {**roomy, "move_room_used": 0.2}}, time_scale=400.0)
    assert verdict["faithful"] is True and verdict["headroom_time_scale"] == 660.0
    assert judge_timing({"r1": ok}, time_scale=400.0)["headroom_time_scale"] is None  # no move: no estimate
    # without the lateness reported, a count still halves the scale
    assert judge_timing({"r1": {**ok, "late_moves": 1}}, time_scale=800.0)["fitting_time_scale"] == 400.0


def test_timer_lateness_and_lag_are_telemetry_where_no_decision_waits_on_arrival() -> None:
    slow = _report(lateness_p99=3.0, lateness_max=9.0, lag_p99=80.0, late_data=0, late_moves=0)
    assert sorted(b.what for b in breaches(slow)) == ["delivery lag", "timer lateness", "timer lateness"]
    assert breaches({**slow, "arrival_judged": False}) == []
    assert [b.what for b in breaches({**slow, "arrival_judged": False, "late_moves": 1})] == [
        "late moves (node moves after their effective time)"]
    # without event-time counts (an older report) the flag changes nothing
    assert len(breaches(_report(lateness_p99=3.0, arrival_judged=False))) == 1


def test_the_summary_adds_the_cores_event_time_counts_to_their_reports() -> None:
    authority, robots = _parts(_report(lag_max=25.0), r1=_report(lag_max=25.0))
    authority["counters"] = {"windows_closed_by_watermark": 28, "windows_closed_by_lateness": 1,
                             "visits_after_close": 0}
    robots["r1"]["counters"] = {"late_moves": 0}
    summary = build_summary(authority, robots, {"driver": "zenoh", "time_scale": 100.0})
    assert summary["faithful"] is True, summary["faithful_reason"]
    assert summary["faithful_reason"].endswith("no late data, no late move")
    run = summary["timing"]["run"]
    assert (run["windows_by_watermark"], run["windows_by_lateness"], run["late_data"], run["late_moves"]) == (
        28, 1, 0, 0)
    robots["r1"]["counters"] = {"late_moves": 1}
    assert build_summary(authority, robots, {"driver": "zenoh", "time_scale": 100.0})["faithful"] is False


def test_in_process_runs_are_faithful_by_construction() -> None:
    summary = build_summary(*_parts(None, r1=None), {"driver": "inprocess", "time_scale": None})
    assert (summary["faithful"], summary["faithful_reason"]) == (True, VIRTUAL_TIME)
    assert summary["timing"] == {"processes": {}, "run": None} and summary["fitting_time_scale"] is None


def test_a_run_without_telemetry_is_not_judged() -> None:
    summary = build_summary(*_parts(None, r1=None), {"driver": "external"})
    assert summary["faithful"] is None and "no timing telemetry" in summary["faithful_reason"]
    assert faithful_warning(summary) is None
    verdict = judge_timing({"r1": _report(lateness_max=9.0)}, time_scale=None)
    assert verdict["faithful"] is False and verdict["fitting_time_scale"] is None


# ------------------------------------------------------------------------------------------- experiments

def _row(trial: int, faithful: bool | None) -> dict[str, Any]:
    r = {c: None for c in COLUMNS}
    r.update(strategy="central", noise=False, trial=trial, seed=trial, driver="zenoh", running_max_mean_s=180.0,
             running_max_std_s=1.0, max_refresh_s=230.0, poor_untrusted_s=600.0, reassignments=1, returns=0,
             false_untrusted=0, wall_s=20.0, faithful=faithful, folder=f"central/trial{trial}", error="")
    return r


def test_results_csv_keeps_the_faithful_column(tmp_path: Path) -> None:
    rows = [_row(1, True), _row(2, False), _row(3, None)]
    write_rows(tmp_path / "results.csv", rows)
    assert "faithful" in (tmp_path / "results.csv").read_text().splitlines()[0].split(",")
    assert [r["faithful"] for r in read_rows(tmp_path / "results.csv")] == [True, False, None]
    assert row_from_summary({"strategy": "central", "faithful": False}, noise=False, trial=1)["faithful"] is False


def test_summary_md_marks_unfaithful_runs() -> None:
    md = stats.render_summary([_row(1, True), _row(2, False)])
    assert "| wall (s) | not faithful |" in md and "| central | no | 2 | 180.0 ± 0.0 |" in md
    assert md.split("| central | no | 2 |")[1].splitlines()[0].endswith("| 1 |")
    assert "Not faithful to the time scale (1 run(s)" in md and "`central/trial2/summary.json`" in md
    clean = stats.render_summary([_row(1, True), _row(2, None)])
    assert "| central | no | 2 |" in clean and "Not faithful" not in clean and "not faithful |" not in clean


# ------------------------------------------------------------------------------------------- the command line

def test_strict_run_exits_3_after_one_warning_line_when_the_run_was_not_faithful(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    from trustpatrol import cli
    from trustpatrol.deploy import launcher

    unfaithful = build_summary(*_parts(_report(lag_p99=2.0), r1=_report(), r2=_report()),
                               {"driver": "zenoh", "time_scale": 100.0, "duration_s": 60.0})
    calls: list[dict[str, Any]] = []

    def fake_run(scenario: Scenario, out: Path, **options: Any) -> dict[str, Any]:
        calls.append(options)
        return unfaithful

    monkeypatch.setattr(launcher, "execute_run", fake_run)
    from trustpatrol.deploy import forked
    monkeypatch.setattr(forked, "prestart", lambda *a, **k: None)  # the launcher is faked: no warm parent either
    args = ["run", "--robots", "2", "--poor", "", "--duration", "60", "--quiet"]
    assert cli.main([*args, "--out", str(tmp_path / "a")]) == 0  # without --strict: a warning only
    assert cli.main([*args, "--out", str(tmp_path / "b"), "--strict"]) == cli.EXIT_UNFAITHFUL == 3
    assert all(c["warn"] is False for c in calls)  # the command prints the warning, the launcher does not
    warnings = [line for line in capsys.readouterr().err.splitlines() if "not faithful" in line]
    assert warnings == [f"trustpatrol: warning: {faithful_warning(unfaithful)}"] * 2


def test_strict_in_process_run_is_faithful_and_exits_0(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from trustpatrol import cli

    out = tmp_path / "run"
    code = cli.main(["run", "--driver", "inprocess", "--duration", "120", "--quiet", "--strict", "--out", str(out)])
    assert code == 0 and "not faithful" not in capsys.readouterr().err
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["faithful"], summary["faithful_reason"]) == (True, VIRTUAL_TIME)
