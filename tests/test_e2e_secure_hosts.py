"""Hosts as network namespaces (tests/netns.py): a deployment, one host per process, started by hand; an intruder.

The router runs on host ``base`` (``base.local``, 10.77.0.1) as ``trustpatrol router --config router.json5``
with the file of ``trustpatrol secure init --router-host base.local``; the authority (``trustpatrol
authority``) and four robots (``trustpatrol robot --id rN --router tls/base.local:7447 --tls certs/rN``,
nothing else but the deployment's name and a folder for their logs) run each on a host of their own; the
last host is an intruder. Addresses exist inside the namespaces only.

* The intruder's refusal matrix (tests/impostor.py) comes first; then, during the run, it forges r2's
  visits and observations with r1's certificate and serves the authority's queryables. The run must
  complete, lose nothing, make the in-process reference's decisions, and nothing forged may reach anyone.
* A robot host reboots mid-run: its process is killed (SIGKILL, on the run's sim clock, by the launcher's
  own fault player, ``deploy/fault_injection.py``) and started again on its host with the same command. It
  rejoins over mutual TLS, and each of its visits is counted once (``tests/test_e2e_hosts.py``'s checks).

Both print their figures (``pytest -s``): the README's closing note quotes them.
"""

from __future__ import annotations

import asyncio
import csv
import json
import sys
import time
from pathlib import Path
from typing import Any

from trustpatrol.common.model.config import Scenario, default_scenario_path, load_scenario, override
from trustpatrol.common.model.faults import parse_fault
from trustpatrol.common.model.world import robot_ids
from trustpatrol.common.runtime.run_files import write_run_scenario
from trustpatrol.deploy import secure_init, summary
from trustpatrol.deploy.crosscheck import compare, time_offsets
from trustpatrol.deploy.fault_injection import play
from trustpatrol.deploy.inprocess import InProcessRun
from trustpatrol.deploy.children import Child, spawn, stop, wait_ready
from tests.impostor import REFUSED
from tests.netns import Host, Network, network  # noqa: F401  (the fixture)
from tests.test_e2e_hosts import assert_rejoined_once
from tests.test_e2e_network import assert_nothing_lost

REPO = Path(__file__).resolve().parents[1]
ROBOTS = ["r1", "r2", "r3", "r4"]
ROUTER = "tls/base.local:7447"
DEPLOYMENT = "museum"
READY_S = 90.0


def _scenario(**fields: Any) -> Scenario:
    return override(load_scenario(default_scenario_path()), {
        "strategy": "local", "robots.count": 4, "duration_s": 600.0, "time_scale": 100.0, "seed": 3, **fields})


def _visit_rows(path: Path) -> list[tuple[float, str, int]]:
    with path.open() as handle:
        return [(round(float(r["t"]), 3), r["robot"], int(r["node"])) for r in csv.DictReader(handle)]


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "trustpatrol.cli", *args]


