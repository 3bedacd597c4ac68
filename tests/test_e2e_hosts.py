"""The per-host commands with real processes on loopback: ``trustpatrol authority`` and ``trustpatrol robot``.

Each process is started the way a person starts it on its own host (``python -m trustpatrol.cli authority``,
``... robot --id rN``): the robots get only their id, the router and the deployment's name. No sleeping:
the test waits for the processes' own lines (a robot's "joining" line, the ready lines) and for the run's
visits on the bus.
"""

from __future__ import annotations

import asyncio
import csv
import json
import os
import signal
import sqlite3
import sys
import time
from pathlib import Path

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.runtime.bus import Bus
from trustpatrol.common.runtime.run_files import write_run_scenario
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.messages import SEQ_STRIDE, MessageDecodeError, VisitReport, decode
from trustpatrol.deploy import summary
from trustpatrol.deploy.crosscheck import compare, time_offsets
from trustpatrol.deploy.inprocess import InProcessRun
from trustpatrol.deploy.children import Child, spawn, stop, wait_ready

READY_S = 90.0
ROBOTS = [f"r{i}" for i in range(1, 9)]


def cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "trustpatrol.cli", *args]


class Hosts:
    """The processes of one deployment, started by hand as on separate machines."""

    def __init__(self, router: str, out: Path, deployment: str, overrides: dict) -> None:
        self.router, self.out, self.deployment = router, out, deployment
        self.scenario = override(load_scenario(default_scenario_path()), overrides)
        self.scenario_file = out.parent / f"{deployment}-scenario.json"
        write_run_scenario(self.scenario_file, self.scenario)
        self.children: dict[str, Child] = {}

    def robot_argv(self, rid: str, *, out: bool = True) -> list[str]:
        return cli("robot", "--id", rid, "--router", self.router, "--deployment", self.deployment,
                   *(["--out", str(self.out)] if out else []))

    async def robot(self, rid: str, *, out: bool = True) -> Child:
        child = self.children[rid] = await spawn(rid, self.robot_argv(rid, out=out), echo=False)
        return child

    async def authority(self, *extra: str, run_id: bool = True) -> Child:
        child = self.children["authority"] = await spawn("authority", cli(
            "authority", "--router", self.router, "--scenario", str(self.scenario_file), "--out", str(self.out),
            "--deployment", self.deployment, *(["--run-id", self.deployment] if run_id else []), *extra), echo=False)
        return child

    def tails(self) -> str:
        return "\n".join(f"{name} (exit {c.proc.returncode}): " + " | ".join(c.tail)
                         for name, c in self.children.items())

    async def finish(self) -> dict[str, int | None]:
        budget = self.scenario.duration_s / self.scenario.time_scale + 60.0
        live = [c for c in self.children.values() if c.proc.returncode is None]
        try:
            await asyncio.wait_for(asyncio.gather(*(c.proc.wait() for c in live)), budget)
        except TimeoutError:
            raise AssertionError(f"the run did not end within {budget:.0f} wall s\n{self.tails()}") from None
        finally:
            await asyncio.gather(*(stop(c) for c in self.children.values()))
        return {name: c.proc.returncode for name, c in self.children.items()}


async def _wait(event: asyncio.Event, what: str, hosts: Hosts) -> None:
    try:
        await asyncio.wait_for(event.wait(), READY_S)
    except TimeoutError:
        raise AssertionError(f"{what} within {READY_S:.0f} s\n{hosts.tails()}") from None


# ------------------------------------------------------------------------------ any start order


