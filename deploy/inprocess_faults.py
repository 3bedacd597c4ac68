"""Faults in the in-process driver: a robot killed or cut off at a sim time, in virtual time (deterministic).

The faults are one more "core" of the discrete-event loop (``FaultCore``, ranked after every robot): its
deadlines are the faults' instants. At a kill, the robot's core is replaced by a :class:`_Dead` stand-in
(messages to it vanish, it has no timer) and the authority is told at that instant (``on_robot_lost``: the
Zenoh driver's liveliness does it a few wall milliseconds later). During a partition the robot runs behind a
:class:`_Cut` proxy: it keeps patrolling on its timers, but what it sends and what is sent to it is dropped;
its reliable messages are resent after the partition heals, as in the Zenoh driver. A killed robot's files
hold what it did until its death. A restart is a kill and, at the same instant, a new core that joins the
run as the Zenoh robot does (the authority's join ask, ``agents/core/rejoin.py``) and whose return the
authority is told (``on_robot_back``); the robot's files are then its second life's.
"""

from __future__ import annotations

import logging
from typing import Any, Protocol

from trustpatrol.agents.core.rejoin import take_up
from trustpatrol.agents.core.robot_core import RobotCore
from trustpatrol.authority.core.joins import Joins
from trustpatrol.common.model.faults import Fault
from trustpatrol.common.wire.messages import JoinRequest

log = logging.getLogger(__name__)

__all__ = ["FAULT_CORE", "FaultCore", "Driver"]


class Driver(Protocol):
    """The parts of ``deploy.inprocess.InProcessRun`` the faults act on."""

    cores: dict[str, Any]
    robots: dict[str, Any]
    authority: Any
    scenario: Any
    world: Any
    run_id: str
    batch_poses: bool
    _rank: dict[str, int]
    _deadline: dict[str, float | None]

    def _reschedule(self, core_id: str) -> None: ...

#: The fault core's id in the driver's core table (not a participant id: nothing is ever sent to it).
FAULT_CORE = "@faults"


class _Dead:
    """What is left of a killed robot: it hears nothing and does nothing."""

    def __init__(self, robot_id: str) -> None:
        self.node_id = robot_id
        self.dropped = 0

    def on_message(self, msg: Any, now: float) -> list[Any]:
        self.dropped += 1
        return []

    def on_timer(self, now: float) -> list[Any]:
        return []

    def next_deadline(self) -> float | None:
        return None


class _Cut:
    """A robot cut off the network: its timers run, its inputs and outputs are dropped (counted)."""

    def __init__(self, core: Any) -> None:
        self.core = core
        self.node_id = core.node_id
        self.dropped = 0

    def on_message(self, msg: Any, now: float) -> list[Any]:
        self.dropped += 1
        return []

    def on_timer(self, now: float) -> list[Any]:
        actions = self.core.on_timer(now)
        self.dropped += len(actions)
        return []

    def next_deadline(self) -> float | None:
        return self.core.next_deadline()


class FaultCore:
    """Plays ``faults`` on ``run`` (see the module docstring); :attr:`log` says what it did."""

    node_id = FAULT_CORE

    def __init__(self, run: Driver, faults: list[Fault]) -> None:
        self._run = run
        events = [(f.at_s, 0, i, f) for i, f in enumerate(faults)]
        events += [(f.end_s, 1, i, f) for i, f in enumerate(faults) if f.action == "partition"]
        self._events = sorted(events, key=lambda e: e[:3])
        self._cut: dict[str, _Cut] = {}
        self.log: list[dict[str, Any]] = []

    @classmethod
    def install(cls, run: Driver, faults: list[Fault]) -> FaultCore:
        """Add the fault core to ``run``'s cores (after every robot: at an instant, the robots move first)."""
        core = cls(run, faults)
        if any(f.action == "restart" for f in faults):
            Joins.open(run.authority, run.run_id)
            run.authority.joins.incarnations.update(dict.fromkeys(run.robots, 1))  # every first life joined
        run.cores[FAULT_CORE] = core
        run._rank[FAULT_CORE] = len(run._rank)  # noqa: SLF001 - the driver's own table, extended once
        return core

    def next_deadline(self) -> float | None:
        return self._events[0][0] if self._events else None

    def on_message(self, msg: Any, now: float) -> list[Any]:
        return []

    def on_timer(self, now: float) -> list[Any]:
        actions: list[Any] = []
        while self._events and self._events[0][0] <= now:
            _, healing, _, fault = self._events.pop(0)
            actions += self._heal(fault, now) if healing else self._strike(fault, now)
        return actions

    def _strike(self, fault: Fault, now: float) -> list[Any]:
        run, rid = self._run, fault.target
        entry: dict[str, Any] = {"spec": fault.spec, "target": rid, "action": fault.action, "at_s": fault.at_s}
        self.log.append(entry)
        if fault.action == "partition":
            self._cut[rid] = run.cores[rid] = _Cut(run.robots[rid])
            entry["span_s"] = fault.span_s
            return []
        run.cores[rid] = _Dead(rid)
        run._deadline[rid] = None  # noqa: SLF001 - its timers in the driver's heap become stale
        entry["killed_at_s"] = now
        log.info("fault %s: %s killed at %.1f s", fault.spec, rid, now)
        actions = run.authority.on_robot_lost(rid, now)
        if fault.action == "restart":
            actions += self._rejoin(rid, now)
            entry["back_at_s"] = now
        return actions

    def _rejoin(self, rid: str, now: float) -> list[Any]:
        """A new core for ``rid`` joins the run at ``now``, as a restarted robot process does."""
        run = self._run
        welcome, _ = run.authority.on_ask("join", JoinRequest(sender=rid, seq=0, t=0.0), now)
        world = run.world
        core = RobotCore(rid, world.graph, world.partition, run.scenario, world=world)
        core.batch_poses = run.batch_poses
        actions = take_up(core, welcome, now)
        run.robots[rid] = run.cores[rid] = core
        run._reschedule(rid)  # noqa: SLF001 - the new core's first deadline
        return actions + run.authority.on_robot_back(rid, now)

    def _heal(self, fault: Fault, now: float) -> list[Any]:
        cut = self._cut.pop(fault.target)
        self._run.cores[fault.target] = cut.core
        next(e for e in self.log if e["spec"] == fault.spec)["dropped"] = cut.dropped
        return []
