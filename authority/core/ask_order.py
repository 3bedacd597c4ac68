"""Trust queries and assist claims in event time: each one answered as of its stamp (pure).

A local monitor's decisions rest on two asks (``agents/core/local_monitor.py``): its trust query, stamped
with the query's scheduled time, and the assist claim that may follow, stamped with the same time. The
in-process driver answers both at their instant, after every message and timer of it
(``deploy/inprocess.py``): a query sees every check observation stamped up to it, and claims are decided in
stamp order, ties in team order (r1 first). Answered on arrival instead, a query could miss an observation
still in flight and a claim could overtake an earlier robot's (load experiment, local seed 22, load 3:
r2's claim for r3's node, stamped 3.8 s after r1's, came first and won). So here

* a **query** stamped ``t`` is answered once every live robot's observations of the latest check at or
  before ``t`` have arrived (every robot checks at the same times: ``agents/core/local_clock.py``);
* a **claim** for robot ``u`` stamped ``t`` is decided once no earlier claim for ``u`` can still come: for
  every other live neighbour of ``u`` whose query is stamped before it (ties: team order), that query has
  been answered and, where the answer made ``u`` its choice (the most untrusted neighbour that it does not
  assist yet), its claim or its decline (``AssistClaim.declined``) has come. A claim for a robot that
  someone else assists already is refused at once (it would be, whatever came before it).

Either waits at most ``timing.allowed_lateness_s`` past its stamp (a node move it leads to takes effect
``robots.task_apply_delay_s`` after that stamp); then it is answered with what has arrived and counted
(``queries_by_lateness``, ``claims_by_lateness``: late data, the run's decision may differ from the
reference's). In-process every ask finds its conditions met at its instant, so nothing changes there.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, Final, NamedTuple

from trustpatrol.authority.core.asks import assist_grant, trust_answer
from trustpatrol.common.model.local_schedule import first_check, first_query, most_untrusted
from trustpatrol.common.wire.contract import DEFERRED, Reply
from trustpatrol.common.wire.messages import AssistClaim, AssistGrant, TrustAnswer, TrustEntry, TrustQuery

if TYPE_CHECKING:
    from trustpatrol.common.model.owners import OwnerTable
    from trustpatrol.common.model.trust_ledger import TrustLedger
    from trustpatrol.common.model.world import World
    from trustpatrol.common.wire.contract import Stamper

__all__ = ["AskDesk", "AskOrder", "Waiting", "choice_of"]

_EPS: Final = 1e-9  # a margin only: both sides compute the stamps by the same additions


class Waiting(NamedTuple):
    """A deferred ask: ``(stamp, rank)`` orders them; ``target`` is the ask's name."""

    stamp: float
    rank: int
    target: str
    msg: Any


def choice_of(entries: Iterable[TrustEntry], neighbours: Iterable[str], assists: Callable[[str], bool]) -> str | None:
    """The neighbour a trust answer makes its asker claim, as ``agents/core/local_step.py`` chooses: the most
    untrusted one, unless the asker assists it already (None: no claim)."""
    entry = most_untrusted(entries, neighbours)  # type: ignore[type-var]  # a TrustEntry is a _Trust
    return None if entry is None or assists(entry.robot) else entry.robot


