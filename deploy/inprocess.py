"""The in-process driver: every core of a run in one process, an in-memory bus, virtual time.

A discrete-event loop: the next thing to happen is either the earliest message in flight or the earliest
deadline a core asked for; time jumps straight to it. Deterministic for a seed, and the reference the
multi-process runs are checked against.

Every delivery happens at its sending instant (the bus has no latency). Order at one instant t: first
the messages sent at t in sending order, then the timers due at t (earliest deadline, ties in core order:
authority, r1, r2, ...; messages they send at t are delivered before the next timer), and only then the
asks (trust queries, assist claims) sent at t, in sending order. A query thus sees every observation sent at the
same instant, also by robots whose checks come later in the order: in the real processes the robots'
simultaneous checks run in parallel and the authority answers a query only after the burst of
publications ahead of it (a query is a round trip through the router, a publication one way). The
Zenoh authority answers local monitors' asks as of their stamps, which is this order
(``authority/core/ask_order.py``); an ask it defers is answered by a ``Reply`` delivered as a message
(here every ask finds its conditions met at its instant: none is deferred, ``counters["asks_deferred"]``).

The event loop keeps the cores' deadlines in a ``TimerQueue`` (``deploy/timer_queue.py``) and re-reads a core's
``next_deadline()`` only after calling it (a pure core changes only when called). Messages and asks in flight are
all due at the current instant, so two FIFO queues hold them (a heap keyed by sending order gave the same order, at
a log-n push and pop per delivery). Robots are run with ``batch_poses``: nobody receives poses, so their 1 Hz
samples are no timer events; the robots record the same samples when they next run. Nobody receives the authority's
period ``trust_report`` either: it is not built (``seq_only_reports``), only its sequence number taken.

Acknowledgements are applied at once, not queued: when a core sends an ``Ack``, its receiver's
``on_message`` (a robot's: ``take_ack``, which leaves the pose samples due to its next event) gets it within
the sender's event and the receiver's deadline is read again (an Ack that
names a hole in the robot's visits, which makes the robot resend at once, is queued as any message; holes
come only from faults, in-process). The acks keep
their semantics (every reliable message is still tracked, acknowledged and timed; duplicates and
stale acks are still counted; a cut-off or dead robot still drops them) and the decisions and logs stay
the same: an Ack changes only its receiver's reliable sender (the message leaves it and gives a round-trip
sample, here always 0 as every delivery is instant) and answers nothing, and it is only applied earlier
within the same instant's messages, never before the message it acknowledges was sent, and always
before that instant's timers and asks, which are the only readers of what is still outstanding (window
pushes, retransmissions). A message the receiver sends in between may start with the timeout after that
sample rather than before it; that timer never runs out (its ack comes at the same instant), so only an
idle wake-up can move. Queued, an ack cost a loop turn and a route lookup per reliable message.

A robot's visit report that nothing waits ahead of in the queue (the last thing its timer event sent) is
delivered to the authority within that event (``_visit_at_once``), as the next loop turn would have done:
``authority_core.take_visit`` takes it, and when all the authority sends is a plain Ack (every visit
in-process but after faults) the Ack is not built: its seq is taken and ``robot_core.take_plain_ack``
applies it, and neither the authority's deadline nor, a second time, the robot's is read (cProfile of
central before: per visit a loop turn, two ``_dispatch``, an Ack and a Send built, ``_apply_ack``, and
three deadline reads). The other receivers' copies (local monitors) are delivered right after it
(``_copies_at_once``), before anything the authority sent in reply, as the next loop turns would have done
(local: seven loop turns per visit).

A visit report heard by a robot goes to ``robot_core.hear_visit``: when no check of its local monitor waits
or is due, only the monitor's records change, and the robot's deadline is not read again (local: 6,902 of
the run's 10,295 deadline reads were after heard visits). ``_copies_at_once`` first offers each copy to
``local_monitor.hear_copy``, which takes that case in one call.
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import time
from collections import Counter, deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from trustpatrol.agents.core.local_monitor import hear_copy
from trustpatrol.agents.core.robot_core import RobotCore, hear_visit, take_ack, take_plain_ack
from trustpatrol.authority.core.authority_core import AuthorityCore, take_visit
from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.world import World, build_world
from trustpatrol.common.wire import channels
from trustpatrol.common.wire.channels import AUTHORITY_ID
from trustpatrol.common.wire.contract import DEFERRED, Ask, Send
from trustpatrol.common.wire.messages import Ack, VisitReport
from trustpatrol.deploy.inprocess_faults import FaultCore
from trustpatrol.deploy.timer_queue import TimerQueue

log = logging.getLogger(__name__)

#: The message types the loop tests by identity, as Final names: compiled, a Final is a C static, an imported name
#: a lookup in the module's globals per test.
_ACK: Final = Ack
_VISIT_REPORT: Final = VisitReport

#: Safety valve: a core that keeps asking for the same instant is a bug, not a simulation.
MAX_EVENTS_AT_ONE_INSTANT: Final = 100_000


@dataclass
class InProcessRun:
    """One run of the protocol cores in virtual time."""

    scenario: Scenario
    run_id: str = "inprocess"
    world: World | None = None
    #: poses have no receivers (common/wire/channels.py): let the robots record them without timer events
    batch_poses: bool = True
    #: trust reports have no receivers either: the authority takes their sequence numbers without building them
    seq_only_reports: bool = True
    counters: Counter = field(default_factory=Counter)
    #: robot kills and partitions at sim times (common/model/faults.py; played by deploy/inprocess_faults.py)
    faults: list[Any] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.world = self.world or build_world(self.scenario)
        graph, partition = self.world.graph, self.world.partition
        self.authority = AuthorityCore(graph, partition, self.scenario, world=self.world)
        self.robots = {r: RobotCore(r, graph, partition, self.scenario, world=self.world) for r in partition.robots()}
        for robot in self.robots.values():
            robot.batch_poses = self.batch_poses
        self._reporter = self.authority.reporter
        self._reporter.seq_only = self.seq_only_reports
        self.cores: dict[str, Any] = {AUTHORITY_ID: self.authority, **self.robots}
        self._policy = self.scenario.policy
        self._robot_ids = list(self.robots)
        self._routes: dict[tuple[str, str, str | None], list[str]] = {}  # (channel, sender, to) -> receivers
        self._hearers: dict[str, list[str]] = {}  # channel -> who hears it (an addressee aside)
        self._rank = {core_id: i for i, core_id in enumerate(self.cores)}
        #: (receiver, message) and (asker, ask) sent at the current instant, in sending order
        self._messages: deque[tuple[str, Any]] = deque()
        self._asks: deque[tuple[str, Ask]] = deque()
        self._deadline: dict[str, float | None] = {}  # each core's deadline as last read
        self._timers = TimerQueue([], self._deadline)  # their entries, ties in core order (made again by _run)
        self.now = 0.0
        self.wall_s = 0.0
        self.acks_at_once = self.acks_to_authority = 0  # delivered by _apply_ack (and by _visit_at_once)
        #: messages and asks the cores sent; plain ints while it runs (a ``Counter`` defines ``__delitem__``, so
        #: ``counters[k] += 1`` went through a Python-level ``__setitem__``: 2.8 % of a central museum run, callgrind)
        self.sent = self.asks_sent = 0
        self.visits_at_once = self.copies_at_once = 0  # delivered by _visit_at_once to the authority, to robots
        self.fault_core = FaultCore.install(self, self.faults) if self.faults else None

    # -- message plumbing -------------------------------------------------------------------------
    def _dispatch(self, sender: str, actions: list[Any]) -> None:
        """Queue the messages and asks ``sender`` just sent, for delivery at the current instant."""
        routes, post = self._routes, self._messages.append
        for action in actions:
            if type(action) is not Send:
                if isinstance(action, Ask):  # answered after this instant's messages and timers (see _ask)
                    self.asks_sent += 1
                    self._asks.append((sender, action))
                else:  # a Reply: the answer to an ask the authority had deferred
                    post((action.to, action.msg))
                continue
            self.sent += 1
            msg = action.msg
            key = (action.channel, msg.sender, action.to)
            route = routes.get(key)
            if route is None:  # who hears it depends on channel, sender and receiver only (the channel table)
                route = routes[key] = self._route(*key)
            kind = type(msg)
            if kind is _ACK and not msg.hole:  # applied at once, not queued (see the module docstring)
                for receiver in route:
                    self._apply_ack(receiver, msg)
                continue
            if (kind is _VISIT_REPORT and route and route[0] == AUTHORITY_ID and not self._messages
                    and action is actions[-1] and type(self.cores[sender]) is RobotCore
                    and type(self.authority) is AuthorityCore):  # not a wrapper (a durable one records messages)
                self._visit_at_once(sender, msg, route)
                continue
            for receiver in route:
                post((receiver, msg))

    def _visit_at_once(self, sender: str, msg: VisitReport, route: list[str]) -> None:
        """Deliver a robot's visit report at once, as the next messages in the queue (nothing waits ahead of it):
        to the authority, then to the other receivers (see the module docstring)."""
        self.visits_at_once += 1
        more = take_visit(self.authority, msg, self.now)
        if more is None:  # a plain Ack, not built: applied to its receiver, whose deadline its caller reads
            self.sent += 1
            self.acks_at_once += 1
            take_plain_ack(self.cores[sender], msg.sender, msg.seq, self.now)
        else:
            if more:  # queued, and so delivered after the copies below, as if these had been queued first
                self._dispatch(AUTHORITY_ID, more)
            self._reschedule(AUTHORITY_ID)
        if len(route) > 1:
            self._copies_at_once(msg, route[1:])

    def _copies_at_once(self, msg: VisitReport, receivers: list[str]) -> None:
        """The local monitors' copies of a visit report, delivered one after the other as the loop would."""
        now, cores = self.now, self.cores
        self.copies_at_once += len(receivers)
        for receiver in receivers:
            core = cores[receiver]
            if type(core) is RobotCore:
                if hear_copy(core.monitor, msg, now):  # hear_visit's fast path in one call: its deadline stayed
                    continue
                actions = hear_visit(core, msg, now)
                if actions is None:  # its deadline stayed
                    continue
            else:
                actions = core.on_message(msg, now)
            if actions:
                self._dispatch(receiver, actions)
            self._reschedule(receiver)

    def _apply_ack(self, receiver: str, ack: Ack) -> None:
        """Deliver ``ack`` at once and re-read its receiver's deadline (what it sends, none today, goes out now)."""
        self.acks_at_once += 1
        if receiver == AUTHORITY_ID:
            self.acks_to_authority += 1
        core = self.cores[receiver]
        more = take_ack(core, ack, self.now) if type(core) is RobotCore else core.on_message(ack, self.now)
        if more:
            self._dispatch(receiver, more)
        self._reschedule(receiver)

    def _route(self, channel: str, sender: str, to: str | None) -> list[str]:
        """``channels.receivers`` of one (channel, sender, to), from who hears the channel worked out once.

        ``receivers`` asks the channel table about every participant; once per sender and receiver that was
        quadratic in the team size. Apart from the addressee, who hears a channel does not depend on
        sender or addressee (``channels.hears``).
        """
        hearers = self._hearers.get(channel)
        if hearers is None:
            hearers = self._hearers[channel] = [
                p for p in (AUTHORITY_ID, *self._robot_ids) if channels.hears(p, channel, self._policy)]
        first = to is not None and to != sender and to in self.cores and channels.hears(to, channel, self._policy, to=to)
        return ([to] if first else []) + [p for p in hearers if p != sender and p != to]  # type: ignore[return-value]

    def _ask(self, asker: str, action: Ask, now: float) -> list[Any]:
        """The authority answers ``action``; the answer goes back to ``asker``, other actions are returned."""
        answer, more = self.authority.on_ask(action.target, action.msg, now)
        if answer is DEFERRED:
            self.counters["asks_deferred"] += 1
        elif answer is not None:
            self._messages.append((asker, answer))
        return more

    def _reschedule(self, core_id: str) -> None:
        """Re-read one core's deadline after it was called (a pure core changes only when called)."""
        deadline = self.cores[core_id].next_deadline()
        if deadline != self._deadline.get(core_id):
            self._deadline[core_id] = deadline
            if deadline is not None:
                self._timers.push(deadline, self._rank[core_id])

    # -- the loop ---------------------------------------------------------------------------------
    def run(self) -> InProcessRun:
        """Run from sim time 0 to ``scenario.duration_s``; returns self for chaining."""
        with _young_heap_only():
            return self._run()

    def _run(self) -> InProcessRun:
        started = time.perf_counter()
        duration = self.scenario.duration_s
        self._timers = TimerQueue(sorted(self._rank, key=self._rank.__getitem__), self._deadline)  # a fault core too
        self._dispatch(AUTHORITY_ID, self.authority.announce(self.run_id, 0.0, 1.0))
        for core_id in self.cores:
            self._reschedule(core_id)
        messages, asks, cores = self._messages, self._asks, self.cores
        timers, deadlines, rank, hear = self._timers, self._deadline, self._rank, hear_visit
        delivered = to_authority = 0
        last_t, same_t = -1.0, 0
        while True:
            first = timers.first()  # the core due first, ties to the first core in order (None: none)
            due = timers.due  # its deadline
            now = self.now  # every message and ask in flight is due now (a stale deadline may be earlier)
            if messages and (first is None or due >= now):
                core_id, msg = messages.popleft()
                delivered += 1
                if core_id == AUTHORITY_ID:
                    to_authority += 1
                elif type(msg) is _VISIT_REPORT and type(cores[core_id]) is RobotCore:  # None: its deadline stayed
                    actions = hear(cores[core_id], msg, now)
                    if actions is None:
                        continue
                    if actions:
                        self._dispatch(core_id, actions)
                    self._reschedule(core_id)
                    continue
                actions = cores[core_id].on_message(msg, now)
            elif asks and (first is None or due > now):
                core_id = AUTHORITY_ID
                to_authority += 1
                actions = self._ask(*asks.popleft(), now)
            elif first is not None:
                if due > duration:
                    break
                core_id = first
                if due > now:
                    self.now = now = due
                actions = cores[core_id].on_timer(now)
            else:
                break
            if actions:
                self._dispatch(core_id, actions)
            deadline = cores[core_id].next_deadline()  # _reschedule, inlined: it runs after every event
            if deadline != deadlines.get(core_id):
                deadlines[core_id] = deadline
                if deadline is not None:  # its entry ahead, if it was the one due, is stale now
                    timers.push(deadline, rank[core_id])
            if now == last_t:
                same_t += 1
                if same_t > MAX_EVENTS_AT_ONE_INSTANT:
                    raise RuntimeError(f"no progress at sim time {now}: a core keeps asking for it")
            else:
                last_t, same_t = now, 0
        self.counters.update(delivered=delivered + self.acks_at_once + self.visits_at_once + self.copies_at_once,
                             to_authority=to_authority + self.acks_to_authority + self.visits_at_once,
                             published=self.sent, asks=self.asks_sent)
        self.now = duration
        self.wall_s = time.perf_counter() - started
        return self

    @property
    def published(self) -> int:
        """Messages the cores sent, the poses recorded in batch and the trust reports not built (as the Zenoh
        processes publish them) included."""
        return (self.counters["published"] + sum(r.poses_batched for r in self.robots.values())
                + self._reporter.skipped)

    def write(self, out: Path) -> dict[str, Any]:
        """Write the same result files as a multi-process run; returns the summary, assembled in memory."""
        from trustpatrol.common.runtime import run_files
        from trustpatrol.deploy import provenance, summary

        out.mkdir(parents=True, exist_ok=True)
        pid = os.getpid()
        authority = run_files.write_authority(out, self.authority, self.now)
        robots = {rid: run_files.write_robot(out, robot, pid=pid, bus_counters={}) for rid, robot in self.robots.items()}
        meta = {"driver": "inprocess", "run_id": self.run_id, "wall_s": self.wall_s,
                "time_scale": None, "seed": self.scenario.seed, "duration_s": self.scenario.duration_s,
                "messages": {"published": self.published,
                             "received": self.counters["delivered"], "malformed": 0},
                **({"faults": self.fault_core.log} if self.fault_core is not None else {})}
        visits = [(v.t, v.node) for v in self.authority.records.visits]
        result = summary.build_summary(authority, robots, meta, visits)
        run_files.write_json(out / "summary.json", result)
        provenance.write(out, self.scenario, driver="inprocess")
        return result


