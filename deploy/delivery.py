"""Who hears what: the one routing table both drivers follow.

The Zenoh shells subscribe to exactly these channels (see ``agents/robot.py`` and
``authority/process.py``); the in-process driver delivers by the same rules, so the two drivers run the
cores on the same message flow.
"""

from __future__ import annotations

from collections.abc import Iterable

from trustpatrol.common.wire.keys import AUTHORITY_ID
from trustpatrol.common.wire.contract import Send


def receivers(action: Send, robots: Iterable[str], *, local_monitors: bool) -> list[str]:
    """The participants that receive ``action`` (the sender is never among them).

    Args:
        action: what a core sent.
        robots: every robot id of the run.
        local_monitors: whether robots listen to each other's visits (local strategy).
    """
    sender = action.msg.sender
    robots = [r for r in robots if r != sender]
    channel = action.channel
    if channel == "visit":
        out = [AUTHORITY_ID] + (robots if local_monitors else [])
    elif channel in ("observation", "heartbeat", "pose"):
        out = [AUTHORITY_ID] if channel == "observation" else []
    elif channel == "task":
        out = [action.to] + ([AUTHORITY_ID] if action.to != AUTHORITY_ID else [])
    elif channel in ("ack", "assist"):
        out = [action.to]
    elif channel in ("assignment", "control"):
        out = robots
    else:  # pragma: no cover - Send validates its channel
        raise ValueError(f"unknown channel {channel!r}")
    return [r for r in out if r != sender]
