"""Faults with real processes: a robot killed with SIGKILL mid-run, and the authority killed and resumed.

The test starts the authority and the robots itself (``deploy.launcher.spawn``) on a router of its own, and
follows the run on the bus: RunStart gives the epoch (sim time = (wall - epoch) x scale), visit reports tell
when the sim clock passed a time. It waits for conditions with timeouts, never sleeps.
"""

from __future__ import annotations

import asyncio
import csv
import json
import os
import signal
import sqlite3
import sys
import time
from pathlib import Path

from trustpatrol.common.wire import keys
from trustpatrol.common.runtime.bus import Bus
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.wire.messages import MessageDecodeError, RunStart, TrustObservation, VisitReport, decode
from trustpatrol.common.runtime.run_files import write_run_scenario
from trustpatrol.common.model.world import robot_ids
from trustpatrol.deploy import summary
from trustpatrol.deploy.launcher import Child, spawn, stop, wait_ready

READY_S = 60.0


class Run:
    """An authority and its robots started by the test, and a bus to watch them."""

    def __init__(self, router: str, out: Path, overrides: dict, run_id: str) -> None:
        self.router, self.out, self.run_id = router, out, run_id
        self.scenario = override(load_scenario(default_scenario_path()), overrides)
        self.children: dict[str, Child] = {}
        self.epoch: float | None = None
        self.latest = 0.0  # latest sim time seen in a visit report
        self._visit = asyncio.Event()

    def argv(self, module: str, *extra: str) -> list[str]:
        return [sys.executable, "-m", module, *extra, "--router", self.router, "--run-id", self.run_id,
                "--scenario", str(self.out / "scenario.json"), "--out", str(self.out)]

    async def start(self, bus: Bus) -> None:
        write_run_scenario(self.out / "scenario.json", self.scenario)
        control = bus.subscribe(keys.control(self.run_id))
        visits = bus.subscribe(keys.all_from(self.run_id, "visit"))
        self.watcher = asyncio.create_task(self._watch(visits))
        self.children["authority"] = await spawn("authority", self.argv("trustpatrol.authority"), echo=False)
        await wait_ready([self.children["authority"]], READY_S)
        for rid in robot_ids(self.scenario.robots.count):
            self.children[rid] = await spawn(rid, self.argv("trustpatrol.agents", "--id", rid), echo=False)
        await wait_ready([self.children[r] for r in robot_ids(self.scenario.robots.count)], READY_S)
        while self.epoch is None:
            try:
                sample = await control.next(READY_S)
            except TimeoutError:
                raise AssertionError(f"no RunStart within {READY_S} s\n{self.tails()}") from None
            msg = decode(sample.payload)
            if isinstance(msg, RunStart):
                self.epoch = msg.epoch_wall
        control.close()

    def tails(self) -> str:
        """What every child printed last, for a failure message."""
        return "\n".join(f"{name} (exit {c.proc.returncode}): " + " | ".join(c.tail)
                         for name, c in self.children.items())

    async def _watch(self, visits) -> None:
        async for sample in visits:
            try:
                msg = decode(sample.payload)
            except MessageDecodeError:
                continue
            if isinstance(msg, VisitReport):
                self.latest = max(self.latest, msg.t)
                self._visit.set()

    async def wait_sim(self, t: float, timeout: float = 60.0) -> None:
        """Wait until a visit report stamped at or after sim time ``t`` was heard."""
        deadline = time.monotonic() + timeout
        while self.latest < t:
            self._visit.clear()
            try:
                await asyncio.wait_for(self._visit.wait(), max(0.0, deadline - time.monotonic()))
            except TimeoutError:
                raise AssertionError(f"sim time {t} not reached (latest visit {self.latest})\n{self.tails()}") from None

    def sim_now(self) -> float:
        assert self.epoch is not None
        return (time.time() - self.epoch) * self.scenario.time_scale

    async def kill(self, name: str) -> float:
        """SIGKILL ``name``; returns the sim time of the kill."""
        child = self.children[name]
        os.kill(child.pid, signal.SIGKILL)
        t = self.sim_now()
        await asyncio.wait_for(child.proc.wait(), 10.0)
        return t

    async def finish(self) -> dict[str, int | None]:
        """Wait for every process to end by itself (the run's budget), stop leftovers, merge the summary."""
        budget = self.scenario.duration_s / self.scenario.time_scale + 45.0
        live = [c for c in self.children.values() if c.proc.returncode is None]
        try:
            await asyncio.wait_for(asyncio.gather(*(c.proc.wait() for c in live)), budget)
        except TimeoutError:
            raise AssertionError(f"the run did not end within {budget:.0f} wall s\n{self.tails()}") from None
        finally:
            await asyncio.gather(*(stop(c) for c in self.children.values()))
            self.watcher.cancel()
        codes = {name: c.proc.returncode for name, c in self.children.items()}
        summary.merge_summary(self.out, {"run_id": self.run_id, "time_scale": self.scenario.time_scale,
                                         "duration_s": self.scenario.duration_s})
        return codes


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


