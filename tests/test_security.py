"""Impostors on loopback: mutual TLS, router access control by certificate name, the receivers' sender check.

A real router process runs on the ``router.json5`` of a ``secure init`` (deploy/secure_init.py) and the
clients connect over ``tls/`` with the files of their folder (common/runtime/tls.py). tests/test_e2e_garbage.py
already shows that a message whose sender is not its key's sender is counted as "sender mismatch"; here the
forger holds r1's certificate, puts on r2's keys *as r2* (which a receiver would accept) and serves the
authority's queryable, and the router must stop all of it. Ordering instead of sleeping: after a forbidden
action the same session does an allowed one, and the router handles one session's messages in order, so the
first message to arrive (or the replies to a later query) decides.
"""

from __future__ import annotations

import asyncio
import json
import sys
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.runtime.bus import Bus
from trustpatrol.common.runtime.message_bus import SENDER_MISMATCH, MessageBus
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.messages import RunStart, VisitReport, encode
from trustpatrol.deploy import secure_init
from trustpatrol.deploy.children import free_port, spawn, stop, wait_ready
from trustpatrol.deploy.launcher import Launch
from tests.impostor import REFUSED, forge, refusal_matrix
from tests.test_e2e_network import assert_nothing_lost

RUN = "secure-test"
ROBOTS = [f"r{i}" for i in range(1, 9)]  # the museum's team: the impostor run below uses this deployment
T = 10.0


def run_start(sender: str, seq: int, t: float) -> RunStart:
    return RunStart(sender=sender, seq=seq, t=t, run_id=RUN, epoch_wall=0.0, time_scale=1.0, duration_s=1.0,
                    strategy="central")


@pytest.fixture(scope="module")
def deployment(tmp_path_factory: pytest.TempPathFactory) -> secure_init.Deployment:
    """A deployment for every run (``secure init``'s default), the router reached as 127.0.0.1."""
    return secure_init.init(tmp_path_factory.mktemp("secure") / "certs", ROBOTS, router_hosts=["127.0.0.1"])


@pytest.fixture(scope="module")
def foreign(tmp_path_factory: pytest.TempPathFactory) -> secure_init.Deployment:
    """Another deployment: the same process names, certificates of another CA."""
    return secure_init.init(tmp_path_factory.mktemp("foreign") / "certs", ["r1"], router_hosts=["127.0.0.1"])


@asynccontextmanager
async def secure_router(deployment: secure_init.Deployment) -> AsyncIterator[str]:
    """A router process on the deployment's router.json5, listening on a free loopback TLS port."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = await spawn("router", [sys.executable, "-m", "trustpatrol.deploy.router", "--listen", endpoint,
                                    "--config", str(deployment.router_config)], echo=False)
    try:
        await wait_ready([router], 15.0)
        yield endpoint
    finally:
        assert await stop(router) == 0


def test_the_router_refuses_every_intruder(deployment: secure_init.Deployment,
                                           foreign: secure_init.Deployment) -> None:
    async def main() -> dict[str, str]:
        async with secure_router(deployment) as endpoint:
            return await refusal_matrix(endpoint, deployment.folder, foreign.folder)

    assert asyncio.run(main()) == REFUSED


def test_without_security_a_forged_sender_is_rejected_and_counted(router: str) -> None:
    """No access control: r1 can put on r2's key, but no receiver accepts a sender that is not the key's."""

    async def main() -> None:
        async with MessageBus.open(connect=[router], name="authority") as auth, \
                Bus.open(connect=[router], name="r1") as r1:
            visits = auth.subscribe(keys.all_from(RUN, "visit"))
            control = auth.subscribe(keys.control(RUN))
            assert await r1.wait_for_subscribers(keys.visit(RUN, "r1"), T)
            await r1.publish(keys.visit(RUN, "r2"), encode(VisitReport(sender="r1", seq=7, t=1.0, node=9)))
            await r1.publish(keys.control(RUN), encode(run_start("r1", 8, 1.0)))  # as the authority
            await r1.publish(keys.control(RUN), encode(run_start("authority", 1, 1.5)))
            own = VisitReport(sender="r1", seq=9, t=2.0, node=1)
            await r1.publish(keys.visit(RUN, "r1"), encode(own))
            key, msg = await visits.next(T)
            assert (key, msg) == (keys.visit(RUN, "r1"), own)
            _, start_msg = await control.next(T)
            assert start_msg.sender == "authority"  # the forged RunStart was skipped, the genuine one read
            assert auth.counters["malformed_by_reason"] == {SENDER_MISMATCH: 2}

    asyncio.run(main())


@pytest.fixture
def museum_local():
    return override(load_scenario(default_scenario_path()),
                    {"strategy": "local", "duration_s": 300.0, "time_scale": 100.0})


def test_a_secure_run_with_an_impostor_keeps_the_authoritys_records(
        deployment: secure_init.Deployment, museum_local, tmp_path: Path) -> None:
    """The real authority and robots over mutual TLS; meanwhile r1's certificate forges r2's visits and
    observations (as r2: the sender check would pass them) and serves the trust queryable the robots ask."""
    launch = Launch(museum_local, tmp_path, echo=False, secure_dir=deployment.folder)

    async def main() -> tuple[dict, dict[str, int]]:
        async with secure_router(deployment) as endpoint:
            launch.router = endpoint
            stop = asyncio.Event()
            forger = asyncio.create_task(forge(endpoint, deployment.tls("r1"), launch.run_id, stop))
            try:
                summary = await launch.run()
            finally:
                stop.set()
            return summary, await forger

    summary, forged = asyncio.run(main())
    assert all(p["exit_code"] == 0 for p in summary["processes"].values()), summary["processes"]
    assert forged["visits"] > 50 and forged["observations"] > 50
    assert summary["messages"]["malformed"] == 0  # nothing forged even reached a receiver
    assert_nothing_lost(tmp_path, sorted(summary["robots"]))  # the authority's visits: exactly the robots' own
    assert forged["asked"] == 0  # the robots' trust queries and assist claims reached the authority only
    assert all(json.loads((tmp_path / "robots" / f"{r}.json").read_text())["bus"]["ask_failures"] == 0
               for r in summary["robots"])  # and every one was answered, by the authority's own answers
    assert summary["secure"] is True
    assert deployment.folder.exists()  # a given secure init folder is kept


def test_secure_run_completes_with_throw_away_certificates(tmp_path: Path) -> None:
    scenario = override(load_scenario(default_scenario_path()),
                        {"strategy": "central", "duration_s": 300.0, "time_scale": 100.0})
    launch = Launch(scenario, tmp_path, echo=False, secure=True)
    summary = asyncio.run(launch.run())
    assert all(p["exit_code"] == 0 for p in summary["processes"].values()), summary["processes"]
    assert summary["messages"]["malformed"] == 0 and summary["secure"] is True
    assert_nothing_lost(tmp_path, sorted(summary["robots"]))
    assert not (tmp_path / "secure").exists()  # the private keys are gone with the run
    assert not list(tmp_path.rglob("*.pem"))


def test_secure_alone_needs_the_embedded_router(tmp_path: Path, capsys) -> None:
    from trustpatrol.cli import main

    out = tmp_path / "run"
    assert main(["run", "--secure", "--router", "tls/127.0.0.1:9", "--out", str(out)]) == 2
    assert "--secure alone is for the embedded router" in capsys.readouterr().err
    assert not out.exists()
