"""The files of a run folder that one process writes or reads itself.

The effective scenario (``scenario.json``, written once by the launcher, read by every process), the
authority's tables and ``authority.json``, and each robot's ``robots/<id>.*``. Joining them into
``summary.json`` is the run layer's job (``deploy/summary.py``).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import msgspec

from trustpatrol.common.model.config import ConfigError, Scenario, load_scenario


def write_run_scenario(path: Path, scenario: Scenario) -> None:
    """Write ``scenario`` (after every override) as JSON, so all processes run the same one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(msgspec.json.format(msgspec.json.encode(scenario), indent=2) + b"\n")


def load_run_scenario(path: Path) -> Scenario:
    """Read a run's ``scenario.json`` (or any scenario TOML)."""
    if path.suffix == ".toml":
        return load_scenario(path)
    try:
        return msgspec.json.decode(path.read_bytes(), type=Scenario)
    except FileNotFoundError as err:
        raise ConfigError(f"{path}: no such scenario file") from err
    except (msgspec.ValidationError, msgspec.DecodeError) as err:
        raise ConfigError(f"{path}: {err}") from err


def write_csv(path: Path, rows: list[list[object]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        csv.writer(handle).writerows(rows)


def write_poses(path: Path, trajectory: Iterable[tuple[float, float, float, float]]) -> None:
    """A trajectory as CSV, ``t,x,y,theta`` to 4 decimals: the bytes ``write_csv`` writes (a number needs no
    quotes), one format per row instead of four plus a list (14,400 rows of a museum run: 50 -> 10 ms)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        handle.write("t,x,y,theta\r\n")
        handle.writelines(["%.4f,%.4f,%.4f,%.4f\r\n" % row for row in trajectory])


def write_json(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, sort_keys=False, allow_nan=False) + "\n")
    tmp.replace(path)


def write_authority(out: Path, core: Any, now: float, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The authority's tables and its summary (``authority.json``)."""
    for name, rows in core.records.csv_tables().items():
        write_csv(out / name, rows)
    summary = core.summary(now)
    summary.update(extra or {})
    write_json(out / "authority.json", summary)
    return summary


def write_robot(out: Path, core: Any, *, pid: int, bus_counters: dict[str, Any],
                incarnation: int = 0) -> dict[str, Any]:
    """One robot's ground-truth visit log, trajectory and counters; returns its record (``robots/<id>.json``).

    ``incarnation``: how often the robot had joined the run before this process (0: its first start);
    a restarted robot's files hold this process's visits only.
    """
    rid = core.node_id
    write_csv(out / "robots" / f"{rid}.csv",
               [["t", "robot", "node"]] + [[repr(t), rid, node] for t, node in core.visit_log])
    write_poses(out / "robots" / f"{rid}_poses.csv", core.trajectory)
    record = {"robot": rid, "pid": pid, "nodes": list(core.nodes), "visits": len(core.visit_log),
              "counters": core.counters, "bus": bus_counters, "incarnation": incarnation}
    write_json(out / "robots" / f"{rid}.json", record)
    return record
