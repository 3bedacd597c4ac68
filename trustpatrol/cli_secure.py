"""The deployment sub-commands of ``trustpatrol``: ``secure init`` and ``router``.

``trustpatrol secure init DIR --robots r1..r8 --router-host base.local`` writes the deployment's CA, one
certificate and key per process and the router's ``router.json5`` (``deploy/secure_init.py``);
``trustpatrol router --listen tls/0.0.0.0:7447 --config DIR/router/router.json5`` runs the embedded router
on it in the foreground (``deploy/router.py``) until SIGINT or SIGTERM.
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import Any

from trustpatrol.deploy.errors import CliError

log = logging.getLogger(__name__)


def cmd_secure_init(args: argparse.Namespace) -> int:
    """``trustpatrol secure init``: write the files, then say which folder goes to which host."""
    from trustpatrol.deploy import secure_init

    try:
        robots = secure_init.parse_robots(args.robots)
        deployment = secure_init.init(
            Path(args.dir), robots, router_hosts=args.router_host or list(secure_init.DEFAULT_ROUTER_HOSTS),
            listen=args.listen or list(secure_init.DEFAULT_LISTEN), days=args.days, force=args.force,
            observers=args.observer if args.observer is not None else ["dashboard"])
    except secure_init.SecureInitError as err:
        raise CliError(str(err)) from err
    folder = deployment.folder
    print(f"wrote {folder}/: the CA ({folder}/ca.pem) and {len(deployment.processes)} certificates "
          f"(the CA's key was not kept)")
    print(f"  router: {folder}/router/ (router.json5 holds its TLS and access control; keep it 0600)")
    for name in deployment.processes:
        if name != secure_init.ROUTER:
            print(f"  {name}: {folder}/{name}/  ->  copy to its host, then --tls <copy>")
    print(f"router names in its certificate: {', '.join(args.router_host or secure_init.DEFAULT_ROUTER_HOSTS)}"
          " (clients must dial one of them: --router tls/NAME:PORT)")
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    """``trustpatrol router``: the embedded Zenoh router in the foreground."""
    from trustpatrol.deploy import router

    logging.getLogger().setLevel(logging.INFO)
    return router.run(args)


def add_commands(sub: Any) -> None:
    """Register ``secure`` (with ``init``) and ``router`` on the ``trustpatrol`` sub-parsers ``sub``."""
    from trustpatrol.deploy.router import add_arguments as add_router_arguments

    secure = sub.add_parser("secure", help="security files of a deployment: CA, certificates, router config")
    actions = secure.add_subparsers(dest="secure_command", required=True)
    init = actions.add_parser(
        "init", help="write a CA, one certificate + key per process and the router's router.json5",
        description="Write the deployment's own CA, one certificate and key per process (router, authority, "
                    "each robot, the read-only observers) with the process name as common name, and the "
                    "router's JSON5 configuration (zenohd -c / trustpatrol router --config): mutual TLS and "
                    "access control by certificate name, derived from the channel table.")
    init.add_argument("dir", metavar="DIR", help="output folder (refused if not empty, unless --force)")
    init.add_argument("--robots", required=True, metavar="IDS", help="robot ids: r1..r8, or r1,r2,r3, or r1..r4,r7")
    init.add_argument("--router-host", action="append", metavar="NAME_OR_IP",
                      help="a host name or address clients reach the router by, written into its certificate "
                           "(repeatable; default 127.0.0.1 and localhost)")
    init.add_argument("--listen", action="append", metavar="ENDPOINT",
                      help="the router's listen endpoint in router.json5 (repeatable; default tls/0.0.0.0:7447)")
    init.add_argument("--observer", action="append", metavar="NAME",
                      help="a read-only process (repeatable; default: dashboard)")
    init.add_argument("--days", type=int, default=365, help="validity of the certificates in days (default 365)")
    init.add_argument("--force", action="store_true", help="replace the files of an earlier secure init in DIR")
    init.set_defaults(func=cmd_secure_init)

    router = sub.add_parser("router", help="run the Zenoh router in the foreground (Ctrl-C stops it)",
                            description="The embedded Zenoh router (a Python session in router mode). It prints "
                                        "'router ready <endpoints>' once open and stops on SIGINT/SIGTERM. Exit "
                                        "codes: 0 stopped, 1 could not open, 2 bad arguments or config file.")
    add_router_arguments(router)
    router.set_defaults(func=cmd_router)
