"""Replay documents and scenes of the dashboard (deploy/dashboard/replay.py, scene.py), from in-process runs."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import msgspec
import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.world import build_world
from trustpatrol.common.runtime.run_files import write_run_scenario
from trustpatrol.deploy.dashboard.replay import NotARunFolder, folder_scenario, load_replay
from trustpatrol.deploy.dashboard.scene import BadReference, build_scene, reference_level
from trustpatrol.deploy.inprocess import InProcessRun

DATA = Path(__file__).parent / "data" / "patrolling_sim"


@pytest.fixture(scope="module")
def museum_run(tmp_path_factory) -> Path:
    """The shipped museum scenario, central strategy, 900 sim s: r3 becomes untrusted at 724.3 s."""
    scenario = override(load_scenario(default_scenario_path()), {"strategy": "central", "duration_s": 900.0})
    folder = tmp_path_factory.mktemp("museum-run")
    InProcessRun(scenario).run().write(folder)
    return folder


def test_the_document_of_a_run_folder(museum_run: Path) -> None:
    doc = load_replay(museum_run)
    assert doc["mode"] == "replay" and doc["now"] == 900.0
    scene = doc["scene"]
    assert scene["robots"] == [f"r{i}" for i in range(1, 9)] and scene["poor"] == ["r3"]
    assert len(scene["map"]["nodes"]) == 32 and len(scene["map"]["rooms"]) == 8
    assert scene["owners"]["10"] == "r3" and scene["thresholds"]["theta_tau"] == 0.5
    series = doc["series"]
    visits = sum(1 for _ in (museum_run / "visits.csv").open()) - 1
    assert len(series["visits"][0]) == visits and series["visits"][0] == sorted(series["visits"][0])
    assert set(series["trust"][1]) == set(scene["robots"])
    assert series["moves"] == [[pytest.approx(724.264, abs=1e-3)], [10], ["r2"]]
    assert len(series["poses"]["r1"][0]) == 901  # 1 Hz over 900 s, under the bound: all kept
    kinds = [(e[1], e[2]) for e in doc["events"]]
    assert kinds == [("run", ""), ("untrusted", "r3"), ("moved", "r3"), ("run", "")]
    msgspec.json.encode(doc)  # plain JSON


def test_rooms_do_not_overlap_and_the_bounds_hold_the_map(museum_run: Path) -> None:
    scene = load_replay(museum_run)["scene"]
    rooms = scene["map"]["rooms"]
    for i, a in enumerate(rooms):
        for b in rooms[i + 1:]:
            apart = a[3] <= b[1] or b[3] <= a[1] or a[4] <= b[2] or b[4] <= a[2]
            assert apart, (a, b)
    x0, y0, x1, y1 = scene["map"]["bounds"]
    assert all(x0 < x < x1 and y0 < y < y1 for _, x, y, _ in scene["map"]["nodes"])
    assert all(x0 <= r[1] and r[3] <= x1 and y0 <= r[2] and r[4] <= y1 for r in rooms)


def test_poses_are_thinned_to_the_bound_and_keep_the_last_sample(museum_run: Path) -> None:
    doc = load_replay(museum_run, max_poses=8 * 250)
    t = doc["series"]["poses"]["r1"][0]
    assert 125 < len(t) <= 251 and t[0] == 0.0 and t[-1] == 900.0  # a stride of ceil(901 / 250) = 4


def test_the_scenario_of_a_folder_comes_from_scenario_json_then_provenance_then_the_summary(
        museum_run: Path, tmp_path: Path) -> None:
    folder = tmp_path / "run"
    shutil.copytree(museum_run, folder)
    for name in ("scenario.json", "provenance.json"):  # a folder with neither: the summary says what it can
        (folder / name).unlink(missing_ok=True)
    scenario, source = folder_scenario(folder)
    assert source == "shipped museum scenario + summary.json"
    assert (scenario.strategy, scenario.duration_s, scenario.robots.count, scenario.robots.poor) == (
        "central", 900.0, 8, ["r3"])
    custom = override(scenario, {"robots.count": 4, "seed": 7})
    (folder / "provenance.json").write_text(json.dumps({"scenario": msgspec.to_builtins(custom)}))
    assert folder_scenario(folder) == (custom, str(folder / "provenance.json"))
    write_run_scenario(folder / "scenario.json", scenario)
    assert folder_scenario(folder)[0] == scenario


def test_a_folder_without_a_summary_is_no_replay(tmp_path: Path) -> None:
    with pytest.raises(NotARunFolder):
        load_replay(tmp_path)


def test_the_reference_line() -> None:
    assert reference_level(None) is None
    assert reference_level("52.5") == {"value": 52.5, "label": "reference 52.5 s"}
    with pytest.raises(BadReference):
        reference_level("-1")
    with pytest.raises(BadReference):
        reference_level("/no/such/run")


def test_the_reference_of_an_all_perform_run_folder(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text(json.dumps({"strategy": "all-perform", "running_max_mean_s": 52.47}))
    assert reference_level(str(tmp_path)) == {"value": 52.47, "label": "all-perform run, mean M_k^R 52.5 s"}


def test_without_a_reference_the_line_is_the_nominal_max_refresh() -> None:
    scenario = load_scenario(default_scenario_path())
    world = build_world(scenario)
    scene = build_scene(scenario, world)
    assert scene["reference"]["value"] == pytest.approx(world.period / scenario.monitor.patrol_period_factor)
    assert "nominal" in scene["reference"]["label"]


def test_a_patrolling_sim_map_without_rooms_and_a_chain_partition(tmp_path: Path) -> None:
    graph = tmp_path / "grid.graph"
    shutil.copy(DATA / "grid.graph", graph)
    scenario = override(load_scenario(default_scenario_path()),
                        {"map.kind": "file", "map.file": str(graph), "robots.count": 5, "robots.poor": ["r2"]})
    scene = build_scene(scenario, build_world(scenario))
    assert scene["map"]["rooms"] == [] and scene["partition"] == "chain"
    assert len(scene["map"]["nodes"]) == 25 and sorted(set(scene["owners"].values())) == ["r1", "r2", "r3", "r4", "r5"]
