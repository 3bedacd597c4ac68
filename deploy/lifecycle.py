"""Start-up and teardown of a multi-process run, as ``summary.json`` reports them (``lifecycle``).

* ``startup_s``: from the command's start to RunStart (the authority's epoch, sim time 0). The command's
  start is the start of the ``trustpatrol`` process (``/proc``) when the command line runs the launcher,
  so the interpreter's own start and imports count; a run started through the API or a sweep counts from
  its launch.
* ``teardown_s``: from the run's end (RunStart + duration / time scale, wall) until the launcher is done:
  every process stopped and the files merged into the summary.
* ``launch_s``: when the launcher started (the command's own imports and checks before it);
  ``router_ready_s``, ``authority_ready_s``, ``robots_ready_s``: when the router, the authority and the
  last robot printed their ready lines, and ``warm_parent_ready_s`` when the warm parent could fork, from
  the command's start; ``stopped_s`` when every process had exited (the rest of teardown is the merge);
* ``forked``: whether the authority and the robots were forked from the warm parent
  (``deploy/forkserver.py``) instead of spawned; ``processes``: how many the launcher started.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["Timeline", "process_start", "run_start_of"]


def process_start() -> float | None:
    """The wall time (epoch s) this process started, from ``/proc`` (to 10 ms); None where it cannot be read."""
    try:
        with open("/proc/self/stat", encoding="ascii") as handle:
            ticks = int(handle.read().rsplit(")", 1)[1].split()[19])  # field 22, starttime, after the comm
        with open("/proc/uptime", encoding="ascii") as handle:
            uptime = float(handle.read().split()[0])
    except (OSError, ValueError, IndexError):
        return None
    return time.time() - (uptime - ticks / os.sysconf("SC_CLK_TCK"))


def run_start_of(out: Path) -> float | None:
    """The RunStart epoch (wall s of sim time 0) the authority of run folder ``out`` recorded; None if none."""
    try:
        epoch = json.loads((out / "authority.json").read_text())["wall_clock"]["epoch"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return float(epoch) if isinstance(epoch, (int, float)) else None


@dataclass
class Timeline:
    """The wall times (epoch s) of one run's phases, marked as they happen."""

    start: float = field(default_factory=time.time)
    marks: dict[str, float] = field(default_factory=dict)

    def mark(self, name: str) -> None:
        """``name`` happened now."""
        self.marks[name] = time.time()

    def section(self, run_start: float | None, play_s: float, done: float, **extra: Any) -> dict[str, Any]:
        """The summary's ``lifecycle``: ``run_start`` is the RunStart epoch (None: the run never started),
        ``play_s`` the run's wall length, ``done`` when the launcher finished."""
        since = {f"{name}_s": at - self.start for name, at in self.marks.items()}
        if run_start is None:
            return {"startup_s": None, "teardown_s": None, **since, **extra}
        return {"startup_s": run_start - self.start, "teardown_s": done - (run_start + play_s), **since,
                "command_start": self.start, "run_start": run_start, **extra}
