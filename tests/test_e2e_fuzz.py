"""Fuzzing a real local-strategy run: every subscribed key and every queryable gets bad input.

Categories, published on every key some process subscribes to (the local strategy's robots also hear
every visit key) and sent to both queryables:

* random bytes (seeded), and a valid message of the key's type truncated to half its length;
* a valid message of the wrong type for the key (a Pose on a visit key, ...);
* out-of-range values the decoder must refuse: a negative time and a NaN time (built by hand: msgspec
  does not validate at construction, only on decode);
* a sender/key mismatch (a message from r7 on a key of r1);
* semantically bad messages the decoder lets through: unknown robot ids and unknown node ids, and a
  sender that is not in the team (the cores count these in ``rejected``).

Every process must stay alive and exit 0, every category must be counted by reason (the bus counters
``malformed_by_reason`` in authority.json and robots/<id>.json, the cores' ``rejected`` counters), and
the run must be unharmed: the authority's visits equal the robots' ground truth.

Fuzz messages that carry a team robot's id as sender use sequence numbers far above the real ones, so
they cannot shadow a real message in the receivers' de-duplication (an impostor that guesses the real
numbers is the concern of the access-control tests).
"""

from __future__ import annotations

import asyncio
import csv
import json
import math
import random
from collections import Counter
from pathlib import Path
from typing import Any

import msgspec

from trustpatrol.common.wire import keys
from trustpatrol.common.runtime.bus import Bus
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.strategy import policy_for
from trustpatrol.common.wire.messages import (
    Ack, AssistClaim, Assignment, AssistingNeighbour, Heartbeat, Pose, ReassignTask, RunStart, TrustObservation, TrustQuery,
    VisitReport, encode,
)

RUN = "fuzz-run"
ROBOTS = [f"r{i}" for i in range(1, 9)]
HIGH = 10**9  # sequence numbers of the fuzzer's messages in a team robot's name
BAD_NODE = 999
BAD_ROBOT = "r99"
SEED = 20240501
POLICY = policy_for("local")


def _with(msg: Any, **fields: Any) -> Any:
    """``msg`` with fields replaced, without validation (msgspec validates only on decode)."""
    return msgspec.structs.replace(msg, **fields)


def matches(pattern: str, key: str) -> bool:
    """Whether the subscriber pattern ``pattern`` (``*`` = one chunk, no ``**``) matches the concrete ``key``."""
    chunks, parts = pattern.split("/"), key.split("/")
    return len(chunks) == len(parts) and all(c in ("*", p) for c, p in zip(chunks, parts))


def _hears(process: str, key: str) -> bool:
    """Whether ``process`` subscribes to ``key`` in a local-strategy run (by the channel table)."""
    return any(matches(pattern, key) for pattern in keys.subscriptions(RUN, process, POLICY))


def _valid(key: str) -> Any:
    """A semantically bad but decodable message of the key's type, in the key sender's name."""
    info = keys.parse(key)
    return _with(_semantic(info), seq=HIGH + 10 * KINDS.index(info.kind))  # (sender, seq) unique over kinds


KINDS = ("visit", "observation", "resend", "task", "ack", "assist", "assignment", "control", "heartbeat")


def _semantic(info: keys.KeyInfo) -> Any:
    s = info.sender
    return {
        "visit": VisitReport(sender=s, seq=HIGH, t=0.0, node=BAD_NODE),
        "resend": VisitReport(sender=s, seq=HIGH, t=0.0, node=BAD_NODE),
        "observation": TrustObservation(sender=s, seq=HIGH, t=0.0, subject=BAD_ROBOT, positive=False),
        "task": ReassignTask(sender=s, seq=HIGH, t=0.0, node=BAD_NODE, from_robot=BAD_ROBOT,
                             to_robot=info.receiver or "r2"),
        "ack": Ack(sender=s, seq=HIGH, t=0.0, of_sender=info.receiver or "r1", of_seq=HIGH),
        "assist": AssistingNeighbour(sender=s, seq=HIGH, t=0.0, assisted=BAD_ROBOT, node=BAD_NODE),
        "assignment": Assignment(sender=s, seq=HIGH, t=0.0, owners=[(BAD_NODE, BAD_ROBOT)], version=HIGH),
        # a promise that waits for visits never sent: it may not move the sender's watermark
        "heartbeat": Heartbeat(sender=s, seq=HIGH, t=0.0, visits=HIGH, watermark=0.0),
        # a decodable RunStart would be a real command: only its malformed variants are sent
        "control": RunStart(sender=s, seq=HIGH, t=0.0, run_id="other", epoch_wall=0.0, time_scale=1.0,
                            duration_s=1.0, strategy="local"),
    }[info.kind]


