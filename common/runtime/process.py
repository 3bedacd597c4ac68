"""The one template of a trustpatrol OS process: a robot (``agents/process.py``) or the authority
(``authority/process.py``), each a protocol core inside a :class:`CoreShell` over Zenoh.

What every process does, in this order:

1. parse ``--router``, ``--run-id``, ``--scenario``, ``--out``, ``-v`` and the mutual-TLS options ``--tls``
   / ``--cert --key --ca`` (:func:`base_parser`, ``common/runtime/tls.py``; the process adds its own options)
   and log to stderr, each line tagged with the process's id (:func:`main`);
2. load the run's ``scenario.json`` and build its world (:func:`load`);
3. open the MessageBus with the process's loss model, subscribe to what the channel table says it hears
   (``keys.subscriptions``), serve its queryables (``keys.served``), follow the liveliness tokens it
   follows (``keys.followed``, fed to its watcher) and declare its own token (``keys.tokens``);
4. install the stop signals and print the ready line ``ready <id> pid=<pid>`` (the launcher and the tests
   wait for it);
5. run the process's own body, and in ``finally`` write its files (whatever happened); the shell's bus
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
from collections.abc import Awaitable, Callable, Coroutine
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.world import World, build_world
from trustpatrol.common.runtime.core_shell import CoreShell, Watcher, install_stop_signals
from trustpatrol.common.runtime.message_bus import MessageBus
from trustpatrol.common.runtime.run_files import load_run_scenario
from trustpatrol.common.runtime.timing import Bounds, Timing
from trustpatrol.common.runtime.tls import add_tls_arguments, client_config, tls_from_args
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.loss import LossModel

log = logging.getLogger(__name__)

__all__ = ["Setup", "base_parser", "load", "main", "run_core"]


def base_parser(prog: str, description: str) -> argparse.ArgumentParser:
    """A parser with the options every process takes; the process adds its own."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument("--router", required=True, help="Zenoh endpoint of the router, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--run-id", required=True, help="run id (namespaces every key)")
    parser.add_argument("--scenario", required=True, help="the run's scenario.json (written by the launcher)")
    parser.add_argument("--out", required=True, help="the run folder the process writes its files into")
    parser.add_argument("-v", "--verbose", action="store_true", help="log at debug level")
    add_tls_arguments(parser)
    return parser


@dataclass(frozen=True)
class Setup:
    """What a process knows before it connects: its arguments, its id, the run's scenario and world."""

    args: argparse.Namespace
    me: str
    scenario: Scenario
    world: World

    @property
    def run(self) -> str:
        return self.args.run_id

    @property
    def out(self) -> Path:
        return Path(self.args.out)


def load(args: argparse.Namespace, me: str) -> Setup:
    """Read the run's scenario and build its world for participant ``me``.

    Raises:
        ValueError: an unreadable or invalid scenario (``ConfigError``), a bad id.
    """
    keys.validate_id(me, "participant id")
    scenario = load_run_scenario(Path(args.scenario))
    return Setup(args, me, scenario, build_world(scenario))


async def run_core(
    setup: Setup,
    core: Any,
    body: Callable[[CoreShell], Awaitable[int]],
    write: Callable[[CoreShell], None],
    *,
    watcher: Watcher | None = None,
) -> int:
    """Connect ``core`` (steps 3-5 of the module docstring) and return ``body``'s exit code.

    Args:
        setup: from :func:`load`.
        core: the process's protocol core.
        body: the process's run, given the ready shell.
        write: writes the process's files; called in ``finally``, before the shell closes.
        watcher: fed the liveliness tokens the process follows (the authority's).

    Raises:
        ValueError: the process follows liveliness tokens but was given no watcher, or bad TLS options.
    """
    run, me = setup.run, setup.me
    followed = keys.followed(run, me)
    if followed and watcher is None:
        raise ValueError(f"{me} follows liveliness tokens ({', '.join(followed)}) but has no watcher")
    config = client_config(setup.args.router, tls_from_args(setup.args))
    async with MessageBus.open(config=config, name=me,
                               loss=LossModel.for_process(setup.scenario, me)) as mbus:
        shell = CoreShell(core, mbus, run, timing=Timing(Bounds.for_scenario(setup.scenario)))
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

    A ``ValueError`` becomes ``<label>: error: <message>`` on stderr and exit code 2.
    """
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format=f"%(levelname)s {me} %(name)s: %(message)s")
    try:
        return asyncio.run(run(args))
    except ValueError as err:
        print(f"{label}: error: {err}", file=sys.stderr)
        return 2