async def _any_order(router: str, out: Path) -> tuple[dict, dict, float]:
    hosts = Hosts(router, out, "hosts-order", {"strategy": "central", "duration_s": 1200.0, "time_scale": 100.0,
                                               "seed": 1})
    started = time.monotonic()
    first = [await hosts.robot(rid, out=rid <= "r4") for rid in ROBOTS[:4]]  # r5..r8 keep no files
    for child in first:  # robots first: they wait for the authority
        await _wait(child.seen(f"{child.name}: joining"), f"{child.name} did not start joining", hosts)
    assert all(not c.ready.is_set() for c in first)  # nobody to join yet
    authority = await hosts.authority()
    for rid in ROBOTS[4:]:
        await hosts.robot(rid, out=False)
    await wait_ready([authority, *(hosts.children[r] for r in ROBOTS)], READY_S)
    codes = await hosts.finish()
    wall = time.monotonic() - started
    merged = summary.merge_summary(out, {"driver": "external", "run_id": "hosts-order"})
    return codes, merged, wall


def test_robots_started_before_the_authority_join_its_run_and_it_matches_the_reference(
        router: str, tmp_path: Path) -> None:
    out = tmp_path / "run"
    codes, merged, wall = asyncio.run(_any_order(router, out))
    assert all(code == 0 for code in codes.values()), codes
    authority = json.loads((out / "authority.json").read_text())
    assert authority["run_id"] == "hosts-order" and authority["joins"] == {r: 1 for r in ROBOTS}
    assert sorted(p.name for p in (out / "robots").glob("*.json")) == [f"r{i}.json" for i in range(1, 5)]
    reference = InProcessRun(override(load_scenario(default_scenario_path()), {
        "strategy": "central", "duration_s": 1200.0, "time_scale": 100.0, "seed": 1})).run().write(tmp_path / "ref")
    assert reference["reassignments"], "the reference moved nothing: the check would be empty"
    assert compare(reference, merged) == [], time_offsets(reference, merged)
    for rid in ROBOTS[:4]:  # the robots that kept their files: the authority has each visit they made
        info = merged["robots"][rid]
        assert info["visits_reported"] == info["robot_counters"]["visits"], rid
        assert info["robot_counters"]["outstanding"] == 0 and info["robot_counters"]["given_up"] == 0, rid
    print(f"\nper-host run: {wall:.1f} wall s, {merged['messages']['published']} published by the processes "
          f"with files, decisions match the reference ({time_offsets(reference, merged)})")


# ------------------------------------------------------------------------------ no --run-id: the authority picks one


async def _picked_run_id(router: str, out: Path) -> tuple[Hosts, dict[str, int | None]]:
    hosts = Hosts(router, out, "hosts-pick", {"strategy": "central", "robots.count": 2, "robots.poor": [],
                                              "duration_s": 300.0, "time_scale": 100.0})
    authority = await hosts.authority(run_id=False)  # as the README's commands start it
    for rid in ("r1", "r2"):
        await hosts.robot(rid)
    await wait_ready([authority, hosts.children["r1"], hosts.children["r2"]], READY_S)
    return hosts, await hosts.finish()


