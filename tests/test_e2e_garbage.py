"""A garbage payload on every subscribed key and queryable is counted, and the run goes on."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

from trustpatrol.common.wire import keys
from trustpatrol.common.runtime.bus import Bus
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.wire.messages import VisitReport, encode
from trustpatrol.deploy.launcher import Launch

RUN = "garbage-run"


def garbage_keys() -> dict[str, list[str]]:
    """Every key some process of a central run subscribes to, by the process that hears it."""
    return {
        "authority": [
            keys.visit(RUN, "r1"), keys.observation(RUN, "r2"), keys.direct(RUN, "r1", "r2", "task"),
            keys.direct(RUN, "r4", keys.AUTHORITY_ID, "ack"), keys.direct(RUN, "r5", keys.AUTHORITY_ID, "assist"),
        ],
        "robots": [keys.control(RUN), keys.assignment(RUN)],  # every robot hears these
        "r1": [keys.direct(RUN, keys.AUTHORITY_ID, "r1", "task"), keys.direct(RUN, keys.AUTHORITY_ID, "r1", "ack")],
    }


async def _fuzz_during_run(router: str, out: Path) -> tuple[dict, float]:
    scenario = override(load_scenario(default_scenario_path()),
                        {"strategy": "central", "duration_s": 600.0, "time_scale": 100.0})
    launch = Launch(scenario, out, router=router, echo=False, run_id=RUN)
    run = asyncio.create_task(launch.run())
    async with Bus.open(connect=[router], name="fuzzer") as bus:
        control = bus.subscribe(keys.control(RUN))
        await asyncio.wait_for(control.next(), 60.0)  # RunStart: everyone is up and listening
        sent_at = asyncio.get_running_loop().time()
        for group in garbage_keys().values():
            for key in group:
                await bus.publish(key, b"\xc1 not msgpack")
                await bus.publish(key, encode(VisitReport(sender="intruder", seq=1, t=1.0, node=1)))
        for ask in (keys.trust_query(RUN), keys.assist_claim(RUN)):
            await bus.query(ask, b"\x92\x01", timeout=2.0)
    return await run, sent_at


def test_garbage_on_every_key_is_counted_and_the_run_goes_on(router: str, tmp_path: Path) -> None:
    summary, _ = asyncio.run(_fuzz_during_run(router, tmp_path))
    groups = garbage_keys()
    authority = json.loads((tmp_path / "authority.json").read_text())["bus"]
    # two bad publications per key (undecodable, sender mismatch) and one bad query per queryable
    assert authority["malformed"] >= 2 * len(groups["authority"]) + 2
    assert authority["malformed_by_reason"].get("sender mismatch", 0) >= len(groups["authority"])
    for rid in (f"r{i}" for i in range(1, 9)):
        bus = json.loads((tmp_path / "robots" / f"{rid}.json").read_text())["bus"]
        expected = 2 * len(groups["robots"]) + (2 * len(groups["r1"]) if rid == "r1" else 0)
        assert bus["malformed"] >= expected, (rid, bus)
    assert all(p["exit_code"] == 0 for p in summary["processes"].values() if p)
    # the run went on: every robot kept patrolling to the end
    last = {r: max(float(line.split(",")[0]) for line in
                   (tmp_path / "robots" / f"{r}.csv").read_text().splitlines()[1:]) for r in summary["robots"]}
    assert all(t > 500.0 for t in last.values()), last
    assert summary["messages"]["malformed"] >= authority["malformed"]
