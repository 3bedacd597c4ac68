"""The authority's command line (``trustpatrol authority``, ``python -m trustpatrol.authority``) and its
announcement line, apart from the authority itself: the ``trustpatrol`` command (also when it runs a
robot) and the launcher read them without importing the authority's core, its storage or scipy.
"""

from __future__ import annotations

import argparse

from trustpatrol.common.model.strategy import STRATEGY_NAMES
from trustpatrol.common.runtime.options import base_parser

#: The authority's database file in its run folder (``authority/storage.py``).
DB_NAME = "authority.db"
#: The line the authority prints once it announced the run (the launcher's fault injection reads the epoch).
ANNOUNCED = "authority: run announced"


def parser(prog: str = "trustpatrol authority", *, add_help: bool = True) -> argparse.ArgumentParser:
    """The authority's command line: the common options and its own."""
    p = base_parser(prog, "the trustpatrol trust authority: serves one run to the robots that join it",
                     add_help=add_help)
    p.add_argument("--scenario", help="the scenario: a TOML file or a run's scenario.json (default: the shipped "
                                      "museum, the paper's 8 robots: trustpatrol/common/model/scenarios/museum.toml)")
    p.add_argument("--out", required=True, help="the run folder the authority writes its files into")
    p.add_argument("--run-id", help="run id (namespaces every key; default: a new one, or the resumed log's)")
    p.add_argument("--strategy", choices=STRATEGY_NAMES, help="overrides the scenario's strategy")
    p.add_argument("--start-timeout", type=float, default=600.0,
                   help="wall s to wait for every robot to join and declare its token (default 600)")
    p.add_argument("--drain-timeout", type=float, default=10.0, help="wall s to wait for robots to leave")
    p.add_argument("--lead", type=float, default=0.3, help="wall s between RunStart and sim time 0")
    p.add_argument("--resume", action="store_true",
                   help=f"restart after a crash: replay OUT/{DB_NAME} and continue the announced run")
    p.add_argument("--resume-grace", type=float, default=3.0,
                   help="wall s a resumed authority, or one whose router came back, waits for a robot's "
                        "token before counting it lost")
    return p
