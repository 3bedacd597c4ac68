"""Parameter sweeps (``--grid`` / ``grid=``): the product and its rows, bad fields and values, a real sweep."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import trustpatrol as tp
from trustpatrol.cli import main
from trustpatrol.common.model.config import ConfigError, Scenario
from trustpatrol.experiments.rows import read_rows
from trustpatrol.experiments.figures import plot_path
from trustpatrol.experiments.grid import decode_value, encode_value, make_grid, parse_grid_arg
from trustpatrol.experiments.runner import plan_runs


@pytest.fixture(scope="module")
def museum() -> Scenario:
    return Scenario.museum()


def test_the_cells_are_the_product_first_field_slowest(museum: Scenario) -> None:
    grid = make_grid(museum, {"trust.eps": [0.05, 0.1, 0.2], "robots.count": [8, 16]})
    assert grid.fields == ("trust.eps", "robots.count")
    assert grid.cells() == [{"trust.eps": e, "robots.count": c} for e in (0.05, 0.1, 0.2) for c in (8, 16)]
    specs = plan_runs(["naive", "central"], 2, 1, cells=len(grid.cells()))
    assert len(specs) == 6 * 2 * 2
    assert [s.folder for s in specs[:5]] == ["cell1/naive/trial1", "cell1/central/trial1", "cell1/naive/trial2",
                                             "cell1/central/trial2", "cell2/naive/trial1"]
    assert {s.seed for s in specs if s.cell == 6} == {1, 2}  # every cell uses the same seeds: paired


def test_values_are_parsed_as_toml_and_validated_like_overrides(museum: Scenario) -> None:
    assert parse_grid_arg('robots.poor=["r3"],["r3", "r6"],[]') == ("robots.poor", [["r3"], ["r3", "r6"], []])
    assert parse_grid_arg("local.coordination=first,none") == ("local.coordination", ["first", "none"])
    assert parse_grid_arg("local.reporter_weighting=true,false")[1] == [True, False]
    grid = make_grid(museum, {"robots.speed": [1]})  # an integer for a float field, as the TOML allows
    assert grid.values == ((1.0,),) and isinstance(grid.values[0][0], float)
    for value in (0.05, 16, True, ["r3", "r6"], "first"):
        assert decode_value(encode_value(value)) == value


@pytest.mark.parametrize(("grid", "words"), [
    ({"trust.epsilon": [0.1]}, ["unknown field 'epsilon'", "$.trust"]),
    ({"robotz.count": [8]}, ["unknown field 'robotz'"]),
    ({"trust.eps": [0.05, 0.7]}, ["trust.eps=0.7", "$.trust.eps", "<= 0.5", "0.7"]),
    ({"robots.count": [8, "many"]}, ["robots.count=many", "$.robots.count", "expected an integer", "'many'"]),
    ({"robots.count": [8, 2]}, ["robots.count=2", "$.robots.poor[0]", "'r3'"]),  # r3 is not in a team of 2
    ({"trust.eps": []}, ["trust.eps", "no values"]),
    ({"trust.eps": [0.1, 0.1]}, ["trust.eps", "repeated"]),
    ({"strategy": ["naive"]}, ["strategy", "--strategies"]),
    ({"seed": [1, 2]}, ["seed", "--trials"]),
])
def test_a_bad_grid_is_one_line_naming_the_field(museum: Scenario, grid: dict, words: list[str]) -> None:
    with pytest.raises(ConfigError) as err:
        make_grid(museum, grid)
    message = str(err.value)
    assert "\n" not in message
    for word in words:
        assert word in message


def test_graph_files_of_a_grid_are_checked_and_made_absolute(museum: Scenario, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    maps = Path(__file__).parent / "data" / "patrolling_sim"
    monkeypatch.chdir(maps)
    base = museum.replace(map={"kind": "file", "file": str(maps / "grid.graph")}, robots={"count": 4, "poor": ["r2"]})
    grid = make_grid(base, {"map.file": ["grid.graph", "example.graph"]})
    assert grid.values == ((str(maps / "grid.graph"), str(maps / "example.graph")),)
    with pytest.raises(ConfigError, match=r"cell map\.file=.*missing\.graph"):
        make_grid(base, {"map.file": ["grid.graph", "missing.graph"]})


def test_a_value_valid_only_with_another_grid_field_is_accepted(museum: Scenario) -> None:
    grid = make_grid(museum, {"robots.poor": [["r12"]], "robots.count": [16]})
    assert grid.cells() == [{"robots.poor": ["r12"], "robots.count": 16}]
    with pytest.raises(ConfigError, match=r"cell robots\.poor=\[\"r12\"\], robots\.count=8: .*'r12'"):
        make_grid(museum, {"robots.poor": [["r12"]], "robots.count": [16, 8]})


def test_a_cell_with_more_robots_than_nodes_fails_before_any_run(museum: Scenario) -> None:
    with pytest.raises(ConfigError, match=r"cell robots\.count=40.*cannot be shared by 40 robots"):
        make_grid(museum, {"robots.count": [8, 40]})


@pytest.mark.parametrize(("arg", "words"), [
    ("trust.epsx=0.1", ["unknown field 'epsx'", "$.trust"]),
    ("trust.eps=0.1,0.9", ["trust.eps=0.9", "$.trust.eps", "<= 0.5"]),
    ("trust.eps", ["--grid", "FIELD=VALUE1,VALUE2"]),
    ("trust.eps=0.1,", ["--grid", "empty value"]),
])
def test_the_command_exits_non_zero_before_any_run(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                   arg: str, words: list[str]) -> None:
    out = tmp_path / "exp"
    code = main(["experiment", "--driver", "inprocess", "--trials", "1", "--grid", arg, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1
    for word in words:
        assert word in err
    assert not out.exists()  # nothing started, nothing written


def test_the_same_field_twice_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["experiment", "--grid", "trust.eps=0.1", "--grid", "trust.eps=0.2", "--out", str(tmp_path / "x")])
    assert code == 2 and "trust.eps: given twice" in capsys.readouterr().err


def test_the_api_refuses_a_bad_grid_before_any_run(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"^grid trust\.eps=0\.9: \$\.trust\.eps: expected a number"):
        tp.experiment(strategies=["naive"], trials=1, out=tmp_path / "exp", grid={"trust.eps": [0.1, 0.9]})
    assert not (tmp_path / "exp").exists()


GRID = {"trust.eps": [0.05, 0.2], "robots.count": [8, 4]}


@pytest.fixture(scope="module")
def sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    out = tmp_path_factory.mktemp("grid") / "sweep"
    rows = tp.experiment(Scenario.museum(duration_s=300.0), strategies=["naive", "all-perform"], trials=1,
                         out=out, grid=GRID)
    return out, rows


def test_a_small_real_sweep_in_process(sweep: tuple[Path, list[dict]]) -> None:
    out, rows = sweep
    assert len(rows) == 4 * 2 and not any(r["error"] for r in rows)
    cells = [(r["trust.eps"], r["robots.count"]) for r in rows]
    assert sorted(set(cells)) == [(0.05, 4), (0.05, 8), (0.2, 4), (0.2, 8)]
    assert all(cells.count(c) == 2 for c in set(cells))
    # each run ran its own cell's scenario
    for r in rows:
        run = json.loads((out / r["folder"] / "provenance.json").read_text())["scenario"]
        assert (run["trust"]["eps"], run["robots"]["count"], run["strategy"]) == (
            r["trust.eps"], r["robots.count"], r["strategy"])
        summary = json.loads((out / r["folder"] / "summary.json").read_text())
        assert len(summary["robots"]) == r["robots.count"]
    # results.csv: a column per grid field, first, read back exactly
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert header[:3] == ["trust.eps", "robots.count", "strategy"]
    back = read_rows(out / "results.csv")
    assert [(b["trust.eps"], b["robots.count"], b["strategy"], b["seed"]) for b in back] == [
        (r["trust.eps"], r["robots.count"], r["strategy"], r["seed"]) for r in rows]
    # summary.md: every cell's statistics under its own heading, from that cell's runs only
    md = (out / "summary.md").read_text()
    headings = [line for line in md.splitlines() if line.startswith("## Cell")]
    assert headings == ["## Cell 1: trust.eps=0.05, robots.count=8", "## Cell 2: trust.eps=0.05, robots.count=4",
                        "## Cell 3: trust.eps=0.2, robots.count=8", "## Cell 4: trust.eps=0.2, robots.count=4"]
    cell2 = md.split("## Cell 2")[1].split("## Cell 3")[0]
    naive = next(r for r in rows if r["strategy"] == "naive" and (r["trust.eps"], r["robots.count"]) == (0.05, 4))
    assert f"| naive | no | 1 | {naive['running_max_mean_s']:.1f} |" in cell2
    overview = md.split("## Grid overview")[1].split("## Cell 1")[0]
    assert f"| 2 | 0.05 | 4 | naive | no | 1 | {naive['running_max_mean_s']:.1f} | - |" in overview
    ap = next(r for r in rows if r["strategy"] == "all-perform" and (r["trust.eps"], r["robots.count"]) == (0.2, 8))
    assert f"| 3 | 0.2 | 8 | all-perform | no | 1 | {ap['running_max_mean_s']:.1f} | 1.000 |" in overview
    assert json.loads((out / "experiment.json").read_text())["cells"]["cell2"] == {"trust.eps": 0.05,
                                                                                  "robots.count": 4}


@pytest.mark.slow
def test_a_grid_draws_fig13_per_cell(sweep: tuple[Path, list[dict]]) -> None:
    names = {p.name for p in plot_path(sweep[0])}
    assert {f"fig13_running_max_cell{i}.png" for i in range(1, 5)} <= names
