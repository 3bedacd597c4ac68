"""The local monitor's pure pieces: the Fig. 3 step, the owner view, the clock, the route costs."""

from __future__ import annotations

import pytest

from trustpatrol.agents.core.kinematics import DWELL_ANGLE
from trustpatrol.agents.core.local_clock import LocalClock
from trustpatrol.agents.core.local_step import StepInput, local_step
from trustpatrol.agents.core.local_view import LocalOwnership, OwnerView, owner_mirror
from trustpatrol.agents.core.node_choice import RouteCosts
from trustpatrol.agents.core.node_history import NodeHistory
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.museum import D_DEFAULT, H_DEFAULT, museum_graph, room_nodes
from trustpatrol.common.model.owners import owners_of_blocks
from trustpatrol.common.model.partition import room_partition
from trustpatrol.common.model.world import World
from trustpatrol.common.wire.messages import TrustEntry

GRAPH = museum_graph()
PARTITION = room_partition(GRAPH)
BASE = override(load_scenario(default_scenario_path()), {"strategy": "local"})
WORLD = World.of(GRAPH, PARTITION, BASE)
OWNERS = owners_of_blocks(PARTITION.blocks)
LOOP = 2 * D_DEFAULT + 2 * H_DEFAULT
COSTS = RouteCosts(GRAPH, 0.25, 1.5, 1.3)
E_CYCLE = LOOP / 0.25 * 1.3


def step_input(tracker: NodeHistory, at: float, **fields: object) -> StepInput:
    """r1's step over the initial partition (its neighbours r3 and r8, museum.py)."""
    defaults: dict[str, object] = dict(view=OwnerView("r1", OWNERS, own=tuple(room_nodes(1))),
                                       neighbours=tuple(WORLD.neighbours["r1"]), tracker=tracker, at=at,
                                       window=100.0, costs=COSTS)
    return StepInput(**{**defaults, **fields})


def entry(robot: str, tau: float, trusted: bool) -> TrustEntry:
    return TrustEntry(robot=robot, alpha=1.0, beta=1.0, tau=tau, gamma=0.95, trusted=trusted)


def tracker_with(visits: list[tuple[float, str, int]]) -> NodeHistory:
    tracker = NodeHistory(GRAPH.nodes, 0.0)
    for t, robot, node in sorted(visits):
        tracker.record_visit(node, t)
    return tracker


# ------------------------------------------------------------------ lines 3-9: observations


def test_observations_compare_a_k_v_with_the_expected_cycle() -> None:
    # r8 visits each of its nodes every 40 s; r3 visited nothing since the start
    visits = [(t, "r8", v) for v in room_nodes(8) for t in range(40, 201, 40)]
    tracker = tracker_with(visits)
    decision = local_step(step_input(tracker, 200.0, observe=True))
    assert WORLD.neighbours["r1"] == ["r3", "r8"]
    assert [(o.node, o.owner) for o in decision.observations] == (
        [(v, "r3") for v in room_nodes(3)] + [(v, "r8") for v in room_nodes(8)])
    for o in decision.observations:
        assert o.weight == pytest.approx(1 / 4) and o.expected == pytest.approx(E_CYCLE)
        if o.owner == "r3":  # open gap 200 s > E(MaxCycle) ~ 70 s
            assert o.average == pytest.approx(200.0) and not o.positive
        else:  # samples completed at 120, 160, 200 (40 s each) in (100, 200] and the open gap 0
            assert o.average == pytest.approx(120.0 / 4) and o.positive
    assert decision.give_back == () and decision.assist is None
    liar = local_step(step_input(tracker, 200.0, observe=True, liar=True))
    assert [o.positive for o in liar.observations] == [False] * 8


def test_no_observations_without_a_check() -> None:
    decision = local_step(step_input(tracker_with([]), 50.0, trust={}))
    assert decision.observations == () and decision.assist is None


# ------------------------------------------------------------------ lines 10-14: assist


def test_most_untrusted_neighbour_lowest_tau_ties_in_natural_order() -> None:
    tracker = tracker_with([])
    trust = {"r8": entry("r8", 0.2, False), "r3": entry("r3", 0.2, False), "r5": entry("r5", 0.01, False)}
    decision = local_step(step_input(tracker, 10.0, trust=trust, node_choice="closest"))
    assert decision.assist is not None and decision.assist[0] == "r3"  # r5 is no neighbour; r3 before r8
    assert decision.assist[1] in room_nodes(3) and not decision.declined
    assert local_step(step_input(tracker, 10.0, trust=trust, node_choice="closest", claimed={"r3"})).assist is None
    assert local_step(step_input(tracker, 10.0, trust=trust, node_choice="closest",
                                 assisting={"r3": room_nodes(3)[0]})).assist is None


