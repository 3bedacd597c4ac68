"""Lateness telemetry of one process of the Zenoh driver, and the bounds a faithful run keeps.

Sim time is wall time x the run's time scale, so a few milliseconds of scheduling delay are a sim second
at 100x. Two quantities say how far a process was from the virtual time the in-process driver keeps:

* **timer lateness**: how late the loop ran a core timer, ``now`` at the ``on_timer`` call minus the
  deadline the core asked for (sim s);
* **delivery lag**: when a message first reached the core, sim time minus the time its sender published
  it (sim s; the sample's send time, ``core_shell.py``; an ask and its answer: their stamp, which is
  their send time), for every accepted message with a stamp: the transport and the scheduling of both
  ends, nothing else. A stamp is not always a send time: a period's messages are stamped at its end
  ``k P`` and sent when its window closes (after the robots' watermarks passed it), a visit is stamped
  with the robot's arrival at the node and sent when the robot's timer ran (its lateness, counted
  apart), a retransmission keeps its first stamp (the wait for its timeout is no delivery delay: the
  event-time counts say what it cost). Measured from the stamp these read as lag that no transport
  caused: 8-17 sim s at every robot for the adaptive re-plan's moves at 100x, stamped before the
  authority's search ran.
  A copy of a message that already arrived (its (sender, seq) among the last :data:`RECENT_KEYS` the
  process heard) is not a delivery, the core drops it: it is counted in ``duplicate_arrivals`` instead.

* **core steps**: how long each call into the core (a message, a timer, an ask) held the loop, in sim s
  (wall x scale): while the core computes, nothing else of the process runs, so a long step is lag for
  every input queued behind it (the ``adaptive`` re-planner's first search, 88 ms of CPU in-process:
  8.8 sim s at 100x). Telemetry (``step_p99_s``, ``step_max_s``), not judged: what it delays is.

All three are kept in a :class:`LogHistogram` (fixed log-spaced buckets, 1 % wide): memory is bounded by the
bucket count whatever the run's length, updates are O(1), and a percentile is reported as the upper edge
of the bucket that holds it (capped by the exact maximum), so it is never below the true order statistic
and at most 1 % above it (or :data:`FLOOR_S` above it, for values under the floor). The reported p99
leaves out the largest 1 % of the samples and at least one (:meth:`LogHistogram.p99`): the usual
nearest-rank p99 from 100 samples on, the second largest below that, so that a process with few samples
(the authority runs a timer per patrol period) is not judged on its single worst one; the maximum is
judged on its own. Pure: the shell hands in the times; nothing here reads a clock.

**The bounds** (:class:`Bounds`). Decisions in this protocol are stable to about 1 sim s: a good museum
robot's refresh is about 52 s and its checks use mean + 3 sigma with sigma at least 5 % of the mean
(about 2.6 s), the central monitor's period P is about 60 s, and a node move takes effect
``robots.task_apply_delay_s`` (10 s) after it was decided. So a run is faithful when, in every process,

* p99 of the timer lateness and p99 of the delivery lag are <= :data:`ALLOWED_P99_S` (1 sim s: an error
  of well under one sigma floor on a refresh, under 2 % of P), and
* their maxima are <= half the node-move apply delay (5 sim s by default; never below 1 sim s): every
  node move reaches its robot before the time it is to take effect, with half the delay to spare.

A message whose lag exceeds :data:`ALLOWED_P99_S` is counted as *late* (``late_messages``).

**Event time** (``common/model/watermarks.py``, ``authority/core/windows.py``): a period closes on the
robots' watermarks, so a message that is late but arrives before its window closes changes nothing, and
what does change a result is counted where it happens: visits that arrived after their window had closed
(``late_data``), node moves that reached their robot after the time they were to take effect
(``late_moves``), and periods closed by the allowed lateness rather than by watermark
(``windows_by_lateness``, telemetry; harmful only through the late data it leaves out). The summary adds
these counts to each process's report (``deploy/summary.py``), and then

* any late data or late move is a breach of its own (the run's decisions or paths differ from the
  in-process reference's);
* the delivery lag's p99 is judged against what the run's windows wait instead of 1 sim s: the
  scenario's ``timing.allowed_lateness_s`` when its strategy still decides on arrival
  (``StrategyPolicy.decides_on_arrival``: the leg test's alarms),
  else ``timing.central_lateness_s`` (the authority's period windows: every input there is retransmitted
  until acknowledged, and what came too late is counted); its maximum is not judged at all: a message
  that came too late for its window or its move is counted as such (a retransmission after an injected
  loss is normal);
* in a strategy that decides nothing on arrival, timer lateness and delivery lag are telemetry
  (``arrival_judged: false``): a late timer or a late message only makes a window wait (its lag under
  loss is the retransmissions', bounded by the robots' push at each period end,
  ``agents/core/window_push.py``) or close late, and what that changes is counted: late data, late moves.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Hashable, Mapping
from dataclasses import dataclass
from typing import Any

from trustpatrol.common.model.config import Scenario

__all__ = ["ALLOWED_P99_S", "EVENT_COUNTS", "FLOOR_S", "RECENT_KEYS", "Bounds", "Breach", "LogHistogram",
           "RecentKeys", "Timing", "breaches", "late_move_ratio"]

#: The p99 bound of timer lateness and delivery lag (sim s), and the lag above which a message is late.
ALLOWED_P99_S = 1.0
#: Values at or below this (sim s) share the lowest bucket (10 microseconds of wall time at 100x).
FLOOR_S = 1e-3
#: Bucket growth: each bucket's upper edge is 1 % above the previous one.
RATIO = 1.01
#: Values above this (sim s) share the top bucket (their maximum is still exact).
CEILING_S = 1e6
#: How many recent (sender, seq) keys a process remembers to recognise a duplicate arrival.
RECENT_KEYS = 4096
_LOG_RATIO = math.log(RATIO)
_TOP = math.ceil(math.log(CEILING_S / FLOOR_S) / _LOG_RATIO)  # the top bucket's index (2083)


class LogHistogram:
    """Counts of non-negative values in log-spaced buckets; p50 / p99 / max without keeping the samples.

    Bucket 0 holds ``[0, FLOOR_S]``; bucket ``i >= 1`` holds ``(FLOOR_S * RATIO**(i-1), FLOOR_S * RATIO**i]``;
    the top bucket also holds everything above :data:`CEILING_S`. Only buckets that were hit are stored, so
    memory is at most ``_TOP + 1`` counters.
    """

    __slots__ = ("count", "max", "_buckets")

    def __init__(self) -> None:
        self.count = 0
        self.max = 0.0
        self._buckets: dict[int, int] = {}

    @property
    def buckets(self) -> int:
        """How many buckets hold a count (the memory in use)."""
        return len(self._buckets)

    def add(self, value: float) -> None:
        """Count one value (negative ones count as 0, NaN is ignored)."""
        if math.isnan(value):
            return
        value = max(value, 0.0)
        index = _index(value)
        self._buckets[index] = self._buckets.get(index, 0) + 1
        self.count += 1
        self.max = max(self.max, value)

    def percentile(self, q: float) -> float | None:
        """The nearest-rank ``q``-th percentile (0 < q <= 100): the smallest recorded value that at least
        ``q`` % of the values do not exceed, as its bucket's upper edge capped by the maximum; None if empty.

        Raises:
            ValueError: ``q`` outside (0, 100].
        """
        if not 0.0 < q <= 100.0:
            raise ValueError(f"percentile: q must be in (0, 100], got {q!r}")
        return self._at_rank(max(1, math.ceil(q / 100.0 * self.count)))

    def p99(self) -> float | None:
        """The value all samples but the largest 1 %, and at least the largest one, do not exceed (the
        nearest-rank p99 from 100 samples on; the second largest below; the only one of a single sample)."""
        return self._at_rank(max(1, self.count - max(1, self.count // 100)))

    def _at_rank(self, rank: int) -> float | None:
        if not self.count:
            return None
        seen = 0
        for index in sorted(self._buckets):
            seen += self._buckets[index]
            if seen >= rank:
                return min(_upper_edge(index), self.max)
        return self.max  # not reached: the counts add up to self.count


def _index(value: float) -> int:
    if value <= FLOOR_S:
        return 0
    if value >= CEILING_S:
        return _TOP
    index = max(1, math.ceil(math.log(value / FLOOR_S) / _LOG_RATIO))
    # the logarithm may round across an edge: the value belongs to the first bucket whose edge bounds it
    if value > _upper_edge(index):
        index += 1
    elif index > 1 and value <= _upper_edge(index - 1):
        index -= 1
    return min(index, _TOP)


def _upper_edge(index: int) -> float:
    return FLOOR_S * RATIO ** index if index < _TOP else math.inf


@dataclass(frozen=True, slots=True)
class Bounds:
    """What a faithful process keeps (see the module docstring).

    Attributes:
        p99_s: the bound of p99 timer lateness (sim s), and of p99 delivery lag without event-time counts;
            also the lag of a late message.
        max_s: the bound of their maxima (sim s).
        lag_p99_s: the bound of p99 delivery lag in a run with event-time counts (sim s).
        timer: timer lateness and delivery lag are judged (False: telemetry only, in a run whose every
            decision is taken on stamps and whose late inputs are counted).
    """

    p99_s: float = ALLOWED_P99_S
    max_s: float = 5.0
    lag_p99_s: float = ALLOWED_P99_S
    timer: bool = True

    @classmethod
    def for_scenario(cls, scenario: Scenario) -> Bounds:
        """The bounds of ``scenario``: max = half its ``robots.task_apply_delay_s``, at least the p99 bound;
        the lag's p99 bound is what the run's windows wait (at least the p99 bound): the local monitors'
        ``timing.allowed_lateness_s`` when the strategy still decides on arrival
        (``StrategyPolicy.decides_on_arrival``), else the authority's ``timing.central_lateness_s``, and
        then timer lateness is not judged."""
        arrival = scenario.policy.decides_on_arrival
        wait = scenario.timing.allowed_lateness_s if arrival else scenario.timing.central_lateness_s
        return cls(max_s=max(ALLOWED_P99_S, scenario.robots.task_apply_delay_s / 2.0),
                   lag_p99_s=max(ALLOWED_P99_S, wait), timer=arrival)


class RecentKeys:
    """The last ``size`` keys offered, to recognise a repeat in O(1) with bounded memory."""

    def __init__(self, size: int = RECENT_KEYS) -> None:
        self._order: deque[Hashable] = deque()
        self._keys: set[Hashable] = set()
        self.size = size

    def __len__(self) -> int:
        return len(self._keys)

    def first_time(self, key: Hashable) -> bool:
        """True (and remembered) unless ``key`` is among the last ``size`` keys remembered."""
        if key in self._keys:
            return False
        if len(self._order) >= self.size:
            self._keys.discard(self._order.popleft())
        self._order.append(key)
        self._keys.add(key)
        return True


class Timing:
    """One process's telemetry: timer lateness, delivery lag, late and duplicate messages (times in sim s).

    Args:
        bounds: the process's bounds; they go into its report, so the summary can judge it alone.
    """

    def __init__(self, bounds: Bounds | None = None) -> None:
        self.bounds = bounds or Bounds()
        self.lateness = LogHistogram()
        self.lag = LogHistogram()
        self.steps = LogHistogram()
        self.late_messages = 0
        self.duplicate_arrivals = 0
        self._recent = RecentKeys()

    def timer(self, deadline: float, now: float) -> None:
        """The loop ran a core timer asked for ``deadline`` at sim time ``now``."""
        self.lateness.add(now - deadline)

    def step(self, held: float) -> None:
        """A core call held the loop for ``held`` sim s."""
        self.steps.add(held)

    def heard(self, sender: str, seq: int) -> bool:
        """Remember message ``(sender, seq)``; False (counted) if it is a copy of one heard recently."""
        if self._recent.first_time((sender, seq)):
            return True
        self.duplicate_arrivals += 1
        return False

    def arrival(self, stamp: float, now: float) -> None:
        """A message stamped ``stamp`` first reached the core at sim time ``now``."""
        lag = now - stamp
        self.lag.add(lag)
        if lag > self.bounds.p99_s:
            self.late_messages += 1

    def report(self) -> dict[str, Any]:
        """The ``timing`` entry of the process's bus counters (percentiles None without samples)."""
        out: dict[str, Any] = {}
        for name, hist in (("lateness", self.lateness), ("lag", self.lag)):
            out[f"{name}_p50_s"] = hist.percentile(50)
            out[f"{name}_p99_s"] = hist.p99()
            out[f"{name}_max_s"] = hist.max if hist.count else None
            out[f"{name}_samples"] = hist.count
        out["step_p99_s"] = self.steps.p99()
        out["step_max_s"] = self.steps.max if self.steps.count else None
        out["late_messages"] = self.late_messages
        out["duplicate_arrivals"] = self.duplicate_arrivals
        out["allowed_p99_s"] = self.bounds.p99_s
        out["allowed_max_s"] = self.bounds.max_s
        out["allowed_lag_p99_s"] = self.bounds.lag_p99_s
        out["arrival_judged"] = self.bounds.timer
        return out


