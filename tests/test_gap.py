"""Gap closed G / G* and the paired-seed tests against naive (and the issue-10 gap table of experiments/targets.py),
checked against values worked out by hand."""

from __future__ import annotations

import dataclasses
import math

import pytest

from trustpatrol.common.model import strategy as strategy_table
from trustpatrol.experiments import stats, targets
from trustpatrol.experiments.gap import gap_closed, paired_vs_naive
from trustpatrol.experiments.rows import COLUMNS


def row(strategy: str, seed: int, rm: float, worst: float | None = None, noise: bool = False) -> dict:
    r = {c: None for c in COLUMNS}
    r.update(strategy=strategy, noise=noise, trial=seed, seed=seed, running_max_mean_s=rm,
             worst_avg_idleness_s=worst, reassignments=0, false_untrusted=0, folder=f"{strategy}/trial{seed}",
             error="")
    return r


# seed 1: naive 200, central 180, all-perform 50, clairvoyant 100; seed 2: 210, 200, 60, 110
ROWS = [row("naive", 1, 200.0, 300.0), row("central", 1, 180.0, 290.0), row("all-perform", 1, 50.0, 100.0),
        row("clairvoyant", 1, 100.0, 200.0),
        row("naive", 2, 210.0, 320.0), row("central", 2, 200.0, 300.0), row("all-perform", 2, 60.0, 120.0),
        row("clairvoyant", 2, 110.0, 220.0)]


def test_g_and_g_star_per_seed_by_hand() -> None:
    g = gap_closed(ROWS, "central", "all-perform")
    assert g is not None and dict(g.per_seed) == pytest.approx({1: 20 / 150, 2: 10 / 150})  # (200-180)/(200-50)
    assert g.mean == pytest.approx(0.1) and g.std == pytest.approx(math.sqrt(2 * (1 / 30) ** 2))
    star = gap_closed(ROWS, "central", "clairvoyant")
    assert star is not None and dict(star.per_seed) == pytest.approx({1: 0.2, 2: 0.1})  # 20/100, 10/100
    idl = gap_closed(ROWS, "central", "all-perform", metric="worst_avg_idleness_s")
    assert idl is not None and dict(idl.per_seed) == pytest.approx({1: 10 / 200, 2: 20 / 200})  # (300-290)/(300-100)


@pytest.fixture
def with_clairvoyant(monkeypatch: pytest.MonkeyPatch) -> None:
    """A ``clairvoyant`` row in the policy table (a stand-in until the strategy exists; the real one if it does)."""
    table = strategy_table.POLICIES
    if "clairvoyant" not in table:
        stand_in = dataclasses.replace(table["central"], name="clairvoyant")
        monkeypatch.setattr(strategy_table, "POLICIES", {**table, "clairvoyant": stand_in})


def test_summary_md_prints_the_hand_values(with_clairvoyant: None) -> None:
    md = stats.render_summary(ROWS)
    section = md.split("## Gap closed")[1].split("\n## ")[0]
    line = next(x for x in section.splitlines() if x.startswith("| central |"))
    # G on M^R 0.100 ± 0.047, G* on M^R 0.150 ± 0.071, G on idleness 0.075 ± 0.035, G* on idleness
    # (300-290)/(300-200) = 0.1 and (320-300)/(320-220) = 0.2: 0.150 ± 0.071; mean difference -15.0
    assert line.startswith("| central | no | 0.100 ± 0.047 | 0.150 ± 0.071 | 0.075 ± 0.035 | 0.150 ± 0.071 | "
                           "-15.0 | 2/2 |")
    assert "- central, G / G* on M^R: seed 1 0.133 / 0.200; seed 2 0.067 / 0.100" in md
    assert "G* is not computed" not in md
    # clairvoyant 100 / 110, central 180 / 200: central is 85 s above it on average, the bound holds
    assert "- **clairvoyant is a bound**: holds — closest central, mean M^R +85.0 s" in md
    beaten = ROWS + [row("local", 1, 95.0), row("local", 2, 108.0)]  # 3.5 s below clairvoyant on average
    assert "- **clairvoyant is a bound**: fails (the bound is too weak) — closest local, mean M^R -3.5 s" in (
        stats.render_summary(beaten))