class Deployment:
    """The hosts of one deployment, its security files and its router (started by :meth:`open`)."""

    def __init__(self, net: Network, tmp_path: Path, scenario: Scenario) -> None:
        self.robots = robot_ids(scenario.robots.count)
        self.base = net.add("base", "base.local")
        self.hosts: dict[str, Host] = {name: net.add(name) for name in ["authority", *self.robots]}
        self.intruder = net.add("intruder")
        self.certs = secure_init.init(tmp_path / "certs", self.robots, router_hosts=["base.local"],
                                      listen=[f"tls/{self.base.addr}:7447"], observers=[])
        self.scenario = scenario
        self.out = tmp_path / "run"
        self.scenario_file = tmp_path / "museum.json"
        write_run_scenario(self.scenario_file, scenario)
        self.children: dict[str, Child] = {}
        self.fault_log: list[dict[str, Any]] = []
        self.router: Child | None = None

    async def open(self) -> None:
        """Start the router on ``base`` and wait for its ready line."""
        self.router = await spawn("router", self.base.argv(*_cli("router", "--config", str(self.certs.router_config))),
                                  echo=False)
        await wait_ready([self.router], READY_S)
        assert self.router.ready_line == f"router ready tls/{self.base.addr}:7447"  # the endpoint of the file

    def robot_argv(self, rid: str) -> list[str]:
        """The command a person types on robot host ``rid``."""
        return self.hosts[rid].argv(*_cli("robot", "--id", rid, "--router", ROUTER, "--tls",
                                          str(self.certs.folder / rid), "--deployment", DEPLOYMENT,
                                          "--out", str(self.out)))

    async def start(self) -> None:
        """The robots first (they wait for the authority), then the authority."""
        for rid in self.robots:
            self.children[rid] = await spawn(rid, self.robot_argv(rid), echo=False)
        self.children["authority"] = await spawn("authority", self.hosts["authority"].argv(*_cli(
            "authority", "--router", ROUTER, "--tls", str(self.certs.folder / "authority"), "--scenario",
            str(self.scenario_file), "--out", str(self.out), "--deployment", DEPLOYMENT, "--run-id", DEPLOYMENT)),
            echo=False)

    # the fault player's side (deploy/fault_injection.Processes): a host's robot killed, then started again
    async def kill(self, name: str) -> int | None:
        child = self.children[name]
        child.proc.kill()
        return await asyncio.wait_for(child.proc.wait(), 10.0)

    async def respawn(self, name: str) -> bool:
        self.children[name] = await spawn(name, self.robot_argv(name), echo=False)  # the same command
        await wait_ready([self.children[name]], READY_S)
        return True

    async def finish(self, budget: float) -> dict[str, int | None]:
        """Wait until every process of the run ended; their exit codes."""
        try:
            await asyncio.wait_for(asyncio.gather(*(c.proc.wait() for c in self.children.values())), budget)
        except TimeoutError:
            tails = "\n".join(f"{n}: {' | '.join(c.tail)}" for n, c in self.children.items()
                              if c.proc.returncode is None)
            raise AssertionError(f"the run did not end within {budget:.0f} wall s; still running:\n{tails}") from None
        codes = {name: c.proc.returncode for name, c in self.children.items()}
        assert all(code == 0 for code in codes.values()), {n: (c.proc.returncode, list(c.tail))
                                                           for n, c in self.children.items()}
        return codes

    def budget(self) -> float:
        return self.scenario.duration_s / self.scenario.time_scale + READY_S

    async def close(self, *others: Child) -> None:
        await asyncio.gather(*(stop(c) for c in [*self.children.values(), *others]))
        if self.router is not None:
            await stop(self.router)


async def _matrix(deployment: Deployment, foreign: Path) -> dict[str, str]:
    proc = await asyncio.create_subprocess_exec(
        *deployment.intruder.argv(sys.executable, "-m", "tests.impostor", "matrix", ROUTER,
                                  str(deployment.certs.folder), str(foreign)),
        cwd=REPO, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(), 120.0)
    assert proc.returncode == 0, err.decode()[-2000:]
    return json.loads(out.decode().splitlines()[-1])


# ------------------------------------------------------------------------------ the run, and an intruder


async def _hosts_run(net: Network, tmp_path: Path) -> tuple[dict, dict[str, str], dict[str, int]]:
    deployment = Deployment(net, tmp_path, _scenario())
    foreign = secure_init.init(tmp_path / "foreign", ["r1"], router_hosts=["base.local"])
    forger: Child | None = None
    try:
        await deployment.open()
        matrix = await _matrix(deployment, foreign.folder)
        forger = await spawn("forger", deployment.intruder.argv(
            sys.executable, "-m", "tests.impostor", "forge", ROUTER, str(deployment.certs.folder / "r1"),
            DEPLOYMENT), echo=False)
        await wait_ready([forger], READY_S)
        t0 = time.monotonic()
        await deployment.start()
        await deployment.finish(deployment.budget())
        wall = time.monotonic() - t0
        assert await stop(forger) == 0, "\n".join(forger.tail)
        result = summary.merge_summary(deployment.out, {"driver": "hosts", "run_id": DEPLOYMENT, "wall_s": wall,
                                                        "router": ROUTER, "secure": True})
        return result, matrix, json.loads(forger.tail[-1])
    finally:
        await deployment.close(*([forger] if forger is not None else []))


