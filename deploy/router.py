"""The embedded default router: a Python Zenoh session in router mode (``trustpatrol router``).

``trustpatrol router --listen tcp/127.0.0.1:7447 [--listen ...] [--config router.json5]`` (also
``python -m trustpatrol.deploy.router``) opens the router (multicast scouting and gossip off, scouting
delay 0), prints exactly one line ``router ready <endpoints>`` to stdout once it is open, and runs until
SIGINT or SIGTERM; then it closes the session and exits 0. A launcher waits for that line instead of
sleeping. ``--config FILE`` is a JSON5 Zenoh configuration, the same file ``zenohd -c`` reads:
``trustpatrol secure init`` writes one with mutual TLS and access control (``deploy/secure_init.py``);
``--listen`` then overrides the file's listen endpoints, and without ``--listen`` the file's are used.
Exit codes: 0 normal stop, 1 the session could not be opened (e.g. the port is taken, a bad TLS file),
2 bad arguments or a configuration file that does not load.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import os
import signal
import sys

import zenoh

from trustpatrol.common.runtime.parent_pipe import watch_parent
from trustpatrol.common.runtime.zenoh_config import zenoh_config

log = logging.getLogger(__name__)

READY_PREFIX = "router ready"


class RouterConfigError(ValueError):
    """A router configuration that cannot be used: one line naming the file and the problem."""


def _endpoint(value: str) -> str:
    proto, sep, addr = value.partition("/")
    if not sep or not proto or not addr or any(c.isspace() for c in value):
        raise argparse.ArgumentTypeError(f"endpoint must look like tcp/127.0.0.1:7447, got {value!r}")
    return value


def _file(value: str) -> str:
    if not os.path.isfile(value):
        raise argparse.ArgumentTypeError(f"no such file: {value!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The router's options (``trustpatrol router`` and ``python -m trustpatrol.deploy.router``)."""
    parser.add_argument("--listen", "-l", action="append", type=_endpoint, metavar="ENDPOINT",
                        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 or tls/0.0.0.0:7447 (repeatable; "
                             "default: the --config file's)")
    parser.add_argument("--config", metavar="FILE", type=_file,
                        help="JSON5 Zenoh config (the router.json5 of 'trustpatrol secure init': mutual TLS and "
                             "access control); endpoints and scouting are set on top")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parse the command line; argparse exits with status 2 on bad arguments."""
    parser = argparse.ArgumentParser(prog="python -m trustpatrol.deploy.router", description=__doc__.splitlines()[0])
    add_arguments(parser)
    return parser.parse_args(argv)


def router_config(listen: list[str] | None, config_file: str | None = None) -> tuple[zenoh.Config, list[str]]:
    """The router's Zenoh config and the endpoints it listens on (``listen``, else the file's).

    Raises:
        RouterConfigError: the file does not load, or no endpoint is given either way.
    """
    if config_file is not None:
        try:
            from_file = json.loads(zenoh.Config.from_file(config_file).get_json("listen/endpoints"))
        except (zenoh.ZError, ValueError) as exc:
            raise RouterConfigError(f"{config_file}: not a Zenoh configuration: {exc}") from None
        if from_file == json.loads(zenoh.Config().get_json("listen/endpoints")):
            from_file = []  # the file names none: Zenoh's default (every interface) is never taken silently
        elif isinstance(from_file, dict):  # per-mode endpoints: {"router": [...], ...}
            from_file = from_file.get("router", [])
        listen = listen or list(from_file or [])
    if not listen:
        where = f"{config_file}: " if config_file else ""
        raise RouterConfigError(f"{where}no listen endpoint (give --listen ENDPOINT)")
    return zenoh_config(listen=listen, mode="router", config_file=config_file), listen


async def serve(conf: zenoh.Config, listen: list[str]) -> None:
    """Run the router on ``conf`` until SIGINT or SIGTERM.

    Raises:
        zenoh.ZError: the session could not be opened.
    """
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    watch_parent("router")  # a child of the launcher ends with it
    session = await asyncio.to_thread(zenoh.open, conf)
    try:
        print(f"{READY_PREFIX} {' '.join(listen)}", flush=True)
        await stop.wait()
        log.info("router: stopping")
    finally:
        await asyncio.to_thread(session.close)


def run(args: argparse.Namespace) -> int:
    """Run the router of the parsed options; returns the exit status."""
    try:
        conf, listen = router_config(args.listen, args.config)
    except RouterConfigError as exc:
        print(f"router: error: {exc}", file=sys.stderr)
        return 2
    try:
        asyncio.run(serve(conf, listen))
    except zenoh.ZError as exc:
        log.error("router: cannot open on %s: %s", listen, exc)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = parse_args(argv)
    logging.basicConfig(level=logging.INFO, stream=sys.stderr, format="%(asctime)s router %(levelname)s %(message)s")
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
