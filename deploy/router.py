"""The embedded default router: a Python Zenoh session in router mode.

``python -m deploy.router --listen tcp/127.0.0.1:7447 [--listen ...]`` opens the router (multicast
scouting and gossip off, scouting delay 0), prints exactly one line ``router ready <endpoints>`` to
stdout once it is open, and runs until SIGINT or SIGTERM; then it closes the session and exits 0.
A launcher waits for that line instead of sleeping. Exit codes: 0 normal stop, 1 the session could
not be opened (e.g. the port is taken), 2 bad arguments. ``--config FILE`` (a JSON5 Zenoh config, e.g.
``access_control``) and ``--usrpwd FILE`` (``user:password`` lines) secure it (deploy/security.py).
"""

from __future__ import annotations

import argparse
import asyncio
import logging
import os
import signal
import sys

import zenoh

from trustpatrol.common.runtime.bus import zenoh_config

log = logging.getLogger(__name__)

READY_PREFIX = "router ready"


def _endpoint(value: str) -> str:
    proto, sep, addr = value.partition("/")
    if not sep or not proto or not addr or any(c.isspace() for c in value):
        raise argparse.ArgumentTypeError(f"endpoint must look like tcp/127.0.0.1:7447, got {value!r}")
    return value


def _file(value: str) -> str:
    if not os.path.isfile(value):
        raise argparse.ArgumentTypeError(f"no such file: {value!r}")
    return value


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse the command line; argparse exits with status 2 on bad arguments."""
    parser = argparse.ArgumentParser(prog="python -m deploy.router", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--listen",
        "-l",
        action="append",
        required=True,
        type=_endpoint,
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    parser.add_argument("--config", metavar="FILE", type=_file,
                        help="JSON5 Zenoh config to start from, e.g. access_control (deploy/security.py writes "
                        "one); endpoints and scouting are set on top")
    parser.add_argument("--usrpwd", metavar="FILE", type=_file,
                        help="user:password dictionary; only these logins may connect")
    return parser.parse_args(argv)


async def serve(listen: list[str], *, config_file: str | None = None, usrpwd_file: str | None = None) -> None:
    """Run the router until SIGINT or SIGTERM.

    Raises:
        zenoh.ZError: the session could not be opened.
    """
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    conf = zenoh_config(listen=listen, mode="router", config_file=config_file, usrpwd_file=usrpwd_file)
    session = await asyncio.to_thread(zenoh.open, conf)
    try:
        print(f"{READY_PREFIX} {' '.join(listen)}", flush=True)
        await stop.wait()
        log.info("router: stopping")
    finally:
        await asyncio.to_thread(session.close)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s router %(levelname)s %(message)s")
    try:
        asyncio.run(serve(args.listen, config_file=args.config, usrpwd_file=args.usrpwd))
    except zenoh.ZError as exc:
        log.error("router: cannot open on %s: %s", args.listen, exc)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
