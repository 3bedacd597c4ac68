"""experiments/stats.py fed with known rows: statistics, claim verdicts and the noise and timing comparisons;
experiments/rows.py: rows from a summary and through results.csv and back.

Every expected number below is worked out by hand in the comment beside it.
"""

from __future__ import annotations

import dataclasses
import io
import math
from pathlib import Path

import pytest

from trustpatrol.common.model import strategy as strategy_table
from trustpatrol.common.model.strategy import POLICIES, STRATEGY_NAMES
from trustpatrol.experiments import stats
from trustpatrol.experiments.rows import (COLUMNS, IDLENESS_COLUMNS, grid_fields_of, read_rows, row_from_summary,
                                          write_rows)
from trustpatrol.experiments.runner import DEFAULT_STRATEGIES, Progress, plan_runs, run_seed


def row(strategy: str, trial: int, rm: float, *, poor_t: float | None = 600.0, false: int = 0, noise: bool = False,
        moves: int = 0, error: str = "") -> dict:
    r = {c: None for c in COLUMNS}
    r.update(strategy=strategy, noise=noise, trial=trial, seed=trial, driver="zenoh", running_max_mean_s=rm,
             running_max_std_s=1.0, max_refresh_s=rm + 50.0, poor_untrusted_s=poor_t, reassignments=moves,
             returns=0, false_untrusted=false, wall_s=10.0, folder=f"{strategy}/trial{trial}", error=error)
    return r


ROWS = [
    row("naive", 1, 200.0, poor_t=664.0), row("naive", 2, 220.0, poor_t=664.0),
    row("central", 1, 180.0, poor_t=600.0, moves=1), row("central", 2, 190.0, poor_t=700.0, moves=1),
    row("local", 1, 205.0, poor_t=500.0, moves=1), row("local", 2, 230.0, poor_t=None, false=1),
    row("all-perform", 1, 50.0, poor_t=None), row("all-perform", 2, 52.0, poor_t=None),
    row("threshold", 1, 200.0, poor_t=60.0, false=1), row("threshold", 2, 220.0, poor_t=60.0),
    row("central", 3, 999.0, error="LaunchError: boom"),
    row("central", 1, 210.0, noise=True, false=0), row("central", 2, 214.0, noise=True, false=1),
    row("threshold", 1, 230.0, noise=True, false=3), row("threshold", 2, 234.0, noise=True, false=5),
]


def by(groups: list, strategy: str, noise: bool = False):
    return next(g for g in groups if g.strategy == strategy and g.noise == noise)


def test_mean_and_sample_std() -> None:
    assert stats.mean_std([200.0, 220.0])[:2] == pytest.approx((210.0, math.sqrt(200.0)))  # (10^2+10^2)/(2-1)
    m, s, n = stats.mean_std([5.0, None])
    assert (m, n) == (5.0, 1) and math.isnan(s)
    assert stats.mean_std([])[2] == 0


def test_group_stats_by_hand() -> None:
    groups = stats.group_stats(ROWS)
    assert [(g.strategy, g.noise) for g in groups] == [
        ("naive", False), ("central", False), ("local", False), ("all-perform", False), ("threshold", False),
        ("central", True), ("threshold", True)]
    central = by(groups, "central")
    assert central.runs == 2  # the failed trial 3 is left out
    assert central.running_max == pytest.approx((185.0, math.sqrt(50.0)))  # 180, 190: (5^2 + 5^2) / 1
    assert central.max_refresh == pytest.approx((235.0, math.sqrt(50.0)))
    assert central.detection == pytest.approx((650.0, math.sqrt(5000.0)))  # 600, 700: (50^2 + 50^2) / 1
    assert (central.detected, central.with_poor, central.reassignments) == (2, 2, 1.0)
    local = by(groups, "local")
    assert (local.detected, local.with_poor, local.false_untrusted) == (1, 2, 1)
    assert by(groups, "all-perform").with_poor == 0
    assert by(groups, "threshold", True).false_per_run == pytest.approx(4.0)  # (3 + 5) / 2


def test_claim_verdicts_by_hand() -> None:
    claims = {c.name: c for c in stats.check_claims(ROWS)}
    below = claims["trust strategies below naive"]
    # central 185 < naive 210, but local 217.5 > 210; local lower than naive in 0 of 2 trials (205>200, 230>220)
    assert below.verdict == "fails"
    assert "lower in 2/2" in below.evidence and "lower in 0/2" in below.evidence
    assert claims["all-perform lowest"].verdict == "holds"  # 51 < 185 (next lowest central)
    assert "next lowest central" in claims["all-perform lowest"].evidence
    detected = claims["poor performer detected"]
    assert detected.verdict == "fails" and "local 1/2" in detected.evidence and "threshold 2/2" in detected.evidence
    false = claims["good robots not falsely untrusted"]
    assert false.verdict == "fails" and "local 1 in 2 runs" in false.evidence
    assert "threshold baseline: 1 in 2 runs" in false.evidence


