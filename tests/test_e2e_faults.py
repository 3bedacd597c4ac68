"""Faults with real processes, injected by the launcher (``trustpatrol run --fault ...``): a robot killed with
SIGKILL mid-run, one cut off the router for a while, one dying without a fault (the run goes on), and the
authority killed and resumed.

The runs are ``Launch`` runs with ``faults`` (``common/model/faults.py``, played by
``deploy/fault_injection.py`` on the run's sim clock); the test follows the run on the bus only to kill a
robot itself once it has patrolled a while. It waits for conditions with timeouts, never sleeps.
"""

from __future__ import annotations

import asyncio
import csv
import json
import os
import signal
import sqlite3
from pathlib import Path

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.faults import parse_faults
from trustpatrol.common.model.world import robot_ids
from trustpatrol.common.runtime.bus import Bus
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.messages import MessageDecodeError, TrustObservation, VisitReport, decode
from trustpatrol.deploy.errors import LaunchError
from trustpatrol.deploy.launcher import Launch

READY_S = 60.0


def launch_with(router: str, out: Path, overrides: dict, run_id: str, faults: list[str]) -> Launch:
    scenario = override(load_scenario(default_scenario_path()), overrides)
    planned = parse_faults(faults, robot_ids(scenario.robots.count), scenario.duration_s)
    return Launch(scenario, out, router=router, echo=False, run_id=run_id, faults=planned, warn=False)


async def _kill_when(router: str, launch: Launch, robot: str, t_min: float) -> None:
    """SIGKILL ``robot`` (no fault: from outside) once one of its visits stamped at or after ``t_min`` is heard."""
    async with Bus.open(connect=[router], name="test-faults") as bus:
        visits = bus.subscribe(keys.visit(launch.run_id, robot))
        while True:
            sample = await asyncio.wait_for(visits.__anext__(), READY_S)
            try:
                msg = decode(sample.payload)
            except MessageDecodeError:
                continue
            if isinstance(msg, VisitReport) and msg.t >= t_min:
                os.kill(launch.children[robot].pid, signal.SIGKILL)
                return


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


# ------------------------------------------------------------------------------------ a robot dies


async def _robot_faults(router: str, out: Path) -> dict:
    # at 50x: on a loaded machine a task message's delivery lag at 100x (0.25 wall s = 25 sim s seen) made a
    # helper pass the node where it would have turned, one loop (40 s) later than the 2P bound allows
    launch = launch_with(router, out, {"strategy": "central", "duration_s": 700.0, "time_scale": 50.0},
                         "fault-robot", ["r6:kill@235"])
    run = asyncio.create_task(launch.run())
    await _kill_when(router, launch, "r5", 560.0)  # r5 dies unplanned (after r6's nodes are covered): the run goes on
    return await run


def test_a_killed_robot_is_marked_failed_and_its_nodes_are_covered_within_two_periods(
    router: str, tmp_path: Path
) -> None:
    summary = asyncio.run(_robot_faults(router, tmp_path))
    codes = {name: p["exit_code"] for name, p in summary["processes"].items()}
    assert codes["r6"] == -signal.SIGKILL and codes["r5"] == -signal.SIGKILL
    assert all(code == 0 for name, code in codes.items() if name not in ("r5", "r6")), codes
    deaths = {d["process"]: (d["exit_code"], d["planned"]) for d in summary["deaths"]}
    assert deaths == {"r5": (-signal.SIGKILL, False), "r6": (-signal.SIGKILL, True)}
    [kill] = summary["faults"]
    assert kill["spec"] == "r6:kill@235"
    t_kill = kill["killed_at_s"]
    assert 235.0 <= t_kill <= 235.0 + 10.0, t_kill  # on the run's sim clock (10 sim s = 0.2 wall s of slack)
    authority = json.loads((tmp_path / "authority.json").read_text())
    period = authority["patrol_period_s"]
    r6 = summary["robots"]["r6"]
    assert r6["failed"] is True and r6["nodes"] == []
    assert t_kill - 5.0 <= r6["failed_at"] <= t_kill + period, (t_kill, r6["failed_at"])
    assert summary["robots"]["r5"]["failed"] is True
    orphaned = r6["original_nodes"]
    moved = [x for x in summary["reassignments"] if x["reason"] == "failed" and x["from"] == "r6"]
    assert sorted(x["node"] for x in moved) == sorted(orphaned)
    assert all(x["to"] not in ("r5", "r6") for x in moved)
    visits = read_csv(tmp_path / "visits.csv")
    covered_after = {}
    for node in orphaned:
        times = [float(v["t"]) for v in visits
                 if int(v["node"]) == node and v["robot"] != "r6" and float(v["t"]) > t_kill]
        assert times, f"node {node} was never visited after r6 died"
        covered_after[node] = min(times) - t_kill
    assert max(covered_after.values()) <= 2 * period, (covered_after, period)
    # the other robots patrolled to the end
    for rid in (r for r in summary["robots"] if r not in ("r5", "r6")):
        rows = read_csv(tmp_path / "robots" / f"{rid}.csv")
        assert float(rows[-1]["t"]) > 600.0, rid
    print(f"\nr6 killed at sim {t_kill:.1f} s, failed_at {r6['failed_at']:.1f} s; orphaned nodes first visited "
          f"{', '.join(f'{n}: +{d:.1f} s' for n, d in sorted(covered_after.items()))} (2P = {2 * period:.1f} s)")


# ------------------------------------------------------------------------------------ the authority dies


async def _authority_restarted(router: str, out: Path) -> dict:
    launch = launch_with(router, out, {"strategy": "local", "duration_s": 2400.0, "time_scale": 100.0},
                         "fault-authority", ["authority:restart@300+30", "r2:partition@1900+100"])
    return await launch.run()


