"""One robot as its own OS process: the pure ``RobotCore`` inside a Zenoh shell (``common/runtime/process.py``).

    python -m trustpatrol.agents --id r3 --router tcp/127.0.0.1:7447 --run-id RUN --scenario RUN/scenario.json --out RUN

It prints ``ready <id> pid=<pid>`` once its subscriptions and liveliness token are declared, waits for the
authority's RunStart, patrols until the run's sim duration, delivers what is still unacknowledged (the
pure ``agents/core/final_flush.py`` decides when to resend and when to give up), writes
``robots/<id>.csv`` (its ground truth), ``robots/<id>_poses.csv`` and ``robots/<id>.json``, and exits 0.
"""

from __future__ import annotations

import argparse
import logging
import os

from trustpatrol.agents.core.final_flush import FinalFlush
from trustpatrol.agents.core.robot_core import RobotCore
from trustpatrol.common.runtime import process, run_files
from trustpatrol.common.runtime.core_shell import CoreShell
from trustpatrol.common.wire.reliable import RetryPolicy

log = logging.getLogger(__name__)


async def run_robot(args: argparse.Namespace) -> int:
    """The robot process (see the module docstring); its exit code.

    Raises:
        ValueError: ``--id`` is not in the run's team, or the scenario is invalid.
    """
    setup = process.load(args, args.id)
    if args.id not in setup.world.robots:
        raise ValueError(f"--id {args.id!r} is not in the team {setup.world.robots}")
    scenario = setup.scenario
    core = RobotCore(args.id, setup.world.graph, setup.world.partition, scenario,
                     retry=RetryPolicy.for_time_scale(scenario.time_scale).lasting(scenario.duration_s))

    async def body(shell: CoreShell) -> int:
        while not shell.stopping:
            if not await shell.step(until=core.duration if core.started else None):
                break
        if not shell.stopping and core.started:
            await _flush(shell, core)
        log.info("%s: done, %d visits", args.id, len(core.visit_log))
        return 0

    def write(shell: CoreShell) -> None:
        run_files.write_robot(setup.out, core, pid=os.getpid(), bus_counters=shell.counters)

    return await process.run_core(setup, core, body, write)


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
    """The robot's command line: the common options and ``--id``."""
    parser = process.base_parser("python -m trustpatrol.agents", "one trustpatrol robot")
    parser.add_argument("--id", required=True, help="robot id, r1..rN")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """``python -m trustpatrol.agents``: run one robot; the process's exit code."""
    args = parse_args(argv)
    return process.main(args, me=args.id, label=f"robot {args.id}", run=run_robot)
