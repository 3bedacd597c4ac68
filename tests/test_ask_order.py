"""Trust queries and assist claims in event time (authority/core/ask_order.py, agents/core/local_monitor.py).

Core level, no network: the messages are handed to the cores in the order a loaded machine may deliver
them, and the decisions must be the ones the in-process driver takes in stamp order.
"""

from __future__ import annotations

import pytest

from trustpatrol.agents.core.robot_core import RobotCore
from trustpatrol.authority.core import AuthorityCore
from trustpatrol.common.model.config import Scenario
from trustpatrol.common.model.local_schedule import first_check, first_query
from trustpatrol.common.model.world import build_world
from trustpatrol.common.wire.contract import DEFERRED, Ask, Reply, Stamper
from trustpatrol.common.wire.messages import (
    AssistClaim, AssistGrant, TrustAnswer, TrustObservation, TrustQuery, VisitReport,
)
from trustpatrol.deploy.inprocess import InProcessRun

SCENARIO = Scenario.museum(strategy="local")
WORLD = build_world(SCENARIO)
ROBOTS = WORLD.robots
P = WORLD.period
CHECK = first_check(P, SCENARIO) + P  # the second check
QUERY = {r: first_query(P, SCENARIO, i, len(ROBOTS)) + P for i, r in enumerate(ROBOTS)}  # its queries
STAMPERS: dict[str, Stamper] = {}


def stamper(robot: str) -> Stamper:
    return STAMPERS.setdefault(robot, Stamper(robot, 1000))


def observation(robot: str, *, about_r3_negative: bool = True) -> TrustObservation:
    """``robot``'s check at CHECK: r3 (slow) negative where r3 is its neighbour, else a neighbour positive."""
    subject = "r3" if "r3" in WORLD.neighbours[robot] else WORLD.neighbours[robot][0]
    return stamper(robot).make(TrustObservation, t=CHECK, subject=subject,
                               positive=subject != "r3" or not about_r3_negative, weight=1.0)


def authority(*, without: tuple[str, ...] = ()) -> AuthorityCore:
    """A local run's authority that has r3 untrusted and every check observation of CHECK but ``without``'s."""
    STAMPERS.clear()
    core = AuthorityCore(WORLD.graph, WORLD.partition, SCENARIO, world=WORLD)
    for _ in range(12):
        core.ledger.observe("r3", False, weight=1.0, observer="r1")
    assert not core.ledger.record("r3").snapshot().trusted
    for robot in ROBOTS:
        if robot not in without:
            core.on_message(observation(robot), CHECK + 0.5)
    return core


def query(robot: str) -> TrustQuery:
    return stamper(robot).make(TrustQuery, t=QUERY[robot], subjects=WORLD.neighbours[robot])


def claim(robot: str, node: int = 9, *, declined: bool = False) -> AssistClaim:
    return stamper(robot).make(AssistClaim, t=QUERY[robot], assisted="r3", node=node, declined=declined)


def replies(actions: list) -> dict[str, object]:
    return {a.to: a.msg for a in actions if isinstance(a, Reply)}


def test_an_earlier_claim_that_arrives_later_still_wins() -> None:
    core = authority()
    late = QUERY["r2"] + 1.0  # r2's claim (its query 3.8 s after r1's) overtook r1's on a loaded machine
    for robot in ("r2", "r5"):
        answer, _ = core.on_ask("trust", query(robot), late)
        assert isinstance(answer, TrustAnswer)
    answer, _ = core.on_ask("assist", claim("r2"), late)
    assert answer is DEFERRED  # r1 queried before r2 and has not been answered: it may claim r3 first
    answer, more = core.on_ask("trust", query("r1"), late + 0.2)
    assert isinstance(answer, TrustAnswer) and not replies(more)  # r1's answer makes r3 its choice: wait for it
    answer, more = core.on_ask("assist", claim("r1", 10), late + 0.4)
    assert isinstance(answer, AssistGrant) and answer.granted
    refusal = replies(more)["r2"]
    assert isinstance(refusal, AssistGrant) and not refusal.granted and refusal.holder == "r1"
    assert core.ledger.assisted_by("r3") == frozenset({"r1"})
    assert core.counters["claims_by_lateness"] == 0 and core.desk.next_deadline() is None


