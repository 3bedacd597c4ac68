"""``trustpatrol experiment --retry-unfaithful``: a run that reports faithful false is run again, and marked."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import msgspec
import pytest

from trustpatrol.common.model.config import Scenario
from trustpatrol.deploy import launcher
from trustpatrol.experiments.runner import RunSpec, execute_spec


@pytest.fixture(scope="module")
def summary(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    scenario = Scenario.museum(duration_s=200.0)
    return launcher.execute_run(scenario, tmp_path_factory.mktemp("ref"), driver="inprocess")


def job(out: Path, retries: int) -> dict[str, Any]:
    spec = RunSpec(strategy="central", noise=False, trial=1, seed=1)
    return {"spec": asdict(spec), "out": str(out), "driver": "zenoh", "twin": False, "cell": {},
            "retry_unfaithful": retries, "scenario": msgspec.json.encode(Scenario.museum(duration_s=200.0))}


def fake_runs(monkeypatch: pytest.MonkeyPatch, summary: dict[str, Any], verdicts: list[bool]) -> list[Path]:
    folders: list[Path] = []

    def execute_run(scenario: Scenario, folder: Path, **_: Any) -> dict[str, Any]:
        folders.append(folder)
        folder.mkdir(parents=True, exist_ok=True)
        faithful = verdicts[len(folders) - 1]
        return {**summary, "faithful": faithful, "faithful_reason": "ok" if faithful else "late data: 3"}

    monkeypatch.setattr(launcher, "execute_run", execute_run)
    return folders


def test_an_unfaithful_run_is_run_again_until_faithful(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                       summary: dict[str, Any]) -> None:
    folders = fake_runs(monkeypatch, summary, [False, False, True])
    result = execute_spec(job(tmp_path, 3))
    assert [f.name for f in folders] == ["trial1", "trial1-rerun1", "trial1-rerun2"]
    assert result["row"]["reruns"] == 2 and result["row"]["faithful"] is True
    assert result["row"]["folder"] == "central/trial1-rerun2" and result["warning"] is None


def test_reruns_stop_at_the_bound_and_the_row_says_so(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                      summary: dict[str, Any]) -> None:
    folders = fake_runs(monkeypatch, summary, [False, False, False, True])
    result = execute_spec(job(tmp_path, 2))
    assert len(folders) == 3 and result["row"]["reruns"] == 2 and result["row"]["faithful"] is False
    assert "late data: 3" in result["warning"]
    folders = fake_runs(monkeypatch, summary, [False])
    assert execute_spec(job(tmp_path / "none", 0))["row"]["reruns"] == 0 and len(folders) == 1
