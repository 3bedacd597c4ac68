"""One robot as its own OS process: the pure ``RobotCore`` inside a Zenoh shell (``common/runtime/process.py``).

    trustpatrol robot --id r3 --router tcp/base-station:7447 [--out DIR] [--deployment NAME] [--tls DIR]

(``python -m trustpatrol.agents`` takes the same options.) The robot knows nothing of its run: it asks the
authority of its deployment to join (``common/runtime/join.py``, waiting for the authority if it is not up)
and gets the run id, the scenario, its route and its sequence base (``agents/core/rejoin.py``). Then it
prints ``ready <id> pid=<pid>`` once its subscriptions and liveliness token are declared, waits for the
authority's RunStart (or, restarted mid-run, starts at once where the authority last saw it), patrols until
the run's sim duration, delivers what is still unacknowledged (the pure ``agents/core/final_flush.py``
decides when to resend and when to give up) and exits 0. With ``--out`` it writes ``robots/<id>.csv`` (its
ground truth), ``robots/<id>_poses.csv`` and ``robots/<id>.json`` there, on its own host; without, nothing.
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

from trustpatrol.agents.core.final_flush import FinalFlush
from trustpatrol.agents.core.rejoin import take_up
from trustpatrol.agents.core.robot_core import RobotCore
from trustpatrol.agents.options import parser
from trustpatrol.common.runtime import process, run_files
from trustpatrol.common.runtime.core_shell import CoreShell
from trustpatrol.common.runtime.join import join, setup_of
from trustpatrol.common.runtime.sim_clock import SimClock
from trustpatrol.common.wire.reliable import RetryPolicy

log = logging.getLogger(__name__)


async def run_robot(args: argparse.Namespace) -> int:
    """The robot process (see the module docstring); its exit code.

    Raises:
        ValueError: the authority refused the id, sent an invalid scenario, or never answered (``--join-timeout``).
    """
    async with process.open_bus(args, args.id) as mbus:
        welcome = await join(mbus, args.deployment, args.id, timeout=args.join_timeout or None)
        setup = setup_of(welcome, args.id, Path(args.out) if args.out else None)
        scenario = setup.scenario
        core = RobotCore(args.id, setup.world.graph, setup.world.partition, scenario, world=setup.world,
                         retry=RetryPolicy.for_time_scale(scenario.time_scale).lasting(scenario.duration_s))
        if welcome.incarnation:
            print(f"{args.id}: rejoining run {welcome.run_id} (incarnation {welcome.incarnation}, "
                  f"{len(welcome.nodes)} nodes)", flush=True)

        async def body(shell: CoreShell) -> int:
            if welcome.run_start is not None:  # the run is under way: take it up now
                start = welcome.run_start
                shell.clock = SimClock(start.epoch_wall, start.time_scale)
                await shell.execute(take_up(core, welcome, max(shell.now(), 0.0)))
            else:
                take_up(core, welcome, 0.0)
            while not shell.stopping:
                if not await shell.step(until=core.duration if core.started else None):
                    break
            if not shell.stopping and core.started:
                await _flush(shell, core)
            log.info("%s: done, %d visits", args.id, len(core.visit_log))
            return 0

        def write(shell: CoreShell) -> None:
            if setup.out is not None:
                run_files.write_robot(setup.out, core, pid=os.getpid(), bus_counters=shell.counters,
                                      incarnation=welcome.incarnation)

        return await process.run_core(setup, mbus, core, body, write, partitions=args.partition)


async def _flush(shell: CoreShell, core: RobotCore) -> None:
    """Drive the final flush on the wall clock: inputs (acknowledgements) in, resends out, until it is done."""
    flush = FinalFlush(core.reliable, shell.wall())
    while not flush.done and not shell.stopping:
        left = (flush.next_deadline() or 0.0) - shell.wall()
        if left > 0:
            await shell.drain_step(left)
            flush.on_input(shell.wall())
        else:
            await shell.execute(flush.on_timer(shell.wall()))
    if flush.gave_up:
        unacked = core.reliable.pending_actions()
        log.warning("%s: final flush gave up after %d rounds; unacknowledged: %s", core.node_id, flush.rounds,
                    ", ".join(f"{type(a.msg).__name__} {a.msg.seq} to {a.to}" for a in unacked))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse the robot's command line (``python -m trustpatrol.agents``)."""
    return parser("python -m trustpatrol.agents").parse_args(argv)


def run(args: argparse.Namespace) -> int:
    """Run one robot with parsed ``args``; the process's exit code."""
    return process.main(args, me=args.id, label=f"robot {args.id}", run=run_robot)


def main(argv: list[str] | None = None) -> int:
    """``python -m trustpatrol.agents``: run one robot; the process's exit code."""
    return run(parse_args(argv))
