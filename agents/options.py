"""The robot's command line (``trustpatrol robot``, ``python -m trustpatrol.agents``), apart from the robot
itself: the ``trustpatrol`` command builds every sub-command's parser, and importing this module costs none
of a robot's (or the authority's) modules.
"""

from __future__ import annotations

import argparse

from trustpatrol.common.runtime.options import base_parser


def parser(prog: str = "trustpatrol robot", *, add_help: bool = True) -> argparse.ArgumentParser:
    """The robot's command line: the common options, ``--id``, ``--out`` and ``--join-timeout``."""
    p = base_parser(prog, "one trustpatrol robot: joins the run of its deployment's authority",
                     add_help=add_help)
    p.add_argument("--id", required=True, help="robot id, r1..rN")
    p.add_argument("--out", help="folder for the robot's own files (robots/<id>.*); default: none written")
    p.add_argument("--join-timeout", type=float, default=0.0, metavar="S",
                   help="wall s to wait for the authority (default 0: for ever)")
    return p
