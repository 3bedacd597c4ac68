"""End to end: the faithful flag of real-process runs (common/runtime/timing.py, deploy/summary.py).

One run at a time scale no machine keeps (20000x: a wall millisecond is 20 sim s) must say so: through
``trustpatrol run --strict`` it exits with code 3 after one warning line, and its ``summary.json`` has
``faithful: false`` with a reason and a smaller fitting scale. One ordinary run (the museum at 100x for
300 sim s) reports telemetry from every process and a verdict consistent with it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from trustpatrol.common.model.config import Scenario
from trustpatrol.deploy.launcher import launch

pytestmark = pytest.mark.e2e

CLI_TIMEOUT_S = 180.0  # the run lasts well under a second of wall time; the rest is starting 10 processes


def _s(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def _telemetry(summary: dict[str, Any]) -> str:
    per_process = "\n".join(
        f"  {name}: lateness p99 {_s(t.get('lateness_p99_s'))} max {_s(t.get('lateness_max_s'))} sim s "
        f"({t.get('lateness_samples')} timers), lag p99 {_s(t.get('lag_p99_s'))} max {_s(t.get('lag_max_s'))} sim s "
        f"({t.get('lag_samples')} messages, {t.get('late_messages')} late)"
        for name, t in (summary.get("timing") or {}).get("processes", {}).items())
    return (f"faithful {summary.get('faithful')}: {summary.get('faithful_reason')}; fitting scale "
            f"{summary.get('fitting_time_scale')}; load average {os.getloadavg()}\n{per_process}")


def test_a_time_scale_the_machine_cannot_keep_is_reported_and_strict_exits_3(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "trustpatrol.cli", "run", "--time-scale", "20000", "--duration", "600",
         "--out", str(out), "--quiet", "--strict"],
        capture_output=True, text=True, timeout=CLI_TIMEOUT_S)
    assert proc.returncode == 3, f"exit code {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    warnings = [line for line in proc.stderr.splitlines() if "not faithful" in line]
    assert len(warnings) == 1, proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["faithful"] is False, _telemetry(summary)
    reason = summary["faithful_reason"]
    worst = reason.split(":")[0]
    assert worst in summary["timing"]["processes"], reason  # names the process
    # central decides on stamps: what 20000x breaks is counted (late data, late moves), or a bound is named
    assert ("sim s allowed" in reason or "late" in reason) and reason in warnings[0]
    assert 0 < summary["fitting_time_scale"] < 20000
    assert f"a time scale of {summary['fitting_time_scale']:g}x would have fitted" in warnings[0]
    run = summary["timing"]["run"]
    assert run["lateness_samples"] > 0 and run["lag_samples"] > 0 and run["late_messages"] > 0
    assert max(run["lateness_p99_s"], run["lag_p99_s"]) > 1.0


def test_an_ordinary_run_reports_its_telemetry_and_a_verdict(tmp_path: Path) -> None:
    # Whether a 100x run is faithful depends on the machine's load until decisions move to event time
    # (issue 11): the test holds the telemetry and the verdict's consistency, not the verdict itself.
    scenario = Scenario.museum(duration_s=300.0, time_scale=100.0)
    summary = launch(scenario, tmp_path / "run", echo=False)
    processes = summary["timing"]["processes"]
    assert set(processes) == {"authority", *(f"r{i}" for i in range(1, 9))}
    assert all(t["lateness_samples"] > 0 and t["lag_samples"] > 0 for t in processes.values()), _telemetry(summary)
    assert all(0.0 <= t["lag_p50_s"] <= t["lag_p99_s"] <= t["lag_max_s"] for t in processes.values())
    assert isinstance(summary["faithful"], bool)
    if summary["faithful"]:
        assert summary["fitting_time_scale"] == 100.0
    else:
        assert summary["faithful_reason"] and summary["fitting_time_scale"] < 100.0, _telemetry(summary)