def test_an_authority_started_without_a_run_id_runs_the_one_it_picked(router: str, tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    hosts, codes = asyncio.run(_picked_run_id(router, out))
    assert codes == {"authority": 0, "r1": 0, "r2": 0}, hosts.tails()
    authority = json.loads((out / "authority.json").read_text())
    run_id = authority["run_id"]
    assert run_id.startswith("run-") and f"authority: run {run_id} of deployment 'hosts-pick'" in hosts.tails()
    for rid in ("r1", "r2"):  # the robots took its RunStart (it named that run) and patrolled
        own = json.loads((out / "robots" / f"{rid}.json").read_text())
        assert own["bus"]["malformed"] == 0 and own["counters"]["visits"] > 5, (rid, own["bus"], own["counters"])
    assert sum(1 for _ in (out / "visits.csv").open()) - 1 == sum(
        json.loads((out / "robots" / f"{r}.json").read_text())["counters"]["visits"] for r in ("r1", "r2"))
    capsys.readouterr()
    from trustpatrol.cli import main

    assert main(["merge", str(out)]) == 0  # the README's last step: the run as its scenario.json says
    assert capsys.readouterr().out.splitlines()[0] == "strategy central, seed 1, 300 sim s (external driver)"
    merged = json.loads((out / "summary.json").read_text())
    assert (merged["seed"], merged["duration_s"], merged["time_scale"], merged["run_id"]) == (1, 300.0, 100.0, run_id)


# ------------------------------------------------------------------------------ a robot host reboots


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


async def _reboot(router: str, out: Path) -> tuple[dict, float, float]:
    hosts = Hosts(router, out, "hosts-reboot", {"strategy": "central", "duration_s": 1800.0, "time_scale": 100.0})
    authority = await hosts.authority()
    for rid in ROBOTS:
        await hosts.robot(rid)
    await wait_ready([authority, *(hosts.children[r] for r in ROBOTS)], READY_S)
    async with Bus.open(connect=[router], name="test-reboot") as bus:
        visits = bus.subscribe(keys.visit("hosts-reboot", "r6"))
        latest = 0.0
        while latest < 300.0:  # r6 has patrolled a while
            sample = await asyncio.wait_for(visits.__anext__(), READY_S)
            try:
                msg = decode(sample.payload)
            except MessageDecodeError:
                continue
            if isinstance(msg, VisitReport):
                latest = max(latest, msg.t)
        os.kill(hosts.children["r6"].pid, signal.SIGKILL)
        await asyncio.wait_for(hosts.children["r6"].proc.wait(), 10.0)
        t_kill = latest
        again = await hosts.robot("r6")  # the same command, as after a reboot
        await wait_ready([again], READY_S)
        t_back = 0.0
        while t_back == 0.0:  # the new life's first visit
            sample = await asyncio.wait_for(visits.__anext__(), READY_S)
            msg = decode(sample.payload)
            if isinstance(msg, VisitReport) and msg.seq >= SEQ_STRIDE:
                t_back = msg.t
        visits.close()
    codes = await hosts.finish()
    return codes, t_kill, t_back


def assert_rejoined_once(out: Path, rid: str) -> tuple[int, int]:
    """Robot ``rid`` of the run in ``out`` was killed once and rejoined: each of its visits is recorded once.

    Its second life wrote ``robots/<rid>.*`` (the first, killed, wrote nothing): every visit of it is in the
    authority's record once, stamped from its sequence base on; the first life's visits are below it.
    Returns how many visits of each life the authority processed.
    """
    authority = json.loads((out / "authority.json").read_text())
    joins = authority["joins"][rid]  # 2, or more if a Welcome came after its ask timed out (one incarnation each)
    assert joins >= 2 and authority["counters"]["rejoins"] == joins - 1
    assert authority["counters"]["robots_failed"] == 1 and authority["counters"]["robots_back"] == 1
    assert authority["robots"][rid]["failed"] is False
    own = json.loads((out / "robots" / f"{rid}.json").read_text())
    assert own["incarnation"] == joins - 1  # the second life took the last Welcome
    assert own["counters"]["outstanding"] == 0 and own["counters"]["given_up"] == 0
    second = [(round(float(r["t"]), 6), int(r["node"])) for r in _rows(out / "robots" / f"{rid}.csv")]
    recorded = [(round(float(r["t"]), 6), int(r["node"])) for r in _rows(out / "visits.csv") if r["robot"] == rid]
    assert second, f"{rid}'s second life made no visit"
    t_back = min(t for t, _ in second)
    assert len(recorded) == len(set(recorded)), f"a visit of {rid} was counted twice"
    assert sorted(v for v in recorded if v[0] >= t_back - 1e-6) == sorted(second)
    # sequence numbers: the first life's below SEQ_STRIDE, the second's from it on, each processed once
    with sqlite3.connect(out / "authority.db") as db:
        payloads = [row[0] for row in db.execute("SELECT payload FROM inputs WHERE kind = 'message'")]
    seqs = [m.seq for m in map(decode, payloads) if isinstance(m, VisitReport) and m.sender == rid]
    lives = ([s for s in seqs if s < SEQ_STRIDE], [s for s in seqs if s >= SEQ_STRIDE])
    assert lives[0] and len(set(lives[1])) == len(second), (len(lives[1]), len(second))
    assert len(set(seqs)) == len(recorded)  # every logged distinct seq is one recorded visit
    return len(set(lives[0])), len(set(lives[1]))


def test_a_robot_killed_and_started_again_rejoins_and_is_counted_once(router: str, tmp_path: Path) -> None:
    out = tmp_path / "run"
    codes, t_kill, t_back = asyncio.run(_reboot(router, out))
    assert all(code == 0 for code in codes.values()), codes  # the second r6 ended well too
    first, second = assert_rejoined_once(out, "r6")
    r6 = [(round(float(r["t"]), 6), int(r["node"])) for r in _rows(out / "robots" / "r6.csv")]
    assert min(t for t, _ in r6) >= t_back - 1e-6  # the second life's log starts with its first new visit
    # the authority took it back: its nodes its own again
    robot = json.loads((out / "authority.json").read_text())["robots"]["r6"]
    assert sorted(robot["nodes"]) == sorted(robot["original_nodes"])
    print(f"\nr6 killed after its visit at sim {t_kill:.1f} s, back (first new visit) at sim {t_back:.1f} s; "
          f"{first} + {second} visits recorded once each")


# ------------------------------------------------------------------------------ refusals, one line each


async def _refusals(router: str, out: Path) -> tuple[Child, Child]:
    hosts = Hosts(router, out, "hosts-refuse", {"strategy": "central", "duration_s": 300.0})
    lonely = await spawn("r1", cli("robot", "--id", "r1", "--router", router, "--deployment", "nobody-here",
                                   "--join-timeout", "2"), echo=False)
    await hosts.authority("--start-timeout", "30")
    stranger = await hosts.robot("r9")
    try:
        await asyncio.wait_for(asyncio.gather(lonely.proc.wait(), stranger.proc.wait()), READY_S)
        await asyncio.gather(lonely.reader, stranger.reader)
    finally:
        await asyncio.gather(stop(lonely), *(stop(c) for c in hosts.children.values()))
    return lonely, stranger


def test_a_robot_without_an_authority_or_outside_the_team_ends_with_one_line(router: str, tmp_path: Path) -> None:
    lonely, stranger = asyncio.run(_refusals(router, tmp_path / "run"))
    assert lonely.proc.returncode == 2 and stranger.proc.returncode == 2
    assert lonely.tail[-1] == ("robot r1: error: no authority of deployment 'nobody-here' answered within 2 s "
                               "(key trustpatrol/@v1/@join/nobody-here/r1)")
    assert stranger.tail[-1].startswith("robot r9: error: the authority refused to let r9 join: 'r9' is not in "
                                        "the team ['r1', ")


# ------------------------------------------------------------------------------ Ctrl-C while joining


async def _interrupted_join(router: str) -> Child:
    robot = await spawn("r1", cli("robot", "--id", "r1", "--router", router, "--deployment", "nobody-yet"),
                        echo=False)
    try:
        joining = robot.seen("r1: joining")
        try:
            await asyncio.wait_for(joining.wait(), READY_S)
        except TimeoutError:
            raise AssertionError(f"r1 did not start joining: {' | '.join(robot.tail)}") from None
        robot.proc.send_signal(signal.SIGINT)  # Ctrl-C: the terminal sends SIGINT to the foreground process
        await asyncio.wait_for(robot.proc.wait(), 30.0)
        await robot.reader
    finally:
        await stop(robot)
    return robot


def test_ctrl_c_while_a_robot_waits_to_join_ends_it_with_one_line_and_code_130(router: str) -> None:
    robot = asyncio.run(_interrupted_join(router))
    assert robot.proc.returncode == 130, list(robot.tail)
    assert list(robot.tail) == ["r1: joining deployment 'nobody-yet' (waiting for its authority)",
                                "robot r1: interrupted"]
