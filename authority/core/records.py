"""The authority's run records and summary: plain rows in memory, CSV-ready; no file I/O (the shell writes files).

Rows are appended in the order the authority processed them. ``visits`` keeps every accepted visit report,
including *late* ones (a report older than the node's latest recorded visit, possible when reports from two
robots cross on the network): a late visit's refresh is computed against the visit just before it in time
order, using this module's own sorted per-node visit times (the refresh tracker only accepts visits in
order). The refresh already logged for the visit after it is not rewritten: the log is an append-only record
of what the authority computed when each report arrived.
"""

from __future__ import annotations

import bisect
import logging
import math
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import astuple, dataclass, field, fields
from typing import TYPE_CHECKING, Any, Final, NamedTuple, TypeVar

from trustpatrol.common.model.owners import OwnerTable  # imported, not only for the type checker: mypyc's
from trustpatrol.common.model.refresh import RefreshTracker  # dataclasses (SummaryState) read their fields' types
from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.model.trust_ledger import TrustLedger

if TYPE_CHECKING:
    from trustpatrol.authority.core.central_monitor import RobotJudgement
    from trustpatrol.common.model.trust import Transition, TrustSnapshot
    from trustpatrol.common.wire.reliable import Deduplicator, ReliableSender

logger = logging.getLogger(__name__)

__all__ = [
    "VisitRow",
    "TrustRow",
    "ReassignmentRow",
    "TransitionRow",
    "MonitorRow",
    "TeamRow",
    "RunRecords",
    "VISIT_COLUMNS",
    "TRUST_COLUMNS",
    "REASSIGNMENT_COLUMNS",
    "TRANSITION_COLUMNS",
    "MONITOR_COLUMNS",
    "TEAM_COLUMNS",
    "to_csv_rows",
    "SummaryState",
    "counter_section",
    "build_summary",
]


class VisitRow(NamedTuple):
    """One accepted visit report: ``refresh_s`` is the time since the node's previous visit (or run start).

    A NamedTuple: one a visit, built in half the time of a frozen dataclass (which sets each field through
    ``object.__setattr__``). ``RunRecords`` keeps its hot tables' rows as plain tuples until they are read
    (see ``_made``)."""

    t: float
    robot: str
    node: int
    refresh_s: float
    late: bool = False


class TrustRow(NamedTuple):
    """One robot's trust state at time ``t`` (a NamedTuple: a row per robot per period)."""

    t: float
    robot: str
    alpha: float
    beta: float
    tau: float
    gamma: float
    trusted: bool


@dataclass(frozen=True, slots=True)
class ReassignmentRow:
    """``node`` moved from ``from_robot`` to ``to_robot`` at ``t`` (``reason``: untrusted, returned, ...)."""

    t: float
    node: int
    from_robot: str
    to_robot: str
    reason: str


@dataclass(frozen=True, slots=True)
class TransitionRow:
    """A change of trust membership (``to_trusted`` True: untrusted -> trusted)."""

    t: float
    robot: str
    to_trusted: bool
    tau: float
    gamma: float


class MonitorRow(NamedTuple):
    """One robot's line of one central-monitor period (paper Fig. 2; a NamedTuple: a row per robot per period).

    Attributes:
        t: time of the period's end.
        robot: the robot judged.
        max_refresh_s: M_k^r.
        avg_refresh_s: A_k^r over the last period.
        theta_m: leave-one-out threshold on M (None: fewer than two other trusted robots).
        theta_a: leave-one-out threshold on A (None likewise).
        observation: ``"negative"``, ``"positive"`` or ``"none"``.
        excused: M exceeded its threshold but the robot is an assistor, so no negative was given.
        trusted: membership after this period's observation.
    """

    t: float
    robot: str
    max_refresh_s: float
    avg_refresh_s: float
    theta_m: float | None
    theta_a: float | None
    observation: str
    excused: bool
    trusted: bool


