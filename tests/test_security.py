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
import zenoh

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.runtime.bus import Bus, zenoh_config
from trustpatrol.common.runtime.message_bus import SENDER_MISMATCH, MessageBus
from trustpatrol.common.runtime.tls import TlsFiles, client_config
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.messages import RunStart, TrustObservation, VisitReport, decode, encode
from trustpatrol.deploy import secure_init
from trustpatrol.deploy.launcher import Launch, free_port, spawn, stop, wait_ready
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


def as_process(endpoint: str, tls: TlsFiles, timeout_ms: int = 5000) -> zenoh.Config:
    return client_config(endpoint, tls, connect_timeout_ms=timeout_ms)


def test_clients_without_a_certificate_or_with_another_cas_are_refused_at_open(
        deployment: secure_init.Deployment, foreign: secure_init.Deployment) -> None:
    async def main() -> None:
        async with secure_router(deployment) as endpoint:
            no_cert = zenoh_config([endpoint], connect_timeout_ms=1500)
            no_cert.insert_json5("transport/link/tls", json.dumps({"root_ca_certificate": str(deployment.tls("r1").ca)}))
            theirs = foreign.tls("r1")  # CN r1 too, signed by the other CA
            trusting_ours = TlsFiles(deployment.tls("r1").ca, theirs.cert, theirs.key)
            plain_tcp = zenoh_config([endpoint.replace("tls/", "tcp/")], connect_timeout_ms=1500)
            for what, conf in (("no certificate", no_cert), ("another CA, trusting it", as_process(endpoint, theirs, 1500)),
                               ("another CA, trusting ours", as_process(endpoint, trusting_ours, 1500)),
                               ("plain tcp to the TLS port", plain_tcp)):
                with pytest.raises(zenoh.ZError):
                    async with Bus.open(config=conf, name="impostor"):
                        pytest.fail(f"{what}: the router let it in")
            async with Bus.open(config=as_process(endpoint, deployment.tls("r1")), name="r1") as bus:
                assert not bus.closed  # the deployment's own certificate gets in

    asyncio.run(main())


def test_a_robot_cannot_put_or_declare_on_another_robots_keys(deployment: secure_init.Deployment) -> None:
    async def main() -> None:
        async with secure_router(deployment) as endpoint:
            async with Bus.open(config=as_process(endpoint, deployment.tls("authority")), name="authority") as auth, \
                    Bus.open(config=as_process(endpoint, deployment.tls("r1")), name="r1") as r1:
                visits = auth.subscribe(keys.all_from(RUN, "visit"))
                control = auth.subscribe(keys.control(RUN))
                tokens = auth.subscribe_liveliness(keys.alive_all(RUN))
                assert await r1.wait_for_subscribers(keys.visit(RUN, "r1"), T)
                forged = VisitReport(sender="r2", seq=1, t=1.0, node=9)  # as r2, on r2's key: a receiver takes it
                await r1.publish(keys.visit(RUN, "r2"), encode(forged))  # denied by the router
                await r1.publish(keys.control(RUN), encode(run_start("authority", 1, 1.0)))  # denied
                own = VisitReport(sender="r1", seq=1, t=2.0, node=1)
                await r1.publish(keys.visit(RUN, "r1"), encode(own))
                first = await asyncio.wait_for(visits.__anext__(), T)
                assert first.key == keys.visit(RUN, "r1") and decode(first.payload) == own
                r1.declare_token(keys.alive(RUN, "r2"))  # denied: r1 cannot look alive as r2
                r1.declare_token(keys.alive(RUN, "r1"))
                event = await asyncio.wait_for(tokens.__anext__(), T)
                assert event.key == keys.alive(RUN, "r1") and event.alive
                # the authority's own control key still works for the authority (its rule, not a blanket deny)
                await auth.publish(keys.control(RUN), b"from the authority")
                assert (await asyncio.wait_for(control.__anext__(), T)).payload == b"from the authority"

    asyncio.run(main())


def test_a_robot_cannot_answer_the_authoritys_queryable(deployment: secure_init.Deployment) -> None:
    async def main() -> None:
        async with secure_router(deployment) as endpoint:
            async with Bus.open(config=as_process(endpoint, deployment.tls("authority")), name="authority") as auth, \
                    Bus.open(config=as_process(endpoint, deployment.tls("r1")), name="r1") as r1, \
                    Bus.open(config=as_process(endpoint, deployment.tls("r2")), name="r2") as r2:
                asked: list[str] = []

                async def forged_answer(key: str, payload: bytes) -> bytes:
                    asked.append(key)
                    return b"forged by r1"

                async def genuine_answer(key: str, payload: bytes) -> bytes:
                    return b"from the authority"

                visits = auth.subscribe(keys.visit(RUN, "r1"))
                assert await r1.wait_for_subscribers(keys.visit(RUN, "r1"), T)
                r1.queryable(keys.trust_query(RUN), forged_answer)  # denied: only the authority serves it
                await r1.publish(keys.visit(RUN, "r1"), b"barrier")  # after the declaration, on the same session
                assert (await asyncio.wait_for(visits.__anext__(), T)).payload == b"barrier"
                auth.queryable(keys.trust_query(RUN), genuine_answer)
                assert await r2.wait_for_queryables(keys.trust_query(RUN), T)
                replies = await r2.query(keys.trust_query(RUN), b"?", timeout=3.0)
                assert [(r.ok, r.payload) for r in replies] == [(True, b"from the authority")]
                assert asked == []  # the router never even routed the query to r1

    asyncio.run(main())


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
    asked: list[str] = []
    forged = {"visits": 0, "observations": 0}

    async def impostor(endpoint: str) -> None:
        async def answer(key: str, payload: bytes) -> bytes:
            asked.append(key)
            return b"forged trust"

        async with Bus.open(config=as_process(endpoint, deployment.tls("r1")), name="impostor") as bus:
            run = launch.run_id
            bus.queryable(keys.trust_query(run), answer)
            bus.queryable(keys.assist_claim(run), answer)
            seq = 10_000
            while True:
                seq += 1
                await bus.publish(keys.visit(run, "r2"), encode(VisitReport(sender="r2", seq=seq, t=1.0, node=0)))
                forged["visits"] += 1
                await bus.publish(keys.observation(run, "r2"), encode(
                    TrustObservation(sender="r2", seq=seq, t=1.0, subject="r1", positive=False, weight=100.0)))
                forged["observations"] += 1
                await asyncio.sleep(0.05)  # a steady stream of forgeries, not synchronisation

    async def main() -> dict:
        async with secure_router(deployment) as endpoint:
            launch.router = endpoint
            forger = asyncio.create_task(impostor(endpoint))
            try:
                return await launch.run()
            finally:
                forger.cancel()
                await asyncio.gather(forger, return_exceptions=True)

    summary = asyncio.run(main())
    assert all(p["exit_code"] == 0 for p in summary["processes"].values()), summary["processes"]
    assert forged["visits"] > 50 and forged["observations"] > 50
    assert summary["messages"]["malformed"] == 0  # nothing forged even reached a receiver
    assert_nothing_lost(tmp_path, sorted(summary["robots"]))  # the authority's visits: exactly the robots' own
    assert asked == []  # the robots' trust queries and assist claims reached the authority only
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
