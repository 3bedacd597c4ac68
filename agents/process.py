"""One robot as its own OS process: the pure ``RobotCore`` inside a Zenoh shell.

    python -m agents --id r3 --router tcp/127.0.0.1:7447 --run-id RUN --scenario RUN/scenario.json --out RUN

It prints ``ready <id> pid=<pid>`` once its subscriptions and liveliness token are declared, waits for the
authority's RunStart, patrols until the run's sim duration, delivers what is still unacknowledged, writes
``robots/<id>.csv`` (its ground truth), ``robots/<id>_poses.csv`` and ``robots/<id>.json``, and exits 0.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import sys
import time
from pathlib import Path

from trustpatrol.agents.core.robot_core import RobotCore
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.loss import LossModel
from trustpatrol.common.runtime.message_bus import MessageBus
from trustpatrol.common.wire.reliable import RetryPolicy
from trustpatrol.common.runtime.run_files import load_run_scenario
from trustpatrol.common.runtime.core_shell import CoreShell, install_stop_signals
from trustpatrol.common.model.world import build_world
from trustpatrol.common.runtime import run_files

log = logging.getLogger("trustpatrol.agents.process")

#: Wall seconds a finished robot keeps resending unacknowledged messages before it gives up.
FLUSH_TIMEOUT_S = 8.0
#: Final flush: wall seconds without an acknowledgement before everything unacknowledged is resent (first
#: round), growing by half each round up to FLUSH_QUIET_MAX_S.
FLUSH_QUIET_S = 0.2
FLUSH_QUIET_MAX_S = 0.5


async def run_robot(args: argparse.Namespace) -> int:
    scenario = load_run_scenario(Path(args.scenario))
    world = build_world(scenario)
    if args.id not in world.robots:
        print(f"robot: --id {args.id!r} is not in the team {world.robots}", file=sys.stderr)
        return 2
    core = RobotCore(args.id, world.graph, world.partition, scenario,
                     retry=RetryPolicy.for_time_scale(scenario.time_scale).lasting(scenario.duration_s))
    out = Path(args.out)
    async with MessageBus.open(connect=[args.router], name=args.id,
                               loss=LossModel.for_process(scenario, args.id)) as mbus:
        run = args.run_id
        shell = CoreShell(core, mbus, run)
        shell.listen(keys.control(run))
        shell.listen(keys.assignment(run))
        shell.listen(keys.to_me(run, args.id, "task"))
        shell.listen(keys.to_me(run, args.id, "ack"))
        if scenario.strategy == "local":
            shell.listen(keys.all_from(run, "visit"))
        mbus.bus.declare_token(keys.alive(run, args.id))
        install_stop_signals(shell, args.id)
        print(f"ready {args.id} pid={os.getpid()}", flush=True)
        try:
            while not shell.stopping:
                until = core.duration if core.started else None
                if not await shell.step(until=until):
                    break
            if not shell.stopping and core.started:
                await _flush(shell, core)
        finally:
            run_files.write_robot(out, core, pid=os.getpid(),
                                bus_counters={**mbus.counters, "ask_failures": shell.ask_failures})
            await shell.aclose()
    log.info("%s: done, %d visits", args.id, len(core.visit_log))
    return 0


async def _flush(shell: CoreShell, core: RobotCore) -> None:
    """Resend what the authority has not acknowledged yet, until it has or FLUSH_TIMEOUT_S wall s are up.

    Self-clocked rounds on the wall clock, not the retry policy: wait until no acknowledgement has arrived
    for a quiet interval (FLUSH_QUIET_S, growing by half each round up to FLUSH_QUIET_MAX_S), then resend
    every still-unacknowledged message once. While acks keep arriving the authority is working through
    its inbox and nothing is resent (resending then only deepens its backlog); each round costs one
    attempt per message, whatever else arrives in between (resending at every inbox item used up the
    attempt bound in a second when other robots' traffic kept arriving). Under 30 % loss of data and acks
    a round trip succeeds with p = 0.49; the 17 rounds of 8 s leave a message undelivered with
    p = 0.51 ** 17, about 1e-5 (0.75 ** 17, under 1 %, at 50 % loss). The authority waits up to its
    --drain-timeout (10 s) for the robots to leave.
    """
    deadline = time.monotonic() + FLUSH_TIMEOUT_S
    quiet = FLUSH_QUIET_S
    while core.reliable.outstanding and not shell.stopping:
        before = core.reliable.outstanding
        until = time.monotonic() + quiet
        while core.reliable.outstanding and not shell.stopping and (left := min(until, deadline) - time.monotonic()) > 0:
            await shell.drain_step(left)
            if core.reliable.outstanding < before:  # progress: the authority is answering, give it time
                before = core.reliable.outstanding
                until = time.monotonic() + quiet
        if not core.reliable.outstanding or shell.stopping or time.monotonic() >= deadline:
            break
        pending = core.flush(shell.now())
        core.reliable.retransmissions += len(pending)
        await shell.execute(pending)
        quiet = min(quiet * 1.5, FLUSH_QUIET_MAX_S)


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m agents", description="one trustpatrol robot")
    parser.add_argument("--id", required=True, help="robot id, r1..rN")
    parser.add_argument("--router", required=True, help="Zenoh endpoint of the router, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--run-id", required=True, help="run id (namespaces every key)")
    parser.add_argument("--scenario", required=True, help="the run's scenario.json (written by the launcher)")
    parser.add_argument("--out", required=True, help="run folder to write robots/<id>.* into")
    parser.add_argument("-v", "--verbose", action="store_true")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format=f"%(levelname)s {args.id} %(name)s: %(message)s")
    try:
        return asyncio.run(run_robot(args))
    except ValueError as err:
        print(f"robot {args.id}: error: {err}", file=sys.stderr)
        return 2
