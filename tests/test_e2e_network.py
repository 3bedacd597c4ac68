"""Real processes through network faults: a router killed and restarted, a robot cut off for longer than the lease.

Both runs end with nothing lost: the authority's visits.csv equals the union of the robots' ground-truth
logs. No sleeping: the test waits on what it observes (visits on the bus, RunStart, liveliness tokens
going and coming back).
"""

from __future__ import annotations

import asyncio
import csv
import json
import os
import random
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from trustpatrol.common.wire import keys
from trustpatrol.common.runtime.bus import Bus
from trustpatrol.common.runtime.zenoh_config import LEASE_ENV
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.wire.messages import MessageDecodeError, RunStart, VisitReport, decode
from trustpatrol.deploy.children import free_port, spawn, stop, wait_ready
from trustpatrol.deploy.launcher import Launch
from tests.conftest import start_router

BASE = load_scenario(default_scenario_path())
#: Lease (ms) the partition test's processes announce: a cut of a few seconds outlasts it.
LEASE_MS = 1500


def _visit_rows(path: Path) -> list[tuple[float, str, int]]:
    with path.open() as f:
        return [(round(float(r["t"]), 3), r["robot"], int(r["node"])) for r in csv.DictReader(f)]


def assert_nothing_lost(out: Path, robots: list[str]) -> dict[str, list[tuple[float, str, int]]]:
    """authority visits.csv == union of robots/<id>.csv (as multisets: nothing lost, nothing twice)."""
    logs = {r: _visit_rows(out / "robots" / f"{r}.csv") for r in robots}
    truth = sorted(row for rows in logs.values() for row in rows)
    recorded = sorted(_visit_rows(out / "visits.csv"))
    missing = sorted(set(truth) - set(recorded))
    extra = sorted(set(recorded) - set(truth))
    assert recorded == truth, f"{len(missing)} visits missing (first {missing[:5]}), {len(extra)} extra ({extra[:5]})"
    return logs


async def _next_visit_after(sub, t_min: float, timeout: float) -> VisitReport:
    deadline = time.monotonic() + timeout
    while True:
        sample = await asyncio.wait_for(sub.__anext__(), max(0.01, deadline - time.monotonic()))
        try:
            msg = decode(sample.payload)
        except MessageDecodeError:
            continue
        if isinstance(msg, VisitReport) and msg.t >= t_min:
            return msg


# ------------------------------------------------------------------------------------------ router restart

async def _router_restart_run(out: Path) -> dict:
    router = start_router()
    port = int(router.endpoint.rsplit(":", 1)[1])
    restarted = None
    try:
        scenario = override(BASE, {"strategy": "central", "duration_s": 900.0, "time_scale": 100.0})
        launch = Launch(scenario, out, router=router.endpoint, echo=False, run_id="router-restart")
        run = asyncio.create_task(launch.run())
        async with Bus.open(connect=[router.endpoint], name="watcher") as bus:
            visits = bus.subscribe(keys.all_from(launch.run_id, "visit"))
            await _next_visit_after(visits, 200.0, 60.0)  # mid-run: sim t >= 200 of 900
        router.proc.kill()  # SIGKILL: no goodbye to the clients
        router.proc.wait(5)
        restarted = await asyncio.to_thread(start_router, port)  # same port; clients reconnect by themselves
        return await run
    finally:
        for r in (router, restarted):
            if r is not None:
                r.stop()
                r.stderr_path.unlink(missing_ok=True)


@pytest.fixture(scope="module")
def router_restart(tmp_path_factory) -> tuple[dict, Path]:
    """One central run whose router is SIGKILLed at sim t ~200 s and restarted on the same port."""
    out = tmp_path_factory.mktemp("router-restart")
    return asyncio.run(_router_restart_run(out)), out


def test_router_killed_and_restarted_mid_run_loses_nothing(router_restart) -> None:
    summary, out = router_restart
    logs = assert_nothing_lost(out, sorted(summary["robots"]))
    assert all(p["exit_code"] == 0 for p in summary["processes"].values()), summary["processes"]
    # every robot patrolled through the gap to the end (r3, the poor performer, loops in up to ~200 s)
    assert all(max(t for t, _, _ in rows) > 650.0 for rows in logs.values())
    # the gap cost retransmissions, not visits: the robots' own counters (robots/<id>.json) and their sum
    own = [json.loads((out / "robots" / f"{r}.json").read_text())["counters"] for r in sorted(summary["robots"])]
    authority = json.loads((out / "authority.json").read_text())["counters"]
    assert sum(c["retransmissions"] for c in own) > 0 and all(c["given_up"] == 0 for c in own)
    total = sum(c["retransmissions"] for c in own) + authority["retransmissions"]
    assert summary["messages"]["retransmissions"] == total
    assert summary["messages"]["given_up"] == 0


def test_router_restart_is_not_a_robot_failure(router_restart) -> None:
    summary, out = router_restart
    counters = json.loads((out / "authority.json").read_text())["counters"]
    assert counters.get("robots_failed", 0) == 0
    assert not [r for r in summary["reassignments"] if r["reason"] == "failed"]


# ------------------------------------------------------------------------------------------------ partition

def _netns_unavailable() -> str | None:
    if sys.platform != "linux":
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "needs root to create a network namespace and a veth pair"
    if shutil.which("ip") is None:
        return "no `ip` command (install iproute2; .ci/run does)"
    return None


def _ip(*args: str) -> None:
    proc = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=10)
    if proc.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {proc.stderr.strip()}")


