"""Result files of a run: each process writes its own part, ``merge_summary`` joins them.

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
from pathlib import Path
from typing import Any

from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.runtime.run_files import write_json


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def merge_summary(out: Path, meta: dict[str, Any]) -> dict[str, Any]:
    """Join ``authority.json`` and every ``robots/<id>.json`` into ``summary.json``.

    ``meta`` carries what only the driver knows (seed, wall time, time scale, driver, message
    counts of processes that are not cores, ...); it wins over the authority's values.
    """
    authority = json.loads((out / "authority.json").read_text())
    robot_files = sorted((out / "robots").glob("*.json"), key=lambda p: robot_sort_key(p.stem))
    robot_info = {p.stem: json.loads(p.read_text()) for p in robot_files}
    robots: dict[str, Any] = {}
    for rid, record in authority["robots"].items():
        own = robot_info.get(rid, {})
        robots[rid] = {"pid": own.get("pid"), **record,
                       "visits_reported": own.get("visits"), "robot_counters": own.get("counters", {})}
    messages = {"published": 0, "received": 0, "malformed": 0}
    for info in list(robot_info.values()) + [{"bus": authority.get("bus", {})}]:
        bus = info.get("bus") or {}
        for key in messages:
            value = bus.get(key, 0)
            messages[key] += value if isinstance(value, int) else int(value.get("total", 0))
    # delivery counters of the acknowledgement scheme, summed over every process
    counters = [own.get("counters") or {} for own in robot_info.values()]
    auth_counters = authority.get("counters") or {}
    messages["injected_drops"] = sum(int((info.get("bus") or {}).get("injected_drops", 0))
                                     for info in list(robot_info.values()) + [{"bus": authority.get("bus", {})}])
    messages["retransmissions"] = sum(int(c.get("retransmissions", 0)) for c in counters) + int(
        auth_counters.get("retransmissions", 0))
    messages["duplicates_ignored"] = sum(int(c.get("duplicates_ignored", 0)) for c in counters) + int(
        auth_counters.get("duplicates", 0))
    messages["given_up"] = sum(int(c.get("given_up", 0)) for c in counters) + int(auth_counters.get("given_up", 0))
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
        "robots": robots,
        "reassignments": authority["reassignments"],
        "transitions": authority.get("transitions", []),
        "messages": messages,
        "authority_counters": authority.get("counters", {}),
    }
    summary.update({k: v for k, v in meta.items() if k not in summary and k != "messages"})
    summary = _clean(summary)
    write_json(out / "summary.json", summary)
    return summary