@contextlib.contextmanager
def _young_heap_only() -> Iterator[None]:
    """Collect only what the run allocates while it runs, and of that only the young objects.

    The objects older than the run (the imports, the world, the cores) are frozen for its duration, unless
    someone else froze objects (a forked child keeps its own). Measured on the museum: one full collection
    per run scanned every module's objects, 4 ms of a 50 ms central run (11.6 ms of 156 for local).

    While it runs, full collections are held off (young collections still run): what a run keeps are
    append-only rows that live to its end, and NamedTuple rows are never untracked by the collector, so each
    full collection scanned them all again, 0.64 s of 3.2 s CPU in a 1,000-robot grid run (900 sim s, six
    collections). A run frees almost no cycles: none in a central or local museum run, 1,122 objects in an
    adaptive one; a cycle that outlives two young collections waits for the first full collection after the
    run. Both settings are restored when the run ends.

    Young collections run every :data:`_YOUNG_THRESHOLD` allocations (not the default 700; none if the caller set
    the threshold to 0), and what survives the run goes to the old generation at its end without a young
    collection scanning it (the rows, which live on): callgrind counted 5.2 % fewer instructions in an adaptive
    museum run (as many as with no collection at all), 3.0 % in a 256-robot grid.
    """
    thresholds = gc.get_threshold()
    young = max(thresholds[0], _YOUNG_THRESHOLD) if thresholds[0] else 0  # 0: the caller turned collection off
    gc.set_threshold(young, thresholds[1], _NO_FULL_COLLECTION)
    frozen = not gc.get_freeze_count()
    if frozen:
        gc.freeze()
    try:
        yield
    finally:
        if frozen:  # the run's survivors join the old objects unscanned (freeze and unfreeze only move lists)
            gc.freeze()
            gc.unfreeze()
        gc.set_threshold(*thresholds)


#: A third-generation threshold that a run never reaches (young collections between two full ones).
_NO_FULL_COLLECTION: Final = 2**30
#: Allocations between two young collections while a run runs (at most some 10,000 young objects: about a MB).
_YOUNG_THRESHOLD: Final = 10_000
