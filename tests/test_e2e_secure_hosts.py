"""Hosts as network namespaces (tests/netns.py): a deployment across seven of them, started by hand, and an intruder.

The router runs on host ``base`` (``base.local``, 10.77.0.1) as ``trustpatrol router --config router.json5``
with the file of ``trustpatrol secure init --router-host base.local``; the authority (``trustpatrol
authority``) and four robots (``trustpatrol robot --id rN --router tls/base.local:7447 --tls certs/rN``,
nothing else but the deployment's name and a folder for their logs) run each on a host of their own; the
seventh host is an intruder. Addresses exist inside the namespaces only. The intruder's refusal matrix
(tests/impostor.py) comes first; then, during the run, it forges r2's visits and observations with r1's
certificate and serves the authority's queryables. The run must complete, lose nothing, make the
in-process reference's decisions, and nothing forged may reach anyone.
"""

from __future__ import annotations

import asyncio
import json
import sys
import time
from pathlib import Path

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.runtime.run_files import write_run_scenario
from trustpatrol.deploy import secure_init, summary
from trustpatrol.deploy.crosscheck import compare
from trustpatrol.deploy.inprocess import InProcessRun
from trustpatrol.deploy.children import Child, spawn, stop, wait_ready
from tests.impostor import REFUSED
from tests.netns import Network, network  # noqa: F401  (the fixture)
from tests.test_e2e_network import assert_nothing_lost

REPO = Path(__file__).resolve().parents[1]
ROBOTS = ["r1", "r2", "r3", "r4"]
ROUTER = "tls/base.local:7447"
DEPLOYMENT = "museum"
READY_S = 90.0


def _scenario():
    return override(load_scenario(default_scenario_path()),
                    {"strategy": "local", "robots.count": 4, "duration_s": 600.0, "time_scale": 100.0, "seed": 3})


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "trustpatrol.cli", *args]


async def _matrix(intruder, certs: Path, foreign: Path) -> dict[str, str]:
    proc = await asyncio.create_subprocess_exec(
        *intruder.argv(sys.executable, "-m", "tests.impostor", "matrix", ROUTER, str(certs), str(foreign)),
        cwd=REPO, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(), 120.0)
    assert proc.returncode == 0, err.decode()[-2000:]
    return json.loads(out.decode().splitlines()[-1])


async def _finish(children: dict[str, Child], budget: float) -> None:
    try:
        await asyncio.wait_for(asyncio.gather(*(c.proc.wait() for c in children.values())), budget)
    except TimeoutError:
        tails = "\n".join(f"{n}: {' | '.join(c.tail)}" for n, c in children.items() if c.proc.returncode is None)
        raise AssertionError(f"the run did not end within {budget:.0f} wall s; still running:\n{tails}") from None


async def _hosts_run(net: Network, tmp_path: Path) -> tuple[dict, dict[str, str], dict[str, int]]:
    base = net.add("base", "base.local")
    hosts = {name: net.add(name) for name in ["authority", *ROBOTS]}
    intruder = net.add("intruder")
    certs = secure_init.init(tmp_path / "certs", ROBOTS, router_hosts=["base.local"],
                             listen=[f"tls/{base.addr}:7447"], observers=[])
    foreign = secure_init.init(tmp_path / "foreign", ["r1"], router_hosts=["base.local"])
    out = tmp_path / "run"
    scenario_file = tmp_path / "museum.json"
    write_run_scenario(scenario_file, _scenario())
    router = await spawn("router", base.argv(*_cli("router", "--config", str(certs.router_config))), echo=False)
    started: dict[str, Child] = {}
    try:
        await wait_ready([router], READY_S)
        assert router.ready_line == f"router ready tls/{base.addr}:7447"  # the endpoint of the file
        matrix = await _matrix(intruder, certs.folder, foreign.folder)
        started["forger"] = await spawn("forger", intruder.argv(
            sys.executable, "-m", "tests.impostor", "forge", ROUTER, str(certs.folder / "r1"), DEPLOYMENT), echo=False)
        await wait_ready([started["forger"]], READY_S)
        t0 = time.monotonic()
        run: dict[str, Child] = {}
        for rid in ROBOTS:  # the robots first: they wait for the authority
            run[rid] = await spawn(rid, hosts[rid].argv(*_cli(
                "robot", "--id", rid, "--router", ROUTER, "--tls", str(certs.folder / rid),
                "--deployment", DEPLOYMENT, "--out", str(out))), echo=False)
        run["authority"] = await spawn("authority", hosts["authority"].argv(*_cli(
            "authority", "--router", ROUTER, "--tls", str(certs.folder / "authority"), "--scenario",
            str(scenario_file), "--out", str(out), "--deployment", DEPLOYMENT, "--run-id", DEPLOYMENT)), echo=False)
        started.update(run)
        await _finish(run, _scenario().duration_s / _scenario().time_scale + READY_S)
        wall = time.monotonic() - t0
        codes = {name: c.proc.returncode for name, c in run.items()}
        assert all(code == 0 for code in codes.values()), {n: (c.proc.returncode, list(c.tail)) for n, c in run.items()}
        forger = started.pop("forger")
        assert await stop(forger) == 0, "\n".join(forger.tail)
        result = summary.merge_summary(out, {"driver": "hosts", "run_id": DEPLOYMENT, "wall_s": wall,
                                             "router": ROUTER, "secure": True})
        return result, matrix, json.loads(forger.tail[-1])
    finally:
        await asyncio.gather(*(stop(c) for c in started.values()))
        await stop(router)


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
