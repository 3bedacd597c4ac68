"""Impostors: Zenoh logins and router access control (deploy/security.py), and the receivers' sender check.

tests/test_e2e_garbage.py already shows that a message whose sender is not its key's sender ("intruder")
is counted as "sender mismatch" by every process of a running team; here the forger names a real robot
or the authority, and with security on the router stops the put before any receiver sees it. Ordering
instead of sleeping: after the forbidden put the same session puts a valid message, and Zenoh delivers
one session's puts in order, so the first message to arrive decides.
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

from trustpatrol.common.wire import keys
from trustpatrol.common.runtime.bus import Bus, read_credentials, zenoh_config
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.strategy import policy_for
from trustpatrol.common.wire.messages import RunStart, VisitReport, decode, encode
from trustpatrol.common.runtime.message_bus import SENDER_MISMATCH, MessageBus
from trustpatrol.deploy.launcher import Launch, free_port, spawn, stop, wait_ready
from trustpatrol.deploy.security import SecurityFiles, access_control, prepare
from tests.test_e2e_network import assert_nothing_lost

RUN = "secure-test"


def run_start(sender: str, seq: int, t: float) -> RunStart:
    return RunStart(sender=sender, seq=seq, t=t, run_id=RUN, epoch_wall=0.0, time_scale=1.0, duration_s=1.0,
                    strategy="central")


@asynccontextmanager
async def secure_router(tmp_path: Path) -> AsyncIterator[tuple[str, SecurityFiles]]:
    files = prepare(tmp_path / "security", RUN, ["r1", "r2"])
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = await spawn("router", [sys.executable, "-m", "trustpatrol.deploy.router", "--listen", endpoint, *files.router_args()],
                         echo=False)
    try:
        await wait_ready([router], 15.0)
        yield endpoint, files
    finally:
        await stop(router)


def login(endpoint: str, files: SecurityFiles, user: str) -> zenoh.Config:
    return zenoh_config([endpoint], credentials=read_credentials(str(files.logins[user])), connect_timeout_ms=5000)


def test_prepared_files_are_private_and_name_every_process(tmp_path: Path) -> None:
    files = prepare(tmp_path / "sec", RUN, ["r1", "r2", "r3"])
    assert (files.folder.stat().st_mode & 0o777) == 0o700
    lines = files.usrpwd.read_text().split()
    assert sorted(line.split(":")[0] for line in lines) == ["authority", "r1", "r2", "r3"]
    assert len({line.split(":")[1] for line in lines}) == 4  # every password differs
    for user, path in files.logins.items():
        assert (path.stat().st_mode & 0o777) == 0o600
        assert read_credentials(str(path))[0] == user
    acl = json.loads(files.router_config.read_text())["access_control"]
    assert acl == access_control(RUN, ["r1", "r2", "r3"])
    assert acl["default_permission"] == "deny" and acl["enabled"] is True
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["r2_put"]["key_exprs"] == keys.publications(RUN, "r2")
    assert rules["r2_token"]["key_exprs"] == [keys.alive(RUN, "r2")]
    assert {p["id"]: p["subjects"] for p in acl["policies"]}["p_r2"] == ["s_r2"]


def test_rules_are_the_channel_tables_grants_per_process() -> None:
    rules = {r["id"]: r for r in access_control(RUN, ["r1", "r2"])["rules"]}
    prefix = keys.run_prefix(RUN)
    r1_put = rules["r1_put"]["key_exprs"]
    assert all(k.startswith(f"{prefix}/from/r1/") for k in r1_put)  # a robot speaks only for itself
    assert f"{prefix}/from/r1/to/authority/resend" in r1_put and keys.visit(RUN, "r1") in r1_put
    assert keys.control(RUN) not in r1_put and keys.assignment(RUN) not in r1_put
    assert rules["r1_query"]["key_exprs"] == [keys.trust_query(RUN), keys.assist_claim(RUN)]
    assert "r1_serve" not in rules and "r1_liveliness" not in rules  # only the authority serves and follows
    assert rules["authority_serve"]["key_exprs"] == [keys.trust_query(RUN), keys.assist_claim(RUN)]
    assert rules["authority_liveliness"]["key_exprs"] == [keys.alive_all(RUN)]
    assert keys.to_me(RUN, "authority", "resend") in rules["authority_subscribe"]["key_exprs"]
    # robots hear visits only where the strategy runs local monitors; without a policy, any strategy's rights
    assert keys.all_from(RUN, "visit") in rules["r1_subscribe"]["key_exprs"]
    central = {r["id"]: r for r in access_control(RUN, ["r1"], policy=policy_for("central"))["rules"]}
    assert central["r1_subscribe"]["key_exprs"] == keys.subscriptions(RUN, "r1", policy_for("central"))
    assert keys.all_from(RUN, "visit") not in central["r1_subscribe"]["key_exprs"]


def test_an_observer_may_only_listen() -> None:
    control = access_control(RUN, ["r1"], policy=policy_for("central"), observers=["dashboard"])
    rules = {r["id"]: r for r in control["rules"]}
    own = [r for r in rules if r.startswith("dashboard_")]
    assert sorted(own) == ["dashboard_liveliness", "dashboard_subscribe"]
    assert rules["dashboard_subscribe"]["messages"] == ["declare_subscriber"]
    assert rules["dashboard_subscribe"]["key_exprs"] == [keys.run_all(RUN)]
    assert set(rules["dashboard_liveliness"]["messages"]) == {"declare_liveliness_subscriber", "liveliness_query"}
    policy = next(p for p in control["policies"] if p["subjects"] == ["s_dashboard"])
    assert sorted(policy["rules"]) == ["dashboard_liveliness", "dashboard_subscribe", "egress_run"]


def test_wrong_or_missing_password_is_refused_at_open(tmp_path: Path) -> None:
    async def main() -> None:
        async with secure_router(tmp_path) as (endpoint, files):
            user, password = read_credentials(str(files.logins["r1"]))
            for creds in ((user, password + "x"), ("r9", password), None):
                conf = zenoh_config([endpoint], credentials=creds, connect_timeout_ms=1500)
                with pytest.raises(zenoh.ZError):
                    async with Bus.open(config=conf, name="impostor"):
                        pass
            async with Bus.open(config=login(endpoint, files, "r1"), name="r1") as bus:
                assert not bus.closed  # the right password gets in

    asyncio.run(main())


def test_a_robot_cannot_put_or_declare_on_another_robots_keys(tmp_path: Path) -> None:
    async def main() -> None:
        async with secure_router(tmp_path) as (endpoint, files):
            async with Bus.open(config=login(endpoint, files, "authority"), name="authority") as auth, \
                    Bus.open(config=login(endpoint, files, "r1"), name="r1") as r1:
                visits = auth.subscribe(keys.all_from(RUN, "visit"))
                control = auth.subscribe(keys.control(RUN))
                tokens = auth.subscribe_liveliness(keys.alive_all(RUN))
                assert await r1.wait_for_subscribers(keys.visit(RUN, "r1"), 10.0)
                forged = VisitReport(sender="r2", seq=1, t=1.0, node=9)
                await r1.publish(keys.visit(RUN, "r2"), encode(forged))  # denied by the router
                await r1.publish(keys.control(RUN), encode(run_start("authority", 1, 1.0)))  # denied
                own = VisitReport(sender="r1", seq=1, t=2.0, node=1)
                await r1.publish(keys.visit(RUN, "r1"), encode(own))
                first = await asyncio.wait_for(visits.__anext__(), 10.0)
                assert first.key == keys.visit(RUN, "r1") and decode(first.payload) == own
                r1.declare_token(keys.alive(RUN, "r2"))  # denied: r1 cannot look alive as r2
                r1.declare_token(keys.alive(RUN, "r1"))
                event = await asyncio.wait_for(tokens.__anext__(), 10.0)
                assert event.key == keys.alive(RUN, "r1") and event.alive
                # the authority's own control key still works for the authority (its rule, not a blanket deny)
                await auth.publish(keys.control(RUN), b"from the authority")
                assert (await asyncio.wait_for(control.__anext__(), 10.0)).payload == b"from the authority"

    asyncio.run(main())


def test_without_security_a_forged_sender_is_rejected_and_counted(router: str) -> None:
    """No access control: r1 can put on r2's key, but no receiver accepts a sender that is not the key's."""

    async def main() -> None:
        async with MessageBus.open(connect=[router], name="authority") as auth, \
                Bus.open(connect=[router], name="r1") as r1:
            visits = auth.subscribe(keys.all_from(RUN, "visit"))
            control = auth.subscribe(keys.control(RUN))
            assert await r1.wait_for_subscribers(keys.visit(RUN, "r1"), 10.0)
            await r1.publish(keys.visit(RUN, "r2"), encode(VisitReport(sender="r1", seq=7, t=1.0, node=9)))
            await r1.publish(keys.control(RUN), encode(run_start("r1", 8, 1.0)))  # as the authority
            await r1.publish(keys.control(RUN), encode(run_start("authority", 1, 1.5)))
            own = VisitReport(sender="r1", seq=9, t=2.0, node=1)
            await r1.publish(keys.visit(RUN, "r1"), encode(own))
            key, msg = await visits.next(10.0)
            assert (key, msg) == (keys.visit(RUN, "r1"), own)
            _, start_msg = await control.next(10.0)
            assert start_msg.sender == "authority"  # the forged RunStart was skipped, the genuine one read
            assert auth.counters["malformed_by_reason"] == {SENDER_MISMATCH: 2}

    asyncio.run(main())


def test_secure_run_completes(tmp_path: Path) -> None:
    scenario = override(load_scenario(default_scenario_path()),
                        {"strategy": "central", "duration_s": 300.0, "time_scale": 100.0})
    launch = Launch(scenario, tmp_path, echo=False, secure=True)
    summary = asyncio.run(launch.run())
    assert all(p["exit_code"] == 0 for p in summary["processes"].values()), summary["processes"]
    assert summary["messages"]["malformed"] == 0
    assert_nothing_lost(tmp_path, sorted(summary["robots"]))
    assert not launch._security.folder.exists()  # the logins are gone with the run
    assert not list(tmp_path.rglob("*.login"))


def test_secure_needs_the_embedded_router(tmp_path: Path, capsys) -> None:
    from trustpatrol.cli import main

    out = tmp_path / "run"
    assert main(["run", "--secure", "--router", "tcp/127.0.0.1:9", "--out", str(out)]) == 2
    assert "--secure needs" in capsys.readouterr().err
    assert not out.exists()
