"""Faults of a multi-process run (``trustpatrol run --fault ...``), played by the launcher on the run's sim clock.

The specs are parsed and checked by ``common/model/faults.py``. Partitions are the processes' own business:
the launcher passes each its windows (``--partition T+D``) when it starts it, and its shell drops its
traffic while one holds. Kills and restarts are the launcher's: it reads the run's epoch from the
authority's announcement line (``authority/process.py``: ``ANNOUNCED``; a resumed authority keeps it),
waits for each fault's sim time on that clock and sends SIGKILL; a restart then starts the process again
with the same command (a robot rejoins, the authority resumes from its log with ``--resume``). Each fault
played is logged (``summary.json`` ``faults``: the sim time of the kill and, for a restart, of the
process's ready line again; None if the run ended first: a robot that restarts slower than the run has left
is stopped again, not waited for).
"""

from __future__ import annotations

import asyncio
import logging
import time
from typing import Any, Protocol

from trustpatrol.authority.options import ANNOUNCED
from trustpatrol.common.model.faults import Fault

log = logging.getLogger(__name__)

__all__ = ["Processes", "partitions_of", "play"]


class Processes(Protocol):
    """What the faults act on: the launcher's ``Launch`` (its children by name, a kill, a restart)."""

    children: dict[str, Any]
    fault_log: list[dict[str, Any]]

    async def kill(self, name: str) -> int | None: ...

    async def respawn(self, name: str) -> bool: ...


def partitions_of(faults: list[Fault], name: str) -> list[str]:
    """The ``--partition`` options of process ``name``."""
    return [arg for f in faults if f.target == name and f.action == "partition"
            for arg in ("--partition", f"{f.at_s:g}+{f.span_s:g}")]


def _epoch(line: str) -> tuple[float, float]:
    fields = dict(part.split("=", 1) for part in line.split() if "=" in part)
    return float(fields["epoch"]), float(fields["time_scale"])


async def play(launch: Processes, faults: list[Fault]) -> None:
    """Play the kills and restarts of ``faults`` (time order) on ``launch``'s processes; log every fault."""
    for fault in faults:
        if fault.action == "partition":
            launch.fault_log.append({"spec": fault.spec, "target": fault.target, "action": fault.action,
                                     "at_s": fault.at_s, "span_s": fault.span_s, "how": "dropped in the bus"})
    timed = [f for f in faults if f.action != "partition"]
    if not timed:
        return
    authority = launch.children["authority"]
    await authority.seen(ANNOUNCED).wait()
    epoch, scale = _epoch(authority.lines[ANNOUNCED])

    def sim_now() -> float:
        return (time.time() - epoch) * scale

    for fault in timed:
        await asyncio.sleep(max(0.0, epoch + fault.at_s / scale - time.time()))  # the fault's instant
        entry: dict[str, Any] = {"spec": fault.spec, "target": fault.target, "action": fault.action,
                                 "at_s": fault.at_s}
        code = await launch.kill(fault.target)
        entry.update(killed_at_s=sim_now(), exit_code=code)
        log.warning("fault %s: %s killed at sim %.1f s", fault.spec, fault.target, entry["killed_at_s"])
        if fault.action == "restart":
            await asyncio.sleep(fault.span_s / scale)  # restart@T+D: down for D sim s (0: at once)
            if await launch.respawn(fault.target):
                entry["back_at_s"] = sim_now()
                log.warning("fault %s: %s started again, ready at sim %.1f s", fault.spec, fault.target,
                            entry["back_at_s"])
            else:
                entry["back_at_s"] = None
                log.warning("fault %s: the run ended before %s was back", fault.spec, fault.target)
        launch.fault_log.append(entry)
