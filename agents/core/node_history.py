"""The visits a local monitor has heard, per node: what its ``A_k^v`` are computed from (pure).

A local monitor reads of its visits only ``A_k^v`` (``common/model/refresh.py``) of its neighbours' nodes: no
owners, robot windows or whole-run statistics. A ``RefreshTracker`` keeps all of those on every visit (a local
run fed its eight monitors' trackers 8,874 visits: 6 % of the run, ``RefreshTracker.record_visit``); this keeps
per node the visit times and refresh samples only, with the tracker's rules: every node starts visited at
``t0``, a late visit (earlier than the node's last) is inserted in time order and shortens the sample after it,
and the same errors (``RefreshError``) for an unknown node, a time before ``t0`` or a query before the latest
visit. ``tests/test_node_history.py`` feeds both the same visits and requires the same ``A_k^v``.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Sequence
from typing import Final

from trustpatrol.common.model.refresh import OutOfOrderVisitError, RefreshError, UnknownNodeError, window_average

__all__ = ["NodeHistory"]

_WHERE: Final = "agents/core/node_history.py"
_INF: Final = math.inf


class NodeHistory:
    """Per node: the visit times, their refresh samples and the last visit."""

    def __init__(self, nodes: Iterable[int], t0: float = 0.0) -> None:
        self.t0 = float(t0)
        self._last: dict[int, float] = dict.fromkeys((int(v) for v in nodes), self.t0)
        self._times: dict[int, list[float]] = {v: [] for v in self._last}
        self._refresh: dict[int, list[float]] = {v: [] for v in self._last}
        self._latest = self.t0

    def record_visit(self, node: int, t: float) -> float:
        """Record a visit of ``node`` at ``t``; returns its refresh sample (RefreshError for a bad node or time)."""
        last = self._last.get(node) if type(node) is int else None
        if last is None:
            raise UnknownNodeError(f"{_WHERE}: unknown node {node!r}")
        if not self.t0 <= t < _INF:  # NaN fails both (math.isfinite: a call more per heard visit)
            raise OutOfOrderVisitError(f"{_WHERE}: visit of node {node} at t={t!r} is not finite or before the run start")
        if t < last:
            return self._insert_late(node, t)
        self._last[node] = t
        self._times[node].append(t)
        self._refresh[node].append(sample := t - last)
        if t > self._latest:
            self._latest = t
        return sample

    def _insert_late(self, node: int, t: float) -> float:
        times, refresh = self._times[node], self._refresh[node]
        i = bisect.bisect_right(times, t)  # times[i] > t exists: t < last visit
        sample = t - (times[i - 1] if i > 0 else self.t0)
        refresh[i] = times[i] - t
        times.insert(i, t)
        refresh.insert(i, sample)
        return sample

    def last_visit(self, node: int) -> float:
        """Time of the last visit to ``node`` (``t0`` if never visited)."""
        try:
            return self._last[node]
        except KeyError:
            raise UnknownNodeError(f"{_WHERE}: unknown node {node!r}") from None

    def node_averages(self, nodes: Sequence[int], now: float, period: float) -> list[float]:
        """:meth:`node_average_refresh` of each of ``nodes``, the time and period checked once (a check asks for
        its every observed node at one time)."""
        if not nodes:
            return []
        out = [self.node_average_refresh(nodes[0], now, period)]  # checks now and period
        times, samples, last = self._times, self._refresh, self._last
        for node in nodes[1:]:
            if node not in last:
                raise UnknownNodeError(f"{_WHERE}: unknown node {node!r}")
            out.append(window_average(times[node], samples[node], last[node], now, period))
        return out

    def node_average_refresh(self, node: int, now: float, period: float) -> float:
        """A_k^v: mean of the node's samples completed in (now - period, now] and its open gap at ``now``."""
        last = self._last.get(node)
        if last is None:
            raise UnknownNodeError(f"{_WHERE}: unknown node {node!r}")
        if not (math.isfinite(now) and now >= self._latest):
            raise OutOfOrderVisitError(f"{_WHERE}: query time now={now!r} is earlier than the latest visit "
                                       f"{self._latest!r}")
        if not (math.isfinite(period) and period > 0.0):
            raise RefreshError(f"{_WHERE}: period must be > 0, got {period!r}")
        return window_average(self._times[node], self._refresh[node], last, now, period)
