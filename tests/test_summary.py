"""deploy/summary.py: the summary built in memory equals the one merged from the per-process files."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.inprocess import InProcessRun
from trustpatrol.deploy.summary import build_summary, merge_summary, read_parts

META = {"driver": "inprocess", "run_id": "t", "wall_s": 1.5, "time_scale": None, "seed": 1, "duration_s": 600.0,
        "messages": {"published": 10, "received": 9, "malformed": 0}, "extra": "kept"}


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[InProcessRun, Path]:
    scenario = override(load_scenario(default_scenario_path()), {"strategy": "local", "duration_s": 600.0})
    folder = tmp_path_factory.mktemp("summary")
    return InProcessRun(scenario).run(), folder


def test_in_memory_parts_give_the_merged_summary(run: tuple[InProcessRun, Path]) -> None:
    sim, folder = run
    sim.write(folder)
    merged = merge_summary(folder, META)
    _, robots = read_parts(folder)
    in_memory = build_summary(sim.authority.summary(sim.now), robots, META)
    assert in_memory == merged
    assert json.loads((folder / "summary.json").read_text()) == merged
    assert merged["extra"] == "kept" and merged["messages"]["published"] == 10  # meta wins
    assert list(merged["robots"]) == list(robots)


def test_parts_are_summed_and_made_json_ready() -> None:
    authority = {"strategy": "central", "max_refresh_s": 200.0, "running_max_mean_s": math.nan,
                 "robots": {"r1": {"nodes": (1, 2), "tau": 0.5}, "r2": {"nodes": [3], "tau": 0.9}},
                 "reassignments": [], "counters": {"retransmissions": 2, "duplicates": 1, "first_sends": 20},
                 "bus": {"published": 5, "received": {"total": 7}, "malformed": 1, "injected_drops": 1,
                         "inbox_dropped": 2, "inbox_max_depth": 40}}
    robots = {"r1": {"pid": 11, "visits": 4, "counters": {"retransmissions": 1, "given_up": 1, "first_sends": 10},
                     "bus": {"published": 3, "received": 2, "malformed": 0, "injected_drops": 2,
                             "inbox_dropped": 1, "inbox_max_depth": 7}},
              "r2": {"pid": 12, "visits": 5}}
    summary = build_summary(authority, robots, {"driver": "zenoh", "seed": 3})
    assert summary["messages"] == {"published": 8, "received": 9, "malformed": 1, "injected_drops": 3,
                                   "retransmissions": 3, "duplicates_ignored": 1, "given_up": 1,
                                   "first_sends": 30, "retransmissions_per_first_send": 0.1,
                                   "inbox_dropped": 3, "inbox_max_depth": 40}
    assert summary["running_max_mean_s"] is None and summary["transitions"] == []
    assert summary["robots"]["r1"] == {"pid": 11, "nodes": [1, 2], "tau": 0.5, "visits_reported": 4,
                                       "robot_counters": {"retransmissions": 1, "given_up": 1, "first_sends": 10}}
    assert summary["robots"]["r2"]["robot_counters"] == {}
    assert (summary["driver"], summary["seed"], summary["wall_s"]) == ("zenoh", 3, None)
