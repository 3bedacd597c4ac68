"""The run's summary, assembled in one place: ``build_summary`` from the parts in memory (the in-process
driver), ``merge_summary`` from the per-process files of a run folder (the launcher, ``trustpatrol merge``).

Layout of a run folder::

    summary.json          the run at a glance (merged by the launcher or the in-process driver)
    visits.csv            t,robot,node,refresh_s as the authority recorded them
    trust.csv             t,robot,alpha,beta,tau,gamma,trusted
    reassignments.csv, transitions.csv, monitor.csv
    authority.json        the authority's own summary and counters
    robots/<id>.csv       t,robot,node: the visits the robot made (its ground truth)
    robots/<id>_poses.csv t,x,y,theta: its trajectory
    robots/<id>.json      its pid, final nodes and counters
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.runtime.run_files import write_json


def _clean(value: Any) -> Any:
    """The value as JSON holds it: non-finite floats become None, tuples lists (so both ways agree)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def _bus_total(bus: Mapping[str, Any], key: str) -> int:
    value = bus.get(key, 0)
    return value if isinstance(value, int) else int(value.get("total", 0))


def build_summary(authority: Mapping[str, Any], robots: Mapping[str, Mapping[str, Any]],
                  meta: Mapping[str, Any]) -> dict[str, Any]:
    """The run's summary from its parts in memory: the one place that assembles ``summary.json``.

    Args:
        authority: what ``authority.json`` holds: ``AuthorityCore.summary(now)``, plus ``bus`` (the
            process's bus counters) when the authority ran as a process.
        robots: robot id -> what ``robots/<id>.json`` holds (``pid``, ``nodes``, ``visits``, ``counters``,
            ``bus``; missing keys count as absent or zero).
        meta: what only the driver knows (seed, wall time, time scale, driver, run id, the message counts
            of a driver whose cores have no bus, ...); it wins over the authority's values.

    Returns:
        The summary, JSON-ready (non-finite numbers as None); the caller writes it.
    """
    out_robots: dict[str, Any] = {}
    for rid, record in authority["robots"].items():
        own = robots.get(rid, {})
        out_robots[rid] = {"pid": own.get("pid"), **record,
                           "visits_reported": own.get("visits"), "robot_counters": own.get("counters", {})}
    buses = [own.get("bus") or {} for own in robots.values()] + [authority.get("bus") or {}]
    messages = {key: sum(_bus_total(bus, key) for bus in buses) for key in ("published", "received", "malformed")}
    # delivery counters of the acknowledgement scheme, summed over every process
    counters = [own.get("counters") or {} for own in robots.values()]
    auth_counters = authority.get("counters") or {}
    messages["injected_drops"] = sum(int(bus.get("injected_drops", 0)) for bus in buses)
    messages["retransmissions"] = sum(int(c.get("retransmissions", 0)) for c in counters) + int(
        auth_counters.get("retransmissions", 0))
    messages["duplicates_ignored"] = sum(int(c.get("duplicates_ignored", 0)) for c in counters) + int(
        auth_counters.get("duplicates", 0))
    messages["given_up"] = sum(int(c.get("given_up", 0)) for c in counters) + int(auth_counters.get("given_up", 0))
    messages["first_sends"] = sum(int(c.get("first_sends", 0)) for c in counters) + int(
        auth_counters.get("first_sends", 0))
    messages["retransmissions_per_first_send"] = (
        messages["retransmissions"] / messages["first_sends"] if messages["first_sends"] else 0.0)
    # publications dropped by a full process inbox (common/runtime/inbox.py), and the deepest it got
    messages["inbox_dropped"] = sum(int(bus.get("inbox_dropped", 0)) for bus in buses)
    messages["inbox_max_depth"] = max((int(bus.get("inbox_max_depth", 0)) for bus in buses), default=0)
    if meta.get("messages"):
        messages = {**messages, **meta["messages"]}
    summary = {
        "strategy": authority["strategy"],
        "seed": meta.get("seed"),
        "duration_s": meta.get("duration_s"),
        "wall_s": meta.get("wall_s"),
        "time_scale": meta.get("time_scale"),
        "driver": meta.get("driver"),
        "run_id": meta.get("run_id"),
        "max_refresh_s": authority["max_refresh_s"],
        "running_max_mean_s": authority.get("running_max_mean_s"),
        "running_max_std_s": authority.get("running_max_std_s"),
        "patrol_period_s": authority.get("patrol_period_s"),
        "robots": out_robots,
        "reassignments": authority["reassignments"],
        "transitions": authority.get("transitions", []),
        "messages": messages,
        "authority_counters": authority.get("counters", {}),
    }
    summary.update({k: v for k, v in meta.items() if k not in summary and k != "messages"})
    return _clean(summary)


def read_parts(out: Path) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """The per-process files of a run folder: ``authority.json`` and robot id -> ``robots/<id>.json``."""
    authority = json.loads((out / "authority.json").read_text())
    robot_files = sorted((out / "robots").glob("*.json"), key=lambda p: robot_sort_key(p.stem))
    return authority, {p.stem: json.loads(p.read_text()) for p in robot_files}


def merge_summary(out: Path, meta: dict[str, Any]) -> dict[str, Any]:
    """Join ``authority.json`` and every ``robots/<id>.json`` into ``summary.json`` and return it.

    ``meta``: see :func:`build_summary`.
    """
    authority, robots = read_parts(out)
    summary = build_summary(authority, robots, meta)
    write_json(out / "summary.json", summary)
    return summary
