"""Refresh statistics: the performance monitor's arithmetic (paper Section IV.C, Fig. 2 and 3).

Definitions used here (times are sim seconds; ``now`` is always an argument):

* The *refresh* of a node is the time between two successive visits to it, by any robot (the
  literature's idleness). Every node starts with its last visit at the run start ``t0``, so a node never
  visited has the *open gap* ``now - t0``; in general the open gap of a node is ``now - last_visit``.
  A visit at ``t`` completes the refresh sample ``t - last_visit`` and resets the node.
* ``M_k^r`` (``running_max``): the maximum of (a) the refresh samples completed by robot r's last k
  visits to nodes that were assigned to r at the time of the visit (a deque of length k, so an old large
  sample drops out once r has made k newer visits), and (b) the open gaps, at ``now``, of every node
  currently assigned to r. Part (b) makes a node that is not being visited at all show a growing refresh.
  A visit by a robot to a node it does not own refreshes the node but does not enter that robot's window.
* A *late* visit (earlier than the node's last visit, e.g. a report retransmitted after a lost message,
  overtaken by a later visit of another robot) is inserted in time order: it completes the sample
  ``t - previous visit`` and shortens the sample of the visit after it to ``next visit - t``; the robot
  windows keep their last k owned visits by time (a late visit older than all k is not in the window but
  counts in the whole-run statistics), also for a visit that is in order for its node but came after a
  later visit of its robot (appended, it was evicted after that later one: museum, central seed 23 at
  30 % loss, r3's M_k^r 159.4 s at 1267 s where the reference's window had dropped it, 97.7 s).
  Ownership of a late visit is the node's owner when it is recorded.
  ``M_k^R`` (``team_running_max``) is the maximum of ``M_k^r`` over the robots.
* ``A_k^v`` (``node_average_refresh``, Fig. 3): for node v and a patrol period P, the mean of the
  values {refresh samples of v completed in the half-open window (now - P, now]} plus the open gap
  ``now - last_visit(v)``. The open gap is always counted, as the node's current refresh: a node with no
  visit in the window gets its open gap alone (which is then > P), and a neglected node's average grows
  with time. The price is a small phase-dependent downward bias for a well-patrolled node (the gap is
  between 0 and one cycle), the same for every robot, so the leave-one-out comparison stays fair.
* ``A_k^r`` (``average_refresh``, eq. 5): the mean of ``A_k^v`` over the nodes currently assigned to r
  (each node counts once, however often it was visited). A robot with no nodes gives 0.0.

The thresholds of eq. 4/5 over these statistics are in :mod:`common.model.leave_one_out`.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections import deque
from collections.abc import Iterable
from typing import Final, final

import numpy as np

from trustpatrol.common.model.model_errors import OutOfOrderVisitError, RefreshError, UnknownNodeError

logger = logging.getLogger(__name__)

_WHERE: Final = "common/refresh.py"
_INF: Final = math.inf


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise RefreshError(f"{_WHERE}: {name} must be finite, got {value!r}")
    return value


def _robot_id(robot: str) -> str:
    if not isinstance(robot, str) or not robot:
        raise RefreshError(f"{_WHERE}: robot id must be a non-empty str, got {robot!r}")
    return robot


@final
class RobotTotals:
    """A robot's owned-visit samples over the whole run: their max, sum and count (one object, not three dicts)."""

    __slots__ = ("max", "sum", "n")

    def __init__(self) -> None:
        self.max = 0.0
        self.sum = 0.0
        self.n = 0


def _totals_of(totals: dict[str, RobotTotals], robot: str) -> RobotTotals:
    found = totals.get(robot)
    if found is None:
        found = totals[robot] = RobotTotals()
    return found


