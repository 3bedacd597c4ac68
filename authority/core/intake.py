"""Trust intake: the robots' reliable reports to the authority, pure.

VisitReport, TrustObservation and AssistingNeighbour are acknowledged on every copy and processed once
per (sender, seq). Choices where the brief and the paper are silent:

* The Ack of a visit names the sender's earliest visit still missing while a later one has arrived
  (``Ack.hole``, from the watermarks): the robot resends that one at once (``agents/core/window_push.py``)
  instead of at its backed-off timeout, since the period windows wait for it.
* A copy is acknowledged also when it is rejected for its content (an unknown node, say): a retry could
  not succeed, so it is counted once and not retried. A visit more than ``future_tolerance_s`` ahead of
  ``now`` (a clock out of step) is not acknowledged, so that the robot sends it again later. (A sender
  that is not a team robot gets no acknowledgement either; the dispatcher refuses it before this.)
* Visits go to the refresh tracker (in time order, also a late one: ``common/model/refresh.py``) and to
  the visit log (``records.py``, which logs a late visit against the visit before it in time). Every
  first copy feeds the sender's watermark (``common/model/watermarks.py``). A visit stamped after the
  open period window's end is held back until that window has closed (``windows.py``), so that it cannot
  count in it; one stamped within a window that has already closed is applied and counted
  (``visits_after_close``): it missed its window's decision.
* Trust observations from robots are applied only where the policy has local monitors (counted and
  ignored otherwise); a robot cannot observe itself, a dead robot is not judged, and a negative about an
  assistor is ignored (the paper allows for an assistor's decreased performance). With
  ``local.reporter_weighting`` each observation is weighted by its reporter's credibility
  (``reputation.py``).
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Final

from trustpatrol.authority.core.records import RunRecords
from trustpatrol.authority.core.report_order import ReportOrder
from trustpatrol.authority.core.reputation import ReporterCredibility
from trustpatrol.authority.core.windows import PeriodWindows
from trustpatrol.common.model.trust import TrustError
from trustpatrol.common.model.trust_ledger import TrustLedger
from trustpatrol.common.model.watermarks import HeldVisits, Watermarks
from trustpatrol.common.wire.contract import Action, Send, Stamper
from trustpatrol.common.wire.messages import Ack, AssistingNeighbour, Heartbeat, TrustObservation, VisitReport
from trustpatrol.common.wire.reliable import Deduplicator

if TYPE_CHECKING:
    from trustpatrol.authority.core.leg_evidence import LegEvidence
    from trustpatrol.common.model.refresh import RefreshTracker
    from trustpatrol.common.model.strategy import StrategyPolicy

logger = logging.getLogger(__name__)

__all__ = ["ReliableReport", "TrustIntake"]

ReliableReport = VisitReport | TrustObservation | AssistingNeighbour
#: compiled, a Final is a C static; an imported name is a lookup in the module's globals per use (docs/compiled.md)
_VISIT_REPORT: Final = VisitReport


class TrustIntake:
    """Takes in visits, trust observations and assisting notices (see the module docstring)."""

    def __init__(
        self,
        *,
        team: frozenset[str],
        nodes: frozenset[int],
        tracker: RefreshTracker,
        ledger: TrustLedger,
        records: RunRecords,
        policy: StrategyPolicy,
        reporter_weighting: bool,
        failed: Mapping[str, float],
        stamper: Stamper,
        dedup: Deduplicator,
        counters: Counter[str],
        rejected: Counter[str],
        future_tolerance_s: float,
        windows: PeriodWindows,
        marks: Watermarks,
    ) -> None:
        """Wire the intake to the core's shared state (held by reference, never copied)."""
        self._team = team
        self._nodes = nodes
        self._tracker = tracker
        self._ledger = ledger
        self._records = records
        self._policy = policy
        self._weighting = reporter_weighting
        self._failed = failed
        self._stamper = stamper
        self._dedup = dedup
        self._counters = counters
        self._rejected = rejected
        self.future_tolerance_s = future_tolerance_s
        self._windows = windows
        self._marks = marks
        self.held = HeldVisits()
        self.reporters = ReporterCredibility()  # used iff local.reporter_weighting
        #: the ``adaptive`` strategy's leg test (``leg_evidence.LegEvidence``), told of every accepted visit in
        #: each robot's own order (``report_order.py``)
        self.legs: LegEvidence | None = None
        self._order = ReportOrder(counters)
        #: told (robot, node) of every accepted visit in time order before the tracker records it (a shared tour's
        #: node belongs, for M_k^r, to the robot that visits it: ``tasks.TaskBoard.tour_visit``)
        self.before_visit: Callable[[str, int], None] | None = None
        #: the latest accepted visit time (statistics are evaluated at ``max(now, latest)``)
        self.latest = 0.0

    def on_watermarked(self, msg: VisitReport | Heartbeat, now: float) -> list[Action]:
        """A visit report (:meth:`on_report`) or a heartbeat (it only moves its sender's watermark)."""
        if type(msg) is _VISIT_REPORT:  # not isinstance: ~1 us on a msgspec type
            return self.on_report(msg, now)
        self._marks.heartbeat(msg.sender, msg.visits, max(msg.t, msg.watermark))  # type: ignore[union-attr]
        return []

    def on_report(self, msg: ReliableReport, now: float) -> list[Action]:
        """One copy of a reliable report from a team robot: its Ack (or nothing), after processing it once."""
        seq = self._stamper.take()  # the Ack's, taken first
        hole = self.take(msg, now)
        return [] if hole is None else [self.ack(seq, msg, now, hole)]

    def take(self, msg: ReliableReport, now: float) -> int | None:
        """:meth:`on_report` without building its Ack, whose seq the caller has taken: the Ack's ``hole`` (0 but for
        a visit's: ``Ack.hole``), None if the copy is not acknowledged."""
        sender, seq, dedup = msg.sender, msg.seq, self._dedup
        kind = type(msg)  # compared by identity: isinstance on a msgspec type costs ~1 us
        if kind is not _VISIT_REPORT:
            if not dedup.first_time(sender, seq):
                return 0  # a duplicate (counted)
            if kind is TrustObservation:
                # a local monitor's check: one message, its observations in order (as msg.each(), no copies built)
                observation: TrustObservation = msg  # type: ignore[assignment]  # its type, tested above
                dimension = observation.dimension
                self._on_observation(sender, observation.subject, observation.positive, observation.weight,
                                     dimension, now)
                for m in observation.more:
                    self._on_observation(sender, m.subject, m.positive, m.weight, dimension, now)
            elif kind is AssistingNeighbour:
                self._on_assisting(msg)  # type: ignore[arg-type]
            return 0
        visit: VisitReport = msg  # type: ignore[assignment]
        t = visit.t
        if t > now + self.future_tolerance_s and not dedup.seen(sender, seq):
            self._rejected["future_visit"] += 1  # not acknowledged: the robot sends it again later
            return None
        if not dedup.first_time(sender, seq):
            return self._marks.hole(sender)  # a duplicate (counted)
        index = visit.index  # each field read once: on a msgspec Struct a read is a lookup by name
        hole = self._marks.visit(sender, index, t, visit.watermark)
        if self._windows.holds(t):
            self.held.hold(t, visit)
        else:
            if self._windows.is_late(t):
                self._counters["visits_after_close"] += 1
            self._on_visit(sender, index, visit.node, t)
        return hole

    def ack(self, seq: int, msg: ReliableReport, now: float, hole: int = 0) -> Send:
        """The Ack number ``seq`` of ``msg`` (``hole``: see :meth:`take`)."""
        return Send("ack", Ack(sender=self._stamper.sender, seq=seq, t=now, of_sender=msg.sender, of_seq=msg.seq,
                               hole=hole), to=msg.sender)

    def watermark(self, robot: str) -> float:
        """Every visit of ``robot`` stamped before this sim time has arrived (``common/model/watermarks.py``)."""
        return self._marks.mark(robot)

    def release(self, until: float | None) -> None:
        """Apply the held visits stamped at or before ``until`` (all for None): their window is open now."""
        for msg in self.held.release(until):
            self._on_visit(msg.sender, msg.index, msg.node, msg.t)

    def _on_visit(self, sender: str, index: int, node: int, t: float) -> None:
        """A visit report's fields, read once by the caller (a msgspec Struct's field is a lookup by name)."""
        tracker = self._tracker
        if node not in self._nodes:
            self._rejected["unknown_node"] += 1
            self._to_legs(sender, index, None, t)  # no leg ends there, but the robot's count goes on
            return
        if not 0.0 <= t < math.inf:  # finite and not negative (NaN fails)
            self._rejected["bad_time"] += 1
            self._to_legs(sender, index, None, -math.inf)
            return
        if t < tracker.last_visit(node):
            self._counters["late_visits"] += 1  # inserted in time order by the tracker (common/model/refresh.py)
        elif self.before_visit is not None:
            self.before_visit(sender, node)
        tracker.record_visit(node, sender, t)
        self._records.add_visit(t, sender, node)
        if t > self.latest:
            self.latest = t
        if self.legs is not None:
            self._to_legs(sender, index, node, t)

    def _to_legs(self, sender: str, index: int, node: int | None, t: float) -> None:
        """Hand the leg test the visits of ``sender`` now in its order (``report_order.py``): a visit ahead of a
        missing one waits for it, else its leg would span both."""
        legs = self.legs
        if legs is not None:
            for v, at in self._order.take(sender, index, node, t):
                if v is not None:
                    legs.on_visit(sender, v, at)

    def _on_observation(self, sender: str, subject: str, positive: bool, weight: float, dimension: str,
                        now: float) -> None:
        self._counters["observations_received"] += 1  # once per (sender, seq): duplicates never get here
        if not self._policy.applies_observations:
            self._counters["observations_ignored_strategy"] += 1
            return
        if subject not in self._team:
            self._rejected["unknown_robot"] += 1
            return
        if subject == sender:
            self._rejected["self_observation"] += 1
            return
        if subject in self._failed:
            self._counters["observations_of_failed_ignored"] += 1  # a dead robot is not judged
            return
        if not positive and self._ledger.is_assistor(subject):
            self._counters["assistor_negatives_ignored"] += 1  # paper: allow for an assistor's decreased performance
            return
        ledger = self._ledger
        try:
            if self._weighting:  # trust-weighted reputation, authority/core/reputation.py: the reporter's credibility
                reporters, tau = self.reporters, ledger.tau  # before this report, then the report judged (taken next)
                weight *= reporters.credibility(sender, tau(sender))
                reporters.judge_report(sender, positive, ledger.record(subject).cell_map(dimension), tau, ledger.taken)
            change = ledger.observe(subject, positive, weight=weight, observer=sender, dimension=dimension)
        except TrustError:
            self._rejected["bad_observation"] += 1
            return
        if change is not None:
            self._records.add_transition(change, now, ledger.record(change.robot).snapshot())

    def _on_assisting(self, msg: AssistingNeighbour) -> None:
        if msg.assisted not in self._team:
            self._rejected["unknown_robot"] += 1
        elif msg.assisted == msg.sender:
            self._rejected["self_assist"] += 1
        elif msg.node not in self._nodes:
            self._rejected["unknown_node"] += 1
        elif msg.active:
            self._ledger.add_assistor(msg.sender, msg.assisted)
        else:
            self._ledger.remove_assistor(msg.sender, msg.assisted)
