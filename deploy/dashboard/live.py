"""Live mode: one more Zenoh client on the run's key space, that only listens.

It finds the run (``--run-id``, else the first run whose authority speaks on
``trustpatrol/@v1/*/from/authority/control`` or ``.../assignment``: a RunStart, or the owner table it
publishes every period, so a dashboard attached mid-run finds it within one period), then subscribes to
everything of that run (``trustpatrol/@v1/<run>/**``, for the rates of every channel) and to its
liveliness tokens, and hands each message to a :class:`~trustpatrol.deploy.dashboard.feed.LiveFeed`. A
RunStart of another run id later (a new run on the same router) starts a new feed.

It never publishes, answers no query and declares no token: the run cannot tell it is there. Zenoh's
callbacks only hand samples to the event loop (``common/runtime/bus.py``) into a bounded inbox that drops
(and counts) what does not fit, so a slow dashboard loses its own samples and never holds up the router.

The run's scenario (the map above all) comes from the run folder's ``scenario.json`` when a run folder is
given (the launcher writes it before any process starts), else from ``--scenario``, else the shipped
museum scenario with the RunStart's strategy, duration and time scale.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zenoh

from trustpatrol.common.model.config import Scenario, default_scenario_path, load_scenario, override
from trustpatrol.common.model.world import build_world
from trustpatrol.common.runtime.message_bus import MessageBus, MessageSubscription
from trustpatrol.common.runtime.run_files import load_run_scenario
from trustpatrol.common.runtime.subscriptions import Subscription
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.messages import AnyMessage, RunStart
from trustpatrol.deploy.dashboard.feed import LiveFeed
from trustpatrol.deploy.dashboard.scene import build_scene

log = logging.getLogger(__name__)

#: Where a run's authority announces itself, whatever the run id.
DISCOVERY = (f"{keys.PREFIX}/*/from/{keys.AUTHORITY_ID}/control", f"{keys.PREFIX}/*/from/{keys.AUTHORITY_ID}/assignment")
#: Samples the dashboard's inbox holds before it drops (a subscription's own bounded inbox).
INBOX = 20_000


class LiveSource:
    """The dashboard's Zenoh client and the feed of the run it watches."""

    mode = "live"

    def __init__(self, endpoint: str, *, run_id: str | None = None, run_dir: Path | None = None,
                 scenario_path: Path | None = None, reference: dict[str, Any] | None = None,
                 clock: Callable[[], float] = time.time, config: zenoh.Config | None = None) -> None:
        self.endpoint = endpoint
        self.config = config  # e.g. mutual TLS (common/runtime/tls.py); None: a plain client of endpoint
        self.run_id = run_id
        self.run_dir = run_dir
        self.scenario_path = scenario_path
        self.reference = reference
        self.clock = clock
        self.feed: LiveFeed | None = None
        self.generation = 0
        self.status = f"connecting to {endpoint}"
        self._mbus: MessageBus | None = None
        self._subs: list[MessageSubscription | Subscription[Any]] = []
        self._tasks: list[asyncio.Task[None]] = []

    async def run(self) -> None:
        """Connect, find the run and feed it until cancelled."""
        async with MessageBus.open(connect=[self.endpoint], name="dashboard", config=self.config) as mbus:
            self._mbus = mbus
            try:
                if self.run_id is not None:
                    self._attach(self.run_id, None)
                    await asyncio.Event().wait()
                self.status = f"waiting for a run on {self.endpoint}"
                await asyncio.gather(*(self._discover(mbus.subscribe(expr, maxsize=100)) for expr in DISCOVERY))
            finally:
                self._detach()

    async def _discover(self, sub: MessageSubscription) -> None:
        try:
            async for key, msg in sub:
                run = keys.parse(key).run
                if self.feed is None or (run != self.feed.run_id and isinstance(msg, RunStart)) or (
                        run != self.feed.run_id and self.feed.ended):
                    self._attach(run, msg)
        finally:
            sub.close()

    def _attach(self, run: str, first: AnyMessage | None) -> None:
        """Watch run ``run`` from now on (``first``: the message that revealed it, fed first)."""
        assert self._mbus is not None
        self._detach()
        scenario, source = self._scenario(first)
        scene = build_scene(scenario, build_world(scenario), reference=self.reference, source=source)
        feed = LiveFeed(scene, run)
        if first is not None:
            key = keys.control(run) if isinstance(first, RunStart) else keys.assignment(run)
            feed.on_message(key, first, self.clock())
        self.feed = feed
        self.generation += 1
        self.status = f"watching run {run}"
        log.info("dashboard: watching run %s (scenario: %s)", run, source)
        messages = self._mbus.subscribe(keys.run_all(run), maxsize=INBOX)
        tokens = self._mbus.bus.subscribe_liveliness(keys.alive_all(run), history=True, maxsize=1000)
        self._subs = [messages, tokens]
        self._tasks = [asyncio.create_task(self._pump(messages, feed), name=f"dashboard {run}"),
                       asyncio.create_task(self._tokens(tokens, feed), name=f"dashboard tokens {run}")]

    def _detach(self) -> None:
        for task in self._tasks:
            task.cancel()
        for sub in self._subs:
            sub.close()
        self._tasks, self._subs = [], []

    async def _pump(self, sub: MessageSubscription, feed: LiveFeed) -> None:
        async for key, msg in sub:
            feed.on_message(key, msg, self.clock())

    async def _tokens(self, sub: Subscription[Any], feed: LiveFeed) -> None:
        async for event in sub:
            try:
                participant = keys.parse(event.key).sender
            except ValueError:
                continue
            feed.on_alive(participant, event.alive, self.clock())

    def _scenario(self, first: AnyMessage | None) -> tuple[Scenario, str]:
        if self.run_dir is not None and (self.run_dir / "scenario.json").exists():
            path = self.run_dir / "scenario.json"
            return load_run_scenario(path), str(path)
        if self.scenario_path is not None:
            return load_run_scenario(self.scenario_path), str(self.scenario_path)
        base = load_scenario(default_scenario_path())
        if isinstance(first, RunStart):
            updates = {"strategy": first.strategy, "duration_s": first.duration_s, "time_scale": first.time_scale}
            base = override(base, updates, strict=False, source="RunStart")
        return base, "shipped museum scenario (give the run folder or --scenario for the run's own map)"

    def counters(self) -> dict[str, Any]:
        """The dashboard's own bus: malformed messages and samples its inbox dropped."""
        if self._mbus is None:
            return {}
        counters = self._mbus.counters
        dropped = sum(s.dropped for s in self._subs)
        return {"malformed": counters["malformed"], "dropped": dropped}

    def snapshot(self) -> dict[str, Any]:
        """The page's starting document (a waiting page before a run is found)."""
        if self.feed is None:
            return {"mode": "live", "scene": None, "status": self.status}
        doc = self.feed.snapshot(self.clock())
        doc["status"] = self.status
        doc["health"].update(self.counters())
        return doc

    def cursor(self) -> dict[str, int]:
        """The cursor of a page that has the current feed's snapshot."""
        return self.feed.cursor() if self.feed is not None else {}

    def delta(self, cursor: dict[str, int]) -> tuple[dict[str, Any] | None, dict[str, int]]:
        """What the current feed heard after ``cursor`` (None: send a snapshot); before a run, the status."""
        if self.feed is None:
            return {"status": self.status}, cursor
        out, cursor = self.feed.delta(cursor, self.clock())
        if out is not None:
            out["health"].update(self.counters())
        return out, cursor
