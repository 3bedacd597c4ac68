"""The options every trustpatrol process takes (robot, authority), in a module of their own: the
``trustpatrol`` command builds the parsers of all its sub-commands without importing what the processes run.
"""

from __future__ import annotations

import argparse

from trustpatrol.common.runtime.tls import add_tls_arguments

__all__ = ["DEFAULT_DEPLOYMENT", "base_parser"]

#: The deployment a robot joins and an authority serves when ``--deployment`` is not given.
DEFAULT_DEPLOYMENT = "default"


def base_parser(prog: str, description: str, *, add_help: bool = True) -> argparse.ArgumentParser:
    """A parser with the options every process takes; the process adds its own (``add_help=False``: a parent
    parser of a ``trustpatrol`` sub-command)."""
    parser = argparse.ArgumentParser(prog=prog, description=description, add_help=add_help)
    parser.add_argument("--router", required=True, help="Zenoh endpoint of the router, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--deployment", default=DEFAULT_DEPLOYMENT,
                        help=f"the deployment's name: robots join the authority serving the same one (default "
                             f"{DEFAULT_DEPLOYMENT!r}; one router may carry several)")
    parser.add_argument("--partition", action="append", default=[], metavar="T+D",
                        help="fault injection: drop everything this process sends and receives from sim time T "
                             "for D sim s, as if cut off the router (repeatable; trustpatrol run --fault)")
    parser.add_argument("-v", "--verbose", action="store_true", help="log at debug level")
    add_tls_arguments(parser)
    return parser