# ------------------------------------------------------------------------------------ a robot dies


async def _robot_killed(router: str, out: Path) -> tuple[dict, float]:
    run = Run(router, out, {"strategy": "central", "duration_s": 700.0, "time_scale": 100.0}, "fault-robot")
    async with Bus.open(connect=[router], name="test-faults") as bus:
        await run.start(bus)
        await run.wait_sim(250.0)
        t_kill = await run.kill("r6")
        codes = await run.finish()
    return codes, t_kill


def test_a_killed_robot_is_marked_failed_and_its_nodes_are_covered_within_two_periods(
    router: str, tmp_path: Path
) -> None:
    codes, t_kill = asyncio.run(_robot_killed(router, tmp_path))
    assert codes["r6"] == -signal.SIGKILL
    assert all(code == 0 for name, code in codes.items() if name != "r6"), codes
    summary = json.loads((tmp_path / "summary.json").read_text())
    authority = json.loads((tmp_path / "authority.json").read_text())
    period = authority["patrol_period_s"]
    r6 = summary["robots"]["r6"]
    assert r6["failed"] is True and r6["nodes"] == []
    assert t_kill - 5.0 <= r6["failed_at"] <= t_kill + period, (t_kill, r6["failed_at"])
    orphaned = r6["original_nodes"]
    moved = [x for x in summary["reassignments"] if x["reason"] == "failed"]
    assert sorted(x["node"] for x in moved) == sorted(orphaned)
    assert all(x["from"] == "r6" and x["to"] != "r6" for x in moved)
    visits = read_csv(tmp_path / "visits.csv")
    covered_after = {}
    for node in orphaned:
        times = [float(v["t"]) for v in visits
                 if int(v["node"]) == node and v["robot"] != "r6" and float(v["t"]) > t_kill]
        assert times, f"node {node} was never visited after r6 died"
        covered_after[node] = min(times) - t_kill
    assert max(covered_after.values()) <= 2 * period, (covered_after, period)
    # the other robots patrolled to the end
    for rid in (r for r in summary["robots"] if r != "r6"):
        rows = read_csv(tmp_path / "robots" / f"{rid}.csv")
        assert float(rows[-1]["t"]) > 600.0, rid
    print(f"\nr6 killed at sim {t_kill:.1f} s, failed_at {r6['failed_at']:.1f} s; orphaned nodes first visited "
          f"{', '.join(f'{n}: +{d:.1f} s' for n, d in sorted(covered_after.items()))} (2P = {2 * period:.1f} s)")


# ------------------------------------------------------------------------------------ the authority dies


