"""The authority's answers to requests (trust queries, assist claims) and its period report to observers (pure).

Choices where the brief and the paper are silent:

* Trust queries are answered for any sender (subjects that are not team robots are left out and
  counted); assist claims only for team robots.
* Assist claims under ``local.coordination`` "first" are granted iff no other robot assists the claimed
  robot (a repeated claim by the holder is granted again); under "none" always. Either way a granted
  claimant becomes an assistor at once.
"""

from __future__ import annotations

import logging
import math
from collections import Counter
from typing import TYPE_CHECKING

from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.wire.contract import Send
from trustpatrol.common.wire.messages import (
    AssistClaim, AssistGrant, MoveEntry, TransitionEntry, TrustAnswer, TrustEntry, TrustQuery, TrustReport,
)

if TYPE_CHECKING:
    from trustpatrol.authority.core.records import RunRecords
    from trustpatrol.common.model.owners import OwnerTable
    from trustpatrol.common.model.trust_ledger import TrustLedger
    from trustpatrol.common.wire.contract import Stamper

logger = logging.getLogger(__name__)

__all__ = ["TrustReporter", "assist_grant", "trust_answer", "trust_entry"]


def trust_entry(robot: str, ledger: TrustLedger, owners: OwnerTable) -> TrustEntry:
    """``robot``'s trust record, its assistors and its current nodes, as a TrustAnswer entry."""
    snap = ledger.record(robot).snapshot()
    return TrustEntry(
        robot=robot, alpha=snap.alpha, beta=snap.beta, tau=snap.tau, gamma=snap.gamma, trusted=snap.trusted,
        assisted_by=sorted(ledger.assisted_by(robot), key=robot_sort_key), nodes=owners.nodes_of(robot),
    )


def trust_answer(
    msg: TrustQuery, now: float, *, robots: list[str], ledger: TrustLedger, owners: OwnerTable,
    stamper: Stamper, rejected: Counter[str],
) -> TrustAnswer:
    """The entries of the queried subjects (every robot when none is named), in the order asked."""
    team = frozenset(robots)
    subjects = list(dict.fromkeys(msg.subjects)) if msg.subjects else robots
    entries = []
    for robot in subjects:
        if robot in team:
            entries.append(trust_entry(robot, ledger, owners))
        else:
            rejected["unknown_robot"] += 1
    return stamper.make(TrustAnswer, t=now, entries=entries)


def assist_grant(
    msg: AssistClaim, now: float, *, team: frozenset[str], nodes: frozenset[int], ledger: TrustLedger,
    coordination: str, stamper: Stamper, counters: Counter[str], rejected: Counter[str],
) -> AssistGrant | None:
    """The grant or refusal of a claim to assist ``msg.assisted`` (None for a sender outside the team)."""
    if msg.sender not in team:
        rejected["unknown_sender"] += 1
        return None

    def grant(granted: bool, holder: str = "") -> AssistGrant:
        return stamper.make(AssistGrant, t=now, assisted=msg.assisted, node=msg.node, granted=granted, holder=holder)

    if msg.assisted not in team:
        rejected["unknown_robot"] += 1
        return grant(False)
    if msg.assisted == msg.sender:
        rejected["self_assist"] += 1
        return grant(False)
    if msg.node not in nodes:
        rejected["unknown_node"] += 1
        return grant(False)
    others = sorted(ledger.assisted_by(msg.assisted) - {msg.sender}, key=robot_sort_key)
    if coordination == "first" and others:
        counters["assist_refused"] += 1
        return grant(False, others[0])
    ledger.add_assistor(msg.sender, msg.assisted)
    counters["assist_granted"] += 1
    return grant(True, msg.sender)


class TrustReporter:
    """Builds the period's :class:`TrustReport` for observers: every robot's record, and the membership
    changes and node moves recorded since the previous report (a cursor into the run records).

    With :attr:`seq_only` (a driver where no one hears the channel, like the in-process one) a report is not
    built: it takes its sequence number and moves the cursors, counted in :attr:`skipped`, and none is sent.
    """

    def __init__(self, robots: list[str], records: RunRecords, stamper: Stamper) -> None:
        self._robots = robots
        self._records = records
        self._stamper = stamper
        self._transitions = 0
        self._moves = 0
        self.seq_only = False
        self.skipped = 0

    def report(self, now: float, ledger: TrustLedger, owners: OwnerTable, running_max_s: float) -> list[Send]:
        """The ``trust_report`` broadcast at ``now`` (sim s), in a list (empty when :attr:`seq_only`)."""
        if self.seq_only:
            self._transitions = len(self._records.transitions)
            self._moves = len(self._records.reassignments)
            self._stamper.skip()
            self.skipped += 1
            return []
        new_transitions = self._records.transitions[self._transitions:]
        new_moves = self._records.reassignments[self._moves:]
        self._transitions += len(new_transitions)
        self._moves += len(new_moves)
        msg = self._stamper.make(
            TrustReport, t=now, entries=[trust_entry(r, ledger, owners) for r in self._robots],
            transitions=[TransitionEntry(t=x.t, robot=x.robot, to_trusted=x.to_trusted, tau=x.tau, gamma=x.gamma)
                         for x in new_transitions],
            reassignments=[MoveEntry(t=x.t, node=x.node, from_robot=x.from_robot, to_robot=x.to_robot,
                                     reason=x.reason) for x in new_moves],
            running_max_s=running_max_s if math.isfinite(running_max_s) else None,
        )
        return [Send("trust_report", msg)]
