"""Cross-check: the multi-process run (real processes over Zenoh) agrees with the in-process reference.

Same scenario, same seed, a 1200 sim s museum run at time scale 150 (8 wall s), central and local.

What must agree, and the tolerances:

* Trust transitions: the same sequence of (robot, direction). Times within half a patrol period P (about
  30 s): a transition can only happen at a period tick (central, the authority's k P) or when the
  observations of a local check (each robot's k P) arrive, so "the same time" means "the same period";
  the multi-process run is later by the delivery delay only (milliseconds of wall time x the scale,
  measured about 2 sim s at 150x on a loaded 2-core machine).
* Reassignments: the same sequence of (node, from, to), times within P / 2 for the same reason.
* Team max refresh: within 5 % of the reference. Visit times come from the kinematic model, not from
  the clock, and the poor performer's speed draws come from the same seeded stream in the same order;
  the network enters only through the instant a route change takes effect (a reassignment applied a
  few sim seconds later than in the reference). Legs are never cut short, so the change takes effect at
  the same next arrival unless an arrival falls inside that delay; then one visit order differs and
  the gap can change by about one leg (a museum leg is 2.5-5 m, 10-20 s at the normal 0.25 m/s, 4-8 %
  of the poor performer's 230-250 s gap). Measured difference: 0.00 s (central, every run).
* Nothing lost: every robot's reliable messages acknowledged, none given up.

Local, known difference (LOCAL_RACE): which neighbour takes a node is a race in the real processes. Every
robot checks and queries the authority at the same k P; whether a neighbour's query is answered before or
after the observation that makes r3 untrusted depends on process scheduling, and with coordination
"first" the first claim wins. The in-process driver answers queries after every observation of the
instant (deploy/inprocess.py). So for local only the first trust transition (before anyone helps: the
later ones depend on who helped) is asserted, and that the nodes go from r3 to one of its room
neighbours; the full comparison is an expected failure that passes when the scheduling happens to
agree (4 of 10 runs on this loaded 2-core machine; then the max refresh differed by 0.00 s).
"""

from __future__ import annotations

from typing import Any

import pytest

from common.config import default_scenario_path, load_scenario, override
from deploy.crosscheck import compare, time_offsets
from deploy.inprocess import InProcessRun
from deploy.launcher import launch

DURATION_S = 1200.0
TIME_SCALE = 150.0
SEED = 1
LOCAL_RACE = ("local: which neighbour wins the assist claim depends on whether its trust query is answered "
              "before the observations of the same check (process scheduling), see the module docstring")


def scenario_for(strategy: str):
    return override(load_scenario(default_scenario_path()),
                    {"strategy": strategy, "duration_s": DURATION_S, "time_scale": TIME_SCALE, "seed": SEED})


@pytest.fixture(scope="module", params=["central", "local"])
def pair(request, tmp_path_factory) -> tuple[str, dict[str, Any], dict[str, Any]]:
    strategy = request.param
    scenario = scenario_for(strategy)
    folder = tmp_path_factory.mktemp(f"crosscheck-{strategy}")
    multi = launch(scenario, folder / "processes", echo=False)
    reference = InProcessRun(scenario).run().write(folder / "inprocess")
    return strategy, reference, multi


def test_the_scenario_exercises_the_strategy(pair) -> None:
    strategy, reference, _ = pair
    assert [(t["robot"], t["to_trusted"]) for t in reference["transitions"]][:1] == [("r3", False)]
    assert reference["reassignments"], f"{strategy}: nothing was reassigned in {DURATION_S:.0f} s"


def test_multi_process_run_matches_the_in_process_reference(pair, request) -> None:
    strategy, reference, multi = pair
    if strategy == "local":
        request.applymarker(pytest.mark.xfail(strict=False, reason=LOCAL_RACE))
    assert compare(reference, multi) == [], (strategy, time_offsets(reference, multi))


def test_local_trust_agrees_and_the_helper_is_a_neighbour(pair) -> None:
    """What the local strategy guarantees in spite of the claim race: the same trust, a neighbour helps."""
    strategy, reference, multi = pair
    if strategy != "local":
        pytest.skip("central: covered exactly above")
    # the first transition precedes any help; later ones depend on who helped (the race), so only the first
    first = {key: reference[key] for key in ("patrol_period_s", "max_refresh_s")}
    first.update(reassignments=[], transitions=reference["transitions"][:1])
    other = {**first, "transitions": multi["transitions"][:1]}
    assert compare(first, other) == []
    neighbours_of_r3 = {"r1", "r2", "r5"}  # common/museum.py: room 3 borders rooms 1, 2 and 5
    assert multi["reassignments"]
    for move in multi["reassignments"]:
        assert move["from"] == "r3" and move["to"] in neighbours_of_r3, move


def test_nothing_was_lost(pair) -> None:
    _, _, multi = pair
    for rid, info in multi["robots"].items():
        counters = info["robot_counters"]
        assert counters["given_up"] == 0 and counters["outstanding"] == 0, rid
        assert info["visits_reported"] == counters["visits"], rid  # the authority has every visit made
    assert multi["messages"]["malformed"] == 0


def test_compare_notices_a_different_reassignment() -> None:
    base = {"patrol_period_s": 60.0, "max_refresh_s": 250.0,
            "transitions": [{"t": 482.8, "robot": "r3", "to_trusted": False}],
            "reassignments": [{"t": 482.8, "node": 10, "from": "r3", "to": "r2"}]}
    moved_elsewhere = {**base, "reassignments": [{"t": 482.8, "node": 8, "from": "r3", "to": "r1"}]}
    a_period_later = {**base, "transitions": [{"t": 543.2, "robot": "r3", "to_trusted": False}]}
    worse = {**base, "max_refresh_s": 270.0}
    assert compare(base, base) == []
    assert len(compare(base, moved_elsewhere)) == 1
    assert len(compare(base, a_period_later)) == 1
    assert len(compare(base, worse)) == 1
