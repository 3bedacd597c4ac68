"""End to end: ``adaptive`` and ``clairvoyant`` as real processes (router, authority, one per robot) on loopback.

Each runs once (module fixture) on the museum with the paper's poor performer r3; the tests read the run
folders the processes wrote and compare them with the in-process naive run of the same seed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.inprocess import InProcessRun
from trustpatrol.deploy.launcher import execute_run

pytestmark = pytest.mark.e2e

DURATION_S = 900.0
TIME_SCALE = 50.0  # at 100x beside another e2e run, its authority fell behind (lag p99 136 sim s, M 112.9 s)
SEED = 1
GOOD = [f"r{i}" for i in range(1, 9) if i != 3]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    base = load_scenario(default_scenario_path())
    out: dict[str, dict[str, Any]] = {}
    for strategy in ("adaptive", "clairvoyant"):
        scenario = override(base, {"strategy": strategy, "duration_s": DURATION_S, "time_scale": TIME_SCALE,
                                   "seed": SEED})
        folder: Path = tmp_path_factory.mktemp(strategy)
        out[strategy] = execute_run(scenario, folder, driver="zenoh", echo=False)
    naive = override(base, {"strategy": "naive", "duration_s": DURATION_S, "seed": SEED})
    team = [row.running_max_s for row in InProcessRun(naive).run().authority.records.team]
    out["naive"] = {"running_max_mean_s": sum(team) / len(team)}
    return out


def test_adaptive_detects_r3_within_four_periods_and_nobody_else(runs) -> None:
    summary = runs["adaptive"]
    untrusted = [(e["t"], e["robot"]) for e in summary["transitions"] if not e["to_trusted"]]
    # if a good robot is untrusted: the timing verdict, visits_out_of_order and windows_closed_by_lateness help tell why
    assert [robot for _, robot in untrusted] == ["r3"], (untrusted, summary["faithful_reason"],
                                                        summary["authority_counters"])
    assert untrusted[0][0] <= 4 * summary["patrol_period_s"]


def test_adaptive_re_plans_r3_down_to_one_node(runs) -> None:
    summary = runs["adaptive"]
    assert any(r["reason"] == "replan" and r["from"] == "r3" for r in summary["reassignments"])
    assert len(summary["robots"]["r3"]["nodes"]) == 1
    assert all(summary["robots"][r]["trusted"] for r in GOOD), summary["faithful_reason"]


def test_adaptive_and_clairvoyant_close_most_of_the_gap(runs) -> None:
    naive = runs["naive"]["running_max_mean_s"]  # about 150 s at 900 s, seed 1
    for strategy in ("adaptive", "clairvoyant"):
        summary = runs[strategy]
        assert summary["running_max_mean_s"] < 0.75 * naive, (strategy, naive, summary["faithful_reason"],
                                                              summary["messages"])


def test_clairvoyant_processes_started_from_the_searched_plan(runs) -> None:
    robots = runs["clairvoyant"]["robots"]
    assert len(robots["r3"]["nodes"]) == 1
    # owned blocks are the initial partition; a tour is handed out with the RunStart (its moves at t = 0)
    assert all(r["t"] == 0.0 for r in runs["clairvoyant"]["reassignments"])
    assert sorted(v for info in robots.values() for v in info["nodes"]) == list(range(32))