def test_a_seed_without_a_gap_has_no_value_and_a_missing_reference_no_gap() -> None:
    rows = [row("naive", 1, 100.0), row("all-perform", 1, 100.0), row("central", 1, 90.0),
            row("naive", 2, 100.0), row("all-perform", 2, 50.0), row("central", 2, 90.0)]
    g = gap_closed(rows, "central", "all-perform")
    assert g is not None and dict(g.per_seed) == pytest.approx({2: 0.2}) and math.isnan(g.std)
    assert gap_closed(rows, "central", "clairvoyant") is None
    assert "No clairvoyant runs: G* is not computed." in stats.render_summary(rows)


def test_paired_tests_against_naive_by_hand() -> None:
    # five seeds, the strategy lower on every one: differences -1, -2, -3, -4, -5
    rows = [row("naive", s, 100.0) for s in range(1, 6)] + [row("central", s, 100.0 - s) for s in range(1, 6)]
    test = paired_vs_naive(rows, "central")
    assert test is not None and (test.pairs, test.lower, test.mean_diff) == (5, 5, -3.0)
    assert test.wilcoxon_p == pytest.approx(2 / 32)  # exact: only the all-negative and all-positive signings
    # t = -3 / (sqrt(2.5) / sqrt(5)) = -3 * sqrt(2) = -4.243 with 4 degrees of freedom: two-sided p = 0.01324
    assert test.ttest_p == pytest.approx(0.01324, abs=1e-5)
    same = paired_vs_naive([row("naive", 1, 5.0), row("threshold", 1, 5.0), row("naive", 2, 6.0),
                            row("threshold", 2, 6.0)], "threshold")
    assert same is not None and same.wilcoxon_p == 1.0 and math.isnan(same.ttest_p) and same.lower == 0


def test_the_targets_table_takes_its_gaps_from_gap_closed() -> None:
    # the ROWS numbers, per strategy in seed order: (M, worst)
    runs = {"naive": [(200.0, 300.0), (210.0, 320.0)], "central": [(180.0, 290.0), (200.0, 300.0)],
            "all-perform": [(50.0, 100.0), (60.0, 120.0)], "clairvoyant": [(100.0, 200.0), (110.0, 220.0)]}
    rows = {s: [{"M": m, "worst": w, "detect": d, "false": f} for (m, w), d, f in zip(pairs, (1.5, 2.5), (0, 1))]
            for s, pairs in runs.items()}
    central = {r["strategy"]: r for r in targets.table(rows)}["central"]
    # G: (20/150 + 10/150) / 2 = 0.1; G*: (20/100 + 10/100) / 2 = 0.15; Gw: (10/200 + 20/200) / 2 = 0.075
    assert (central["G"], central["G*"], central["Gw"], central["Gw/G"]) == pytest.approx((0.1, 0.15, 0.075, 0.75))
    assert (central["M"], central["detect"], central["false"]) == (190.0, 2.5, 1)
    # a seed where all-perform is no better than naive has no G (as in summary.md), it does not make G NaN
    rows["all-perform"][0]["M"] = 200.0
    assert {r["strategy"]: r for r in targets.table(rows)}["central"]["G"] == pytest.approx(10 / 150)


def test_the_targets_maps_include_diag_labs_and_room_grids_of_any_size(tmp_path) -> None:
    from trustpatrol.common.model.world import build_world

    diag = build_world(targets.map_scenario("diag", tmp_path))
    assert len(diag.graph.nodes) == 27 and len(diag.robots) == 4  # patrolling_sim's DIAG_labs
    grid = targets.map_scenario("rooms-3x3", tmp_path)
    assert grid.robots.count == 9 and grid.robots.poor == ["r2"]
    assert len(build_world(grid).graph.nodes) == 36  # four nodes a room
    with pytest.raises(ValueError, match="rooms-RxC"):
        targets.map_scenario("atlantis", tmp_path)
