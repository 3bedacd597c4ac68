"""Replay: a finished run folder as one dashboard document, sent once; the page plays it.

Read: ``visits.csv``, ``trust.csv``, ``team.csv``, ``reassignments.csv``, ``transitions.csv``,
``summary.json`` (the failures) and ``robots/<id>_poses.csv``. The scenario comes from ``scenario.json``
(multi-process runs), else ``provenance.json`` (API runs), else the shipped museum scenario with the
summary's strategy, seed, duration and team size (a CLI in-process run writes neither file).

Bounded: poses are thinned to at most :data:`MAX_POSES` samples in all (every k-th sample per robot;
the page interpolates between them), values are rounded to what the page can show (1 ms, 1 mm). Visits,
trust rows and events are kept whole: each node's idleness needs every visit.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

import msgspec

from trustpatrol.common.model.config import ConfigError, Scenario, default_scenario_path, load_scenario, override
from trustpatrol.common.model.world import build_world
from trustpatrol.common.runtime.run_files import load_run_scenario
from trustpatrol.deploy.dashboard import events
from trustpatrol.deploy.dashboard.scene import build_scene

#: Pose samples sent for the whole run, all robots together.
MAX_POSES = 150_000


class NotARunFolder(ValueError):
    """The folder holds no finished run (no ``summary.json``)."""


def folder_scenario(folder: Path) -> tuple[Scenario, str]:
    """The scenario of the run in ``folder`` and where it was read from.

    Raises:
        ConfigError: ``scenario.json`` or the provenance record is there but invalid.
    """
    path = folder / "scenario.json"
    if path.exists():
        return load_run_scenario(path), str(path)
    provenance = folder / "provenance.json"
    if provenance.exists():
        record = json.loads(provenance.read_text())
        try:
            return msgspec.convert(record["scenario"], Scenario), str(provenance)
        except (KeyError, msgspec.ValidationError) as err:
            raise ConfigError(f"{provenance}: scenario: {err}") from err
    base = load_scenario(default_scenario_path())
    summary_path = folder / "summary.json"
    if not summary_path.exists():
        return base, "shipped museum scenario (no scenario.json in the run folder yet)"
    summary = json.loads(summary_path.read_text())
    robots = summary.get("robots") or {}
    updates: dict[str, Any] = {k: summary[k] for k in ("strategy", "seed", "duration_s") if summary.get(k) is not None}
    if robots:
        updates["robots.count"] = len(robots)
        updates["robots.poor"] = [r for r, info in robots.items() if info.get("poor_performer")]
    return override(base, updates, source=str(summary_path)), "shipped museum scenario + summary.json"


def _rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def _num(value: str, digits: int = 3) -> float | None:
    x = float(value)
    return round(x, digits) if math.isfinite(x) else None


def _flag(value: str) -> int:
    return 1 if value.strip().lower() in ("true", "1") else 0


def _columns(rows: list[list[Any]], width: int) -> list[list[Any]]:
    return [list(column) for column in zip(*rows)] if rows else [[] for _ in range(width)]


def _poses(folder: Path, robots: list[str], budget: int) -> dict[str, list[list[float]]]:
    out: dict[str, list[list[float]]] = {}
    per_robot = max(200, budget // max(1, len(robots)))
    for rid in robots:
        rows = _rows(folder / "robots" / f"{rid}_poses.csv")
        step = max(1, math.ceil(len(rows) / per_robot))
        kept = rows[::step]
        if rows and kept[-1] is not rows[-1]:
            kept.append(rows[-1])  # the last pose, so the robot ends where it ended
        out[rid] = _columns([[_num(r["t"]), _num(r["x"]), _num(r["y"]), _num(r["theta"])] for r in kept], 4)
    return out


def _events(folder: Path, summary: dict[str, Any], duration: float) -> list[events.Event]:
    found = [events.run(0.0, "run start")]
    for r in _rows(folder / "transitions.csv"):
        found.append(events.transition(float(r["t"]), r["robot"], bool(_flag(r["to_trusted"])),
                                       float(r["tau"]), float(r["gamma"])))
    for r in _rows(folder / "reassignments.csv"):
        found.append(events.move(float(r["t"]), int(r["node"]), r["from"], r["to"], r["reason"]))
    for rid, info in (summary.get("robots") or {}).items():
        if info.get("failed") and info.get("failed_at") is not None:
            found.append(events.failed(float(info["failed_at"]), rid))
    found.append(events.run(duration, "run end"))
    found.sort(key=lambda e: e[0])  # stable: same-time events keep the order above
    return [[round(e[0], 3), *e[1:]] for e in found]


def load_replay(folder: Path, *, reference: dict[str, Any] | None = None,
                max_poses: int = MAX_POSES) -> dict[str, Any]:
    """The dashboard document of the finished run in ``folder``.

    Raises:
        NotARunFolder: no ``summary.json``.
        ConfigError: an invalid scenario file.
    """
    summary_path = folder / "summary.json"
    if not summary_path.exists():
        raise NotARunFolder(f"{folder}: no summary.json (not a finished run folder)")
    summary = json.loads(summary_path.read_text())
    scenario, source = folder_scenario(folder)
    scene = build_scene(scenario, build_world(scenario), reference=reference, source=source)
    robots = scene["robots"]
    visits = [[_num(r["t"]), r["robot"], int(r["node"]), _num(r["refresh_s"])]
              for r in _rows(folder / "visits.csv")]
    trust = [[_num(r["t"]), r["robot"], _num(r["alpha"]), _num(r["beta"]), _num(r["tau"], 4),
              _num(r["gamma"], 4), _flag(r["trusted"])] for r in _rows(folder / "trust.csv")]
    team = [[_num(r["t"]), _num(r["running_max_s"])] for r in _rows(folder / "team.csv")]
    moves = [[_num(r["t"]), int(r["node"]), r["to"]] for r in _rows(folder / "reassignments.csv")]
    duration = float(summary.get("duration_s") or scenario.duration_s)
    return {
        "mode": "replay",
        "scene": scene,
        "run": {"id": summary.get("run_id", ""), "folder": str(folder), "end_s": duration,
                "driver": summary.get("driver", "")},
        "now": duration,
        "series": {"poses": _poses(folder, robots, max_poses), "visits": _columns(visits, 4),
                   "trust": _columns(trust, 7), "team": _columns(team, 2), "moves": _columns(moves, 3)},
        "events": _events(folder, summary, duration),
        "final": {"max_refresh_s": summary.get("max_refresh_s"),
                  "running_max_mean_s": summary.get("running_max_mean_s")},
    }