@dataclass(frozen=True, slots=True)
class Breach:
    """One bound a process's report exceeds."""

    what: str  # "timer lateness", "delivery lag", or an event-time count ("late data", "late moves")
    statistic: str  # "p99", "max" or "count"
    observed: float
    allowed: float
    #: a count's ratio where its report says how far over it was (late moves), else None (2)
    count_ratio: float | None = None

    @property
    def ratio(self) -> float:
        """How many times over the bound (> 1; for a count the lag its worst case had over the lag it had
        room for, where known (late moves: :func:`late_move_ratio`), else 2)."""
        if self.statistic == "count":
            return self.count_ratio if self.count_ratio and self.count_ratio > 1.0 else 2.0
        return self.observed / self.allowed if self.allowed > 0 else math.inf

    def describe(self) -> str:
        """E.g. ``timer lateness p99 4.2 sim s > 1 sim s allowed`` or ``late data: 3``."""
        if self.statistic == "count":
            return f"{self.what}: {self.observed:g}"
        return f"{self.what} {self.statistic} {_s(self.observed)} sim s > {_s(self.allowed)} sim s allowed"


def _s(seconds: float) -> str:
    return f"{seconds:.3g}" if seconds < 1000 else f"{seconds:.0f}"


#: The event-time counts a report may hold (added by the summary), each a breach when > 0.
EVENT_COUNTS = {"late_data": "late data (visits after their window closed, asks answered by lateness)",
                "late_moves": "late moves (node moves after their effective time)"}


