"""What both halves of the benchmark share: the scenario of a team size, the figures every run reports.

The in-process half (``bench/benchmark.py``) and the multi-process half (``bench/processes.py``) build their
runs with :func:`scenario_for`, measure peak memory with :func:`hwm_kb`, round-trip times with
:func:`percentile`, and hand :func:`decisions` to the cross-check against the in-process reference.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from trustpatrol.common.model.config import Scenario, default_scenario_path, load_scenario, override
from trustpatrol.common.model.maps import grid_for_team

__all__ = ["build_of", "decisions", "hwm_kb", "percentile", "scenario_for"]

BUILD_PROBE = "from trustpatrol import _native; print(_native.state())"


def build_of(python: str, folder: Path) -> str:
    """The build a tree's interpreter runs (``pure``, ``compiled``, ``stale``: docs/compiled.md; ``pure`` for a tree
    from before the compiled build)."""
    import subprocess

    out = subprocess.run([python, "-c", BUILD_PROBE], cwd=folder, capture_output=True, text=True)
    return out.stdout.strip() if out.returncode == 0 else "pure"


def scenario_for(team: int, duration: float, scale: float, folder: Path, strategy: str = "central") -> Scenario:
    """The benchmark scenario of ``team`` robots (8: the museum; else a room grid written into ``folder``), seed 1."""
    updates: dict[str, Any] = {"strategy": strategy, "duration_s": duration, "time_scale": scale, "seed": 1,
                               "robots.count": team}
    if team != 8:
        path = folder / f"grid{team}.json"
        if not path.exists():
            grid_for_team(team).save_json(path)
        updates.update({"map.kind": "file", "map.file": str(path)})
    return override(load_scenario(default_scenario_path()), updates)


def percentile(values: list[float], q: float) -> float:
    """The nearest-rank ``q``-th percentile of ``values`` (NaN for none)."""
    if not values:
        return math.nan
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, max(0, math.ceil(q / 100.0 * len(ordered)) - 1))]


def decisions(summary: dict[str, Any]) -> dict[str, Any]:
    """The parts of a run's summary compared with the in-process reference."""
    keys = ("patrol_period_s", "max_refresh_s", "transitions", "reassignments", "running_max_mean_s")
    return {k: summary[k] for k in keys}


def hwm_kb(pid: int) -> float:
    """Peak resident memory (VmHWM, kB) of process ``pid``; 0 once it is gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return float(line.split()[1])
    except OSError:
        pass
    return 0.0