@dataclass(frozen=True, slots=True)
class TeamRow:
    """The team's running max refresh M_k^R at a period tick ``t``."""

    t: float
    running_max_s: float


VISIT_COLUMNS: Final = ("t", "robot", "node", "refresh_s")
TRUST_COLUMNS: Final = ("t", "robot", "alpha", "beta", "tau", "gamma", "trusted")
REASSIGNMENT_COLUMNS: Final = ("t", "node", "from", "to", "reason")
TRANSITION_COLUMNS: Final = ("t", "robot", "to_trusted", "tau", "gamma")
MONITOR_COLUMNS: Final = MonitorRow._fields
TEAM_COLUMNS: Final = ("t", "running_max_s")


def _cell(value: object) -> object:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return ""
    return value


def to_csv_rows(rows: Iterable[object], columns: tuple[str, ...] | None = None) -> Iterator[list[object]]:
    """Rows as lists for ``csv.writer``, header first.

    Each row contributes its fields in declaration order, truncated to ``len(columns)`` (so ``VisitRow`` gives
    the four visits.csv columns without its ``late`` flag). Booleans become ``true``/``false``, None and
    non-finite floats an empty cell.

    Args:
        rows: records of one of this module's row types.
        columns: header; defaults to the row type's field names (the first row decides).
    """
    iterator = iter(rows)
    first = next(iterator, None)
    if columns is None:
        columns = _field_names(first) if first is not None else ()
    yield list(columns)
    if first is None:
        return
    width = len(columns)
    values = _values_of(first)
    yield [_cell(v) for v in values(first)[:width]]
    for row in iterator:
        yield [_cell(v) for v in values(row)[:width]]


def _field_names(row: object) -> tuple[str, ...]:
    return row._fields if isinstance(row, tuple) else tuple(f.name for f in fields(row))  # type: ignore[attr-defined,arg-type]


def _values_of(row: object) -> Callable[[Any], tuple[Any, ...]]:
    """A NamedTuple row is its own tuple of values; a dataclass row's are ``astuple``'s."""
    return tuple if isinstance(row, tuple) else astuple


