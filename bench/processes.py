"""The multi-process half of the benchmark: one launched run, sampled from /proc and queried while it runs.

:func:`run_processes` launches the scenario as separate processes (``deploy/launcher.py``) while a
:class:`Sampler` thread reads every child's VmHWM and utime + stime from /proc every ``SAMPLE_S`` wall
seconds, and a query client sends trust queries to the running authority through the router. The run's
decisions are cross-checked against the in-process reference (``deploy/crosscheck.py``).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from bench.measuring import decisions, hwm_kb, percentile, scenario_for

__all__ = ["SAMPLE_S", "Sampler", "run_processes"]

SAMPLE_S = 0.25
CLK_TCK = os.sysconf("SC_CLK_TCK")
#: The module a child runs -> its role in the figures.
ROLES = {"trustpatrol.authority": "authority", "trustpatrol.agents": "robot", "trustpatrol.deploy.router": "router"}


class Sampler(threading.Thread):
    """Every SAMPLE_S: VmHWM and utime + stime of each child process of this one, by role."""

    def __init__(self) -> None:
        super().__init__(name="bench-sampler", daemon=True)
        self.stop = threading.Event()
        self.procs: dict[int, dict[str, Any]] = {}

    def run(self) -> None:
        me = str(os.getpid())
        while not self.stop.wait(SAMPLE_S):  # a sampling period, not a synchronisation
            for entry in os.scandir("/proc"):
                if not entry.name.isdigit():
                    continue
                try:
                    stat = Path(f"/proc/{entry.name}/stat").read_text()
                    fields = stat[stat.rindex(")") + 2:].split()
                    if fields[1] != me:  # ppid
                        continue
                    pid = int(entry.name)
                    info = self.procs.setdefault(pid, {"role": _role(pid), "hwm_kb": 0.0, "first": time.monotonic()})
                    info["hwm_kb"] = max(info["hwm_kb"], hwm_kb(pid))
                    info["cpu_s"] = (int(fields[11]) + int(fields[12])) / CLK_TCK
                    info["last"] = time.monotonic()
                except (OSError, ValueError, IndexError):
                    continue


def _role(pid: int) -> str:
    """The role of a child by the module it runs (``python -m MODULE``, as the launcher starts it)."""
    args = [a.decode(errors="replace") for a in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")]
    module = args[args.index("-m") + 1] if "-m" in args[:-1] else ""
    return ROLES.get(module, "other")


async def _query_client(launch: Any, rtts: list[float], done: asyncio.Event) -> None:
    """Trust queries to the running authority, 20 per wall second, until the run ends.

    Each query is stamped with the run's sim time (from the authority's RunStart, 0 before it): the
    authority measures every stamped input's delivery lag, and queries stamped 0 made ``make bench``
    report a lag p99 of about 1640 sim s at 300x (each query "arrived" its whole sim age late).
    """
    from trustpatrol.common.runtime.bus import Bus
    from trustpatrol.common.runtime.sim_clock import SimClock
    from trustpatrol.common.wire import keys
    from trustpatrol.common.wire.messages import RunStart, TrustQuery, decode, encode

    while "router" not in launch.children or not launch.children["router"].ready.is_set():
        if done.is_set():
            return
        await asyncio.sleep(0.05)  # the launcher offers no event for "router started"; a benchmark may poll
    endpoint = launch.children["router"].ready_line.split()[2]
    clock: list[SimClock] = []

    async def follow_start(subscription: Any) -> None:
        async for sample in subscription:
            msg = decode(sample.payload)
            if isinstance(msg, RunStart):
                clock.append(SimClock(msg.epoch_wall, msg.time_scale))
                return

    async with Bus.open(connect=[endpoint], name="bench-query") as bus:
        starts = asyncio.create_task(follow_start(bus.subscribe(keys.control(launch.run_id))))
        seq = 0
        try:
            while not done.is_set():
                seq += 1
                now = max(0.0, clock[0].now()) if clock else 0.0
                payload = encode(TrustQuery(sender="bench", seq=seq, t=now, subjects=[]))
                t0 = time.perf_counter()
                replies = await bus.query(keys.trust_query(launch.run_id), payload, timeout=1.0)
                if replies and replies[0].ok:
                    rtts.append(time.perf_counter() - t0)
                try:
                    await asyncio.wait_for(done.wait(), 0.05)
                except TimeoutError:
                    pass
        finally:
            starts.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await starts


async def _launch_with_client(scenario: Any, out: Path) -> tuple[dict[str, Any], list[float]]:
    from trustpatrol.deploy.launcher import Launch

    launch = Launch(scenario, out, echo=False)
    done = asyncio.Event()
    rtts: list[float] = []
    client = asyncio.create_task(_query_client(launch, rtts, done))
    try:
        summary = await launch.run()
    finally:
        done.set()
        await client
    return summary, rtts


def run_processes(team: int, duration: float, scale: float, strategy: str, folder: Path,
                  reference: dict[str, Any] | None) -> dict[str, Any]:
    """One multi-process run with its figures; a run that fails to start or end is a row that says so."""
    from trustpatrol.deploy.errors import LaunchError

    try:
        return _run_processes(team, duration, scale, strategy, folder, reference)
    except LaunchError as err:
        first = str(err).splitlines()[0]
        print(f"  {team} robots at {scale:g}x failed: {first}", file=sys.stderr, flush=True)
        return {"match": False, "given_up": 0, "problems": [f"launch failed: {first}"], "run_wall_s": math.nan}


def _run_processes(team: int, duration: float, scale: float, strategy: str, folder: Path,
                   reference: dict[str, Any] | None) -> dict[str, Any]:
    from trustpatrol.deploy.crosscheck import compare

    scenario = scenario_for(team, duration, scale, folder, strategy)
    out = Path(tempfile.mkdtemp(prefix=f"mp-{team}-", dir=folder))
    sampler = Sampler()
    sampler.start()
    started = time.monotonic()
    summary, rtts = asyncio.run(_launch_with_client(scenario, out))
    wall = time.monotonic() - started
    sampler.stop.set()
    sampler.join()
    procs = list(sampler.procs.values())
    authority = next((p for p in procs if p["role"] == "authority"), {})
    auth_life = max(authority.get("last", 0) - authority.get("first", 0), 1e-9)
    auth_json = json.loads((out / "authority.json").read_text())
    bus = auth_json.get("bus", {})
    through = int(bus.get("received", 0)) + int(bus.get("published", 0))
    robots = summary["robots"].values()
    lost = sum(1 for r in robots if r["visits_reported"] != r["robot_counters"].get("visits"))
    problems = compare(reference, summary) if reference else []
    play = duration / scale
    return {"sim_per_wall": duration / wall, "run_wall_s": wall, "setup_s": wall - play,
            "wall_30min_s": (wall - play) + 1800.0 / scale, "time_scale": scale,
            "peak_mb_total": sum(p["hwm_kb"] for p in procs) / 1024.0,
            "peak_mb_per_process": max((p["hwm_kb"] for p in procs), default=0.0) / 1024.0,
            "peak_mb_robot": max((p["hwm_kb"] for p in procs if p["role"] == "robot"), default=0.0) / 1024.0,
            "authority_msgs_per_s": through / play,
            "query_rtt_p50_ms": percentile(rtts, 50) * 1e3, "query_rtt_p99_ms": percentile(rtts, 99) * 1e3,
            "queries": len(rtts), "authority_cpu_pct": 100.0 * authority.get("cpu_s", 0.0) / auth_life,
            "cpu_s_total": sum(p.get("cpu_s", 0.0) for p in procs),
            "given_up": summary["messages"].get("given_up", 0),
            "retransmissions": summary["messages"].get("retransmissions", 0), "robots_with_lost_visits": lost,
            "match": not problems and lost == 0, "problems": problems, "summary": decisions(summary)}
