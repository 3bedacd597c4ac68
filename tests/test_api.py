"""The public API: scenarios with validated overrides, runs, sweeps, run folders read back, the worked example."""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import numpy as np
import pytest

import trustpatrol as tp

REPO = Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data" / "patrolling_sim"


def test_scenario_overrides_are_validated_like_the_toml() -> None:
    s = tp.Scenario.museum(seed=4, robots__count=8, trust={"eps": 0.05})
    assert (s.seed, s.robots.count, s.trust.eps) == (4, 8, 0.05)
    assert s.trust.theta_gamma == tp.Scenario.museum().trust.theta_gamma  # a section dict merges, never replaces
    with pytest.raises(tp.ConfigError, match=r"unknown field 'bogus' in \$\.robots"):
        tp.Scenario.museum(robots__bogus=1)
    with pytest.raises(tp.ConfigError, match="strategy"):
        tp.Scenario.museum(strategy="nonsense")


def test_a_graph_file_scenario_names_a_missing_file() -> None:
    s = tp.Scenario.from_graph(DATA / "grid.graph", robots=4, robots__poor=["r2"])
    assert (s.map.kind, s.robots.count, s.robots.poor) == ("file", 4, ["r2"])
    with pytest.raises(tp.ConfigError, match="no-such.graph"):
        tp.Scenario.from_graph(DATA / "no-such.graph", robots=4)


def test_run_returns_the_logs_and_the_folder_reads_back_the_same(tmp_path: Path) -> None:
    scenario = tp.Scenario.museum(duration_s=700.0)
    result = tp.run(scenario, strategy="central", seed=2, out=tmp_path / "run")
    assert result.summary["strategy"] == "central" and result.summary["seed"] == 2
    visits = result.visits
    assert visits["t"].dtype == np.float64 and visits["node"].dtype.kind == "i"
    assert len(visits["t"]) == sum(1 for _ in (tmp_path / "run" / "visits.csv").open()) - 1
    assert set(visits["robot"]) == {f"r{i}" for i in range(1, 9)}
    assert result.trust["trusted"].dtype == bool
    assert result.provenance["scenario"]["seed"] == 2 and result.scenario.strategy == "central"
    again = tp.RunResult.load(tmp_path / "run")
    assert again.summary == result.summary
    assert np.array_equal(again.visits["t"], visits["t"])


def test_per_node_idleness_as_columns(tmp_path: Path) -> None:
    result = tp.run(tp.Scenario.museum(duration_s=400.0), strategy="naive", seed=1, out=tmp_path / "run")
    idl = result.idleness
    times = {n: np.sort(result.visits["t"][result.visits["node"] == n]) for n in np.unique(result.visits["node"])}
    assert list(idl["node"]) == sorted(times)
    for node, avg, visits in zip(idl["node"], idl["avg_s"], idl["visits"]):
        ts = times[node]
        assert visits == len(ts)
        assert (np.isnan(avg) if len(ts) < 2 else avg == pytest.approx(np.diff(ts).mean()))
    assert np.nanmax(idl["avg_s"]) == pytest.approx(result.summary["idleness"]["worst_avg"])


def test_a_run_without_out_leaves_no_folder() -> None:
    result = tp.run(strategy="naive", duration_s=300.0)
    assert result.path is None and result.summary["duration_s"] == 300.0


def test_provenance_names_code_packages_scenario_and_host(tmp_path: Path) -> None:
    record = tp.run(strategy="naive", duration_s=200.0, out=tmp_path / "r").provenance
    assert record["results_schema"] == 1
    assert set(record["packages"]) == {"eclipse-zenoh", "msgspec", "numpy", "scipy", "networkx"}
    assert all(record["packages"].values())
    assert len(record["scenario_sha256"]) == 64 and record["host"] and record["python"]
    assert record["trustpatrol"]["version"] == tp.__version__


def test_another_results_schema_is_refused(tmp_path: Path) -> None:
    folder = tmp_path / "r"
    tp.run(strategy="naive", duration_s=200.0, out=folder)
    record = json.loads((folder / "provenance.json").read_text())
    (folder / "provenance.json").write_text(json.dumps({**record, "results_schema": 999}))
    with pytest.raises(tp.ResultsSchemaError, match="results_schema: 999"):
        tp.RunResult.load(folder)
    (folder / "provenance.json").unlink()
    with pytest.raises(tp.ResultsSchemaError, match="missing"):
        tp.RunResult.load(folder)


@pytest.mark.slow
def test_experiment_returns_one_row_per_strategy_and_trial() -> None:
    rows = tp.experiment(tp.Scenario.museum(duration_s=400.0), strategies=["naive", "all-perform"], trials=2)
    assert sorted((r["strategy"], r["trial"], r["seed"]) for r in rows) == [
        ("all-perform", 1, 1), ("all-perform", 2, 2), ("naive", 1, 1), ("naive", 2, 2)]
    with pytest.raises(tp.ConfigError, match="nonsense"):
        tp.experiment(strategies=["nonsense"])


@pytest.mark.slow
def test_the_worked_example_runs_and_draws_its_figure(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = importlib.util.spec_from_file_location("compare_strategies", REPO / "docs" / "examples" / "compare_strategies.py")
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    assert example.main(["--out", str(tmp_path), "--trials", "2", "--duration", "700"]) == 0
    out = capsys.readouterr().out
    lines = {line.split()[0]: float(line.split()[2]) for line in out.splitlines() if "M^R" in line}
    assert set(lines) == {"naive", "central", "local", "all-perform"}
    assert lines["all-perform"] < lines["naive"]
    assert (tmp_path / "fig13_running_max.png").stat().st_size > 1000


def test_run_takes_faults_like_the_command_line() -> None:
    scenario = tp.Scenario.museum(duration_s=700.0)
    result = tp.run(scenario, strategy="central", seed=2, faults=["r6:kill@300", "r3:partition@200+100"])
    assert [(f["spec"], f["action"]) for f in sorted(result.summary["faults"], key=lambda f: f["at_s"])] == [
        ("r3:partition@200+100", "partition"), ("r6:kill@300", "kill")]
    r6 = result.summary["robots"]["r6"]
    assert r6["failed"] is True and r6["failed_at"] == pytest.approx(300.0) and r6["nodes"] == []
    assert not ((result.visits["robot"] == "r6") & (result.visits["t"] > 300.0)).any()  # dead: no visit after
    moved = result.reassignments["node"][result.reassignments["reason"] == "failed"]
    assert sorted(moved) == sorted(r6["original_nodes"])  # its nodes failed over to the others
    healthy = tp.run(scenario, strategy="central", seed=2)
    assert "faults" not in healthy.summary and not healthy.summary["robots"]["r6"]["failed"]


@pytest.mark.parametrize(("faults", "problem"), [
    (["r9:kill@100"], "target 'r9' is neither 'authority' nor a robot"),
    (["authority:restart@100"], "the in-process driver injects kill, partition, restart of a robot only"),
    (["r2:explode@100"], "r2:explode@100"),
    ("r6:kill@300", "give a list of specs"),
])
def test_a_bad_fault_is_a_config_error_before_anything_runs(tmp_path: Path, faults: object, problem: str) -> None:
    with pytest.raises(tp.ConfigError, match=f"^faults: .*{re.escape(problem)}"):
        tp.run(tp.Scenario.museum(duration_s=700.0), faults=faults, out=tmp_path / "run")  # type: ignore[arg-type]
    assert not (tmp_path / "run").exists()