async def _authority_restarted(router: str, out: Path) -> tuple[dict, float, float, float]:
    run = Run(router, out, {"strategy": "local", "duration_s": 1500.0, "time_scale": 100.0}, "fault-authority")
    async with Bus.open(connect=[router], name="test-faults") as bus:
        await run.start(bus)
        await run.wait_sim(300.0)
        t_kill = await run.kill("authority")
        started = time.monotonic()
        run.children["authority"] = await spawn("authority", run.argv("trustpatrol.authority", "--resume"), echo=False)
        await wait_ready([run.children["authority"]], READY_S)
        restart_wall = time.monotonic() - started
        t_back = run.sim_now()
        codes = await run.finish()
    return codes, t_kill, t_back, restart_wall


def test_a_killed_and_resumed_authority_loses_no_visit_or_observation_and_trust_continues(
    router: str, tmp_path: Path
) -> None:
    codes, t_kill, t_back, restart_wall = asyncio.run(_authority_restarted(router, tmp_path))
    assert all(code == 0 for code in codes.values()), codes
    authority = json.loads((tmp_path / "authority.json").read_text())
    # a restart slower than ~10 wall s (a very loaded machine) would leave too little of the run to check
    assert t_back < 1500.0 - 2 * authority["patrol_period_s"], f"the authority took {restart_wall:.1f} wall s to restart"
    assert authority["storage"]["resumed"] is True and authority["storage"]["replayed"]["errors"] == 0
    robots = [r for r in authority["robots"]]
    # every visit a robot made is in the authority's record, once
    truth = sorted((row["robot"], int(row["node"]), round(float(row["t"]), 6))
                   for rid in robots for row in read_csv(tmp_path / "robots" / f"{rid}.csv"))
    recorded = sorted((row["robot"], int(row["node"]), round(float(row["t"]), 6))
                      for row in read_csv(tmp_path / "visits.csv"))
    assert recorded == truth
    during = [x for x in truth if t_kill < x[2] < t_back]
    assert during, "no visit happened while the authority was away"
    # every observation a robot sent was processed once: the log holds each (sender, seq) of them
    sent = {}
    for rid in robots:
        info = json.loads((tmp_path / "robots" / f"{rid}.json").read_text())
        assert info["counters"]["outstanding"] == 0 and info["counters"]["given_up"] == 0, (rid, info["counters"])
        sent[rid] = info["counters"].get("monitor_observations_sent", 0)
    with sqlite3.connect(tmp_path / "authority.db") as db:
        payloads = [row[0] for row in db.execute("SELECT payload FROM inputs WHERE kind = 'message'")]
    logged = {}
    for payload in payloads:
        msg = decode(payload)
        if isinstance(msg, TrustObservation):
            logged.setdefault(msg.sender, set()).add(msg.seq)
    assert {r: len(logged.get(r, ())) for r in robots} == sent
    assert sum(sent.values()) > 0
    # trust continues: evidence never shrinks across the restart, and the poor performer's tau keeps falling
    trust = read_csv(tmp_path / "trust.csv")
    for rid in robots:
        rows = [r for r in trust if r["robot"] == rid]
        alphas, betas = [float(r["alpha"]) for r in rows], [float(r["beta"]) for r in rows]
        assert alphas == sorted(alphas) and betas == sorted(betas), rid
    poor = [r for r in trust if r["robot"] == "r3"]
    before = [float(r["tau"]) for r in poor if float(r["t"]) <= t_kill]
    after = [float(r["tau"]) for r in poor if float(r["t"]) >= t_back]
    assert before and after
    assert after[0] <= before[-1] and after[-1] < before[-1], (before[-1], after)
    print(f"\nauthority killed at sim {t_kill:.1f} s, ready again after {restart_wall:.2f} wall s (sim {t_back:.1f} s), "
          f"replayed {sum(authority['storage']['replayed'].values())} inputs in {authority['storage']['replay_s']:.3f} s; "
          f"{len(during)} visits made meanwhile, all recorded; r3 tau {before[-1]:.3f} -> {after[-1]:.3f}; "
          f"resumed process logged {authority['storage']['appended']} inputs in {authority['storage']['append_s']:.3f} s")
