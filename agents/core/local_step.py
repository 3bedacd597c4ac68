"""The local monitor's step, paper Fig. 3, as one pure function from what the robot knows to decisions.

The paper's loop (Fig. 3)::

     1: loop
     2:   Do Every P Seconds:
     3:   for all v : V_n^r do
     4:     if (A_k^v > E(MaxCycle)) then
     5:       UpdateTrustModel(getNodeOwner(v), beta);
     6:     else
     7:       UpdateTrustModel(getNodeOwner(v), alpha)
     8:     end if
     9:   end for
    10:   u <- MostUntrusted(U ∩ N_r);
    11:   if (u) then
    12:     SendReassignTaskMessage(u);
    13:     SendAssistingMessage(u);
    14:   end if
    15: end loop

The trust model lives at the authority, so a robot knows the untrusted set U only from the answer to its
trust query. Each period therefore has two calls of :func:`local_step`: at the period's check
(``observe=True``, lines 3-9: one observation per node of V_n^r) and when the answer to the period's query
is in (``trust`` given, lines 10-14 plus giving back the nodes of robots trusted again). Observations are
weighted ``1 / |observed nodes of that owner|`` so that each observer gives each neighbour at most one
unit of evidence per period. A liar (``robots.liars``, experiments only) reports every neighbour negative.
``MostUntrusted`` is the untrusted neighbour with the lowest tau (ties: natural robot order); nothing new
is decided for a robot I already assist or have claimed to assist. The node to take is chosen by
:mod:`agents.core.node_choice`; whether to claim it first or act at once is the caller's (coordination).
"""

from __future__ import annotations

import logging
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from trustpatrol.agents.core.local_view import OwnerView
from trustpatrol.agents.core.node_history import NodeHistory
from trustpatrol.agents.core.node_choice import RouteCosts, best_node, closest_node
from trustpatrol.common.model.local_schedule import most_untrusted
from trustpatrol.common.model.partition import robot_sort_key
from trustpatrol.common.wire.messages import TrustEntry

logger = logging.getLogger(__name__)

__all__ = ["Observation", "StepDecision", "StepInput", "local_step"]


class StepInput(NamedTuple):
    """What one step reads; nothing in it is changed (a NamedTuple: one per check and per answer, and a frozen
    dataclass's construction, a guarded setattr per field, was 1 % of a local run).

    Attributes:
        view: who owns which node (V_n^r are the nodes of ``neighbours``).
        neighbours: N_r, natural order.
        tracker: the visits heard, for A_k^v.
        at: the time A_k^v is judged at.
        window: A_k^v averages over (at - window, at].
        costs: E(MaxCycle) and loop lengths.
        observe: the period's check is due (lines 3-9).
        trust: the authority's answer to my trust query, robot -> entry (lines 10-14); None: not in yet.
        assisting: robot I assist -> the node I took from it.
        claimed: robots I have an unanswered claim for.
        node_choice: ``"best"`` or ``"closest"`` (``local.node_choice``).
        fallback_nodes: my nodes to measure from when I have none (my initial block).
        liar: report every neighbour negative.
    """

    view: OwnerView
    neighbours: Sequence[str]
    tracker: NodeHistory
    at: float
    window: float
    costs: RouteCosts
    observe: bool = False
    trust: Mapping[str, TrustEntry] | None = None
    assisting: Mapping[str, int] | None = None
    claimed: Collection[str] = ()
    node_choice: str = "best"
    fallback_nodes: Sequence[int] = ()
    liar: bool = False


class Observation(NamedTuple):
    """One trust observation of a node's owner (lines 4-7): ``positive`` is alpha, otherwise beta (a NamedTuple:
    ten per check, as a frozen dataclass 2 % of a local run)."""

    node: int
    owner: str
    average: float  # A_k^v
    expected: float  # E(MaxCycle) of the owner
    positive: bool
    weight: float


@dataclass(frozen=True)
class StepDecision:
    """What the robot does after one step.

    Attributes:
        observations: lines 3-9, in node order grouped by owner.
        give_back: assisted robots trusted again, natural order: each gets its node back.
        assist: lines 11-13: (u, the node of u to take), or None.
        declined: ``best`` node choice found no node that lowers the max refresh.
        target: u, the neighbour lines 11-13 were about (None: none, or one I assist or have claimed already).
    """

    observations: tuple[Observation, ...] = ()
    give_back: tuple[str, ...] = ()
    assist: tuple[str, int] | None = None
    declined: bool = False
    target: str | None = None


def local_step(s: StepInput) -> StepDecision:
    """One pass of Fig. 3 over what robot ``s.view.me`` knows (see the module docstring)."""
    def refresh(v: int) -> float:  # A_k^v
        return s.tracker.node_average_refresh(v, s.at, s.window)

    observations: list[Observation] = []
    if s.observe:  # 2: Do Every P Seconds:
        new, liar = tuple.__new__, s.liar  # Observation's fields in order, without its Python-level __new__ per node
        for owner, nodes in s.view.groups(s.neighbours):  # 3: for all v : V_n^r do (nodes: all of owner's)
            expected = s.costs.expected_cycle(nodes)
            weight = 1.0 / len(nodes)
            for v, avg in zip(nodes, s.tracker.node_averages(nodes, s.at, s.window)):  # A_k^v of each
                # 4: if (A_k^v > E(MaxCycle)) then 5: UpdateTrustModel(getNodeOwner(v), beta)
                # 6: else 7: UpdateTrustModel(getNodeOwner(v), alpha)
                positive = not avg > expected and not liar
                observations.append(new(Observation, (v, owner, avg, expected, positive, weight)))
    if s.trust is None:
        return StepDecision(tuple(observations))
    trust, assisting = s.trust, s.assisting or {}
    # (ours) first, every robot I assist that is trusted again gets its node back
    give_back = tuple(u for u in sorted(assisting, key=robot_sort_key)
                      if (e := trust.get(u)) is not None and e.trusted)
    view = s.view.with_overrides({assisting[u]: u for u in give_back}) if give_back else s.view
    # 10: u <- MostUntrusted(U ∩ N_r)
    u_entry = most_untrusted(trust.values(), s.neighbours)  # type: ignore[type-var]  # a TrustEntry is a _Trust
    if u_entry is None:
        return StepDecision(tuple(observations), give_back)
    u = u_entry.robot
    if u in assisting or u in s.claimed:
        return StepDecision(tuple(observations), give_back)
    mine = view.mine()
    taken = set(mine)
    candidates = [v for v in (u_entry.nodes or view.nodes_of(u)) if v not in taken]
    measure_from = mine or list(s.fallback_nodes)
    chosen: int | None
    if s.node_choice == "closest" or not candidates:
        chosen, declined = closest_node(s.costs.graph, candidates, measure_from), False
    else:
        chosen = best_node(s.costs, candidates, measure_from, view.nodes_of(u), refresh)
        declined = chosen is None
    # 11: if (u) then 12: SendReassignTaskMessage(u) 13: SendAssistingMessage(u)
    return StepDecision(tuple(observations), give_back, None if chosen is None else (u, chosen), declined, u)