class Netns:
    """One namespace joined to the host by a veth pair in a private 10.200.a.b/30 used nowhere else."""

    def __init__(self) -> None:
        tag = f"{os.getpid() % 100000}{random.randrange(100):02d}"
        self.name, self.host_if, self.ns_if = f"tpns{tag}", f"tph{tag}", f"tpn{tag}"
        used = subprocess.run(["ip", "-4", "-o", "addr"], capture_output=True, text=True).stdout
        free = [(a, b) for a in range(256) for b in range(0, 256, 4) if f" 10.200.{a}.{b + 1}/" not in used
                and f" 10.200.{a}.{b + 2}/" not in used]
        a, b = random.choice(free)
        self.host_addr, self.ns_addr = f"10.200.{a}.{b + 1}", f"10.200.{a}.{b + 2}"

    def create(self) -> None:
        _ip("netns", "add", self.name)
        _ip("link", "add", self.host_if, "type", "veth", "peer", "name", self.ns_if, "netns", self.name)
        _ip("addr", "add", f"{self.host_addr}/30", "dev", self.host_if)
        _ip("link", "set", self.host_if, "up")
        _ip("-n", self.name, "addr", "add", f"{self.ns_addr}/30", "dev", self.ns_if)
        _ip("-n", self.name, "link", "set", self.ns_if, "up")
        _ip("-n", self.name, "link", "set", "lo", "up")

    def link(self, up: bool) -> None:
        """Cut or restore the link from the namespace side (the host keeps its address)."""
        _ip("-n", self.name, "link", "set", self.ns_if, "up" if up else "down")

    def delete(self) -> None:
        subprocess.run(["ip", "netns", "del", self.name], capture_output=True, timeout=10)  # takes the veth along
        subprocess.run(["ip", "link", "del", self.host_if], capture_output=True, timeout=10)  # if it was left


@pytest.fixture
def netns() -> Iterator[Netns]:
    reason = _netns_unavailable()
    if reason:
        pytest.skip(reason)
    ns = Netns()
    try:
        ns.create()
    except RuntimeError as err:
        ns.delete()
        pytest.skip(f"cannot set up a network namespace here: {err}")
    try:
        yield ns
    finally:
        ns.delete()


async def _partition_run(ns: Netns, out: Path, cut_robot: str) -> tuple[dict, float, float, dict]:
    env = {LEASE_ENV: str(LEASE_MS)}
    endpoint = f"tcp/{ns.host_addr}:{free_port()}"
    router = await spawn("router", [sys.executable, "-m", "trustpatrol.deploy.router", "--listen", endpoint], echo=False, env=env)
    try:
        await wait_ready([router], 15.0)
        scenario = override(BASE, {"strategy": "naive", "duration_s": 1200.0, "time_scale": 100.0})
        launch = Launch(scenario, out, router=endpoint, echo=False, run_id="partition", env=env,
                        wrap={cut_robot: ["ip", "netns", "exec", ns.name]})
        run = asyncio.create_task(launch.run())
        timing: dict = {}
        async with Bus.open(connect=[endpoint], name="watcher") as bus:
            control = bus.subscribe(keys.control(launch.run_id))
            tokens = bus.subscribe_liveliness(keys.alive(launch.run_id, cut_robot))
            visits = bus.subscribe(keys.visit(launch.run_id, cut_robot))
            start = None
            while start is None:
                msg = decode((await asyncio.wait_for(control.__anext__(), 60.0)).payload)
                start = msg if isinstance(msg, RunStart) else None
            await _next_visit_after(visits, 150.0, 60.0)  # the robot is patrolling, heard through the veth
            cut_wall = time.time()
            ns.link(False)
            while (await asyncio.wait_for(tokens.__anext__(), 30.0)).alive:  # lease expired: the router
                pass                                                        # dropped the robot's session
            timing["token_lost_after_s"] = time.time() - cut_wall
            ns.link(True)
            restore_wall = time.time()
            while not (await asyncio.wait_for(tokens.__anext__(), 30.0)).alive:  # reconnected by itself
                pass
            timing["reconnected_after_s"] = time.time() - restore_wall
        summary = await run
    finally:
        await stop(router)
    to_sim = lambda wall: (wall - start.epoch_wall) * start.time_scale  # noqa: E731
    return summary, to_sim(cut_wall), to_sim(restore_wall), timing


def test_robot_cut_off_longer_than_the_lease_keeps_patrolling_and_delivers(netns: Netns, tmp_path: Path) -> None:
    cut_robot = "r8"
    summary, t_cut, t_restore, timing = asyncio.run(_partition_run(netns, tmp_path, cut_robot))
    print(f"cut at sim {t_cut:.0f} s, restored at sim {t_restore:.0f} s, {timing}")
    assert timing["token_lost_after_s"] * 1000 >= LEASE_MS * 0.9, timing  # the cut outlasted the lease
    logs = assert_nothing_lost(tmp_path, sorted(summary["robots"]))
    print(f"{len(logs[cut_robot])} visits of {cut_robot}, retransmissions {summary['messages'].get('retransmissions')}")
    during = [t for t, _, _ in logs[cut_robot] if t_cut < t < t_restore]
    assert len(during) >= 3, (t_cut, t_restore, during)  # it kept patrolling while cut off
    assert max(t for t, _, _ in logs[cut_robot]) > 1100.0  # and went on to the end
    assert all(p["exit_code"] == 0 for p in summary["processes"].values()), summary["processes"]
    auth = json.loads((tmp_path / "authority.json").read_text())
    assert auth["bus"]["malformed"] == 0
