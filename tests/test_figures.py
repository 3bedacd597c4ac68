"""Figures from a small in-process run folder and from an experiment folder: non-empty PNG files."""

from __future__ import annotations

from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # renders the figures of whole runs

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.runtime.run_files import write_run_scenario
from trustpatrol.deploy.inprocess import InProcessRun
from trustpatrol.experiments.rows import row_from_summary, write_rows
from trustpatrol.experiments.figures import plot_path

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def run_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("fig") / "central" / "trial1"
    scenario = override(load_scenario(default_scenario_path()), {"strategy": "central", "duration_s": 900.0})
    summary = InProcessRun(scenario).run().write(folder)
    write_run_scenario(folder / "scenario.json", scenario)
    assert summary["reassignments"], "the run should hold a reassignment to draw"
    return folder


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data.startswith(PNG) and len(data) > 5000, path


def test_plot_of_a_run_folder(run_folder: Path) -> None:
    paths = plot_path(run_folder)
    assert sorted(p.name for p in paths) == [
        "fig5_trust.png", "fig6_assignments.png", "fig7_trajectories.png", "fig8_refresh.png"]
    for path in paths:
        assert path.parent == run_folder / "figures"
        assert_png(path)


def test_plot_of_an_experiment_folder(run_folder: Path) -> None:
    root = run_folder.parent.parent
    summary = __import__("json").loads((run_folder / "summary.json").read_text())
    rows = [row_from_summary(summary, noise=False, trial=1, folder="central/trial1")]
    rows.append({**rows[0], "strategy": "naive", "trial": 1, "running_max_mean_s": 200.0, "folder": "missing"})
    write_rows(root / "results.csv", rows)
    paths = plot_path(root)
    names = sorted(p.name for p in paths)
    assert names == ["fig13_running_max.png", "fig5_trust_central.png", "fig6_assignments_central.png",
                     "fig7_trajectories_central.png", "fig8_refresh_central.png"]
    for path in paths:
        assert_png(path)


def test_plot_of_a_folder_without_results(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="results.csv"):
        plot_path(tmp_path)