@dataclass
class RunRecords:
    """Everything the authority records during a run (appended in processing order).

    ``visits``, ``trust`` and ``monitor`` are the records' own lists: read them, do not change them.
    """

    t0: float = 0.0
    reassignments: list[ReassignmentRow] = field(default_factory=list)
    transitions: list[TransitionRow] = field(default_factory=list)
    team: list[TeamRow] = field(default_factory=list)
    _node_times: dict[int, list[float]] = field(default_factory=dict, repr=False)
    #: the rows of a visit, a trust state and a monitor line: made NamedTuples when read, plain tuples till then
    _visits: list[VisitRow] = field(default_factory=list, repr=False)
    _new_visits: list[tuple[Any, ...]] = field(default_factory=list, repr=False)
    _trust: list[TrustRow] = field(default_factory=list, repr=False)
    _new_trust: list[tuple[Any, ...]] = field(default_factory=list, repr=False)
    _monitor: list[MonitorRow] = field(default_factory=list, repr=False)
    _new_monitor: list[tuple[Any, ...]] = field(default_factory=list, repr=False)

    @property
    def visits(self) -> list[VisitRow]:
        """Every accepted visit report, in processing order."""
        return _made(self._visits, self._new_visits, VisitRow)

    @property
    def trust(self) -> list[TrustRow]:
        """Every robot's trust state at every period tick (and at each change between ticks)."""
        return _made(self._trust, self._new_trust, TrustRow)

    @property
    def monitor(self) -> list[MonitorRow]:
        """A line per judged robot per monitor period."""
        return _made(self._monitor, self._new_monitor, MonitorRow)

    def add_visit(self, t: float, robot: str, node: int) -> None:
        """Log a visit; its refresh is ``t`` minus the latest logged visit of ``node`` at or before ``t``.

        A visit earlier than the node's latest logged visit is marked ``late``; a visit at exactly the same
        time as the latest one is not late (its refresh is 0).
        """
        times = self._node_times.get(node)
        if times is None:
            times = self._node_times[node] = []
        late = t < times[-1] if times else False
        if late:
            i = bisect.bisect_right(times, t)
            previous = times[i - 1] if i > 0 else self.t0
            times.insert(i, t)
        else:  # in time order, the common case
            previous = times[-1] if times else self.t0
            times.append(t)
        self._new_visits.append((t, robot, node, t - previous, late))

    def last_visit(self, node: int) -> float:
        """Latest logged visit time of ``node`` (``t0`` if none)."""
        times = self._node_times.get(node)
        return times[-1] if times else self.t0

    def visit_times(self, node: int) -> list[float]:
        """Every logged visit time of ``node``, sorted."""
        return list(self._node_times.get(node, ()))

    def add_monitor(self, judgements: Iterable[RobotJudgement], t: float) -> None:
        """One central-monitor period: a row per judged robot."""
        append, head = self._new_monitor.append, (t,)  # a RobotJudgement has a MonitorRow's fields after t, in order
        for j in judgements:
            append(head + j)

    def add_trust(self, snapshots: Iterable[TrustSnapshot], t: float) -> None:
        """Every given robot's trust state at ``t``."""
        for s in snapshots:
            self._new_trust.append((t, s.robot, s.alpha, s.beta, s.tau, s.gamma, s.trusted))

    def add_transition(self, change: Transition, t: float, snapshot: TrustSnapshot | None = None) -> None:
        """A membership change; with ``snapshot`` (a change between ticks) also the robot's trust row."""
        self.transitions.append(TransitionRow(t, change.robot, change.to_trusted, change.tau, change.gamma))
        if snapshot is not None:
            self.add_trust([snapshot], t)

    def csv_tables(self) -> dict[str, list[list[object]]]:
        """Every table as CSV rows (header first), keyed by file name."""
        return {
            "visits.csv": list(to_csv_rows(self.visits, VISIT_COLUMNS)),
            "trust.csv": list(to_csv_rows(self.trust, TRUST_COLUMNS)),
            "reassignments.csv": list(to_csv_rows(self.reassignments, REASSIGNMENT_COLUMNS)),
            "transitions.csv": list(to_csv_rows(self.transitions, TRANSITION_COLUMNS)),
            "monitor.csv": list(to_csv_rows(self.monitor, MONITOR_COLUMNS)),
            "team.csv": list(to_csv_rows(self.team, TEAM_COLUMNS)),
        }


_Row = TypeVar("_Row", bound=tuple)  # type: ignore[type-arg]


def _made(rows: list[_Row], new: list[tuple[Any, ...]], row: type[_Row]) -> list[_Row]:
    """``rows`` after the ``new`` plain tuples are made ``row``s and moved to it. Compiled, a plain tuple is built
    in 170 ns, a NamedTuple in 440 (``tuple.__new__(row, values)``; its own ``__new__`` is interpreted, 0.2 us
    more): a visit row each visit, the largest share of ``add_visit``."""
    if new:
        make = tuple.__new__
        rows.extend([make(row, values) for values in new])
        new.clear()
    return rows


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class SummaryState:
    """What the summary needs besides the records: the authority's state at the end of the run.

    Attributes:
        strategy: the run's strategy name.
        period: P (s).
        robots: the team, in team order.
        tracker: the refresh tracker (every robot's and the team's refresh statistics).
        ledger: the trust ledger (trust records, assistors).
        owners: the owner table (current and original nodes, its version).
        poor: the robots that perform poorly in this run.
        failed: robot -> sim time it was found dead.
        counters: the ``counters`` section (``counter_section``).
    """

    strategy: str
    period: float
    robots: Sequence[str]
    tracker: RefreshTracker
    ledger: TrustLedger
    owners: OwnerTable
    poor: frozenset[str]
    failed: Mapping[str, float]
    counters: Mapping[str, Any]