def late_move_ratio(report: Mapping[str, Any]) -> float | None:
    """How many times too slow the latest late node move was: it had ``move_apply_delay_s`` from its decision
    to its effective time and came ``late_moves_max_s`` after that, so its lag was (delay + late) / delay
    times what fitted (the robot may have had longer: the move counts as late once the route was read after
    the effective time, so this overestimates, and a time scale divided by it fits). None where unreported."""
    delay, late = report.get("move_apply_delay_s"), report.get("late_moves_max_s")
    if not delay or late is None or delay <= 0:
        return None
    return (float(delay) + float(late)) / float(delay)


def breaches(report: Mapping[str, Any]) -> list[Breach]:
    """The bounds a :meth:`Timing.report` exceeds (its own ``allowed_*``, or the defaults), worst first.

    A report with event-time counts (:data:`EVENT_COUNTS`) is judged as the module docstring says.
    """
    p99 = float(report.get("allowed_p99_s") or ALLOWED_P99_S)
    top = float(report.get("allowed_max_s") or Bounds().max_s)
    event_time = any(key in report for key in EVENT_COUNTS)
    lag = (("p99", float(report.get("allowed_lag_p99_s") or p99)),) if event_time else (("p99", p99), ("max", top))
    found = []
    if not report.get("arrival_judged", True) and event_time:
        timer, lag = (), ()
    else:
        timer = (("p99", p99), ("max", top))
    for name, what, limits in (("lateness", "timer lateness", timer), ("lag", "delivery lag", lag)):
        for statistic, allowed in limits:
            observed = report.get(f"{name}_{statistic}_s")
            if observed is not None and observed > allowed:
                found.append(Breach(what, statistic, float(observed), allowed))
    found += [Breach(what, "count", float(report[key]), 0.0, late_move_ratio(report) if key == "late_moves" else None)
              for key, what in EVENT_COUNTS.items() if report.get(key)]
    return sorted(found, key=lambda b: b.ratio, reverse=True)
