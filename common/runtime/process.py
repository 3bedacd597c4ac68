"""The one template of a trustpatrol OS process: a robot (``agents/process.py``) or the authority
(``authority/process.py``), each a protocol core inside a :class:`CoreShell` over Zenoh.

What every process does, in this order:

1. parse ``--router``, ``--deployment``, ``--partition``, ``-v`` and the mutual-TLS options ``--tls`` /
   ``--cert --key --ca`` (``common/runtime/options.py``, ``common/runtime/tls.py``; the process adds its own options)
   and log to stderr, each line tagged with the process's id (:func:`main`);
2. open its MessageBus to the router (:func:`open_bus`, with mutual TLS when given);
3. know its run: the authority reads its scenario file, a robot asks the authority to join (``join.py``);
   either way it ends with a :class:`Setup` (scenario, world, run id, run folder);
4. give the bus the process's loss model, subscribe to what the channel table says it hears
   (``keys.subscriptions``), serve its queryables (``keys.served``), follow the liveliness tokens it
   follows (``keys.followed``, fed to its watcher) and declare its own token (``keys.tokens``);
5. install the stop signals and print the ready line ``ready <id> pid=<pid>`` (the launcher and the tests
   wait for it);
6. run the process's own body, and in ``finally`` write its files (whatever happened); the shell's bus
   counters carry its lateness telemetry (``timing``, judged against the scenario's bounds: ``timing.py``);

and a ``ValueError`` (a bad scenario, an id not in the team, ...) ends it with one line
``<label>: error: <message>`` on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import sys
from collections.abc import AsyncIterator, Awaitable, Callable, Coroutine, Iterable
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.faults import parse_faults
from trustpatrol.common.model.world import World
from trustpatrol.common.runtime.core_shell import CoreShell, Watcher, install_stop_signals
from trustpatrol.common.runtime.message_bus import MessageBus
from trustpatrol.common.runtime.parent_pipe import watch_parent
from trustpatrol.common.runtime.timing import Bounds, Timing
from trustpatrol.common.runtime.tls import client_config, tls_from_args
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.loss import LossModel

log = logging.getLogger(__name__)

__all__ = ["Setup", "main", "open_bus", "run_core"]


@dataclass(frozen=True)
class Setup:
    """What a process knows once it knows its run: its id, the run's id, scenario and world, its folder."""

    me: str
    run_id: str
    scenario: Scenario
    world: World
    out: Path | None  # None: the process writes no files (a robot started without --out)

    @property
    def run(self) -> str:
        return self.run_id


@asynccontextmanager
async def open_bus(args: argparse.Namespace, me: str) -> AsyncIterator[MessageBus]:
    """``async with open_bus(args, me) as mbus``: the process's MessageBus to ``--router`` (mutual TLS with
    ``--tls`` or ``--cert --key --ca``: ``common/runtime/tls.py``).

    Raises:
        ValueError: a bad id, or bad TLS options.
    """
    keys.validate_id(me, "participant id")
    config = client_config(args.router, tls_from_args(args))
    async with MessageBus.open(name=me, config=config) as mbus:
        yield mbus


async def run_core(
    setup: Setup,
    mbus: MessageBus,
    core: Any,
    body: Callable[[CoreShell], Awaitable[int]],
    write: Callable[[CoreShell], None],
    *,
    watcher: Watcher | None = None,
    partitions: Iterable[str] = (),
) -> int:
    """Connect ``core`` (steps 4-6 of the module docstring) and return ``body``'s exit code.

    Args:
        setup: the process's run.
        mbus: the process's bus (:func:`open_bus`).
        core: the process's protocol core.
        body: the process's run, given the ready shell.
        write: writes the process's files; called in ``finally``, before the shell closes.
        watcher: fed the liveliness tokens the process follows (the authority's).
        partitions: ``T+D`` windows (sim s) during which the process is cut off (``--partition``).

    Raises:
        ValueError: the process follows liveliness tokens but was given no watcher, or a bad partition.
    """
    run, me = setup.run, setup.me
    followed = keys.followed(run, me)
    if followed and watcher is None:
        raise ValueError(f"{me} follows liveliness tokens ({', '.join(followed)}) but has no watcher")
    mbus.loss = LossModel.for_process(setup.scenario, me)
    cuts = parse_faults([f"{me}:partition@{p}" for p in partitions], setup.world.robots, setup.scenario.duration_s)
    shell = CoreShell(core, mbus, run, timing=Timing(Bounds.for_scenario(setup.scenario)))
    shell.partitions = cuts
    try:
        for key in keys.subscriptions(run, me, setup.scenario.policy):
            shell.listen(key)
        for key in keys.served(run, me):
            shell.serve(key)
        for key in followed:
            assert watcher is not None
            shell.follow(key, watcher)
        for key in keys.tokens(run, me):
            mbus.bus.declare_token(key)
        install_stop_signals(shell, me)
        print(f"ready {me} pid={os.getpid()}", flush=True)
        try:
            return await body(shell)
        finally:
            write(shell)
    finally:
        await shell.aclose()


def main(args: argparse.Namespace, *, me: str, label: str,
         run: Callable[[argparse.Namespace], Coroutine[Any, Any, int]]) -> int:
    """Set up logging for participant ``me``, run ``run(args)`` on a new event loop, return its exit code.

    A ``ValueError`` becomes ``<label>: error: <message>`` on stderr and exit code 2. Ctrl-C before the stop
    signals are installed (connecting to the router; a robot's join, waiting for its authority) ends it with
    ``<label>: interrupted`` and exit code 130, as a shell reports SIGINT; the bus is closed on the way out (the
    main task is cancelled). Once the process runs, SIGINT stops it cleanly instead (``install_stop_signals``: its
    files written, exit 0). A child of the launcher stops when the launcher dies (``parent_pipe.py``).
    """
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format=f"%(levelname)s {me} %(name)s: %(message)s", force=True)

    async def watched() -> int:
        watch_parent(label)
        return await run(args)

    try:
        return asyncio.run(watched())
    except ValueError as err:
        print(f"{label}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{label}: interrupted", file=sys.stderr)
        return 130
