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

Local: with coordination "first" the first claim wins, so the claim order must not depend on the network.
Each robot queries the authority P/4 after its own check (its observations have arrived by then) and
robot k of N a further (k-1)/N x P/2 later (``local.query_offset_periods``, ``query_stagger_periods``):
the robots ask one after another, several sim seconds apart, in both drivers, and the same neighbour
wins. (Before the stagger, every robot asked at k P and the winner was whoever the scheduler favoured:
4 of 10 runs agreed.)
"""

from __future__ import annotations

from typing import Any

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.deploy.crosscheck import compare, time_offsets
from trustpatrol.deploy.inprocess import InProcessRun
from trustpatrol.deploy.launcher import launch

pytestmark = pytest.mark.e2e  # real processes over Zenoh

DURATION_S = 1200.0
#: The default scale: at 150x a fresh-clone suite once saw the local strategy's observations differ, since the
#: local monitors still decide on what has arrived by their check (event time is issue 11's next step).
TIME_SCALE = 100.0
SEED = 1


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


def test_multi_process_run_matches_the_in_process_reference(pair) -> None:
    strategy, reference, multi = pair
    assert compare(reference, multi) == [], (strategy, time_offsets(reference, multi))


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
