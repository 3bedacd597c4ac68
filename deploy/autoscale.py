"""``--time-scale auto``: find the highest time scale this machine keeps for a scenario, by short probe runs.

A probe is the scenario itself (same map, team, strategy and seed) for as much of its length as
:data:`PROBE_WALL_S` of wall time holds at the candidate scale, at least :data:`PROBE_PERIODS` patrol
periods, run as real processes at that scale; its ``summary.json`` judges it (``faithful``, ``deploy/summary.py``).
The first candidate is :data:`START`; while every probe is faithful the next one is twice as fast, but no
faster than the kept probe's ``headroom_time_scale`` (the scale at which its slowest node move would just
have come in time, had its wall lag stayed the same: ``deploy/summary.py``), which is probed next when it is
lower than a failed scale (a probe kept by luck near the limit says it has no room left). Until
a probe is faithful, an unfaithful one proposes the next, lower
candidate: the scale its summary says would have fitted (``fitting_time_scale``, half the candidate without
one), at most 90 % of the candidate and never below :data:`FLOOR`. That estimate is conservative (a loaded
loop's delays are not all proportional to the scale), so once one probe kept its scale and another did
not, the search bisects between them (geometric mean) until they are within :data:`RESOLUTION` (10 %) or
:data:`MAX_PROBES` probes were made; the result is the highest scale a probe kept (the floor if none did),
once a second probe at it keeps it too (near the limit a run keeps its scale or not by luck: central
museum runs at 800x were faithful in 1 of 3, load 3); if that one fails, the scale counts as failed and
the search goes on below it, for up to :data:`CONFIRMATIONS` such second probes. The
run's own telemetry still judges whether it stayed faithful for its whole length (the load may change).
"""

from __future__ import annotations

import argparse
import logging
import math
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from trustpatrol.common.model.config import Scenario, override
from trustpatrol.common.model.world import build_world

logger = logging.getLogger(__name__)

__all__ = ["AUTO", "CONFIRMATIONS", "FLOOR", "MAX_PROBES", "PROBE_PERIODS", "PROBE_WALL_S", "START", "Calibration",
           "calibrate", "time_scale_arg"]

AUTO = "auto"
#: The first candidate scale (sim s per wall s).
START = 800.0
#: The lowest scale the search proposes.
FLOOR = 10.0
#: Probes at most, and the second probes of a chosen scale on top of them.
MAX_PROBES = 6
CONFIRMATIONS = 2
#: The search ends when the lowest failed scale is within this factor of the highest kept one.
RESOLUTION = 1.1
#: A probe's shortest length in patrol periods: the first period is the start-up, the others are closed by
#: the authority on the robots' watermarks, so a probe exercises the whole event-time path.
PROBE_PERIODS = 3
#: A probe's longest run, wall seconds: the whole scenario where that fits. Three periods held no node move:
#: the museum's central run moves its first at 12 P, and the move's 10 sim s to take effect are what a high
#: scale misses first (12.5 ms at 800x): 3-period probes kept 951x where whole runs failed from 645x.
PROBE_WALL_S = 4.0

Runner = Callable[..., dict[str, Any]]


@dataclass
class Calibration:
    """The chosen scale and the probes that chose it, as ``(scale, faithful, reason)``."""

    time_scale: float
    probes: list[tuple[float, bool | None, str]] = field(default_factory=list)

    def describe(self) -> str:
        """One line: the chosen scale and each probe's verdict."""
        tried = ", ".join(f"{s:g}x {'ok' if ok else 'not faithful'}" for s, ok, _ in self.probes)
        return f"time scale {self.time_scale:g}x (probes: {tried})"


def time_scale_arg(text: str) -> float | str:
    """An argparse type: ``auto`` or a number (its range is the scenario's to check: ``$.time_scale``)."""
    if text.strip().lower() == AUTO:
        return AUTO
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'auto', got {text!r}") from None


def calibrate(scenario: Scenario, *, runner: Runner | None = None, work: Path | None = None,
              start: float = START) -> Calibration:
    """The highest scale a probe of ``scenario`` kept (see the module docstring).

    Args:
        scenario: the run to be made (its ``time_scale`` is ignored).
        runner: ``deploy.launcher.execute_run`` or a stand-in with its signature.
        work: folder for the probes' run folders (default: a temporary one, removed afterwards).
        start: the first candidate.
    """
    if runner is None:
        from trustpatrol.deploy.launcher import execute_run as runner
    periods = PROBE_PERIODS * build_world(scenario).period
    result = Calibration(FLOOR)
    kept, failed = 0.0, math.inf  # the highest scale a probe kept, the lowest one a probe did not
    with tempfile.TemporaryDirectory(prefix="trustpatrol-calibrate-") as tmp:
        root = work or Path(tmp)

        def probe(candidate: float) -> dict[str, Any]:
            probe_s = min(scenario.duration_s, max(periods, PROBE_WALL_S * candidate))
            run = override(scenario, {"time_scale": candidate, "duration_s": probe_s}, source="calibration")
            out = root / f"probe{len(result.probes) + 1}-{candidate:g}x"
            summary = runner(run, out, driver="zenoh", echo=False, warn=False)
            result.probes.append((candidate, summary.get("faithful"), str(summary.get("faithful_reason", ""))))
            logger.info("calibration probe at %gx: faithful %s (%s)", candidate, summary.get("faithful"),
                        summary.get("faithful_reason"))
            return summary

        headroom: dict[float, float] = {}  # a kept scale -> where its slowest node move would have come late
        candidate, confirmed = start, False
        for _ in range(MAX_PROBES + CONFIRMATIONS):
            summary = probe(candidate)
            faithful = summary.get("faithful")
            if faithful:
                kept, confirmed = candidate, candidate == kept
                room = float(summary.get("headroom_time_scale") or math.inf)
                headroom[kept] = min(headroom.get(kept, math.inf), max(room, kept))
            elif candidate == kept:  # a second probe at the chosen scale failed: it was kept by luck
                failed, kept = kept, max((s for s, ok, _ in result.probes if ok and s < kept), default=0.0)
            else:
                failed = candidate
            upper = min(failed, headroom.get(kept, math.inf))  # no probe above a kept one's headroom
            if upper / max(kept, 1e-9) <= RESOLUTION or (not faithful and candidate <= FLOOR):
                if confirmed or not kept:
                    break
                candidate = kept  # near the limit a scale passes by luck: probe the chosen one again
            elif kept and upper == math.inf:  # every probe kept its scale so far: try twice as fast
                candidate = 2.0 * kept
            elif kept and upper < failed:  # the kept probe's headroom: where it says the limit is
                candidate = upper
            elif kept:  # between a kept and a failed scale: halfway, on a log scale
                candidate = math.sqrt(kept * failed)
            else:
                fitting = float(summary.get("fitting_time_scale") or 0.0)
                candidate = max(FLOOR, min(0.9 * candidate, fitting or candidate / 2.0))
    result.time_scale = kept or FLOOR
    return result