def test_claims_that_hold_and_claims_not_checked() -> None:
    good = [r for r in ROWS if r["strategy"] in ("naive", "central", "all-perform") and not r["noise"]]
    verdicts = {c.name: c.verdict for c in stats.check_claims(good)}
    assert verdicts == {"trust strategies below naive": "holds", "all-perform lowest": "holds",
                        "poor performer detected": "holds", "good robots not falsely untrusted": "holds"}
    verdicts = {c.name: c.verdict for c in stats.check_claims([row("central", 1, 100.0)])}
    assert verdicts["trust strategies below naive"] == "not checked"
    assert verdicts["all-perform lowest"] == "not checked"


def test_noise_comparison_and_claim() -> None:
    lines = {line.strategy: line for line in stats.noise_comparison(ROWS)}
    assert lines["central"].false_clean == 0.0 and lines["central"].false_noisy == pytest.approx(0.5)  # (0+1)/2
    assert lines["threshold"].false_clean == pytest.approx(0.5) and lines["threshold"].false_noisy == 4.0
    assert math.isnan(lines["naive"].false_noisy) and lines["naive"].runs_noisy == 0
    claim = stats.noise_claim(list(lines.values()))
    assert claim.verdict == "holds" and "threshold 4.00" in claim.evidence and "central 0.50" in claim.evidence
    # a beta strategy with as many false events as the threshold: fails
    worse = ROWS + [row("local", 1, 1.0, noise=True, false=4), row("local", 2, 1.0, noise=True, false=4)]
    assert stats.noise_claim(stats.noise_comparison(worse)).verdict == "fails"
    assert stats.noise_claim(stats.noise_comparison(ROWS[:10])).verdict == "not checked"


def test_timing_noise_by_hand() -> None:
    rows = [row("central", 1, 180.0, poor_t=600.0), row("central", 2, 190.0, poor_t=700.0, moves=1)]
    twins = [row("central", 1, 178.0, poor_t=610.0), row("central", 2, 195.0, poor_t=700.0, moves=0)]
    tn = stats.timing_noise(rows, twins)
    assert tn.pairs == 2
    assert tn.running_max_abs == pytest.approx((3.5, 5.0))  # |180-178| = 2, |190-195| = 5
    assert tn.running_max_rel_max == pytest.approx(5.0 / 195.0)
    assert tn.detection_abs == pytest.approx((5.0, 10.0))  # 10 and 0
    assert tn.same_events == 1  # trial 2 differs in reassignments
    assert stats.timing_noise(rows, []) is None


def test_summary_markdown_holds_table_claims_and_noise() -> None:
    md = stats.render_summary(ROWS, meta={"trials": 2})
    assert "| central | no | 2 | 185.0 ± 7.1 |" in md
    assert "1 run(s) failed" in md
    assert "- **all-perform lowest**: holds" in md
    assert "| threshold | 0.50 (2 runs) | 4.00 (2 runs) |" in md
    assert "- **beta model more robust to noise than a threshold**: holds" in md
    assert "No in-process twins" in md