def fuzz_keys() -> list[str]:
    """Every key some process of a local run subscribes to (one concrete key per pattern)."""
    return [
        keys.visit(RUN, "r1"), keys.visit(RUN, "r6"), keys.observation(RUN, "r2"),
        keys.direct(RUN, "r1", "r2", "task"), keys.direct(RUN, keys.AUTHORITY_ID, "r1", "task"),
        keys.direct(RUN, "r4", keys.AUTHORITY_ID, "ack"), keys.direct(RUN, keys.AUTHORITY_ID, "r1", "ack"),
        keys.direct(RUN, "r5", keys.AUTHORITY_ID, "assist"), keys.direct(RUN, "r3", keys.AUTHORITY_ID, "resend"),
        keys.control(RUN), keys.assignment(RUN), keys.broadcast(RUN, "r2", "heartbeat"),
    ]


#: bus-level rejections per key: 3 random, 1 truncated, 1 wrong type, 2 out of range, 1 sender mismatch
BUS_PER_KEY = 8


def payloads(key: str, rng: random.Random) -> list[bytes]:
    """The bus-level bad publications for ``key`` (BUS_PER_KEY of them)."""
    info = keys.parse(key)
    good = _valid(key)
    other = "r7" if info.sender != "r7" else "r8"
    return [
        *(rng.randbytes(rng.randint(1, 64)) for _ in range(3)),
        encode(good)[: len(encode(good)) // 2],
        encode(Pose(sender=info.sender, seq=HIGH + 1, t=10.0, x=0.0, y=0.0, theta=0.0)),  # no fuzzed key carries poses
        encode(_with(good, t=-5.0, seq=HIGH + 2)),
        encode(_with(good, t=math.nan, seq=HIGH + 3)),
        encode(_with(good, sender=other, seq=HIGH + 4)),
    ]


def query_payloads(rng: random.Random) -> dict[str, list[bytes]]:
    """Bad queries per queryable kind; every one is counted by the bus or rejected by the core."""
    claim = AssistClaim(sender="r1", seq=HIGH, t=0.0, assisted="r3", node=BAD_NODE)  # unknown node
    query = TrustQuery(sender="r1", seq=HIGH, t=0.0, subjects=[BAD_ROBOT])  # unknown robot
    visit = VisitReport(sender="r1", seq=HIGH, t=0.0, node=1)  # wrong type for either queryable
    return {
        "trust": [rng.randbytes(rng.randint(1, 64)), encode(query)[:5], encode(_with(query, t=math.nan)),
                  encode(visit), encode(query)],
        "assist": [rng.randbytes(rng.randint(1, 64)), encode(claim)[:5], encode(_with(claim, t=-1.0)),
                   encode(visit), encode(claim), encode(_with(claim, sender=BAD_ROBOT)),
                   encode(_with(claim, assisted=BAD_ROBOT, node=0))],
    }


async def _fuzz_during_run(router: str, out: Path) -> dict:
    from trustpatrol.deploy.launcher import Launch

    scenario = override(load_scenario(default_scenario_path()),
                        {"strategy": "local", "duration_s": 900.0, "time_scale": 100.0})
    launch = Launch(scenario, out, router=router, echo=False, run_id=RUN)
    run = asyncio.create_task(launch.run())
    rng = random.Random(SEED)
    async with Bus.open(connect=[router], name="fuzzer") as bus:
        control = bus.subscribe(keys.control(RUN))
        await asyncio.wait_for(control.next(), 60.0)  # RunStart: everyone is up and listening
        # the queries first and all at once: on a loaded machine each may take up to its timeout to return
        batches = [(keys.trust_query(RUN) if kind == "trust" else keys.assist_claim(RUN), payload)
                   for kind, batch in query_payloads(rng).items() for payload in batch]
        await asyncio.gather(*(bus.query(key, payload, timeout=5.0) for key, payload in batches))
        for key in fuzz_keys():
            for payload in payloads(key, rng):
                await bus.publish(key, payload)
            if keys.parse(key).kind != "control":
                await bus.publish(key, encode(_valid(key)))
        await bus.publish(keys.visit(RUN, BAD_ROBOT),
                          encode(VisitReport(sender=BAD_ROBOT, seq=1, t=10.0, node=BAD_NODE)))
    return await run


def _visits(path: Path) -> Counter[tuple[str, int, float]]:
    with path.open(newline="") as handle:
        return Counter((row["robot"], int(row["node"]), float(row["t"])) for row in csv.DictReader(handle))


def test_fuzzing_every_key_and_queryable_is_counted_by_reason(router: str, tmp_path: Path) -> None:
    summary = asyncio.run(_fuzz_during_run(router, tmp_path))
    assert all(p["exit_code"] == 0 for p in summary["processes"].values() if p), summary["processes"]

    authority = json.loads((tmp_path / "authority.json").read_text())
    files = {r: json.loads((tmp_path / "robots" / f"{r}.json").read_text()) for r in ROBOTS}
    buses = {keys.AUTHORITY_ID: authority["bus"], **{r: files[r]["bus"] for r in ROBOTS}}
    for process, bus in buses.items():
        heard = [k for k in fuzz_keys() if _hears(process, k)]
        reasons = bus["malformed_by_reason"]
        queries = 6 if process == keys.AUTHORITY_ID else 0  # undecodable queries: random, truncated, bad time
        assert bus["malformed"] >= BUS_PER_KEY * len(heard) + queries, (process, bus)
        assert reasons.get("sender mismatch", 0) >= len(heard), (process, reasons)
        assert reasons.get("wrong type for key", 0) >= len(heard), (process, reasons)
        assert reasons.get("invalid field: t", 0) >= 2 * len(heard), (process, reasons)

    rejected = authority["counters"]["rejected"]
    assert rejected.get("unknown_node", 0) >= 2 + 1  # visits of r1 and r6 to node 999; the assist claim
    assert rejected.get("unknown_sender", 0) >= 2  # the visit from r99; the assist claim from r99
    assert rejected.get("unknown_robot", 0) >= 5  # observation, task, assisting note, trust query, claim
    assert rejected.get("wrong_ask", 0) >= 2  # a VisitReport on each queryable
    assert authority["counters"]["stale_acks"] >= 1  # an ack of a message the authority never sent
    for rid, info in files.items():
        c = info["counters"]
        # owner table with an unknown node (everyone); r1: task to it, r2: task from r1 with unknown ids
        assert c["rejected"] >= 1 + (rid in ("r1", "r2")), (rid, c)
        assert c["monitor_visits_rejected"] >= 2 + (rid not in ("r1", "r6")), (rid, c)  # node 999 visits
    assert files["r1"]["counters"]["stale_acks"] >= 1

    # the run was unharmed: every robot patrolled to the end and nothing fake reached the records
    truth: Counter[tuple[str, int, float]] = Counter()
    for rid in ROBOTS:
        truth.update(_visits(tmp_path / "robots" / f"{rid}.csv"))
        assert max(t for _, _, t in _visits(tmp_path / "robots" / f"{rid}.csv")) > 800.0
    assert _visits(tmp_path / "visits.csv") == truth


def test_the_fuzzer_covers_every_subscription() -> None:
    """Every pattern the authority and a robot subscribe to gets fuzzed (a new channel cannot be missed)."""
    for process in (keys.AUTHORITY_ID, "r1"):
        for pattern in keys.subscriptions(RUN, process, POLICY):
            assert any(matches(pattern, key) for key in fuzz_keys()), (process, pattern)


def test_robot_core_acknowledges_but_does_not_apply_unknown_ids() -> None:
    """The pure core behind the counts above (no processes): bad ids are counted, the route is untouched."""
    from trustpatrol.agents.core.robot_core import RobotCore
    from trustpatrol.common.model.config import Scenario
    from trustpatrol.common.wire.messages import AssistGrant, ReturnAllTasks, TrustAnswer, TrustEntry
    from trustpatrol.common.model.world import build_world

    scenario = override(Scenario(), {"strategy": "local"})
    world = build_world(scenario)
    core = RobotCore("r2", world.graph, world.partition, scenario)
    core.on_message(RunStart(sender="authority", seq=0, t=0.0, run_id="x", epoch_wall=0.0, time_scale=1.0,
                             duration_s=1000.0, strategy="local"), 0.0)
    route = core.nodes
    bad = [
        ReassignTask(sender="r1", seq=HIGH, t=1.0, node=BAD_NODE, from_robot="r1", to_robot="r2"),
        ReassignTask(sender="r1", seq=HIGH + 1, t=1.0, node=0, from_robot=BAD_ROBOT, to_robot="r2"),
        ReturnAllTasks(sender="authority", seq=HIGH, t=1.0, robot="r2", nodes=[BAD_NODE]),
    ]
    for msg in bad:  # acknowledged, so the sender stops retrying, and counted
        (ack,) = core.on_message(msg, 5.0)
        assert isinstance(ack.msg, Ack) and ack.msg.of_seq == msg.seq
    others = [
        Assignment(sender="authority", seq=HIGH + 1, t=1.0, owners=[(0, BAD_ROBOT)], version=HIGH),
        TrustAnswer(sender="authority", seq=HIGH + 2, t=1.0, entries=[TrustEntry(
            robot=BAD_ROBOT, alpha=1.0, beta=9.0, tau=0.1, gamma=0.95, trusted=False, nodes=[BAD_NODE])]),
        AssistGrant(sender="authority", seq=HIGH + 3, t=1.0, assisted=BAD_ROBOT, node=BAD_NODE, granted=True),
    ]
    for msg in others:
        assert core.on_message(msg, 5.0) == []
    assert core.counters["rejected"] == len(bad) + len(others)
    assert core.nodes == route and core.assignment_version == -1
