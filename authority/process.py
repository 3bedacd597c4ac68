"""The trust authority as its own OS process: the pure ``AuthorityCore`` inside a Zenoh shell.

    python -m authority --router tcp/127.0.0.1:7447 --run-id RUN --scenario RUN/scenario.json --out RUN

It prints ``ready authority pid=<pid>``, waits until every robot's liveliness token is present, announces
RunStart (epoch a little in the future, so every robot hears it before sim time 0), serves trust queries
and assist claims, runs the central monitor, and after the run's sim duration waits for the robots to
deliver their last reports and leave, then writes visits.csv, trust.csv, ... and authority.json.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import sys
import time
from pathlib import Path

from authority.core.authority_core import AuthorityCore
from common import keys
from common.clock import SimClock
from common.msgbus import MessageBus
from common.reliable import RetryPolicy
from common.runfiles import load_run_scenario
from common.shell import CoreShell, install_stop_signals
from common.world import build_world
from deploy import results

log = logging.getLogger("authority.process")

START_RESEND_WALL_S = 0.2


class Roster:
    """Which robots are alive, from their liveliness tokens."""

    def __init__(self, robots: list[str]) -> None:
        self.robots = set(robots)
        self.alive: set[str] = set()
        self.changed = asyncio.Event()

    async def follow(self, sub) -> None:
        async for event in sub:
            rid = event.key.rsplit("/", 1)[-1]
            if rid not in self.robots:
                continue
            (self.alive.add if event.alive else self.alive.discard)(rid)
            self.changed.set()

    async def wait(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.changed.clear()
            try:
                await asyncio.wait_for(self.changed.wait(), left)
            except TimeoutError:
                return predicate()
        return True


async def run_authority(args: argparse.Namespace) -> int:
    scenario = load_run_scenario(Path(args.scenario))
    world = build_world(scenario)
    core = AuthorityCore(world.graph, world.partition, scenario,
                         retry=RetryPolicy.for_time_scale(scenario.time_scale))
    out = Path(args.out)
    run = args.run_id
    async with MessageBus.open(connect=[args.router], name="authority") as mbus:
        shell = CoreShell(core, mbus, run)
        for kind in ("visit", "observation"):
            shell.listen(keys.all_from(run, kind))
        shell.listen(keys.all_direct(run, "task"))
        shell.listen(keys.to_me(run, keys.AUTHORITY_ID, "ack"))
        shell.listen(keys.to_me(run, keys.AUTHORITY_ID, "assist"))
        await shell.serve(keys.trust_query(run), "trust")
        await shell.serve(keys.assist_claim(run), "assist")
        roster = Roster(world.robots)
        async with asyncio.TaskGroup() as tasks:
            follower = tasks.create_task(roster.follow(mbus.bus.subscribe_liveliness(keys.alive_all(run))))
            mbus.bus.declare_token(keys.alive(run, keys.AUTHORITY_ID))
            install_stop_signals(shell, "authority")
            print(f"ready authority pid={os.getpid()}", flush=True)
            try:
                code = await _run(args, scenario, core, shell, roster)
            finally:
                follower.cancel()
                results.write_authority(out, core, min(shell.now(), scenario.duration_s) if shell.clock else 0.0,
                                        extra={"pid": os.getpid(), "bus": mbus.counters,
                                               "wall_clock": {"epoch": shell.clock.epoch_wall if shell.clock else None}})
                await shell.aclose()
    return code


async def _run(args, scenario, core: AuthorityCore, shell: CoreShell, roster: Roster) -> int:
    everyone = lambda: roster.alive >= roster.robots  # noqa: E731
    if not await roster.wait(everyone, args.start_timeout):
        missing = sorted(roster.robots - roster.alive)
        print(f"authority: error: robots never came up: {', '.join(missing)}", file=sys.stderr)
        return 3
    epoch = time.time() + args.lead
    shell.clock = SimClock(epoch, scenario.time_scale)
    await shell.execute(core.announce(args.run_id, epoch, scenario.time_scale))
    async with asyncio.TaskGroup() as tasks:
        resender = tasks.create_task(_resend_start(core, shell))
        try:
            while not shell.stopping and await shell.step(until=scenario.duration_s):
                pass
            # after the end: take the robots' last reports until they have all left
            deadline = time.monotonic() + args.drain_timeout
            while not shell.stopping and roster.alive and time.monotonic() < deadline:
                await shell.drain_step(min(0.2, deadline - time.monotonic()))
        finally:
            resender.cancel()
    return 0


async def _resend_start(core: AuthorityCore, shell: CoreShell) -> None:
    """RunStart again every START_RESEND_WALL_S until every robot has acknowledged it."""
    while core.awaiting_start():
        await asyncio.sleep(START_RESEND_WALL_S)  # a retransmission timer, not a synchronisation
        await shell.execute(core.resend_start())


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m authority", description="the trustpatrol trust authority")
    parser.add_argument("--router", required=True, help="Zenoh endpoint of the router")
    parser.add_argument("--run-id", required=True)
    parser.add_argument("--scenario", required=True, help="the run's scenario.json (written by the launcher)")
    parser.add_argument("--out", required=True, help="run folder to write the records into")
    parser.add_argument("--start-timeout", type=float, default=60.0, help="wall s to wait for every robot")
    parser.add_argument("--drain-timeout", type=float, default=10.0, help="wall s to wait for robots to leave")
    parser.add_argument("--lead", type=float, default=0.3, help="wall s between RunStart and sim time 0")
    parser.add_argument("-v", "--verbose", action="store_true")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s authority %(name)s: %(message)s")
    try:
        return asyncio.run(run_authority(args))
    except ValueError as err:
        print(f"authority: error: {err}", file=sys.stderr)
        return 2
