"""The per-host sub-commands: ``trustpatrol authority`` and ``trustpatrol robot``, one process each.

A deployment on several machines runs a router somewhere, ``trustpatrol authority`` on the base station and
``trustpatrol robot --id rN`` on each robot, in any order: a robot needs only its id and the router's
endpoint (and its deployment's name and credentials), and gets everything else from the authority over
Zenoh. The options are the processes' own (``authority/process.py``, ``agents/process.py``), so
``python -m trustpatrol.authority`` and ``python -m trustpatrol.agents`` take the same ones.
"""

from __future__ import annotations

import argparse


def cmd_authority(args: argparse.Namespace) -> int:
    """``trustpatrol authority``: the trust authority of one run; its exit code."""
    from trustpatrol.authority.process import run

    return run(args)


def cmd_robot(args: argparse.Namespace) -> int:
    """``trustpatrol robot``: one robot, joining its deployment's run; its exit code."""
    from trustpatrol.agents.process import run

    return run(args)


def add_commands(sub: argparse._SubParsersAction) -> None:  # noqa: SLF001 - argparse's own type
    """Register ``authority`` and ``robot`` on the ``trustpatrol`` sub-command parser ``sub``."""
    from trustpatrol.agents.options import parser as robot_parser  # the parsers only: no process's modules
    from trustpatrol.authority.options import parser as authority_parser

    authority = sub.add_parser("authority", parents=[authority_parser(add_help=False)],
                               help="the trust authority of one run, on its own host (robots join it)",
                               description=authority_parser().description)
    authority.set_defaults(func=cmd_authority)
    robot = sub.add_parser("robot", parents=[robot_parser(add_help=False)],
                           help="one robot on its own host: joins the run of its deployment's authority",
                           description=robot_parser().description)
    robot.set_defaults(func=cmd_robot)