def test_trusted_again_are_given_back_first_in_natural_order() -> None:
    trust = {"r8": entry("r8", 0.6, True), "r3": entry("r3", 0.7, True)}
    assisting = {"r8": room_nodes(8)[0], "r3": room_nodes(3)[0]}
    decision = local_step(step_input(tracker_with([]), 10.0, trust=trust, assisting=assisting))
    assert decision.give_back == ("r3", "r8") and decision.assist is None


def test_best_declines_when_no_node_lowers_the_max() -> None:
    # nothing heard: u's speed estimate is the nominal one, so no move can beat its own loop
    decision = local_step(step_input(tracker_with([]), 10.0, trust={"r3": entry("r3", 0.1, False)}))
    assert decision.assist is None and decision.declined


# ------------------------------------------------------------------ the owner view


def test_owner_view_layers() -> None:
    a, b = room_nodes(1)[:2]
    c = room_nodes(3)[0]
    view = OwnerView("r1", OWNERS, overrides={a: "r3", c: "r1"}, own=(b, a))
    assert view.owners[a] == "r1"  # my own nodes win over my overrides
    assert view.owners[c] == "r1" and view.mine() == [b, a]
    assert view.nodes_of("r3") == room_nodes(3)[1:]
    off_route = OwnerView("r1", OWNERS, overrides={c: "r1"})
    assert off_route.mine() == sorted([*room_nodes(1), c])
    back = off_route.with_overrides({c: "r3"})
    assert back.nodes_of("r3") == room_nodes(3) and off_route.owners[c] == "r1"  # the original is unchanged
    assert list(view.observed(["r8", "r3"])) == ["r3", "r8"]  # ordered by first node


def test_owner_mirror_adopts_the_first_table_and_confirms_overrides() -> None:
    mirror = owner_mirror(PARTITION.blocks)
    assert mirror.version == -1 and mirror.owner(room_nodes(3)[0]) == "r3"
    ownership = LocalOwnership("r1", PARTITION.blocks, mirror)
    v = room_nodes(3)[0]
    ownership.overrides[v] = "r1"
    ownership.adopt(OWNERS, 0)  # the authority's version 0 does not show my move yet
    assert mirror.version == 0 and ownership.overrides == {v: "r1"} and ownership.view().owners[v] == "r1"
    moved = {**OWNERS, v: "r1"}
    mirror.replace(moved, 1)  # the robot core adopted it on the shared table
    ownership.confirm()
    assert ownership.overrides == {} and ownership.view().owners[v] == "r1"
    ownership.adopt(OWNERS, 1)  # not newer: ignored
    assert ownership.view().owners[v] == "r1"


def test_the_ownership_view_is_kept_until_a_table_an_override_or_my_nodes_change() -> None:
    mirror, own = owner_mirror(PARTITION.blocks), list(room_nodes(1))
    ownership = LocalOwnership("r1", PARTITION.blocks, mirror, own_nodes=lambda: own)
    first = ownership.view()
    assert ownership.view() is first  # nothing changed: the same snapshot, its groups computed once
    v, w = room_nodes(3)[0], room_nodes(8)[0]
    ownership.overrides[v] = "r1"
    assert ownership.view().owners[v] == "r1" and first.owners[v] == "r3"
    own.append(w)
    assert ownership.view().mine() == [*room_nodes(1), w]
    mirror.move(room_nodes(2)[0], "r4")
    assert ownership.view().nodes_of("r4") == sorted([*room_nodes(4), room_nodes(2)[0]])


# ------------------------------------------------------------------ the clock and the costs


def test_clock_first_check_query_offset_and_late_calls() -> None:
    clock = LocalClock(60.0, BASE, rank=2, team_size=8)
    assert clock.next_deadline() is None
    clock.start()
    clock.start()
    first = (BASE.monitor.startup_grace_periods + 1) * 60.0
    offset = 60.0 * (BASE.local.query_offset_periods + BASE.local.query_stagger_periods * 2 / 8)
    assert clock.next_deadline() == first and clock.next_query == pytest.approx(first + offset)
    assert not clock.check_due(first - 0.1)
    assert clock.check_due(first + 200.0)  # late: one check, the missed ones are skipped
    assert clock.next_check == first + 240.0 and not clock.check_due(first + 200.0)
    assert clock.query_due(first + offset) and clock.next_query == pytest.approx(first + offset + 60.0)


def test_expected_cycle() -> None:
    assert COSTS.expected_cycle(room_nodes(3)) == pytest.approx(E_CYCLE)
    assert COSTS.expected_cycle([room_nodes(3)[0]]) == pytest.approx(DWELL_ANGLE / 1.5 * 1.3)
    assert COSTS.loop_length(room_nodes(3)) == pytest.approx(LOOP)
