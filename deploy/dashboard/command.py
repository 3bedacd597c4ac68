"""``trustpatrol dashboard [RUN_DIR] [--router ENDPOINT] [--run-id ID] [--host H] [--port P]``.

Without ``--router``: replay of the finished run in ``RUN_DIR``. With ``--router``: live, as one more
Zenoh client of that router (``RUN_DIR``, if given, is the run's folder, read for its scenario). Once it
listens it prints one line, ``ready dashboard <url>`` (the launcher's ready-line convention), and serves
until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from trustpatrol.deploy.dashboard.scene import reference_level
from trustpatrol.deploy.errors import CliError

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
READY_PREFIX = "ready dashboard"
DESCRIPTION = "Watch a patrol in the browser: a finished run folder replayed, or a run live over Zenoh."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The dashboard's options, for ``trustpatrol dashboard`` and ``python -m trustpatrol.deploy.dashboard``."""
    parser.add_argument("run_dir", nargs="?", metavar="RUN_DIR",
                        help="run folder: replayed when finished; live (with --router) its scenario.json gives the map")
    parser.add_argument("--router", metavar="ENDPOINT", help="watch live through this Zenoh router, e.g. "
                        "tcp/127.0.0.1:7447")
    parser.add_argument("--run-id", help="live: the run to watch (default: the first run heard on the router)")
    parser.add_argument("--scenario", metavar="PATH", help="live: scenario TOML or JSON, when no RUN_DIR gives it")
    parser.add_argument("--reference", metavar="SECONDS|RUN_DIR",
                        help="running-max reference line: seconds, or an all-perform run folder "
                             "(default: the partition's nominal max refresh)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"port to listen on (default {DEFAULT_PORT}; 0: any free port)")
    from trustpatrol.common.runtime.tls import add_tls_arguments

    add_tls_arguments(parser)  # live over a secured router: --tls DIR/dashboard, the read-only observer's files


def build_source(args: argparse.Namespace) -> Any:
    """The replay or live source the options ask for.

    Raises:
        CliError: no RUN_DIR and no --router, a RUN_DIR that is no finished run, or a bad --reference.
    """
    from trustpatrol.deploy.dashboard.replay import NotARunFolder
    from trustpatrol.deploy.dashboard.scene import BadReference

    try:
        reference = reference_level(args.reference)
    except BadReference as err:
        raise CliError(str(err)) from err
    run_dir = Path(args.run_dir) if args.run_dir else None
    if args.router:
        from trustpatrol.common.runtime.tls import client_config, tls_from_args
        from trustpatrol.deploy.dashboard.live import LiveSource

        scenario = Path(args.scenario) if args.scenario else None
        try:
            config = client_config(args.router, tls_from_args(args))
        except ValueError as err:
            raise CliError(f"dashboard: {err}") from err
        return LiveSource(args.router, run_id=args.run_id, run_dir=run_dir, scenario_path=scenario,
                          reference=reference, config=config)
    if run_dir is None:
        raise CliError("dashboard: give a finished RUN_DIR to replay, or --router ENDPOINT to watch a run live")
    if args.run_id or args.scenario:
        raise CliError("dashboard: --run-id and --scenario are for live mode (--router)")
    from trustpatrol.deploy.dashboard.server import ReplaySource

    try:
        return ReplaySource(run_dir, reference=reference)
    except NotARunFolder as err:
        raise CliError(str(err)) from err


def _ready(url: str, what: str) -> None:
    print(f"{READY_PREFIX} {url}", flush=True)
    log.info("dashboard: %s at %s (Ctrl-C stops it)", what, url)


async def _serve(source: Any, host: str, port: int, what: str) -> None:
    from trustpatrol.deploy.dashboard.server import serve

    loop = asyncio.get_running_loop()
    task = asyncio.create_task(serve(source, host, port, ready=lambda url: _ready(url, what)))
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, task.cancel)
    try:
        await task
    except asyncio.CancelledError:
        log.info("dashboard: stopped")


def cmd_dashboard(args: argparse.Namespace) -> int:
    """Serve the dashboard the options describe until SIGINT or SIGTERM.

    Raises:
        CliError: bad options, or the address cannot be bound.
    """
    source = build_source(args)
    what = f"replay of {args.run_dir}" if source.mode == "replay" else f"live on {args.router}"
    try:
        asyncio.run(_serve(source, args.host, args.port, what))
    except OSError as err:
        raise CliError(f"dashboard: cannot listen on {args.host}:{args.port}: {err.strerror or err} "
                       "(another port: --port)") from err
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m trustpatrol.deploy.dashboard``: parse, serve, return the exit code (2 on a user error)."""
    parser = argparse.ArgumentParser(prog="trustpatrol dashboard", description=DESCRIPTION)
    add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(levelname)s %(name)s: %(message)s")
    try:
        return cmd_dashboard(args)
    except (CliError, ValueError) as err:
        print(f"trustpatrol: error: {err}", file=sys.stderr)
        return 2
