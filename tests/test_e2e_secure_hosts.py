"""Hosts as network namespaces (tests/netns.py): a secured run across seven of them, and an intruder.

The router runs on host ``base`` (``base.local``, 10.77.0.1) as ``trustpatrol router --config
router.json5`` with the file of ``trustpatrol secure init --router-host base.local``; the authority and four
robots run each on a host of their own and dial ``tls/base.local:7447`` with their own certificate folder;
the seventh host is an intruder. Addresses exist inside the namespaces only. The intruder's refusal matrix
(tests/impostor.py) comes first; then, during the run, it forges r2's visits and observations with r1's
certificate and serves the authority's queryables. The run must complete, lose nothing, make the in-process
reference's decisions, and nothing forged may reach anyone.
"""

from __future__ import annotations

import asyncio
import json
import sys
from pathlib import Path

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy import secure_init
from trustpatrol.deploy.crosscheck import compare
from trustpatrol.deploy.inprocess import InProcessRun
from trustpatrol.deploy.launcher import Launch, spawn, stop, wait_ready
from tests.impostor import REFUSED
from tests.netns import Network, network  # noqa: F401  (the fixture)
from tests.test_e2e_network import assert_nothing_lost

REPO = Path(__file__).resolve().parents[1]
ROBOTS = ["r1", "r2", "r3", "r4"]
ROUTER = "tls/base.local:7447"
READY_S = 60.0


def _scenario():
    return override(load_scenario(default_scenario_path()),
                    {"strategy": "local", "robots.count": 4, "duration_s": 600.0, "time_scale": 100.0, "seed": 3})


async def _matrix(intruder, certs: Path, foreign: Path) -> dict[str, str]:
    proc = await asyncio.create_subprocess_exec(
        *intruder.argv(sys.executable, "-m", "tests.impostor", "matrix", ROUTER, str(certs), str(foreign)),
        cwd=REPO, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(), 120.0)
    assert proc.returncode == 0, err.decode()[-2000:]
    return json.loads(out.decode().splitlines()[-1])


async def _hosts_run(net: Network, tmp_path: Path) -> tuple[dict, dict[str, str], dict[str, int]]:
    base = net.add("base", "base.local")
    net.add("authority")
    for rid in ROBOTS:
        net.add(rid)
    intruder = net.add("intruder")
    deployment = secure_init.init(tmp_path / "certs", ROBOTS, router_hosts=["base.local"],
                                  listen=[f"tls/{base.addr}:7447"], observers=[])
    foreign = secure_init.init(tmp_path / "foreign", ["r1"], router_hosts=["base.local"])
    router = await spawn("router", base.argv(sys.executable, "-m", "trustpatrol.cli", "router", "--config",
                                             str(deployment.router_config)), echo=False)
    forger = None
    try:
        await wait_ready([router], READY_S)
        assert router.ready_line == f"router ready tls/{base.addr}:7447"  # the endpoint of the file
        matrix = await _matrix(intruder, deployment.folder, foreign.folder)
        launch = Launch(_scenario(), tmp_path / "run", router=ROUTER, echo=False, secure_dir=deployment.folder,
                        run_id="hosts", wrap={name: net.hosts[name].argv() for name in ["authority", *ROBOTS]})
        forger = await spawn("forger", intruder.argv(sys.executable, "-m", "tests.impostor", "forge", ROUTER,
                                                     str(deployment.folder / "r1"), launch.run_id), echo=False)
        await wait_ready([forger], READY_S)
        summary = await launch.run()
        assert await stop(forger) == 0, "\n".join(forger.tail)
        forged = json.loads(forger.tail[-1])
        return summary, matrix, forged
    finally:
        if forger is not None:
            await stop(forger)
        await stop(router)


def test_a_run_across_hosts_over_mutual_tls_refuses_the_intruder(network: Network, tmp_path: Path) -> None:
    summary, matrix, forged = asyncio.run(_hosts_run(network, tmp_path))
    assert matrix == REFUSED
    assert all(p["exit_code"] == 0 for p in summary["processes"].values()), summary["processes"]
    assert summary["secure"] is True and summary["router"] == ROUTER
    out = tmp_path / "run"
    assert_nothing_lost(out, ROBOTS)
    assert summary["messages"]["malformed"] == 0 and summary["messages"]["given_up"] == 0
    assert forged["visits"] > 20 and forged["observations"] > 20 and forged["asked"] == 0
    assert all(json.loads((out / "robots" / f"{r}.json").read_text())["bus"]["ask_failures"] == 0 for r in ROBOTS)
    reference = InProcessRun(_scenario()).run().write(tmp_path / "reference")
    assert compare(reference, summary) == []
