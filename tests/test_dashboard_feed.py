"""The live dashboard's pure state (deploy/dashboard/feed.py, series.py, events.py): no network, no clock."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.world import build_world
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.messages import Assignment, Pose, RunStart, VisitReport
from trustpatrol.deploy.dashboard import events
from trustpatrol.deploy.dashboard.feed import POSE_WALL_HZ, LiveFeed
from trustpatrol.deploy.dashboard.scene import build_scene
from trustpatrol.deploy.dashboard.series import ColumnLog

RUN = "run-test"
EPOCH = 1000.0  # wall time of sim 0
SCALE = 100.0


@pytest.fixture
def feed() -> LiveFeed:
    scenario = override(load_scenario(default_scenario_path()), {"duration_s": 600.0, "time_scale": SCALE})
    return LiveFeed(build_scene(scenario, build_world(scenario)), RUN)


def wall(sim_t: float) -> float:
    return EPOCH + sim_t / SCALE


def start(feed: LiveFeed) -> None:
    msg = RunStart(sender="authority", seq=0, t=0.0, run_id=RUN, epoch_wall=EPOCH, time_scale=SCALE, duration_s=600.0,
                   strategy="central")
    feed.on_message(keys.control(RUN), msg, wall(0.0))


def visit(feed: LiveFeed, robot: str, seq: int, t: float, node: int, key: str | None = None) -> None:
    msg = VisitReport(sender=robot, seq=seq, t=t, node=node)
    feed.on_message(key or keys.visit(RUN, robot), msg, wall(t) + 0.002)


# ------------------------------------------------------------------------------------------ ColumnLog
def test_column_log_reads_since_a_cursor_and_trims_the_oldest() -> None:
    log = ColumnLog(2, maxlen=4)
    for i in range(4):
        log.append((i, f"r{i}"))
    assert log.since(0) == [[0, 1, 2, 3], ["r0", "r1", "r2", "r3"]]
    assert log.since(3) == [[3], ["r3"]] and log.since(4) == [[], []]
    for i in range(4, 9):  # past maxlen + a quarter: trimmed back to maxlen
        log.append((i, ""))
    assert log.total == 9 and len(log) == 4 and log.base == 5
    assert log.lost(4) and not log.lost(5)
    assert log.since(7)[0] == [7, 8]
    assert log.rows(8) == [[8, ""]]
    with pytest.raises(ValueError):
        log.append((1,))


# ------------------------------------------------------------------------------------------- handlers
def test_the_run_start_sets_the_clock(feed: LiveFeed) -> None:
    assert feed.state == "waiting" and feed.now(wall(50.0)) == 0.0
    start(feed)
    assert feed.state == "live"
    assert feed.now(wall(123.0)) == pytest.approx(123.0)
    assert feed.now(wall(9999.0)) == 600.0  # clamped to the duration
    assert [e[3] for e in feed.events.rows()][-1].startswith("run start (central, 600 sim s at 100x)")


def test_visits_give_refresh_and_count_a_retransmission_once(feed: LiveFeed) -> None:
    start(feed)
    visit(feed, "r1", 1, 10.0, 1)
    visit(feed, "r2", 1, 12.0, 5)
    visit(feed, "r1", 2, 60.0, 1)
    visit(feed, "r1", 2, 60.0, 1, key=keys.direct(RUN, "r1", "authority", "resend"))  # the same visit again
    t, robots, nodes, refresh = feed.logs["visits"].since(0)
    assert (t, robots, nodes) == ([10.0, 12.0, 60.0], ["r1", "r2", "r1"], [1, 5, 1])
    assert refresh == [10.0, 12.0, 50.0]  # since the node's previous visit, or since 0
    assert feed.repeated == 1


def test_poses_are_thinned_to_a_bounded_rate(feed: LiveFeed) -> None:
    start(feed)
    step = SCALE / POSE_WALL_HZ  # sim seconds between kept samples
    for i in range(40):  # one sample per sim second
        feed.on_message(keys.pose(RUN, "r2"), Pose(sender="r2", seq=i, t=float(i), x=i * 0.25, y=1.0, theta=0.0),
                        wall(i))
    kept = feed.poses["r2"].since(0)[0]
    assert kept == [float(i) for i in range(0, 40, int(step))]


def test_a_new_assignment_version_moves_nodes_and_logs_the_move(feed: LiveFeed) -> None:
    start(feed)
    owners = sorted((int(v), r) for v, r in feed.scene["owners"].items())
    feed.on_message(keys.assignment(RUN), Assignment(sender="authority", seq=1, t=60.0, owners=owners, version=0),
                    wall(60.0))
    assert feed.logs["moves"].total == 0  # the initial table: nothing moved
    moved = [(v, "r2" if v == 10 else r) for v, r in owners]
    feed.on_message(keys.assignment(RUN), Assignment(sender="authority", seq=2, t=663.9 - 300, owners=moved, version=1),
                    wall(363.9))
    feed.on_message(keys.assignment(RUN), Assignment(sender="authority", seq=3, t=420.0, owners=moved, version=1),
                    wall(420.0))  # the periodic repeat of the same version
    assert feed.logs["moves"].since(0) == [[363.9], [10], ["r2"]]
    assert feed.events.rows()[-1] == [363.9, "moved", "r3", "node 10 moved r3 -> r2"]


def test_tokens_report_failures_and_returns_but_not_the_processes_finishing(feed: LiveFeed) -> None:
    start(feed)
    for p in ("authority", "r1", "r4"):
        feed.on_alive(p, True, wall(1.0))
    feed.on_alive("r4", False, wall(200.0))
    feed.on_alive("r4", True, wall(260.0))
    feed.on_alive("r1", False, wall(599.9))  # the end of the run: robots stop
    feed.on_alive("authority", False, wall(599.9))
    kinds = [(e[1], e[2]) for e in feed.events.rows()]
    assert ("failed", "r4") in kinds and ("back", "r4") in kinds
    assert ("failed", "r1") not in kinds
    assert feed.health(wall(599.9))["alive"] == ["r4"]


def test_the_end_of_the_run_is_logged_once(feed: LiveFeed) -> None:
    start(feed)
    feed.delta(feed.cursor(), wall(650.0))
    feed.delta(feed.cursor(), wall(700.0))
    assert feed.state == "ended"
    assert [e for e in feed.events.rows() if e[3] == "run end"] == [[600.0, "run", "", "run end"]]


@dataclass
class Entry:
    robot: str
    alpha: float
    beta: float
    tau: float
    gamma: float
    trusted: bool


@dataclass
class Transition:
    t: float
    robot: str
    to_trusted: bool
    tau: float
    gamma: float


@dataclass
class Move:
    t: float
    node: int
    from_robot: str
    to_robot: str
    reason: str


def test_the_trust_report_handler_fills_trust_events_and_the_team_line(feed: LiveFeed) -> None:
    start(feed)
    feed.on_trust_report(663.9, [Entry("r1", 30, 1, 0.97, 0.99, True), Entry("r3", 1, 12, 0.077, 0.903, False)],
                         [Transition(663.9, "r3", False, 0.077, 0.903)], [Move(663.9, 10, "r3", "r2", "untrusted")],
                         running_max_s=181.0)
    assert feed.logs["trust"].since(0) == [[663.9, 663.9], ["r1", "r3"], [30, 1], [1, 12], [0.97, 0.077],
                                           [0.99, 0.903], [1, 0]]
    assert feed.logs["team"].since(0) == [[663.9], [181.0]]
    texts = [e[3] for e in feed.events.rows()]
    assert "r3 became untrusted (tau 0.08, gamma 0.90)" in texts
    assert "node 10 moved r3 -> r2 (untrusted; r2 assists)" in texts
    assert feed.reasons_on_wire  # from now on an assignment diff only moves the node


# -------------------------------------------------------------------------------------------- output
def test_a_delta_holds_only_what_came_after_the_cursor(feed: LiveFeed) -> None:
    start(feed)
    visit(feed, "r1", 1, 10.0, 1)
    snapshot = feed.snapshot(wall(11.0))
    assert snapshot["series"]["visits"][0] == [10.0] and snapshot["scene"]["robots"][0] == "r1"
    cursor = feed.cursor()
    visit(feed, "r1", 2, 20.0, 2)
    delta, cursor = feed.delta(cursor, wall(21.0))
    assert delta is not None
    assert delta["series"] == {"visits": [[20.0], ["r1"], [2], [20.0]]}
    assert delta["events"] == [] and delta["now"] == pytest.approx(21.0) and delta["state"] == "live"
    delta, _ = feed.delta(cursor, wall(22.0))
    assert delta is not None and delta["series"] == {}


def test_a_reader_behind_the_bounded_history_is_told_to_start_again(feed: LiveFeed) -> None:
    start(feed)
    cursor = feed.cursor()
    feed.logs["visits"] = ColumnLog(4, maxlen=2)
    for i in range(5):
        visit(feed, "r1", i + 1, 10.0 + i, 1)
    assert feed.delta({**cursor, "visits": 0}, wall(20.0))[0] is None


def test_health_gives_rates_per_channel_and_the_delivery_lag(feed: LiveFeed) -> None:
    start(feed)
    feed.health(wall(0.0))
    for i in range(50):
        visit(feed, "r1", i + 1, float(i), 1)  # each heard 2 ms after it was made
    health = feed.health(wall(0.0) + 2.0)
    assert health["rates"]["visit"] == pytest.approx(25.0)
    assert health["lag_ms"]["p50"] == pytest.approx(2.0, abs=0.01)
    assert health["received"] == 51 and health["by_channel"]["control"] == 1


def test_event_rows_name_the_robot_and_the_reason() -> None:
    assert events.move(5.0, 9, "r3", "r5", "local") == [5.0, "assisting", "r3", "r5 assists r3: takes node 9"]
    assert events.move(5.0, 9, "r5", "r3", "return")[1] == "returned"
    assert events.transition(1.0, "r3", True, 0.6, 0.5) == [1.0, "trusted", "r3", "r3 trusted again (tau 0.60, gamma 0.50)"]
    assert events.failed(2.0, "r4")[1:3] == ["failed", "r4"]
