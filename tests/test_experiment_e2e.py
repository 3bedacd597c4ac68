"""A quick experiment end to end: 2 strategies x 2 trials of real processes over Zenoh, then the table.

900 sim s at 150x (6 wall s of patrol per run, plus start-up), two runs at a time. The test checks the files
and that the table and the claims are computed from the runs' own summary.json files.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.experiments import stats
from trustpatrol.experiments.rows import read_rows
from trustpatrol.experiments.cli import add_commands  # noqa: F401 - the sub-commands import
from trustpatrol.experiments.runner import run_experiment

pytestmark = pytest.mark.e2e  # real processes over Zenoh

STRATEGIES = ("naive", "central")


@pytest.fixture(scope="module")
def experiment(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, str]:
    out = tmp_path_factory.mktemp("exp") / "quick"
    base = override(load_scenario(default_scenario_path()), {"duration_s": 900.0, "time_scale": 150.0})
    bar = io.StringIO()
    result = run_experiment(base, out, strategies=STRATEGIES, trials=2, seed=5, driver="zenoh", jobs=2,
                            progress=bar)
    return out, result, bar.getvalue()


def test_every_file_is_written(experiment) -> None:
    out, result, _ = experiment
    for name in ("results.csv", "twins.csv", "summary.md", "experiment.json", "figures/fig13_running_max.png",
                 "figures/fig5_trust_central.png", "figures/fig8_refresh_central.png",
                 "figures/fig6_assignments_central.png", "figures/fig7_trajectories_central.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for strategy in STRATEGIES:
        for trial in (1, 2):
            folder = out / strategy / f"trial{trial}"
            for name in ("summary.json", "visits.csv", "trust.csv", "team.csv", "scenario.json",
                         "robots/r1_poses.csv"):
                assert (folder / name).is_file(), folder / name
            assert (out / "twins" / strategy / f"trial{trial}" / "summary.json").is_file()
    assert not [r for r in result["rows"] if r["error"]], result["rows"]


def test_rows_come_from_the_run_summaries(experiment) -> None:
    out, _, _ = experiment
    rows = read_rows(out / "results.csv")
    assert sorted((r["strategy"], r["trial"], r["seed"]) for r in rows) == [
        ("central", 1, 5), ("central", 2, 6), ("naive", 1, 5), ("naive", 2, 6)]
    for r in rows:
        summary = json.loads((out / r["folder"] / "summary.json").read_text())
        assert summary["driver"] == "zenoh" and summary["seed"] == r["seed"] and summary["strategy"] == r["strategy"]
        assert r["running_max_mean_s"] == pytest.approx(summary["running_max_mean_s"], abs=1e-3)
        assert r["max_refresh_s"] == pytest.approx(summary["max_refresh_s"], abs=1e-3)
        poor = [t["t"] for t in summary["transitions"] if t["robot"] == "r3" and not t["to_trusted"]]
        assert r["poor_untrusted_s"] == (pytest.approx(min(poor), abs=1e-3) if poor else None)
        good = [t for t in summary["transitions"] if t["robot"] != "r3" and not t["to_trusted"]]
        assert r["false_untrusted"] == len(good)
        moved = [m for m in summary["reassignments"] if m["reason"] not in ("returned", "return")]
        assert r["reassignments"] == len(moved)
        if r["strategy"] == "naive":
            assert r["reassignments"] == 0
        # the merged multi-process summary has the idleness of the run's visits.csv: recomputed here
        times: dict[str, list[float]] = {}
        with (out / r["folder"] / "visits.csv").open(newline="") as handle:
            for visit in csv.DictReader(handle):
                times.setdefault(visit["node"], []).append(float(visit["t"]))
        gaps = {n: [b - a for a, b in zip(sorted(ts), sorted(ts)[1:])] for n, ts in times.items()}
        worst = max(sum(g) / len(g) for g in gaps.values() if g)
        assert summary["idleness"]["worst_avg"] == pytest.approx(worst)
        assert r["worst_avg_idleness_s"] == pytest.approx(worst, abs=1e-3)
        assert r["global_max_idleness_s"] == pytest.approx(max(max(g) for g in gaps.values() if g), abs=1e-3)


def test_summary_table_and_claims_match_the_rows(experiment) -> None:
    out, result, _ = experiment
    md = (out / "summary.md").read_text()
    rows = read_rows(out / "results.csv")
    twins = read_rows(out / "twins.csv")
    # the runner's table is the rendering of its rows (the meta line aside); results.csv holds the same rows
    assert md.split("\n")[4:] == stats.render_summary(result["rows"], result["twins"]).split("\n")[2:]
    from_csv = [x for g in stats.group_stats(rows) for x in g.running_max]
    assert from_csv == pytest.approx([x for g in stats.group_stats(result["rows"]) for x in g.running_max], abs=1e-2)
    assert len(twins) == len(rows)
    for strategy in STRATEGIES:  # the table's M^R column by hand, from the two runs' own summary.json
        a, b = (json.loads((out / strategy / f"trial{k}" / "summary.json").read_text())["running_max_mean_s"]
                for k in (1, 2))
        mean, sd = (a + b) / 2, abs(a - b) / 2 ** 0.5  # sample sd of two values: |a - b| / sqrt(2)
        assert f"| {strategy} | no | 2 | {mean:.1f} ± {sd:.1f} |" in md
    for claim in stats.check_claims(rows):
        assert f"- **{claim.name}**: {claim.verdict}" in md
    assert "all-perform lowest**: not checked" in md  # all-perform was not run
    assert "Timing noise of real processes" in md and "pairs" in md


def test_progress_bar_reported_every_run(experiment) -> None:
    _, _, text = experiment
    lines = [line for line in text.splitlines() if line.strip()]
    assert lines[0].startswith("[") and "0/4 runs" in lines[0]
    assert "4/4 runs" in lines[-1] and "elapsed" in lines[-1] and "remaining" in lines[-1]
    assert len(lines) == 5
