"""The trust authority as its own OS process: the pure ``AuthorityCore`` inside a Zenoh shell
(``common/runtime/process.py``).

    python -m trustpatrol.authority --router tcp/127.0.0.1:7447 --run-id RUN --scenario RUN/scenario.json --out RUN

It prints ``ready authority pid=<pid>``, waits until every robot's liveliness token is present, announces
RunStart (epoch a little in the future, so every robot hears it before sim time 0; the core resends it on
its timer until every robot acknowledged it), serves trust queries and assist claims, runs the central
monitor, and after the run's sim duration waits for the robots to deliver their last reports and leave,
then writes visits.csv, trust.csv, ... and authority.json. The robots' tokens go to the pure
``authority/core/liveliness.py``, which tells the core which robot died (and which came back).
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from collections.abc import Callable
from typing import Any

from trustpatrol.authority.core.authority_core import AuthorityCore
from trustpatrol.authority.core.liveliness import Liveliness
from trustpatrol.authority.storage import DB_NAME, AuthorityStore, DurableCore, replay
from trustpatrol.common.runtime import process, run_files
from trustpatrol.common.runtime.core_shell import CoreShell
from trustpatrol.common.runtime.sim_clock import SimClock
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.reliable import RetryPolicy

log = logging.getLogger(__name__)


async def run_authority(args: argparse.Namespace) -> int:
    """The authority process (see the module docstring); its exit code.

    Raises:
        ValueError: an invalid scenario, or an input log that cannot be resumed (``StorageError``).
    """
    setup = process.load(args, keys.AUTHORITY_ID)
    scenario = setup.scenario
    core = AuthorityCore(setup.world.graph, setup.world.partition, scenario,
                         retry=RetryPolicy.for_time_scale(scenario.time_scale), world=setup.world)
    store = AuthorityStore(setup.out / DB_NAME, setup.run, resume=args.resume)
    try:
        storage: dict[str, Any] = {"resumed": bool(args.resume)}
        if args.resume:
            started = time.perf_counter()
            storage["replayed"] = replay(store, core)
            storage["replay_s"] = time.perf_counter() - started
            print(f"authority: resumed from {store.path}: {sum(storage['replayed'].values())} inputs replayed "
                  f"in {storage['replay_s']:.2f} s", flush=True)
        durable = DurableCore(core, store)
        liveliness = Liveliness(setup.world.robots, grace=args.resume_grace)

        def write(shell: CoreShell) -> None:
            storage.update(appended=store.appended, append_s=store.commit_s, journal_mode=store.journal_mode)
            now = min(shell.now(), scenario.duration_s) if shell.clock else 0.0
            run_files.write_authority(setup.out, durable, now, extra={
                "pid": os.getpid(), "bus": shell.counters, "storage": storage,
                "wall_clock": {"epoch": shell.clock.epoch_wall if shell.clock else None}})

        async def body(shell: CoreShell) -> int:
            return await _run(args, durable, shell, liveliness)

        return await process.run_core(setup, durable, body, write, watcher=liveliness)
    finally:
        store.close()


async def _run(args: argparse.Namespace, core: DurableCore, shell: CoreShell, liveliness: Liveliness) -> int:
    scenario = core.scenario
    start = core.run_start
    if start is not None:  # resumed after the announcement: same epoch, no second RunStart
        shell.clock = SimClock(start.epoch_wall, start.time_scale)
        expected = liveliness.robots - set(core.failed)
        await _wait_until(shell, lambda: liveliness.alive >= expected, args.resume_grace)
        for lost in liveliness.resume(core.failed):  # died while the authority was away
            shell.post(lost)
    else:
        if not await _wait_until(shell, liveliness.everyone_alive, args.start_timeout):
            if shell.stopping:
                return 0
            missing = sorted(liveliness.robots - liveliness.alive)
            print(f"authority: error: robots never came up: {', '.join(missing)}", file=sys.stderr)
            return 3
        epoch = time.time() + args.lead
        shell.clock = SimClock(epoch, scenario.time_scale)
        liveliness.arm()
        await shell.execute(core.announce(args.run_id, epoch, scenario.time_scale, shell.now()))
    while not shell.stopping and await shell.step(until=scenario.duration_s):
        pass
    liveliness.disarm()  # from now on robots leave because the run is over
    # after the end: take the robots' last reports until they have all left
    deadline = shell.wall() + args.drain_timeout
    while not shell.stopping and liveliness.alive and (left := deadline - shell.wall()) > 0:
        await shell.drain_step(left)
    return 0


async def _wait_until(shell: CoreShell, predicate: Callable[[], bool], timeout: float) -> bool:
    """Handle inputs until ``predicate()`` holds (True), or ``timeout`` wall s pass or a stop comes (False)."""
    deadline = shell.wall() + timeout
    while not predicate():
        left = deadline - shell.wall()
        if left <= 0 or shell.stopping:
            return False
        await shell.drain_step(left)
    return True


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The authority's command line: the common options and its own."""
    parser = process.base_parser("python -m trustpatrol.authority", "the trustpatrol trust authority")
    parser.add_argument("--start-timeout", type=float, default=60.0, help="wall s to wait for every robot")
    parser.add_argument("--drain-timeout", type=float, default=10.0, help="wall s to wait for robots to leave")
    parser.add_argument("--lead", type=float, default=0.3, help="wall s between RunStart and sim time 0")
    parser.add_argument("--resume", action="store_true",
                        help=f"restart after a crash: replay OUT/{DB_NAME} and continue the announced run")
    parser.add_argument("--resume-grace", type=float, default=3.0,
                        help="wall s a resumed authority, or one whose router came back, waits for a robot's "
                             "token before counting it lost")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """``python -m trustpatrol.authority``: run the trust authority; the process's exit code."""
    return process.main(parse_args(argv), me=keys.AUTHORITY_ID, label="authority", run=run_authority)