def test_a_decline_lets_the_next_claimant_have_it_at_once() -> None:
    core = authority()
    t = QUERY["r2"] + 1.0
    for robot in ("r2", "r5"):
        core.on_ask("trust", query(robot), t)
    assert core.on_ask("assist", claim("r2"), t)[0] is DEFERRED
    core.on_ask("trust", query("r1"), t + 0.1)
    answer, more = core.on_ask("assist", claim("r1", 0, declined=True), t + 0.2)
    assert isinstance(answer, AssistGrant) and not answer.granted  # no node taken: nothing held
    grant = replies(more)["r2"]
    assert isinstance(grant, AssistGrant) and grant.granted and core.ledger.assisted_by("r3") == frozenset({"r2"})


def test_a_claim_waits_at_most_the_allowed_lateness_and_is_counted_as_late_data() -> None:
    core = authority()
    assert core.on_ask("assist", claim("r2"), QUERY["r2"] + 0.5)[0] is DEFERRED  # r1 never asks (lost)
    bound = QUERY["r2"] + SCENARIO.timing.allowed_lateness_s
    assert core.next_deadline() <= bound
    assert not replies(core.on_timer(bound - 0.1))
    grant = replies(core.on_timer(bound))["r2"]
    assert isinstance(grant, AssistGrant) and grant.granted and core.counters["claims_by_lateness"] == 1


def test_a_claim_for_a_robot_someone_assists_already_is_refused_at_once() -> None:
    core = authority()
    core.ledger.add_assistor("r5", "r3")
    answer, _ = core.on_ask("assist", claim("r2"), QUERY["r2"] + 0.5)
    assert isinstance(answer, AssistGrant) and not answer.granted and answer.holder == "r5"


def test_a_query_waits_for_the_check_observations_stamped_before_it() -> None:
    core = authority(without=("r5",))  # r5's negative of r3 is still on its way
    before = core.ledger.record("r3").snapshot().beta
    answer, _ = core.on_ask("trust", query("r1"), QUERY["r1"] + 0.5)
    assert answer is DEFERRED
    more = core.on_message(observation("r5"), QUERY["r1"] + 1.0)
    answer = replies(more)["r1"]
    assert isinstance(answer, TrustAnswer)
    r3 = next(e for e in answer.entries if e.robot == "r3")
    assert r3.beta > before  # the answer holds the observation stamped before the query
    assert core.counters["queries_by_lateness"] == 0


def test_a_query_is_answered_by_lateness_when_an_observation_never_comes() -> None:
    core = authority(without=("r5",))
    assert core.on_ask("trust", query("r1"), QUERY["r1"] + 0.5)[0] is DEFERRED
    answer = replies(core.on_timer(QUERY["r1"] + SCENARIO.timing.allowed_lateness_s))["r1"]
    assert isinstance(answer, TrustAnswer) and core.counters["queries_by_lateness"] == 1
    assert core.summary(QUERY["r1"] + 10.0) is not None


def test_the_reference_never_waits() -> None:
    """In-process every ask finds its conditions met at its instant (so the goldens did not move)."""
    run = InProcessRun(Scenario.museum(strategy="local", seed=22, duration_s=1200.0)).run()
    assert run.counters["asks_deferred"] == 0
    assert run.authority.counters["assist_granted"] == 1 and run.authority.counters["assist_declined"] > 0


# --- the robot's side --------------------------------------------------------------------------------------

def robot(robot_id: str = "r2") -> RobotCore:
    core = RobotCore(robot_id, WORLD.graph, WORLD.partition, SCENARIO, world=WORLD)
    core.monitor.start()
    return core


def test_a_query_and_its_claim_are_stamped_with_the_query_s_scheduled_time() -> None:
    monitor = robot().monitor
    due = monitor.clock.next_query
    acts = monitor.on_timer(due + 0.7)  # the loop ran the timer 0.7 sim s late
    asks = [a for a in acts if isinstance(a, Ask) and a.target == "trust"]
    assert [a.msg.t for a in asks] == [due]


def test_visits_stamped_after_the_query_wait_for_its_answer() -> None:
    monitor = robot().monitor
    due = monitor.clock.next_query
    monitor.on_timer(due)
    heard = stamper("r4").make(VisitReport, t=due + 2.0, node=WORLD.partition.blocks["r4"][0], index=0,
                               watermark=due + 20.0)
    monitor.on_message(heard, due + 2.5)
    assert monitor.tracker.last_visit(heard.node) < due + 2.0  # held: the answer is judged as of the query
    monitor.on_message(TrustAnswer(sender="authority", seq=1, t=due, entries=[]), due + 3.0)
    assert monitor.tracker.last_visit(heard.node) == pytest.approx(due + 2.0)