def test_a_killed_and_resumed_authority_loses_no_visit_or_observation_and_trust_continues(
    router: str, tmp_path: Path
) -> None:
    summary = asyncio.run(_authority_restarted(router, tmp_path))
    assert all(p["exit_code"] == 0 for p in summary["processes"].values()), summary["processes"]
    assert [(d["process"], d["planned"]) for d in summary["deaths"]] == [("authority", True)]
    cut, fault = summary["faults"]
    assert cut["spec"] == "r2:partition@1900+100" and fault["spec"] == "authority:restart@300+30"
    t_kill, t_back = fault["killed_at_s"], fault["back_at_s"]
    restart_wall = (t_back - t_kill) / summary["time_scale"]
    authority = json.loads((tmp_path / "authority.json").read_text())
    # a restart slower than ~15 wall s (a very loaded machine) would leave too little of the run to check
    assert t_back < 1900.0 - 2 * authority["patrol_period_s"], f"the authority took {restart_wall:.1f} wall s to restart"
    assert authority["storage"]["resumed"] is True and authority["storage"]["replayed"]["errors"] == 0
    robots = [r for r in authority["robots"]]
    # every visit a robot made is in the authority's record, once
    truth = sorted((row["robot"], int(row["node"]), round(float(row["t"]), 6))
                   for rid in robots for row in read_csv(tmp_path / "robots" / f"{rid}.csv"))
    recorded = sorted((row["robot"], int(row["node"]), round(float(row["t"]), 6))
                      for row in read_csv(tmp_path / "visits.csv"))
    assert recorded == truth
    during = [x for x in truth if t_kill < x[2] < t_back]
    assert during, "no visit happened while the authority was away"
    assert any(r == "r2" and 1900.0 <= t < 2000.0 for r, _, t in truth)  # r2's visits while cut off: all recorded
    r2 = json.loads((tmp_path / "robots" / "r2.json").read_text())
    assert r2["bus"]["partition_dropped"] > 0 and r2["counters"]["retransmissions"] > 0
    # every observation a robot sent was processed once: the log holds each (sender, seq) of them
    sent = {}
    for rid in robots:
        info = json.loads((tmp_path / "robots" / f"{rid}.json").read_text())
        assert info["counters"]["outstanding"] == 0 and info["counters"]["given_up"] == 0, (rid, info["counters"])
        sent[rid] = info["counters"].get("monitor_observations_sent", 0)
    with sqlite3.connect(tmp_path / "authority.db") as db:
        payloads = [row[0] for row in db.execute("SELECT payload FROM inputs WHERE kind = 'message'")]
    logged: dict[str, dict[int, int]] = {}  # sender -> seq -> observations in it
    for payload in payloads:
        msg = decode(payload)
        if isinstance(msg, TrustObservation):
            logged.setdefault(msg.sender, {})[msg.seq] = len(msg.each())
    assert {r: sum(logged.get(r, {}).values()) for r in robots} == sent
    assert sum(sent.values()) > 0
    # trust continues: evidence never shrinks across the restart, and the poor performer's tau keeps falling
    trust = read_csv(tmp_path / "trust.csv")
    for rid in robots:
        rows = [r for r in trust if r["robot"] == rid]
        alphas, betas = [float(r["alpha"]) for r in rows], [float(r["beta"]) for r in rows]
        assert alphas == sorted(alphas) and betas == sorted(betas), rid
    poor = [r for r in trust if r["robot"] == "r3"]
    before = [float(r["tau"]) for r in poor if float(r["t"]) <= t_kill]
    after = [float(r["tau"]) for r in poor if float(r["t"]) >= t_back]
    assert before and after
    assert after[0] <= before[-1] and after[-1] < before[-1], (before[-1], after)
    print(f"\nauthority killed at sim {t_kill:.1f} s, ready again after {restart_wall:.2f} wall s (sim {t_back:.1f} s), "
          f"replayed {sum(authority['storage']['replayed'].values())} inputs in {authority['storage']['replay_s']:.3f} s; "
          f"{len(during)} visits made meanwhile, all recorded; r3 tau {before[-1]:.3f} -> {after[-1]:.3f}; "
          f"resumed process logged {authority['storage']['appended']} inputs in {authority['storage']['append_s']:.3f} s")


# ------------------------------------------------------------------------------ the authority dies unplanned


async def _authority_dies(router: str, out: Path) -> tuple[str, dict]:
    launch = launch_with(router, out, {"strategy": "central", "duration_s": 900.0, "time_scale": 100.0},
                         "fault-authority-dies", [])
    run = asyncio.create_task(launch.run())
    async with Bus.open(connect=[router], name="test-faults") as bus:
        visits = bus.subscribe(keys.all_from(launch.run_id, "visit"))
        while True:
            sample = await asyncio.wait_for(visits.__anext__(), READY_S)
            msg = decode(sample.payload)
            if isinstance(msg, VisitReport) and msg.t >= 100.0:
                break
        os.kill(launch.children["authority"].pid, signal.SIGKILL)
    try:
        await run
    except LaunchError as err:
        return str(err), {name: c.proc.returncode for name, c in launch.children.items()}
    raise AssertionError("the run went on without its authority")


def test_the_authority_dying_unplanned_ends_the_run_and_stops_the_robots(router: str, tmp_path: Path) -> None:
    message, codes = asyncio.run(_authority_dies(router, tmp_path))
    assert message.startswith("authority (pid ") and "exited with code -9" in message
    assert codes["authority"] == -signal.SIGKILL
    assert all(code is not None for code in codes.values()), codes  # nobody left running