def test_rows_round_trip_through_csv(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    write_rows(path, ROWS)
    back = read_rows(path)
    assert len(back) == len(ROWS)
    assert back[5]["poor_untrusted_s"] is None and back[5]["false_untrusted"] == 1
    assert back[-1]["noise"] is True and back[-1]["running_max_mean_s"] == 234.0
    assert back[10]["error"] == "LaunchError: boom"
    assert [g.running_max for g in stats.group_stats(back)] == [g.running_max for g in stats.group_stats(ROWS)]


def test_grid_columns_come_first_and_read_back_typed(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    rows = [{**ROWS[0], "trust.eps": 0.05, "robots.poor": ["r3", "r6"], "local.coordination": "none"}]
    write_rows(path, rows, ("trust.eps", "robots.poor", "local.coordination"))
    assert path.read_text().splitlines()[1].startswith('0.05,"[""r3"", ""r6""]",none,naive,')
    assert grid_fields_of(path) == ("trust.eps", "robots.poor", "local.coordination")
    back = read_rows(path)[0]
    assert (back["trust.eps"], back["robots.poor"], back["local.coordination"]) == (0.05, ["r3", "r6"], "none")


def test_row_from_summary() -> None:
    summary = {
        "strategy": "central", "seed": 3, "driver": "zenoh", "running_max_mean_s": 170.0, "running_max_std_s": 40.0,
        "max_refresh_s": 250.0, "wall_s": 12.0,
        "robots": {"r1": {"poor_performer": False}, "r2": {"poor_performer": False}, "r3": {"poor_performer": True}},
        "transitions": [{"t": 50.0, "robot": "r2", "to_trusted": False}, {"t": 664.0, "robot": "r3", "to_trusted": False},
                        {"t": 900.0, "robot": "r3", "to_trusted": True}, {"t": 950.0, "robot": "r3", "to_trusted": False}],
        "reassignments": [{"t": 664.0, "reason": "untrusted"}, {"t": 700.0, "reason": "local"},
                          {"t": 900.0, "reason": "returned"}],
    }
    r = row_from_summary(summary, noise=False, trial=3, folder="central/trial3")
    assert (r["poor_untrusted_s"], r["false_untrusted"], r["reassignments"], r["returns"]) == (664.0, 1, 2, 1)
    assert r["worst_avg_idleness_s"] is None and r["complete_patrol_cycles"] is None  # no idleness section
    assert r["detection_periods"] is None  # no patrol period in this summary
    timed = row_from_summary({**summary, "patrol_period_s": 80.0}, noise=False, trial=3, onset_s=600.0)
    assert timed["detection_periods"] == pytest.approx(0.8)  # (664 - 600) / 80
    rows = [{**timed, "trial": 1}, {**timed, "trial": 2, "detection_periods": 1.6}]
    table = stats.render_summary(rows).split("## Gap closed")[0]
    assert "| 664.0 ± 0.0 (2/2) | 1.20 ± 0.57 |" in table  # mean 1.2, sd sqrt(2 * 0.4^2) = 0.566
    idleness = {"worst_avg": 120.0, "graph_avg": 60.0, "graph_median": 55.0, "graph_std": 9.0, "global_min": 40.0,
                "global_avg": 58.0, "global_std": 12.0, "global_max": 230.0, "complete_patrol_cycles": 14}
    r = row_from_summary({**summary, "idleness": idleness}, noise=False, trial=3)
    assert [r[c] for c in IDLENESS_COLUMNS] == [120.0, 60.0, 55.0, 9.0, 40.0, 58.0, 12.0, 230.0]
    assert r["complete_patrol_cycles"] == 14


def test_seeds_derive_from_the_experiment_seed() -> None:
    assert [run_seed(10, k) for k in (1, 2, 3)] == [10, 11, 12]
    specs = plan_runs(["naive", "central"], 2, 7, (False, True))
    assert len(specs) == 8
    assert {(s.strategy, s.trial): s.seed for s in specs if not s.noise} == {
        ("naive", 1): 7, ("central", 1): 7, ("naive", 2): 8, ("central", 2): 8}
    assert {s.folder for s in specs if s.noise} == {"naive-noise/trial1", "central-noise/trial1",
                                                    "naive-noise/trial2", "central-noise/trial2"}


def test_plan_runs_checks_the_names_against_the_policy_table() -> None:
    assert DEFAULT_STRATEGIES == STRATEGY_NAMES
    with pytest.raises(ValueError, match="'fastest' is not one of"):
        plan_runs(["central", "fastest"], 1, 1)


def test_the_strategy_sets_of_the_claims_come_from_the_policies() -> None:
    assert stats.BETA_STRATEGIES == ("naive", "central", "local", "all-perform")
    assert stats.ACTING_BETA == ("central", "local")


def test_who_has_a_poor_performer_is_the_policys_word(monkeypatch: pytest.MonkeyPatch) -> None:
    # a table in which central runs without its poor performer: its group counts no run with one
    table = {**POLICIES, "central": dataclasses.replace(POLICIES["central"], poor_active=False)}
    monkeypatch.setattr(strategy_table, "POLICIES", table)
    groups = stats.group_stats(ROWS)
    assert (by(groups, "central").with_poor, by(groups, "naive").with_poor) == (0, 2)


def test_progress_line_format() -> None:
    now = [100.0]
    bar = Progress(4, io.StringIO(), width=8, clock=lambda: now[0])
    now[0] = 130.0
    bar.step("x")
    # 1 of 4 done after 30 s: 90 s remain
    assert bar.line() == "[##......] 1/4 runs  elapsed 0:00:30  remaining ~0:01:30"
