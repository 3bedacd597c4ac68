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

from trustpatrol.authority.core.authority_core import AuthorityCore, RobotBack, RobotLost
from trustpatrol.authority.storage import DB_NAME, AuthorityStore, DurableCore, replay
from trustpatrol.common.wire import keys
from trustpatrol.common.runtime.sim_clock import SimClock
from trustpatrol.common.wire.loss import LossModel
from trustpatrol.common.runtime.message_bus import MessageBus
from trustpatrol.common.wire.reliable import RetryPolicy
from trustpatrol.common.runtime.run_files import load_run_scenario
from trustpatrol.common.runtime.core_shell import CoreShell, install_stop_signals
from trustpatrol.common.model.world import build_world
from trustpatrol.common.runtime import run_files

log = logging.getLogger("trustpatrol.authority.process")

START_RESEND_WALL_S = 0.2
#: Wall seconds between a token's disappearance and the check whether its robot (or the router) is gone.
LOST_WINDOW_S = 0.05


class Roster:
    """Which robots are alive, from their liveliness tokens; tells dead robots from a lost router.

    A token that disappears is confirmed ``LOST_WINDOW_S`` wall s later: if by then *every* robot's token is
    gone, it is the authority's link to the router that broke (a router restart drops all tokens at once),
    not the robots; those robots are only suspects, and a suspect whose token is not back ``grace`` wall s
    after the tokens start coming back is reported lost. Otherwise each robot still missing is reported lost.
    """

    def __init__(self, robots: list[str], grace: float = 3.0) -> None:
        self.robots = set(robots)
        self.alive: set[str] = set()
        self.changed = asyncio.Event()
        self.on_lost = None  # called with the id of a robot found dead (set during the run)
        self.on_back = None  # called with the id of a robot reported dead whose token came back
        self.reported: set[str] = set()
        self.grace = grace
        self._gone: set[str] = set()
        self._suspects: set[str] = set()
        self._checks: list[asyncio.TimerHandle] = []

    async def follow(self, sub) -> None:
        loop = asyncio.get_running_loop()
        try:
            async for event in sub:
                rid = event.key.rsplit("/", 1)[-1]
                if rid not in self.robots:
                    continue
                was_alive = rid in self.alive
                (self.alive.add if event.alive else self.alive.discard)(rid)
                self.changed.set()
                if self.on_lost is None:
                    continue
                if was_alive and not event.alive:
                    if not self._gone:
                        self._checks.append(loop.call_later(LOST_WINDOW_S, self._confirm))
                    self._gone.add(rid)
                elif event.alive and self._suspects and len(self.alive) == 1:  # the link is back
                    self._checks.append(loop.call_later(self.grace, self._confirm_suspects))
                if event.alive and rid in self.reported and self.on_back is not None:
                    self.reported.discard(rid)
                    self.on_back(rid)
        finally:
            for handle in self._checks:
                handle.cancel()

    def _confirm(self) -> None:
        missing, self._gone = self._gone - self.alive, set()
        if not missing or self.on_lost is None:
            return
        if not self.alive:  # every token vanished together: the router, not the robots
            log.warning("every robot token vanished at once (%s): waiting for the router", sorted(missing))
            self._suspects |= missing
            return
        for rid in sorted(missing):
            self._report(rid)

    def _report(self, rid: str) -> None:
        self.reported.add(rid)
        self.on_lost(rid)

    def _confirm_suspects(self) -> None:
        missing, self._suspects = self._suspects - self.alive, set()
        if self.on_lost is not None:
            for rid in sorted(missing):
                self._report(rid)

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
    store = AuthorityStore(out / DB_NAME, run, resume=args.resume)
    storage_info: dict = {"resumed": bool(args.resume)}
    if args.resume:
        started = time.perf_counter()
        storage_info["replayed"] = replay(store, core)
        storage_info["replay_s"] = time.perf_counter() - started
        print(f"authority: resumed from {store.path}: {sum(storage_info['replayed'].values())} inputs replayed "
              f"in {storage_info['replay_s']:.2f} s", flush=True)
    core = DurableCore(core, store)
    async with MessageBus.open(connect=[args.router], name="authority",
                               loss=LossModel.for_process(scenario, keys.AUTHORITY_ID)) as mbus:
        shell = CoreShell(core, mbus, run)
        for kind in ("visit", "observation"):
            shell.listen(keys.all_from(run, kind))
        shell.listen(keys.all_direct(run, "task"))
        shell.listen(keys.to_me(run, keys.AUTHORITY_ID, "ack"))
        shell.listen(keys.to_me(run, keys.AUTHORITY_ID, "assist"))
        await shell.serve(keys.trust_query(run), "trust")
        await shell.serve(keys.assist_claim(run), "assist")
        roster = Roster(world.robots, grace=args.resume_grace)
        async with asyncio.TaskGroup() as tasks:
            follower = tasks.create_task(roster.follow(mbus.bus.subscribe_liveliness(keys.alive_all(run))))
            mbus.bus.declare_token(keys.alive(run, keys.AUTHORITY_ID))
            install_stop_signals(shell, "authority")
            print(f"ready authority pid={os.getpid()}", flush=True)
            try:
                code = await _run(args, scenario, core, shell, roster)
            finally:
                follower.cancel()
                storage_info.update(appended=store.appended, append_s=store.commit_s, journal_mode=store.journal_mode)
                run_files.write_authority(out, core, min(shell.now(), scenario.duration_s) if shell.clock else 0.0,
                                        extra={"pid": os.getpid(), "bus": mbus.counters, "storage": storage_info,
                                               "wall_clock": {"epoch": shell.clock.epoch_wall if shell.clock else None}})
                await shell.aclose()
                store.close()
    return code


async def _run(args, scenario, core: AuthorityCore, shell: CoreShell, roster: Roster) -> int:
    lost = lambda rid: shell.inbox.put_nowait(RobotLost(rid))  # noqa: E731 - a core input, in inbox order
    roster.on_back = lambda rid: shell.inbox.put_nowait(RobotBack(rid))
    start = core.run_start
    if start is not None:  # resumed after the announcement: same epoch, no second RunStart
        shell.clock = SimClock(start.epoch_wall, start.time_scale)
        expected = roster.robots - set(core.failed)
        await roster.wait(lambda: roster.alive >= expected, args.resume_grace)
        roster.reported |= set(core.failed)
        for rid in sorted(expected - roster.alive):  # died while the authority was away
            roster.reported.add(rid)
            lost(rid)
        roster.on_lost = lost
    else:
        everyone = lambda: roster.alive >= roster.robots  # noqa: E731
        if not await roster.wait(everyone, args.start_timeout):
            missing = sorted(roster.robots - roster.alive)
            print(f"authority: error: robots never came up: {', '.join(missing)}", file=sys.stderr)
            return 3
        epoch = time.time() + args.lead
        shell.clock = SimClock(epoch, scenario.time_scale)
        roster.on_lost = lost
        await shell.execute(core.announce(args.run_id, epoch, scenario.time_scale))
    async with asyncio.TaskGroup() as tasks:
        resender = tasks.create_task(_resend_start(core, shell))
        try:
            while not shell.stopping and await shell.step(until=scenario.duration_s):
                pass
            roster.on_lost = None  # from now on robots leave because the run is over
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
    parser.add_argument("--resume", action="store_true",
                        help=f"restart after a crash: replay OUT/{DB_NAME} and continue the announced run")
    parser.add_argument("--resume-grace", type=float, default=3.0,
                        help="wall s a resumed authority, or one whose router came back, waits for a robot's token before counting it lost")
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
