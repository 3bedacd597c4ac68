"""A garbage payload on every subscribed key and queryable is counted, and the run goes on."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

from trustpatrol.common.wire import keys
from trustpatrol.common.runtime.bus import Bus
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.strategy import policy_for
from trustpatrol.common.wire.messages import VisitReport, encode
from trustpatrol.deploy.launcher import Launch
from tests.test_e2e_fuzz import matches

RUN = "garbage-run"


POLICY = policy_for("central")
ROBOTS = [f"r{i}" for i in range(1, 9)]


def garbage_keys() -> list[str]:
    """One concrete key per pattern the authority or r1 subscribes to in a central run (its ``*`` filled in)."""
    out = set()
    for me in (keys.AUTHORITY_ID, "r1"):
        for pattern in keys.subscriptions(RUN, me, POLICY):
            ids = iter(("r3", "r4"))
            out.add("/".join(next(ids) if chunk == "*" else chunk for chunk in pattern.split("/")))
    return sorted(out)


def heard(process: str) -> list[str]:
    """The garbage keys ``process`` subscribes to."""
    return [k for k in garbage_keys() if any(matches(p, k) for p in keys.subscriptions(RUN, process, POLICY))]


async def _fuzz_during_run(router: str, out: Path) -> tuple[dict, float]:
    scenario = override(load_scenario(default_scenario_path()),
                        {"strategy": "central", "duration_s": 600.0, "time_scale": 100.0})
    launch = Launch(scenario, out, router=router, echo=False, run_id=RUN)
    run = asyncio.create_task(launch.run())
    async with Bus.open(connect=[router], name="fuzzer") as bus:
        control = bus.subscribe(keys.control(RUN))
        await asyncio.wait_for(control.next(), 60.0)  # RunStart: everyone is up and listening
        sent_at = asyncio.get_running_loop().time()
        for key in garbage_keys():
            await bus.publish(key, b"\xc1 not msgpack")
            await bus.publish(key, encode(VisitReport(sender="intruder", seq=1, t=1.0, node=1)))
        for ask in (keys.trust_query(RUN), keys.assist_claim(RUN)):
            await bus.query(ask, b"\x92\x01", timeout=2.0)
    return await run, sent_at


def test_garbage_on_every_key_is_counted_and_the_run_goes_on(router: str, tmp_path: Path) -> None:
    summary, _ = asyncio.run(_fuzz_during_run(router, tmp_path))
    authority = json.loads((tmp_path / "authority.json").read_text())["bus"]
    # two bad publications per key (undecodable, sender mismatch) and one bad query per queryable
    assert len(heard(keys.AUTHORITY_ID)) >= 5 and len(heard("r1")) >= 4  # visit, observation, task, ack, ...
    assert authority["malformed"] >= 2 * len(heard(keys.AUTHORITY_ID)) + 2
    assert authority["malformed_by_reason"].get("sender mismatch", 0) >= len(heard(keys.AUTHORITY_ID))
    for rid in ROBOTS:
        bus = json.loads((tmp_path / "robots" / f"{rid}.json").read_text())["bus"]
        assert bus["malformed"] >= 2 * len(heard(rid)), (rid, bus)
    assert all(p["exit_code"] == 0 for p in summary["processes"].values() if p)
    # the run went on: every robot kept patrolling to the end
    last = {r: max(float(line.split(",")[0]) for line in
                   (tmp_path / "robots" / f"{r}.csv").read_text().splitlines()[1:]) for r in summary["robots"]}
    assert all(t > 500.0 for t in last.values()), last
    assert summary["messages"]["malformed"] >= authority["malformed"]