class RefreshTracker:
    """Per-node visit history, node ownership and per-robot windows of the last k owned visits."""

    def __init__(self, nodes: Iterable[int], t0: float, window_visits: int = 8) -> None:
        """Start every node with its last visit at ``t0`` and no owner.

        Args:
            nodes: Node ids of the patrol graph.
            t0: Run start time.
            window_visits: k, the number of a robot's last owned visits in ``running_max``; >= 1.

        Raises:
            RefreshError: a node id is not an int or is repeated, t0 is not finite, or k < 1.
        """
        self.t0 = _finite("t0", t0)
        if isinstance(window_visits, bool) or not isinstance(window_visits, int) or window_visits < 1:
            raise RefreshError(f"{_WHERE}: window_visits must be an int >= 1, got {window_visits!r}")
        self.window_visits = window_visits
        self._last: dict[int, float] = {}
        for node in nodes:
            if isinstance(node, bool) or not isinstance(node, (int, np.integer)):
                raise RefreshError(f"{_WHERE}: node id must be an int, got {node!r}")
            node = int(node)
            if node in self._last:
                raise RefreshError(f"{_WHERE}: node {node} is given twice")
            self._last[node] = self.t0
        self._times: dict[int, list[float]] = {v: [] for v in self._last}
        self._refresh: dict[int, list[float]] = {v: [] for v in self._last}
        self._visitor: dict[int, list[tuple[str, bool]]] = {v: [] for v in self._last}  # (robot, owned)
        self._owner: dict[int, str | None] = {v: None for v in self._last}
        self._owned: dict[str, set[int]] = {}  # robot -> its nodes (the inverse of _owner, no empty sets)
        self._windows: dict[str, deque[tuple[float, int, float]]] = {}
        self._totals: dict[str, RobotTotals] = {}  # robot -> its whole-run owned-visit statistics
        self._max_sample = 0.0
        self._latest = self.t0

    # --- input -------------------------------------------------------------------------------

    def _node(self, node: int) -> int:
        try:
            if node in self._last:
                return int(node)
        except TypeError:
            pass
        raise UnknownNodeError(f"{_WHERE}: unknown node {node!r}")

    def _check_now(self, now: float) -> float:
        now = _finite("now", now)
        if now < self._latest:
            raise OutOfOrderVisitError(f"{_WHERE}: query time now={now!r} is earlier than the latest recorded "
                                       f"visit {self._latest!r}")
        return now

    def record_visit(self, node: int, robot: str, t: float) -> float:
        """Record that ``robot`` visited ``node`` at time ``t``.

        The visit always refreshes the node; its sample enters the robot's window of last k visits only
        when the node is assigned to that robot. A visit earlier than the node's last visit is inserted in
        time order (see the module docstring).

        Returns:
            The refresh sample ``t - previous visit of node`` (the last visit, for an in-order visit).

        Raises:
            UnknownNodeError: the node is not in the graph.
            OutOfOrderVisitError: ``t`` is earlier than the run start ``t0``.
            RefreshError: bad robot id or non-finite ``t``.
        """
        node = node if type(node) is int and node in self._last else self._node(node)  # exact-type fast paths
        robot = robot if type(robot) is str and robot else _robot_id(robot)
        t = t if type(t) is float and -_INF < t < _INF else _finite("visit time t", t)
        last = self._last[node]
        if t < self.t0:
            raise OutOfOrderVisitError(f"{_WHERE}: visit of node {node} by {robot} at t={t!r} is earlier than the "
                                       f"run start {self.t0!r}")
        if t < last:
            return self._insert_late(node, robot, t)
        sample = t - last
        owned = self._owner[node] == robot
        self._last[node] = t
        self._times[node].append(t)
        self._refresh[node].append(sample)
        self._visitor[node].append((robot, owned))
        if sample > self._max_sample:
            self._max_sample = sample
        if t > self._latest:
            self._latest = t
        if owned:
            window = self._windows.get(robot)
            if window is None:
                window = self._windows[robot] = deque(maxlen=self.window_visits)
            if window and window[-1][0] > t:  # in order for its node, not for its robot (it came after a later one)
                _insert_by_time(window, (t, node, sample))
            else:
                window.append((t, node, sample))
            totals = _totals_of(self._totals, robot)
            if sample > totals.max:
                totals.max = sample
            totals.sum += sample
            totals.n += 1
        return sample

    def _insert_late(self, node: int, robot: str, t: float) -> float:
        """Insert a visit earlier than the node's last one; recompute the two samples it touches."""
        times, refresh, visitor = self._times[node], self._refresh[node], self._visitor[node]
        i = bisect.bisect_right(times, t)  # times[i] > t exists: t < last visit
        previous = times[i - 1] if i > 0 else self.t0
        sample = t - previous
        (next_robot, next_owned), old_next, new_next = visitor[i], refresh[i], times[i] - t
        refresh[i] = new_next
        times.insert(i, t)
        refresh.insert(i, sample)
        owned = self._owner[node] == robot
        visitor.insert(i, (robot, owned))
        if next_owned:  # the next visit's sample shrank: its robot's window and whole-run statistics
            window = self._windows.get(next_robot, ())
            for j, (wt, wn, _) in enumerate(window):
                if wt == times[i + 1] and wn == node:
                    window[j] = (wt, wn, new_next)  # type: ignore[index]
                    break
            _totals_of(self._totals, next_robot).sum += new_next - old_next
        if owned:
            own_window = self._windows.get(robot)
            if own_window is None:
                own_window = self._windows[robot] = deque(maxlen=self.window_visits)
            _insert_by_time(own_window, (t, node, sample))
            totals = _totals_of(self._totals, robot)
            totals.sum += sample
            totals.n += 1
        for r in {who for who, changed in ((robot, owned), (next_robot, next_owned)) if changed and who is not None}:
            _totals_of(self._totals, r).max = max((x for v in self._times for x, (who, own) in
                                                   zip(self._refresh[v], self._visitor[v]) if own and who == r),
                                                  default=0.0)
        self._max_sample = max((max(x, default=0.0) for x in self._refresh.values()), default=0.0)
        return sample

    def assign(self, node: int, robot: str) -> None:
        """Make ``robot`` the owner of ``node`` (replacing any previous owner)."""
        node = self._node(node)
        robot = _robot_id(robot)
        previous = self._owner[node]
        if previous is not None:
            nodes = self._owned[previous]
            nodes.discard(node)
            if not nodes:
                del self._owned[previous]
        self._owner[node] = robot
        self._owned.setdefault(robot, set()).add(node)

    # --- state -------------------------------------------------------------------------------

    def owner(self, node: int) -> str | None:
        """The robot ``node`` is assigned to, or None."""
        return self._owner[self._node(node)]

    def nodes_of(self, robot: str) -> list[int]:
        """The nodes currently assigned to ``robot``, sorted."""
        return sorted(self._owned.get(robot, ()))

    def robots(self) -> list[str]:
        """Robots that own a node or have an owned visit in their window, sorted."""
        names = set(self._owned) | set(self._windows)
        return sorted(names)

    def last_visit(self, node: int) -> float:
        """Time of the last visit to ``node`` (``t0`` if never visited)."""
        return self._last[node] if type(node) is int and node in self._last else self._last[self._node(node)]

    def open_gap(self, node: int, now: float) -> float:
        """The refresh ``node`` is accumulating: ``now - last_visit(node)``."""
        node = self._node(node)
        return self._check_now(now) - self._last[node]

    def node_refresh_samples(self, node: int) -> list[tuple[float, float]]:
        """Every completed refresh sample of ``node`` as (visit time, refresh), in time order."""
        node = self._node(node)
        return list(zip(self._times[node], self._refresh[node]))

    def window(self, robot: str) -> list[tuple[float, int, float]]:
        """The robot's last k owned visits as (time, node, refresh), oldest first."""
        return list(self._windows.get(robot, ()))

    # --- statistics ------------------------------------------------------------------------

    def running_max(self, robot: str, now: float) -> float:
        """M_k^r: max of the robot's window samples and the open gaps of its current nodes (0.0 if none)."""
        return self._running_max(robot, self._check_now(now))

    def _running_max(self, robot: str, now: float) -> float:
        return _largest_wait(self._windows.get(robot), self._owned.get(robot), self._last, now)

    def team_running_max(self, now: float) -> float:
        """M_k^R: the maximum of ``running_max`` over the robots (0.0 if there are none)."""
        now = self._check_now(now)
        return max([self._running_max(r, now) for r in self._owned.keys() | self._windows.keys()], default=0.0)

    def _check_period(self, period: float) -> float:
        period = _finite("period", period)
        if period <= 0.0:
            raise RefreshError(f"{_WHERE}: period must be > 0, got {period!r}")
        return period

    def node_average_refresh(self, node: int, now: float, period: float) -> float:
        """A_k^v: mean of v's samples completed in (now - period, now] and its open gap at now."""
        node, now, period = self._node(node), self._check_now(now), self._check_period(period)
        return window_average(self._times[node], self._refresh[node], self._last[node], now, period)

    def average_refresh(self, robot: str, now: float, period: float) -> float:
        """A_k^r: mean of ``node_average_refresh`` over the robot's current nodes (0.0 if it has none)."""
        now = self._check_now(now)
        period = self._check_period(period)
        return _mean_average(self, self.nodes_of(robot), now, period)

    def max_refresh_overall(self, now: float) -> float:
        """Max over every completed sample of the run and every node's open gap at ``now``."""
        now = self._check_now(now)
        return max(self._max_sample, max((now - t for t in self._last.values()), default=0.0))

    def robot_max_refresh_overall(self, robot: str, now: float) -> float:
        """Max over the whole run of the robot's owned-visit samples and its current nodes' open gaps.

        Owned visits are visits to nodes assigned to the robot at the time (the same visits that enter
        its window); 0.0 if there are none and it owns no node.
        """
        now = self._check_now(now)
        gaps = (now - self._last[v] for v in self.nodes_of(robot))
        totals = self._totals.get(robot)
        return max(totals.max if totals is not None else 0.0, max(gaps, default=0.0))

    def robot_avg_refresh_overall(self, robot: str, now: float) -> float:
        """Mean over the whole run of the robot's owned-visit samples.

        A robot that has completed no owned visit gets the mean open gap of its current nodes instead
        (so a robot that never moved does not look perfect); NaN if it also owns no node.
        """
        now = self._check_now(now)
        totals = self._totals.get(robot)
        if totals is not None and totals.n:
            return totals.sum / totals.n
        gaps = [now - self._last[v] for v in self.nodes_of(robot)]
        return sum(gaps) / len(gaps) if gaps else math.nan