def test_a_deployment_across_hosts_over_mutual_tls_refuses_the_intruder(network: Network, tmp_path: Path) -> None:
    result, matrix, forged = asyncio.run(_hosts_run(network, tmp_path))
    assert matrix == REFUSED
    out = tmp_path / "run"
    assert_nothing_lost(out, ROBOTS)
    assert result["messages"]["malformed"] == 0 and result["messages"]["given_up"] == 0
    assert forged["visits"] > 20 and forged["observations"] > 20 and forged["asked"] == 0
    assert all(json.loads((out / "robots" / f"{r}.json").read_text())["bus"]["ask_failures"] == 0 for r in ROBOTS)
    reference = InProcessRun(_scenario()).run().write(tmp_path / "reference")
    assert compare(reference, result) == []
    messages = result["messages"]
    print(f"\nmulti-host run (7 namespaces, mutual TLS, {len(ROBOTS)} robots, {_scenario().duration_s:.0f} sim s at "
          f"{_scenario().time_scale:g}x): {result['wall_s']:.1f} wall s from the first robot's start to the last "
          f"exit; {messages['published']} messages published, {messages['received']} received, "
          f"{messages['retransmissions']} retransmissions of {messages['first_sends']} reliable sends, "
          f"{messages['given_up']} given up, {messages['malformed']} malformed; visits "
          f"{sum(1 for _ in (out / 'visits.csv').open()) - 1} recorded = the robots' own logs; decisions match "
          f"the in-process reference ({len(reference['reassignments'])} reassignments, "
          f"{len(reference['transitions'])} transitions; {time_offsets(reference, result)})")
    print("refusal matrix: " + "; ".join(f"{what}: {outcome}" for what, outcome in matrix.items()))
    print(f"forger during the run: {forged['visits']} visits and {forged['observations']} observations forged "
          f"as r2 with r1's certificate, its queryables asked {forged['asked']} times; 0 reached the authority")


# ------------------------------------------------------------------------------ a robot host reboots


REBOOT = "r2:restart@400"
#: Six robots: a museum robot of four owns eight nodes, whose exact fail-over search keeps a loaded
#: authority's loop busy for many wall seconds (authority/core/failover.py: EXACT_LIMIT); of six, five.
REBOOT_ROBOTS = 6


async def _reboot_run(net: Network, tmp_path: Path) -> tuple[Deployment, float]:
    # 3600 sim s at 100x: 32 wall s left after the kill, for a restart that took 3 to 20 wall s on a loaded machine
    deployment = Deployment(net, tmp_path, _scenario(strategy="central", duration_s=3600.0,
                                                     **{"robots.count": REBOOT_ROBOTS}))
    try:
        await deployment.open()
        t0 = time.monotonic()
        await deployment.start()
        await wait_ready(list(deployment.children.values()), READY_S)
        fault = parse_fault(REBOOT, deployment.robots, deployment.scenario.duration_s)
        await asyncio.wait_for(play(deployment, [fault]), deployment.budget())
        await deployment.finish(deployment.budget())
        return deployment, time.monotonic() - t0
    finally:
        await deployment.close()


def test_a_robot_host_rebooted_mid_run_rejoins_over_mutual_tls_and_is_counted_once(
        network: Network, tmp_path: Path) -> None:
    deployment, wall = asyncio.run(_reboot_run(network, tmp_path))
    out = deployment.out
    (played,) = deployment.fault_log
    assert played["back_at_s"] is not None and played["back_at_s"] < deployment.scenario.duration_s, played
    first, second = assert_rejoined_once(out, "r2")
    others = [r for r in deployment.robots if r != "r2"]
    recorded = sorted(row for row in _visit_rows(out / "visits.csv") if row[1] != "r2")
    assert recorded == sorted(row for r in others for row in _visit_rows(out / "robots" / f"{r}.csv"))
    authority = json.loads((out / "authority.json").read_text())
    assert {r: n for r, n in authority["joins"].items() if r != "r2"} == dict.fromkeys(others, 1)
    failed = [r for r in authority["reassignments"] if r["reason"] == "failed"]
    assert failed and {r["from"] for r in failed} == {"r2"}  # its nodes failed over when it died ...
    assert all(played["killed_at_s"] <= r["t"] < played["back_at_s"] for r in failed), (failed, played)
    returned = [r for r in authority["reassignments"] if r["reason"] == "returned"]  # its token back: RobotBack
    assert sorted((r["node"], r["from"]) for r in returned) == sorted((r["node"], r["to"]) for r in failed)
    assert all(r["to"] == "r2" and r["t"] > max(f["t"] for f in failed) for r in returned)
    expected = set(authority["robots"]["r2"]["original_nodes"])  # its own nodes, and what trust moved since
    for move in sorted((r for r in authority["reassignments"] if r["reason"] not in ("failed", "returned")),
                       key=lambda r: r["t"]):  # central moves the poor r3's nodes to a neighbour, r2 or another
        if move["to"] == "r2":
            expected.add(move["node"])
        elif move["from"] == "r2":
            expected.discard(move["node"])
    assert sorted(authority["robots"]["r2"]["nodes"]) == sorted(expected)
    print(f"\nr2's host rebooted ({REBOOT}): killed at sim {played['killed_at_s']:.0f} s, ready again at sim "
          f"{played['back_at_s']:.0f} s; {first} + {second} visits recorded once each; {len(failed)} nodes "
          f"failed over and returned; {authority['joins']['r2']} joins of r2; the run took {wall:.1f} wall s")
