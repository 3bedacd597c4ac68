"""The in-process driver: every core of a run in one process, an in-memory bus, virtual time.

A discrete-event loop: the next thing to happen is either the earliest message in flight or the earliest
deadline a core asked for; time jumps straight to it. Deterministic for a seed (ties are broken by
arrival order and robot order), and the reference the multi-process runs are checked against.
"""

from __future__ import annotations

import heapq
import itertools
import logging
import os
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents.core.robot_core import RobotCore
from authority.core.authority_core import AuthorityCore
from common.config import Scenario
from common.keys import AUTHORITY_ID
from common.protocol import Ask, Send
from common.world import World, build_world
from deploy.delivery import receivers

log = logging.getLogger(__name__)

#: Safety valve: a core that keeps asking for the same instant is a bug, not a simulation.
MAX_EVENTS_AT_ONE_INSTANT = 100_000


@dataclass
class InProcessRun:
    """One run of the protocol cores in virtual time."""

    scenario: Scenario
    run_id: str = "inprocess"
    latency: float = 0.0
    world: World | None = None
    counters: Counter = field(default_factory=Counter)

    def __post_init__(self) -> None:
        self.world = self.world or build_world(self.scenario)
        graph, partition = self.world.graph, self.world.partition
        self.authority = AuthorityCore(graph, partition, self.scenario)
        self.robots = {r: RobotCore(r, graph, partition, self.scenario) for r in partition.robots()}
        self.cores: dict[str, Any] = {AUTHORITY_ID: self.authority, **self.robots}
        self._local = self.scenario.strategy == "local"
        self._inflight: list[tuple[float, int, str, Any]] = []
        self._order = itertools.count()
        self.now = 0.0
        self.wall_s = 0.0

    # -- message plumbing -------------------------------------------------------------------------
    def _dispatch(self, sender: str, actions: list[Any], now: float) -> None:
        for action in actions:
            if isinstance(action, Ask):
                self.counters["asks"] += 1
                answer, more = self.authority.on_ask(action.target, action.msg, now)
                if answer is not None:
                    self._post(now, sender, answer)
                self._dispatch(AUTHORITY_ID, more, now)
                continue
            assert isinstance(action, Send)
            self.counters["published"] += 1
            for receiver in receivers(action, self.robots, local_monitors=self._local):
                if receiver in self.cores:
                    self._post(now + self.latency, receiver, action.msg)

    def _post(self, at: float, receiver: str, msg: Any) -> None:
        heapq.heappush(self._inflight, (at, next(self._order), receiver, msg))

    def _next_timer(self) -> tuple[float, str] | None:
        best: tuple[float, str] | None = None
        for core_id, core in self.cores.items():
            deadline = core.next_deadline()
            if deadline is not None and (best is None or deadline < best[0]):
                best = (deadline, core_id)
        return best

    # -- the loop ---------------------------------------------------------------------------------
    def run(self) -> InProcessRun:
        """Run from sim time 0 to ``scenario.duration_s``; returns self for chaining."""
        started = time.perf_counter()
        duration = self.scenario.duration_s
        self._dispatch(AUTHORITY_ID, self.authority.announce(self.run_id, 0.0, 1.0), 0.0)
        last_t, same_t = -1.0, 0
        while True:
            timer = self._next_timer()
            msg_t = self._inflight[0][0] if self._inflight else None
            if msg_t is not None and (timer is None or msg_t <= timer[0]):
                t, _, receiver, msg = heapq.heappop(self._inflight)
                if t > duration:
                    break
                self.now = max(self.now, t)
                self.counters["delivered"] += 1
                self._dispatch(receiver, self.cores[receiver].on_message(msg, self.now), self.now)
            elif timer is not None:
                t, core_id = timer
                if t > duration:
                    break
                self.now = max(self.now, t)
                self._dispatch(core_id, self.cores[core_id].on_timer(self.now), self.now)
            else:
                break
            if self.now == last_t:
                same_t += 1
                if same_t > MAX_EVENTS_AT_ONE_INSTANT:
                    raise RuntimeError(f"no progress at sim time {self.now}: a core keeps asking for it")
            else:
                last_t, same_t = self.now, 0
        self.now = duration
        self.wall_s = time.perf_counter() - started
        return self

    def write(self, out: Path) -> dict[str, Any]:
        """Write the same result files as a multi-process run; returns the summary."""
        from deploy import results

        out.mkdir(parents=True, exist_ok=True)
        pid = os.getpid()
        results.write_authority(out, self.authority, self.now)
        for robot in self.robots.values():
            results.write_robot(out, robot, pid=pid, bus_counters={})
        meta = {"driver": "inprocess", "run_id": self.run_id, "wall_s": self.wall_s,
                "time_scale": None, "seed": self.scenario.seed, "duration_s": self.scenario.duration_s,
                "messages": {"published": self.counters["published"],
                             "received": self.counters["delivered"], "malformed": 0}}
        return results.merge_summary(out, meta)