def counter_section(
    *, rejected: Counter[str], ignored: Counter[str], counters: Mapping[str, Any], dedup: Deduplicator,
    sender: ReliableSender,
) -> dict[str, Any]:
    """The summary's ``counters``: ``rejected`` by reason, ``duplicates``, ``late_visits``, ``first_sends``,
    ``retransmissions``, ``given_up``, ``outstanding``, ``ignored`` by message type, then every other event counter (sorted)."""
    section: dict[str, Any] = {
        "rejected": dict(sorted(rejected.items())),
        "duplicates": dedup.duplicates,
        "late_visits": counters["late_visits"],
        "first_sends": sender.first_sends,
        "retransmissions": sender.retransmissions,
        "given_up": sender.given_up,
        "outstanding": sender.outstanding,
        "ignored": dict(sorted(ignored.items())),
    }
    section.update({k: v for k, v in sorted(counters.items()) if k not in section})
    return section


def build_summary(records: RunRecords, state: SummaryState, now: float) -> dict[str, Any]:
    """The authority's run summary as plain JSON-ready values (NaN becomes None).

    Keys: ``strategy``, ``patrol_period_s``, ``max_refresh_s`` (every completed refresh and every open gap
    at ``now``), ``running_max_mean_s`` and ``running_max_std_s`` (mean and population std of the team's
    running max refresh M_k^R sampled at every period tick: the paper's bar chart), ``visits``,
    ``assignment_version``, ``robots`` (per id: ``nodes``, ``original_nodes``, ``max_refresh_s``,
    ``avg_refresh_s``, ``alpha``, ``beta``, ``tau``, ``gamma``, ``trusted``, ``poor_performer``,
    ``assisting``, ``assisted_by``, ``failed``, ``failed_at`` (sim s, None if alive)), ``reassignments``
    (``t, node, from, to, reason``), ``transitions`` (``t, robot, to_trusted, tau, gamma``) and ``counters``
    (``state.counters``).
    """
    tracker, ledger, owners = state.tracker, state.ledger, state.owners
    robots: dict[str, Any] = {}
    for r in state.robots:
        s = ledger.record(r).snapshot()
        robots[r] = {
            "nodes": owners.nodes_of(r),
            "original_nodes": list(owners.original[r]),
            "max_refresh_s": _num(tracker.robot_max_refresh_overall(r, now)),
            "avg_refresh_s": _num(tracker.robot_avg_refresh_overall(r, now)),
            "alpha": s.alpha, "beta": s.beta, "tau": s.tau, "gamma": s.gamma, "trusted": s.trusted,
            "poor_performer": r in state.poor,
            "assisting": sorted(ledger.assisting(r), key=robot_sort_key),
            "assisted_by": sorted(ledger.assisted_by(r), key=robot_sort_key),
            "failed": r in state.failed, "failed_at": state.failed.get(r),
        }
    team = [row.running_max_s for row in records.team]
    mean = sum(team) / len(team) if team else math.nan
    std = math.sqrt(sum((x - mean) ** 2 for x in team) / len(team)) if team else math.nan
    return {
        "strategy": state.strategy,
        "patrol_period_s": state.period,
        "max_refresh_s": _num(tracker.max_refresh_overall(now)),
        "running_max_mean_s": _num(mean),
        "running_max_std_s": _num(std),
        "visits": len(records.visits),
        "assignment_version": owners.version,
        "robots": robots,
        "reassignments": [
            {"t": x.t, "node": x.node, "from": x.from_robot, "to": x.to_robot, "reason": x.reason}
            for x in records.reassignments
        ],
        "transitions": [
            {"t": x.t, "robot": x.robot, "to_trusted": x.to_trusted, "tau": x.tau, "gamma": x.gamma}
            for x in records.transitions
        ],
        "counters": dict(state.counters),
    }