class AskOrder:
    """What each local monitor has sent in event time, and the asks waiting for it (see the module docstring)."""

    def __init__(self, robots: Sequence[str], neighbours: Mapping[str, Sequence[str]], *, first_check: float,
                 period: float, query_period: float, first_query: Mapping[str, float], lateness_s: float,
                 counters: Counter[str]) -> None:
        """Asks of ``robots`` (team order) whose checks come at ``first_check`` and every ``period`` after, and
        whose queries at ``first_query[robot]`` and every ``query_period`` after (``LocalClock``'s schedule)."""
        self._rank = {r: i for i, r in enumerate(robots)}
        self._neighbours = {r: tuple(neighbours.get(r, ())) for r in robots}
        self._checks = [first_check]
        self._period = period
        self._query_period = query_period
        self._first_query = dict(first_query)
        self.lateness_s = float(lateness_s)
        self.counters = counters
        counters.update(queries_by_lateness=0, claims_by_lateness=0)
        self._observed: dict[str, float] = {}  # robot -> the latest check stamp of its observations here
        self._answered: dict[str, tuple[float, str | None]] = {}  # robot -> (its latest query answered, its choice)
        self._decided: dict[str, float] = {}  # robot -> the stamp of its latest claim or decline decided
        self.waiting: list[Waiting] = []

    # -- what has come ---------------------------------------------------------------------------------
    def observed(self, robot: str, stamp: float) -> None:
        """An observation of ``robot``'s check stamped ``stamp`` arrived."""
        self._observed[robot] = max(stamp, self._observed.get(robot, -math.inf))

    def answered(self, msg: TrustQuery, choice: str | None) -> None:
        """``msg`` was answered; the answer makes its sender claim ``choice`` (None: nobody)."""
        self._answered[msg.sender] = (msg.t, choice)

    def decided(self, msg: AssistClaim) -> None:
        """The claim (or decline) ``msg`` was decided."""
        self._decided[msg.sender] = max(msg.t, self._decided.get(msg.sender, -math.inf))

    # -- when an ask may be answered -------------------------------------------------------------------
    def query_ready(self, msg: TrustQuery, live: Iterable[str]) -> bool:
        """Every live robot's observations of the latest check at or before ``msg.t`` are here."""
        check = self._latest_check(msg.t)
        if check is None:
            return True
        observed, since = self._observed, check - _EPS
        return all(observed.get(r, -math.inf) >= since for r in live)

    def claim_ready(self, msg: AssistClaim, live: Iterable[str], assisted_by: frozenset[str] | set[str]) -> bool:
        """No claim for ``msg.assisted`` stamped before ``msg`` can still come (or it would be refused anyway)."""
        if msg.declined or assisted_by - {msg.sender}:
            return True
        key = (msg.t, self._rank.get(msg.sender, len(self._rank)))
        for other in live:
            if other == msg.sender or msg.assisted not in self._neighbours.get(other, ()):
                continue
            stamp, choice = self._answered.get(other, (None, None))
            following = self._first_query.get(other, math.inf) if stamp is None else stamp + self._query_period
            if (following, self._rank[other]) < key:
                return False  # its query of this round has not been answered yet
            if stamp is not None and (stamp, self._rank[other]) < key and choice == msg.assisted \
                    and self._decided.get(other, -math.inf) < stamp - _EPS:
                return False  # answered, it may claim the same robot: its claim or decline is still to come
        return True

    # -- the deferred asks -----------------------------------------------------------------------------
    def defer(self, target: str, msg: Any) -> None:
        """Keep ``msg`` (asked on ``target``) until it may be answered."""
        self.waiting.append(Waiting(msg.t, self._rank.get(msg.sender, len(self._rank)), target, msg))
        self.waiting.sort(key=lambda w: (w.stamp, w.rank))

    def next_deadline(self) -> float | None:
        """The lateness bound of the earliest deferred ask (None: none waits)."""
        if not self.waiting:  # the common case: read at every deadline of the authority
            return None
        return min(w.stamp + self.lateness_s for w in self.waiting)

    def take(self, now: float, ready: Callable[[Waiting], bool]) -> tuple[Waiting, bool] | None:
        """The first deferred ask, in stamp order, that ``ready`` accepts or whose lateness is over at ``now``
        (True: answered by lateness, counted), removed; None if none may be answered yet."""
        for i, item in enumerate(self.waiting):
            if ready(item):
                return self.waiting.pop(i), False
            if now >= item.stamp + self.lateness_s:
                self.counters["queries_by_lateness" if item.target == "trust" else "claims_by_lateness"] += 1
                return self.waiting.pop(i), True
        return None

    def _latest_check(self, t: float) -> float | None:
        """The latest check time at or before ``t`` (None before the first), added up as ``LocalClock`` does."""
        checks = self._checks
        while checks[-1] + self._period <= t + _EPS:
            checks.append(checks[-1] + self._period)
        index = len(checks) - 1
        while index >= 0 and checks[index] > t + _EPS:
            index -= 1
        return checks[index] if index >= 0 else None


