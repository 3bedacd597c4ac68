"""The trust authority as its own OS process: the pure ``AuthorityCore`` inside a Zenoh shell
(``common/runtime/process.py``).

    trustpatrol authority --router tcp/base-station:7447 --out runs/today [--scenario museum.toml] \
        [--run-id ID] [--strategy NAME] [--deployment NAME] [--tls DIR]

(``python -m trustpatrol.authority`` takes the same options.) It writes the effective scenario (``--strategy``
applied) to ``OUT/scenario.json``, picks a run id unless given, prints ``ready authority pid=<pid>`` and a line
naming the run, and serves the join ask of its deployment: each robot, started with its id and the router
only, gets the run id, the scenario, its route and its sequence base from it (``authority/core/joins.py``).
It waits until every robot's liveliness token is present, announces RunStart (epoch a little in the future,
so every robot hears it before sim time 0; the core resends it on its timer until every robot acknowledged
it), serves trust queries and assist claims, runs the central monitor, and after the run's sim duration
waits for the robots to deliver their last reports and leave, then writes visits.csv, trust.csv, ... and
authority.json. The robots' tokens go to the pure ``authority/core/liveliness.py``, which tells the core
which robot died (and which came back, e.g. restarted and joined again).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

from trustpatrol.authority.core.authority_core import AuthorityCore
from trustpatrol.authority.core.joins import Joins
from trustpatrol.authority.core.liveliness import Liveliness
from trustpatrol.authority.options import ANNOUNCED, DB_NAME, parser
from trustpatrol.authority.storage import AuthorityStore, DurableCore, replay
from trustpatrol.common.model.config import default_scenario_path, override
from trustpatrol.common.model.world import build_world
from trustpatrol.common.runtime import process, run_files
from trustpatrol.common.runtime.core_shell import CoreShell
from trustpatrol.common.runtime.options import DEFAULT_DEPLOYMENT
from trustpatrol.common.runtime.sim_clock import SimClock
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.reliable import RetryPolicy

log = logging.getLogger(__name__)


def _setup(args: argparse.Namespace) -> process.Setup:
    """The run: its id (given, the resumed log's, or a new one), the effective scenario (written to OUT), the world.

    Raises:
        ValueError: an unreadable or invalid scenario, a bad run id, a log that cannot be resumed.
    """
    out = Path(args.out)
    run_id = args.run_id
    if run_id is None and args.resume:
        run_id = AuthorityStore.run_id_of(out / DB_NAME)
    run_id = keys.validate_id(run_id or f"run-{uuid.uuid4().hex[:10]}", "--run-id")
    scenario = run_files.load_run_scenario(Path(args.scenario) if args.scenario else default_scenario_path())
    if args.strategy:
        scenario = override(scenario, {"strategy": args.strategy}, source="--strategy")
    world = build_world(scenario)
    run_files.write_run_scenario(out / "scenario.json", scenario)
    return process.Setup(keys.AUTHORITY_ID, run_id, scenario, world, out)


#: Modules the authority's core imports on first use during the run (``route.py``: the Christofides tour of a
#: failover's or a re-plan's partition of the whole graph); imported before the run instead, so that no import
#: of a third of a second falls into it.
RUN_TIME_IMPORTS = ("networkx",)


async def run_authority(args: argparse.Namespace) -> int:
    """The authority process (see the module docstring); its exit code.

    Raises:
        ValueError: an invalid scenario, or an input log that cannot be resumed (``StorageError``).
    """
    setup = _setup(args)
    assert setup.out is not None
    for module in RUN_TIME_IMPORTS:
        importlib.import_module(module)
    scenario = setup.scenario
    core = AuthorityCore(setup.world.graph, setup.world.partition, scenario,
                         retry=RetryPolicy.for_time_scale(scenario.time_scale), world=setup.world)
    Joins.open(core, setup.run_id)
    joins = core.joins
    assert joins is not None
    if scenario.map.kind == "file":  # robots on other hosts get the graph file with their Welcome
        joins.map_name, joins.map_file = Path(scenario.map.file).name, Path(scenario.map.file).read_bytes()
    store = AuthorityStore(setup.out / DB_NAME, setup.run_id, resume=args.resume)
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
            assert setup.out is not None
            run_files.write_authority(setup.out, durable, now, extra={
                "pid": os.getpid(), "bus": shell.counters, "storage": storage, "run_id": setup.run_id,
                "joins": dict(joins.incarnations),
                "wall_clock": {"epoch": shell.clock.epoch_wall if shell.clock else None}})

        async def body(shell: CoreShell) -> int:
            shell.serve(keys.join_all(args.deployment), target="join", asker=keys.joiner)
            named = f" --deployment {args.deployment}" if args.deployment != DEFAULT_DEPLOYMENT else ""
            print(f"authority: run {setup.run_id} of deployment {args.deployment!r}, robots "
                  f"{', '.join(setup.world.robots)}; start each with: trustpatrol robot --id rN --router "
                  f"{args.router}{named}", flush=True)
            return await _run(args, durable, shell, liveliness)

        async with process.open_bus(args, keys.AUTHORITY_ID) as mbus:
            return await process.run_core(setup, mbus, durable, body, write, watcher=liveliness,
                                          partitions=args.partition)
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
        # the run's id: --run-id, or the one _setup picked (args.run_id is None then)
        await shell.execute(core.announce(shell.run_id, epoch, scenario.time_scale, shell.now()))
        print(f"{ANNOUNCED} epoch={epoch!r} time_scale={scenario.time_scale!r}", flush=True)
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
    """Parse the authority's command line (``python -m trustpatrol.authority``)."""
    return parser("python -m trustpatrol.authority").parse_args(argv)


def run(args: argparse.Namespace) -> int:
    """Run the trust authority with parsed ``args``; the process's exit code."""
    return process.main(args, me=keys.AUTHORITY_ID, label="authority", run=run_authority)


def main(argv: list[str] | None = None) -> int:
    """``python -m trustpatrol.authority``: run the trust authority; the process's exit code."""
    return run(parse_args(argv))
