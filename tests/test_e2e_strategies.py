"""End to end: the four strategies as real processes (router, authority, one per robot) on loopback.

Each strategy runs once (module fixture) on the museum with the paper's poor performer r3; the tests
then read the run folders the processes wrote.
"""

from __future__ import annotations

import csv
import os
from collections import Counter
from pathlib import Path
from typing import Any

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.launcher import launch

STRATEGIES = ("naive", "central", "local", "all-perform")
DURATION_S = 1500.0  # the poor performer needs 12 monitor periods (about 12 min: 1 of grace, 11 negatives)
TIME_SCALE = 150.0
SEED = 3
GOOD = [f"r{i}" for i in range(1, 9) if i != 3]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, dict[str, Any]]]:
    base = load_scenario(default_scenario_path())
    out: dict[str, tuple[Path, dict[str, Any]]] = {}
    for strategy in STRATEGIES:
        scenario = override(base, {"strategy": strategy, "duration_s": DURATION_S,
                                   "time_scale": TIME_SCALE, "seed": SEED})
        folder = tmp_path_factory.mktemp(strategy)
        out[strategy] = (folder, launch(scenario, folder, echo=False))
    return out


def _untrusted_at_end(summary: dict[str, Any]) -> set[str]:
    return {r for r, info in summary["robots"].items() if not info["trusted"]}


def _became_untrusted(summary: dict[str, Any]) -> set[str]:
    return {e["robot"] for e in summary["transitions"] if not e["to_trusted"]}


@pytest.mark.parametrize("strategy", ["central", "local"])
def test_trust_strategies_detect_the_poor_performer_and_move_its_nodes(runs, strategy: str) -> None:
    _, summary = runs[strategy]
    assert "r3" in _became_untrusted(summary)
    moved_from_r3 = [r for r in summary["reassignments"] if r["from"] == "r3"]
    assert moved_from_r3, summary["reassignments"]
    assert len(summary["robots"]["r3"]["nodes"]) < len(summary["robots"]["r3"]["original_nodes"])
    assert not (_untrusted_at_end(summary) & set(GOOD))
    assert not (_became_untrusted(summary) & set(GOOD))


@pytest.mark.parametrize("strategy", ["central", "local"])
def test_trust_strategies_lower_the_team_running_max_refresh(runs, strategy: str) -> None:
    naive = runs["naive"][1]["running_max_mean_s"]
    assert runs[strategy][1]["running_max_mean_s"] < naive


def test_naive_moves_nothing_and_all_perform_has_no_reassignment(runs) -> None:
    assert runs["naive"][1]["reassignments"] == []
    all_perform = runs["all-perform"][1]
    assert all_perform["reassignments"] == []
    assert not _became_untrusted(all_perform)
    assert all_perform["running_max_mean_s"] < runs["naive"][1]["running_max_mean_s"]


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_every_robot_ran_in_its_own_process(runs, strategy: str) -> None:
    folder, summary = runs[strategy]
    pids = [info["pid"] for info in summary["robots"].values()]
    assert len(pids) == 8 and len(set(pids)) == 8
    assert os.getpid() not in pids
    assert summary["processes"]["authority"]["pid"] not in pids
    assert all(code == 0 for code in (p["exit_code"] for p in summary["processes"].values()))
    for rid in summary["robots"]:
        assert (folder / "robots" / f"{rid}.csv").exists()


@pytest.mark.parametrize("strategy", STRATEGIES)
def test_authority_recorded_exactly_the_visits_the_robots_made(runs, strategy: str) -> None:
    folder, _ = runs[strategy]
    with (folder / "visits.csv").open() as handle:
        recorded = Counter((row["robot"], int(row["node"]), float(row["t"]))
                           for row in csv.DictReader(handle))
    truth: Counter = Counter()
    for path in (folder / "robots").glob("r*.csv"):
        if path.stem.endswith("_poses"):
            continue
        with path.open() as handle:
            truth.update((row["robot"], int(row["node"]), float(row["t"]))
                         for row in csv.DictReader(handle))
    assert sum(truth.values()) > 8 * 20
    assert recorded == truth
