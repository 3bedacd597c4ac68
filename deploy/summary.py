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

Timing fidelity (``common/runtime/timing.py``): every process of the Zenoh driver reports its timer lateness
and delivery lag in its bus counters (``timing``); the summary lists them under ``timing`` (per process, and
the run's worst of each) and judges the run: ``faithful`` is true when every process kept the bounds,
false with ``faithful_reason`` naming the worst breach otherwise, and ``fitting_time_scale`` is a time scale
that would have fitted (the run's own when it did); ``headroom_time_scale``, of a faithful run with node
moves, is the scale at which its slowest move would just have come in time had its wall lag stayed the same
(its scale / the largest share of its room a move used, ``move_room_used``: its lag from decision to arrival
over the time from its decision to the first read of the route at or after its effective time; an upper
estimate: a faster run loads the machine more; ``--time-scale auto`` probes no higher). Sim-time lateness
is wall delay x time scale, so the scale that fits is the run's scale x allowed / observed for the worst
breach, rounded down to two significant digits (conservative: an overloaded loop's wall delays also shrink
at a lower scale). The in-process driver keeps virtual time: its runs are faithful by construction.

Node idleness (``idleness``): the patrolling_sim metrics of ``common/model/idleness.py`` computed from the
authority's visit log (``visits.csv``, the same visits ``running_max_mean_s`` comes from, so the two views of
patrol quality agree on what happened; a robot killed mid-run keeps its reported visits) over every patrol
node (the union of the robots' original partitions). Per-vertex keys are the node ids as strings (JSON).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from trustpatrol.common.model.idleness import idleness_metrics
from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.runtime.run_files import write_json
from trustpatrol.common.runtime.timing import Bounds, breaches

#: ``faithful_reason`` of an in-process run.
VIRTUAL_TIME = "virtual time"
_WORST = ("lateness_p50_s", "lateness_p99_s", "lateness_max_s", "lag_p50_s", "lag_p99_s", "lag_max_s", "step_p99_s",
          "step_max_s", "window_close_max_s", "late_moves_max_s", "move_room_used")
_SUMMED = ("lateness_samples", "lag_samples", "late_messages", "duplicate_arrivals", "windows_by_watermark",
           "windows_by_lateness", "late_data", "late_moves", "late_moves_unread")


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


def idleness_section(visits: Iterable[tuple[float, int]], authority: Mapping[str, Any]) -> dict[str, Any]:
    """The summary's ``idleness``: patrolling_sim's metrics of the visit log over every patrol node.

    Args:
        visits: ``(t, node)`` of every visit the authority recorded.
        authority: the authority's summary; its robots' ``original_nodes`` (else ``nodes``) are the vertices.
    """
    vertices = sorted({int(n) for record in authority["robots"].values()
                       for n in record.get("original_nodes", record.get("nodes", ()))})
    metrics = idleness_metrics(visits, vertices)
    metrics["per_vertex"] = {str(v): m for v, m in metrics["per_vertex"].items()}
    return metrics


def read_visits(out: Path) -> list[tuple[float, int]]:
    """``(t, node)`` of every row of a run folder's ``visits.csv`` (none if the file is absent)."""
    path = out / "visits.csv"
    if not path.exists():
        return []
    with path.open(newline="") as handle:
        return [(float(row["t"]), int(row["node"])) for row in csv.DictReader(handle)]


def build_summary(authority: Mapping[str, Any], robots: Mapping[str, Mapping[str, Any]],
                  meta: Mapping[str, Any], visits: Iterable[tuple[float, int]] | None = None) -> dict[str, Any]:
    """The run's summary from its parts in memory: the one place that assembles ``summary.json``.

    Args:
        authority: what ``authority.json`` holds: ``AuthorityCore.summary(now)``, plus ``bus`` (the
            process's bus counters) when the authority ran as a process.
        robots: robot id -> what ``robots/<id>.json`` holds (``pid``, ``nodes``, ``visits``, ``counters``,
            ``bus``; missing keys count as absent or zero).
        meta: what only the driver knows (seed, wall time, time scale, driver, run id, the message counts
            of a driver whose cores have no bus, ...); it wins over the authority's values.
        visits: ``(t, node)`` of every visit the authority recorded (its ``visits.csv``); None: no
            ``idleness`` section (its value is None).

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
    reports = {"authority": _event_time((authority.get("bus") or {}).get("timing"), auth_counters),
               **{rid: _event_time((own.get("bus") or {}).get("timing"), own.get("counters") or {})
                  for rid, own in robots.items()}}
    timing = judge_timing(reports, time_scale=meta.get("time_scale"), virtual=meta.get("driver") == "inprocess")
    summary = {
        "strategy": authority["strategy"],
        "seed": meta.get("seed"),
        "duration_s": meta.get("duration_s"),
        "wall_s": meta.get("wall_s"),
        "time_scale": meta.get("time_scale"),
        "driver": meta.get("driver"),
        "run_id": meta.get("run_id"),
        "faithful": timing["faithful"],
        "faithful_reason": timing["faithful_reason"],
        "fitting_time_scale": timing["fitting_time_scale"],
        "headroom_time_scale": timing.get("headroom_time_scale"),
        "max_refresh_s": authority["max_refresh_s"],
        "running_max_mean_s": authority.get("running_max_mean_s"),
        "running_max_std_s": authority.get("running_max_std_s"),
        "patrol_period_s": authority.get("patrol_period_s"),
        "robots": out_robots,
        "reassignments": authority["reassignments"],
        "transitions": authority.get("transitions", []),
        "idleness": idleness_section(visits, authority) if visits is not None else None,
        "messages": messages,
        "timing": timing["timing"],
        "authority_counters": authority.get("counters", {}),
    }
    summary.update({k: v for k, v in meta.items() if k not in summary and k != "messages"})
    return _clean(summary)


def _event_time(report: Mapping[str, Any] | None, counters: Mapping[str, Any]) -> dict[str, Any] | None:
    """A process's timing report with its core's event-time counts (``timing.EVENT_COUNTS``) added.

    The authority's: periods closed by watermark and by lateness, visits after their window and trust queries
    and assist claims answered by lateness (``late_data``);
    a robot's: node moves after their effective time (``late_moves``; ``late_moves_unread``, telemetry, those
    that came before the route was read and so applied as of their effective time), and its local monitor's checks
    closed by lateness and visits heard after their check or never heard (``late_data``).
    """
    if not report:
        return None
    out = dict(report)
    if "windows_closed_by_watermark" in counters or "visits_after_close" in counters:
        out["windows_by_watermark"] = int(counters.get("windows_closed_by_watermark", 0))
        out["windows_by_lateness"] = int(counters.get("windows_closed_by_lateness", 0))
        out["late_data"] = int(counters.get("visits_after_close", 0)) + int(  # and asks answered by lateness
            counters.get("queries_by_lateness", 0)) + int(counters.get("claims_by_lateness", 0))
        out["window_close_max_s"] = float(counters.get("window_close_max_s", 0.0))  # how long after its end
    if "late_moves" in counters:
        out["late_moves"] = int(counters["late_moves"])
        out["late_moves_unread"] = int(counters.get("late_moves_unread", 0))  # telemetry: as of their time
        for key in ("late_moves_max_s", "move_room_used", "move_apply_delay_s"):  # the fitting scale
            if key in counters:
                out[key] = float(counters[key])
        if "monitor_checks_by_lateness" in counters:
            out["windows_by_lateness"] = int(counters["monitor_checks_by_lateness"])
            out["late_data"] = int(counters.get("monitor_visits_after_check", 0)) + int(
                counters.get("monitor_visits_missed", 0))
    return out


def judge_timing(reports: Mapping[str, Mapping[str, Any] | None], *, time_scale: float | None,
                 virtual: bool = False) -> dict[str, Any]:
    """The run's ``timing`` section and its verdict, from each process's ``timing`` report.

    Args:
        reports: process name -> its ``Timing.report()`` (None or empty for a process without one).
        time_scale: the run's time scale (None if unknown: then no fitting scale).
        virtual: the run kept virtual time (the in-process driver): faithful by construction.

    Returns:
        ``{"timing": {"processes": ..., "run": ...}, "faithful": bool | None, "faithful_reason": str,
        "fitting_time_scale": float | None}``; ``faithful`` is None when no process reported timing.
    """
    if virtual:
        return {"timing": {"processes": {}, "run": None}, "faithful": True, "faithful_reason": VIRTUAL_TIME,
                "fitting_time_scale": None}
    processes = {name: dict(report) for name, report in reports.items() if report}
    section = {"processes": processes, "run": _worst(processes.values()) if processes else None}
    if not processes:
        return {"timing": section, "faithful": None, "faithful_reason": "no timing telemetry in the process files",
                "fitting_time_scale": None}
    found = [(name, breach) for name, report in processes.items() for breach in breaches(report)]
    if not found:
        bounds = next(iter(processes.values()))
        p99, top = bounds.get("allowed_p99_s", Bounds().p99_s), bounds.get("allowed_max_s", Bounds().max_s)
        reason = f"every process within p99 {p99:g} sim s and max {top:g} sim s of timer lateness and delivery lag"
        if any("late_data" in r or "late_moves" in r for r in processes.values()):
            reason = (f"every process within p99 {p99:g} sim s and max {top:g} sim s of timer lateness and p99 "
                      f"{bounds.get('allowed_lag_p99_s', p99):g} sim s of delivery lag; no late data, no late move")
            if not bounds.get("arrival_judged", True):
                reason = "every decision on stamps: no late data, no late move"
        return {"timing": section, "faithful": True, "fitting_time_scale": time_scale, "faithful_reason": reason,
                "headroom_time_scale": _headroom(processes.values(), time_scale)}
    name, worst = max(found, key=lambda item: item[1].ratio)
    out_of_bounds = len({n for n, _ in found})
    reason = f"{name}: {worst.describe()} ({out_of_bounds} of {len(processes)} processes out of bounds)"
    fitting = _round_down(time_scale / worst.ratio) if time_scale else None
    return {"timing": section, "faithful": False, "faithful_reason": reason, "fitting_time_scale": fitting}


def _headroom(reports: Iterable[Mapping[str, Any]], time_scale: float | None) -> float | None:
    """The scale at which the slowest node move of a faithful run would just have come in time (None: no move,
    or no scale): see the module docstring."""
    used = [float(r["move_room_used"]) for r in reports if r.get("move_room_used")]
    if not time_scale or not used:
        return None
    return _round_down(time_scale / max(used))


def _worst(reports: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """The run's worst of each statistic over its processes, and the sample counts summed."""
    reports = list(reports)
    out: dict[str, Any] = {}
    for key in _WORST:
        values = [r[key] for r in reports if r.get(key) is not None]
        out[key] = max(values) if values else None
    for key in _SUMMED:
        out[key] = sum(int(r.get(key) or 0) for r in reports)
    return out


def _round_down(value: float) -> float:
    """``value`` rounded down to two significant digits (23.8 -> 23, 6.67 -> 6.6, 4321 -> 4300)."""
    if value <= 0 or not math.isfinite(value):
        return 0.0
    exponent = math.floor(math.log10(value)) - 1
    digits = math.floor(value / 10.0 ** exponent + 1e-9)  # 0.3 / 0.01 is 29.999...
    return round(digits * 10.0 ** exponent, max(0, -exponent))


def faithful_warning(summary: Mapping[str, Any]) -> str | None:
    """The one-line warning of a run that was not faithful (None for a faithful or an unjudged run)."""
    if summary.get("faithful") is not False:
        return None
    line = f"run not faithful to its time scale: {summary.get('faithful_reason')}"
    fitting, scale = summary.get("fitting_time_scale"), summary.get("time_scale")
    if fitting is not None:
        line += f"; a time scale of {fitting:g}x would have fitted"
        if scale is not None:
            line += f" (this run: {scale:g}x)"
    return line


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
    summary = build_summary(authority, robots, meta, read_visits(out))
    write_json(out / "summary.json", summary)
    return summary