class AskDesk:
    """The authority's answers to trust queries and assist claims: at once, or in event time where local
    monitors ask them (an :class:`AskOrder`; see the module docstring)."""

    def __init__(self, world: World, scenario: Any, *, event_time: bool, ledger: TrustLedger, owners: OwnerTable,
                 nodes: frozenset[int], live: Callable[[], Sequence[str]], stamper: Stamper, counters: Counter[str],
                 rejected: Counter[str]) -> None:
        """Answers for the team of ``world``; ``event_time``: queries and claims wait as the module docstring says."""
        self.robots = world.robots
        self._team = frozenset(self.robots)
        self._neighbours = world.neighbours
        self._ledger, self._owners, self._nodes, self._live = ledger, owners, nodes, live
        self._stamper, self._counters, self._rejected = stamper, counters, rejected
        self._coordination = scenario.local.coordination
        period, n = world.period, len(self.robots)
        self.order = AskOrder(
            self.robots, world.neighbours, first_check=first_check(period, scenario), period=period,
            query_period=period * scenario.local.query_period_factor,
            first_query={r: first_query(period, scenario, i, n) for i, r in enumerate(self.robots)},
            lateness_s=scenario.timing.allowed_lateness_s, counters=counters) if event_time else None

    def ask(self, target: str, msg: TrustQuery | AssistClaim, now: float) -> tuple[Any, list[Reply]]:
        """The answer to ``msg`` (None: none, for a claim from outside the team), or ``DEFERRED``; and the
        deferred answers that may go now that it has been answered."""
        order = self.order
        waits = target == "trust" or (msg.sender in self._team and msg.assisted in self._team)  # type: ignore[union-attr]
        if order is not None and waits and not self._ready(target, msg):
            order.defer(target, msg)
            return DEFERRED, []
        return self._answer(target, msg, now), self.due(now) if order is not None and order.waiting else []

    def observed(self, sender: str, stamp: float, now: float) -> list[Reply]:
        """A check's observations stamped ``stamp`` came from ``sender``: the deferred answers that may go now."""
        if self.order is None:
            return []
        self.order.observed(sender, stamp)
        return self.due(now)

    def next_deadline(self) -> float | None:
        return self.order.next_deadline() if self.order is not None else None

    def due(self, now: float) -> list[Reply]:
        """Every deferred ask that may be answered at ``now``, in stamp order."""
        out: list[Reply] = []
        while self.order is not None and (taken := self.order.take(now, lambda w: self._ready(w.target, w.msg))):
            msg = taken[0].msg
            answer = self._answer(taken[0].target, msg, now)
            if answer is not None:
                out.append(Reply(msg.sender, msg.seq, answer))
        return out

    def _ready(self, target: str, msg: Any) -> bool:
        live = self._live()
        if target == "trust":
            return self.order.query_ready(msg, live)  # type: ignore[union-attr]  # _ready runs with an order only
        return self.order.claim_ready(msg, live, self._ledger.assisted_by(msg.assisted))  # type: ignore[union-attr]

    def _answer(self, target: str, msg: Any, now: float) -> TrustAnswer | AssistGrant | None:
        if target == "trust":
            answer = trust_answer(msg, now, robots=self.robots, ledger=self._ledger, owners=self._owners,
                                  stamper=self._stamper, rejected=self._rejected)
            if self.order is not None:
                self.order.answered(msg, choice_of(answer.entries, self._neighbours.get(msg.sender, ()),
                                                   lambda u: msg.sender in self._ledger.assisted_by(u)))
            return answer
        if msg.declined and msg.sender in self._team:
            self._counters["assist_declined"] += 1
            grant: AssistGrant | None = self._stamper.make(AssistGrant, t=now, assisted=msg.assisted, node=msg.node,
                                                           granted=False)
        else:
            grant = assist_grant(msg, now, team=self._team, nodes=self._nodes, ledger=self._ledger,
                                 coordination=self._coordination, stamper=self._stamper, counters=self._counters,
                                 rejected=self._rejected)
        if self.order is not None and msg.sender in self._team:
            self.order.decided(msg)
        return grant
