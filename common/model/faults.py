"""Faults injected into a run, from the command line: ``--fault r6:kill@600`` (pure).

A spec is ``TARGET:ACTION@T`` or, for a partition, ``TARGET:partition@T+D``; ``T`` and ``D`` are sim seconds,
``TARGET`` is ``authority`` or a robot of the team (``r1``..``rN``). The actions:

* ``kill``: the robot's process is killed (SIGKILL) at ``T`` and stays dead: the fault under study of the
  paper's fail-over (its nodes go to the others). Not for the authority: its death ends the run.
* ``restart``: the process is killed at ``T`` and started again with the same command, at once or, as
  ``restart@T+D``, after ``D`` sim seconds down (Zenoh driver): a robot rejoins its run
  (``authority/core/joins.py``), the authority resumes from its log (``--resume``).
* ``partition``: the process is cut off the router from ``T`` to ``T + D``: everything it would send or
  receive in between is dropped (its reliable messages are resent after), its liveliness token stays.

Which driver runs which: the Zenoh driver all of them; the in-process driver those of a robot
(:data:`INPROCESS_ACTIONS`; a restart there is instantaneous); the authority's restart has no meaning
without processes (the in-process authority never loses its state).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Literal

__all__ = ["ACTIONS", "AUTHORITY", "INPROCESS_ACTIONS", "Fault", "FaultError", "parse_fault", "parse_faults"]

Action = Literal["kill", "restart", "partition"]
ACTIONS: tuple[Action, ...] = ("kill", "restart", "partition")
#: What the in-process driver can inject (robots only).
INPROCESS_ACTIONS: frozenset[str] = frozenset({"kill", "partition", "restart"})
AUTHORITY = "authority"

_SPEC = re.compile(r"^(?P<target>[A-Za-z0-9_.-]+):(?P<action>[a-z]+)@(?P<at>[^+]+)(?:\+(?P<span>.+))?$")


class FaultError(ValueError):
    """A fault spec that cannot be injected (the message names the spec and the problem)."""


@dataclass(frozen=True, slots=True)
class Fault:
    """One fault: ``action`` on ``target`` at sim time ``at_s`` (for ``span_s`` sim seconds: a partition, or the
    time a restarted process stays down)."""

    target: str
    action: Action
    at_s: float
    span_s: float = 0.0
    spec: str = ""

    @property
    def end_s(self) -> float:
        """When a partition ends or a restart starts the process again (``at_s`` for a kill or an instant restart)."""
        return self.at_s + self.span_s

    def active(self, now: float) -> bool:
        """A partition that holds at sim time ``now``."""
        return self.action == "partition" and self.at_s <= now < self.end_s


def _seconds(spec: str, what: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise FaultError(f"--fault {spec}: {what} {text!r} is not a number of sim seconds") from None
    if not math.isfinite(value) or value <= 0.0:
        raise FaultError(f"--fault {spec}: {what} must be a finite number of sim seconds > 0, got {text}")
    return value


def parse_fault(spec: str, robots: Iterable[str], duration_s: float, *, driver: str = "zenoh") -> Fault:
    """Parse and check one spec against the team ``robots`` and the run's ``duration_s``.

    Raises:
        FaultError: a malformed spec, an unknown target or action, a time outside the run, a partition
            without its length (or another action with one), or a fault the driver cannot inject.
    """
    m = _SPEC.match(spec.strip())
    if m is None:
        raise FaultError(f"--fault {spec}: expected TARGET:ACTION@T (or TARGET:partition@T+D), e.g. r6:kill@600")
    target, action, span = m["target"], m["action"], m["span"]
    team = list(robots)
    if target != AUTHORITY and target not in team:
        raise FaultError(f"--fault {spec}: target {target!r} is neither 'authority' nor a robot of the team "
                         f"({team[0]}..{team[-1]})" if team else f"--fault {spec}: the team is empty")
    if action not in ACTIONS:
        raise FaultError(f"--fault {spec}: action {action!r} is not one of {', '.join(ACTIONS)}")
    at = _seconds(spec, "time", m["at"])
    if at >= duration_s:
        raise FaultError(f"--fault {spec}: time {at:g} s is not inside the run (duration {duration_s:g} s)")
    if action == "partition" and span is None:
        raise FaultError(f"--fault {spec}: a partition needs its length: partition@T+D")
    if action == "kill" and span is not None:
        raise FaultError(f"--fault {spec}: only a partition or a restart has a length (+{span})")
    length = _seconds(spec, "length", span) if span is not None else 0.0
    if target == AUTHORITY and action == "kill":
        raise FaultError(f"--fault {spec}: killing the authority ends the run; authority:restart@T kills it and "
                         "resumes it from its log")
    if driver == "inprocess" and (target == AUTHORITY or action not in INPROCESS_ACTIONS):
        raise FaultError(f"--fault {spec}: the in-process driver injects {', '.join(sorted(INPROCESS_ACTIONS))} "
                         "of a robot only (no authority process to restart or cut off)")
    if driver == "inprocess" and action == "restart" and span is not None:
        raise FaultError(f"--fault {spec}: the in-process driver restarts a robot at once (no +{span})")
    return Fault(target, action, at, length, spec.strip())  # type: ignore[arg-type]


def parse_faults(specs: Iterable[str], robots: Iterable[str], duration_s: float, *,
                 driver: str = "zenoh") -> list[Fault]:
    """Every spec parsed (:func:`parse_fault`), in time order; a target's faults must not overlap.

    Raises:
        FaultError: a bad spec, or two faults of one target overlapping (a partition still holding, or a
            fault after a kill).
    """
    team = list(robots)
    faults = sorted((parse_fault(s, team, duration_s, driver=driver) for s in specs), key=lambda f: f.at_s)
    last: dict[str, Fault] = {}
    for fault in faults:
        before = last.get(fault.target)
        if before is not None and (before.action == "kill" or fault.at_s < before.end_s
                                   or fault.at_s == before.at_s):
            raise FaultError(f"--fault {fault.spec}: overlaps --fault {before.spec}")
        last[fault.target] = fault
    return faults
