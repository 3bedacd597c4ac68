"""deploy/summary.py: the summary built in memory equals the one merged from the per-process files."""

from __future__ import annotations

import csv
import json
import math
import statistics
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
    visits = [(v.t, v.node) for v in sim.authority.records.visits]
    in_memory = build_summary(sim.authority.summary(sim.now), robots, META, visits)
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


def test_idleness_of_a_tiny_visit_log_by_hand() -> None:
    # node 1 at 0, 10, 30 (intervals 10, 20); node 2 at 5, 9 (4); node 3 (r2's) never visited
    authority = {"strategy": "naive", "max_refresh_s": 30.0,
                 "robots": {"r1": {"nodes": [1, 2], "original_nodes": [1, 2]}, "r2": {"nodes": [], "original_nodes": [3]}},
                 "reassignments": []}
    visits = [(0.0, 1), (5.0, 2), (9.0, 2), (10.0, 1), (30.0, 1)]
    idl = build_summary(authority, {}, {"driver": "zenoh"}, visits)["idleness"]
    assert idl["per_vertex"] == {"1": {"avg": 15.0, "std": 5.0, "visits": 3},
                                 "2": {"avg": 4.0, "std": 0.0, "visits": 2},
                                 "3": {"avg": None, "std": None, "visits": 0}}
    assert (idl["worst_avg"], idl["graph_avg"], idl["graph_median"], idl["graph_std"]) == (15.0, 9.5, 9.5, 5.5)
    assert (idl["global_min"], idl["global_max"], idl["global_avg"]) == (4.0, 20.0, pytest.approx(34 / 3))
    assert idl["complete_patrol_cycles"] == 0 and idl["unmeasured_vertices"] == [3]
    assert build_summary(authority, {}, {"driver": "zenoh"})["idleness"] is None


def test_both_drivers_report_the_idleness_of_visits_csv(run: tuple[InProcessRun, Path]) -> None:
    sim, folder = run
    written = sim.write(folder)
    merged = merge_summary(folder, META)
    times: dict[int, list[float]] = {}
    with (folder / "visits.csv").open(newline="") as handle:
        for row in csv.DictReader(handle):
            times.setdefault(int(row["node"]), []).append(float(row["t"]))
    averages = {n: statistics.fmean(b - a for a, b in zip(sorted(ts), sorted(ts)[1:])) for n, ts in times.items()}
    for idl in (written["idleness"], merged["idleness"]):
        assert idl["worst_avg"] == pytest.approx(max(averages.values()))
        assert idl["graph_median"] == pytest.approx(statistics.median(averages.values()))
        assert idl["per_vertex"]["1"]["visits"] == len(times[1])
        assert len(idl["per_vertex"]) == len(times) == 32  # 4 patrol nodes in each of the 8 rooms, all visited