def robot_statistics(tracker: RefreshTracker, robots: Iterable[str], now: float, period: float,
                     ) -> tuple[dict[str, float], dict[str, float]]:
    """``tracker.running_max`` and ``average_refresh`` of each of ``robots``, the time and period checked once (a
    monitor period asks for every robot at one time; a function of this module: the class is at its size limit)."""
    now, period = tracker._check_now(now), tracker._check_period(period)
    robots, owned = list(robots), tracker._owned
    m = {r: tracker._running_max(r, now) for r in robots}
    a = {r: _mean_average(tracker, sorted(owned.get(r, ())), now, period) for r in robots}  # average_refresh's order
    return m, a


def _mean_average(tracker: RefreshTracker, nodes: list[int], now: float, period: float) -> float:
    """The mean of ``window_average`` over ``nodes`` in their order (0.0 for none)."""
    times, samples, last, total = tracker._times, tracker._refresh, tracker._last, 0.0
    for v in nodes:
        total += window_average(times[v], samples[v], last[v], now, period)
    return total / len(nodes) if nodes else 0.0


def _largest_wait(window: deque[tuple[float, int, float]] | None, owned: set[int] | None, last: dict[int, float],
                  now: float) -> float:
    """M_k^r of a robot with the ``window`` of samples and the ``owned`` nodes (last visits in ``last``)."""
    best = 0.0  # samples and open gaps are >= 0; loops, not max() and min(): generic calls when compiled
    if window:
        for entry in window:
            if entry[2] > best:
                best = entry[2]
    if owned:  # the largest open gap: the oldest last visit's (rounding is monotonic)
        oldest = math.inf
        for node in owned:
            if last[node] < oldest:
                oldest = last[node]
        gap = now - oldest
        best = gap if gap > best else best
    return best


def window_average(times: list[float], samples: list[float], last: float, now: float, period: float) -> float:
    """A_k^v of a node whose visits at ``times`` (sorted) completed ``samples`` and whose last visit is ``last``."""
    cutoff, start, total = now - period, len(times), 0.0
    while start > 0 and times[start - 1] > cutoff:  # bisect_right(times, cutoff), walked back over the window's
        start -= 1  # visits, which the sum walks anyway (compiled, a bisect_right call is some 700 instructions)
    for i in range(start, len(samples)):  # sums in loops, not sum(): a generic call when compiled, and a
        total += samples[i]  # compensated sum from Python 3.12 on; these are the same additions in every version
    return (total + (now - last)) / (len(samples) - start + 1)


def _insert_by_time(window: deque[tuple[float, int, float]], entry: tuple[float, int, float]) -> None:
    """Put ``entry`` into a robot's window (a full deque keeps its length) so that the last k by time stay."""
    entries = sorted([*window, entry], key=lambda e: e[0])  # stable: equal times keep order
    if len(window) < (window.maxlen or len(entries)) or entries[0] != entry:
        window.clear()
        window.extend(entries[-(window.maxlen or len(entries)):])
