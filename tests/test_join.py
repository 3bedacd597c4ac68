"""The join ask without processes: the authority's Welcome, a robot core taking it up, incarnations and dedup."""

from __future__ import annotations

import msgspec
import pytest

from trustpatrol.agents.core.rejoin import take_up
from trustpatrol.agents.core.robot_core import RobotCore
from trustpatrol.authority.core.authority_core import AuthorityCore
from trustpatrol.authority.core.joins import Joins
from trustpatrol.common.model.config import Scenario, default_scenario_path, load_scenario, override
from trustpatrol.common.model.world import build_world
from trustpatrol.common.wire import keys
from trustpatrol.common.wire.contract import Send, Stamper
from trustpatrol.common.wire.messages import (
    SEQ_STRIDE, Ack, JoinRequest, ReassignTask, RunStart, VisitReport, Welcome,
)
from trustpatrol.common.wire.reliable import Deduplicator

SCENARIO = override(load_scenario(default_scenario_path()), {"strategy": "central", "duration_s": 1200.0})
WORLD = build_world(SCENARIO)
R3_NODES = [8, 9, 10, 11]  # the museum's room 3 (common/model/museum.py)


def authority() -> AuthorityCore:
    core = AuthorityCore(WORLD.graph, WORLD.partition, SCENARIO, world=WORLD)
    Joins.open(core, "run-7")
    return core


def ask_join(core: AuthorityCore, robot: str, now: float) -> Welcome:
    answer, actions = core.on_ask("join", JoinRequest(sender=robot, seq=0, t=0.0), now)
    assert actions == [] and isinstance(answer, Welcome)
    return answer


def robot(rid: str = "r3") -> RobotCore:
    return RobotCore(rid, WORLD.graph, WORLD.partition, SCENARIO, world=WORLD)


def test_a_first_join_before_the_run_gets_the_run_the_scenario_and_the_initial_block() -> None:
    welcome = ask_join(authority(), "r3", 0.0)
    assert (welcome.run_id, welcome.incarnation, welcome.first_seq, welcome.error) == ("run-7", 0, 0, "")
    assert welcome.nodes == R3_NODES and welcome.at_node is None and welcome.run_start is None
    assert msgspec.json.decode(welcome.scenario, type=Scenario) == SCENARIO


def test_a_robot_not_in_the_team_is_refused_and_the_core_refuses_to_take_that_up() -> None:
    welcome = ask_join(authority(), "r9", 0.0)
    assert "r9" in welcome.error
    with pytest.raises(ValueError, match="refused"):
        take_up(robot(), welcome, 0.0)


def test_a_rejoin_mid_run_gets_a_new_sequence_base_its_last_node_and_the_run_start() -> None:
    core = authority()
    ask_join(core, "r3", 0.0)
    core.announce("run-7", 1000.0, 100.0, 0.0)
    r3 = Stamper("r3")
    for t, node in ((20.0, 9), (35.0, 10)):
        core.on_message(r3.make(VisitReport, t=t, node=node), t)
    again = ask_join(core, "r3", 40.0)
    assert again.incarnation == 1 and again.first_seq == SEQ_STRIDE
    assert again.at_node == 10 and again.nodes == R3_NODES
    assert isinstance(again.run_start, RunStart) and again.run_start.epoch_wall == 1000.0
    assert ask_join(core, "r3", 41.0).first_seq == 2 * SEQ_STRIDE  # every join is a new incarnation
    assert core.joins is not None and core.joins.incarnations == {"r3": 3}


def test_the_authority_counts_a_new_incarnations_visits_and_still_drops_old_duplicates() -> None:
    core = authority()
    core.announce("run-7", 1000.0, 100.0, 0.0)
    old, new = Stamper("r3"), Stamper("r3", first_seq=SEQ_STRIDE)
    first = old.make(VisitReport, t=20.0, node=9)
    core.on_message(first, 20.0)
    core.on_message(new.make(VisitReport, t=60.0, node=8), 60.0)  # seq SEQ_STRIDE: new, not a duplicate
    core.on_message(first, 61.0)  # the old incarnation's copy arriving late: counted once only
    assert [(v.robot, v.node, v.t) for v in core.records.visits] == [("r3", 9, 20.0), ("r3", 8, 60.0)]
    assert core.dedup.duplicates == 1


def test_a_robot_taking_up_a_mid_run_welcome_starts_at_once_where_it_was_last_seen() -> None:
    core = authority()
    ask_join(core, "r3", 0.0)  # its first life
    core.announce("run-7", 1000.0, 100.0, 0.0)
    core.on_message(Stamper("r3").make(VisitReport, t=20.0, node=10), 20.0)
    welcome = ask_join(core, "r3", 40.0)
    r3 = robot()
    actions = take_up(r3, welcome, 40.0)
    assert r3.started and r3.t_start == 40.0 and r3.stamper.next_seq == SEQ_STRIDE + 1  # the RunStart's ack
    assert [a.msg.of_seq for a in actions if isinstance(a, Send) and a.channel == "ack"] == [welcome.run_start.seq]
    assert r3.pose.x == WORLD.graph.position(10)[0] and r3.pose.y == WORLD.graph.position(10)[1]
    assert r3.target == 11  # it drives on to its route's next node
    sent: list[Send] = []
    while not any(a.channel == "visit" for a in sent):
        sent += r3.on_timer(r3.next_deadline())
    visit = next(a.msg for a in sent if a.channel == "visit")
    assert visit.node == 11 and visit.seq >= SEQ_STRIDE and visit.t > 40.0


def test_an_authority_message_older_than_the_welcome_is_acknowledged_but_not_applied_again() -> None:
    core = authority()
    ask_join(core, "r3", 0.0)
    core.announce("run-7", 1000.0, 100.0, 0.0)
    stale = core.stamper.make(ReassignTask, t=30.0, node=9, from_robot="r3", to_robot="r2", reason="failed")
    welcome = ask_join(core, "r3", 40.0)
    fresh = core.stamper.make(ReassignTask, t=50.0, node=8, from_robot="r3", to_robot="r2", reason="failed")
    r3 = robot()
    take_up(r3, msgspec.structs.replace(welcome, nodes=[8, 10, 11]), 40.0)
    assert sorted(r3.nodes) == [8, 10, 11]
    acks = r3.on_message(stale, 45.0)
    assert [a.msg.of_seq for a in acks] == [stale.seq] and sorted(r3.nodes) == [8, 10, 11]
    r3.on_message(fresh, 55.0)
    r3.on_timer(55.0 + SCENARIO.robots.task_apply_delay_s)
    assert sorted(r3.nodes) == [10, 11]


def _tasks_to(actions: list, robot: str) -> list[tuple[int, int]]:
    return [(a.msg.seq, a.msg.node) for a in actions if isinstance(a.msg, ReassignTask) and a.to == robot]


def test_tasks_outstanding_to_a_previous_life_are_forgotten_at_the_rejoin_which_carries_them() -> None:
    core = authority()
    for rid in core.robots:
        ask_join(core, rid, 0.0)
    core.announce("run-7", 1000.0, 100.0, 0.0)
    handed = _tasks_to(core.on_robot_lost("r4", 30.0), "r6")  # r6 takes two of r4's nodes ...
    assert len(handed) == 2
    due = core.sender.next_deadline()
    assert _tasks_to(core.on_timer(due), "r6") == handed  # ... and dies unacknowledged: they are resent,
    for _ in range(20):  # without back-off until their effective time, then backed off
        if core.sender.estimator("r6").rto > core.sender.policy.first_timeout:
            break
        due = core.sender.next_deadline()
        core.on_timer(due)
    assert core.sender.estimator("r6").rto > core.sender.policy.first_timeout
    welcome = ask_join(core, "r6", due + 1.0)  # it restarts before its loss was noticed
    assert {node for _, node in handed} <= set(welcome.nodes)  # the Welcome carries those tasks
    assert all(seq < welcome.seq for seq, _ in handed)  # so the new life counts them as seen
    assert core.counters["cancelled_to_previous_life"] == 2 and core.sender.outstanding_to("r6") == 0
    assert core.sender.estimator("r6").rto == core.sender.policy.first_timeout  # a new process: timeouts afresh
    later: list = []
    while (t := core.sender.next_deadline()) is not None and t < 200.0:
        later += core.on_timer(t)
    assert later and _tasks_to(later, "r6") == []  # r2's still go out (r2 never acknowledged); r6's never again
    assert core.sender.outstanding_to("r2") == 2


def test_an_ack_of_a_previous_lifes_late_message_reaches_the_new_life_which_ignores_it() -> None:
    core = authority()
    ask_join(core, "r3", 0.0)
    core.announce("run-7", 1000.0, 100.0, 0.0)
    old = Stamper("r3").make(VisitReport, t=20.0, node=9)  # sent by the first life just before it died
    welcome = ask_join(core, "r3", 40.0)
    r3 = robot()
    take_up(r3, welcome, 40.0)
    sent: list[Send] = []
    while not any(a.channel == "visit" for a in sent):
        sent += r3.on_timer(r3.next_deadline())
    new = next(a.msg for a in sent if a.channel == "visit")
    assert r3.reliable.outstanding == 1
    acks = [a for a in core.on_message(old, 45.0) if isinstance(a.msg, Ack)]  # processed once, acknowledged
    assert [(a.to, a.msg.of_seq) for a in acks] == [("r3", old.seq)]
    assert [v.node for v in core.records.visits] == [9]
    for ack in acks:
        r3.on_message(ack.msg, 46.0)
    assert r3.counters["stale_acks"] == 1 and r3.reliable.outstanding == 1  # its own visit still awaits its Ack
    for ack in core.on_message(new, new.t):
        r3.on_message(ack.msg, new.t)
    assert r3.reliable.outstanding == 0 and [v.node for v in core.records.visits] == [9, new.node]


def test_a_welcome_that_only_repeats_the_initial_block_leaves_the_core_as_a_fresh_one() -> None:
    welcome = ask_join(authority(), "r3", 0.0)
    fresh, joined = robot(), robot()
    take_up(joined, welcome, 0.0)
    assert (joined.pose, joined.nodes, joined.stamper.next_seq) == (fresh.pose, fresh.nodes, 0)


def test_join_keys_name_their_robot_and_lie_outside_every_run() -> None:
    key = keys.join("museum-lab", "r3")
    assert key == "trustpatrol/@v1/@join/museum-lab/r3"
    assert keys.joiner(key) == "r3"
    assert keys.join_all("museum-lab") == "trustpatrol/@v1/@join/museum-lab/*"
    with pytest.raises(ValueError, match="not a"):
        keys.joiner(keys.trust_query("museum-lab"))
    with pytest.raises(ValueError):
        keys.parse(key)  # no run's key parses as a join key, nor the other way round
    with pytest.raises(ValueError, match="forbidden"):
        keys.join("a/b", "r3")


def test_seen_below_marks_everything_older_as_duplicate_and_keeps_the_newer() -> None:
    dedup = Deduplicator()
    assert dedup.first_time("authority", 12)
    dedup.seen_below("authority", 10)
    assert not dedup.first_time("authority", 3) and not dedup.first_time("authority", 9)
    assert not dedup.first_time("authority", 12) and dedup.first_time("authority", 10)
    assert dedup.first_time("authority", 11) and dedup.state()["authority"] == (12, [])
    assert dedup.duplicates == 3


def test_ack_of_a_rejoined_robots_message_reaches_its_sender() -> None:
    core = authority()
    core.announce("run-7", 1000.0, 100.0, 0.0)
    msg = Stamper("r3", first_seq=SEQ_STRIDE).make(VisitReport, t=60.0, node=8)
    acks = [a.msg for a in core.on_message(msg, 60.0) if isinstance(a.msg, Ack)]
    assert [(a.of_sender, a.of_seq) for a in acks] == [("r3", SEQ_STRIDE)]


def test_the_authority_command_names_a_bad_scenario_in_one_line_before_it_connects(tmp_path, capsys) -> None:
    from trustpatrol.cli import main

    code = main(["authority", "--router", "tcp/127.0.0.1:9", "--scenario", str(tmp_path / "nope.toml"),
                 "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == [f"authority: error: {tmp_path / 'nope.toml'}: cannot read: No such file or directory"]
    assert not (tmp_path / "run").exists()  # nothing written


def test_ctrl_c_while_the_command_still_loads_is_one_line_and_code_130(monkeypatch, capsys) -> None:
    from trustpatrol import cli

    def interrupted() -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    assert cli.main(["robot", "--id", "r1", "--router", "tcp/127.0.0.1:9"]) == 130
    assert capsys.readouterr().err.splitlines() == ["trustpatrol: interrupted"]


def test_an_authority_without_scenario_runs_the_shipped_museum_and_picks_a_run_id(tmp_path) -> None:
    from trustpatrol.authority.process import _setup, parse_args

    setup = _setup(parse_args(["--router", "tcp/127.0.0.1:9", "--out", str(tmp_path / "run")]))
    assert setup.scenario == load_scenario(default_scenario_path()) and setup.world.robots == WORLD.robots
    assert setup.run_id.startswith("run-") and (tmp_path / "run" / "scenario.json").is_file()


def test_robots_sharing_an_out_folder_each_rename_a_whole_map_copy_into_place(tmp_path, monkeypatch) -> None:
    """Two robots of one host write the sent graph file under one ``out``: a reader only ever sees a whole file."""
    import os

    from trustpatrol.common.model.maps import grid_for_team
    from trustpatrol.common.runtime import join

    grid_for_team(16).save_json(tmp_path / "grid16.json")
    sent = (tmp_path / "grid16.json").read_bytes()
    scenario = override(load_scenario(default_scenario_path()),
                        {"robots.count": 16, "map.kind": "file", "map.file": str(tmp_path / "grid16.json")})
    welcome = Welcome(sender="authority", seq=1, t=0.0, run_id="run", incarnation=0, first_seq=0,
                      scenario=msgspec.json.encode(scenario), map_name="grid16.json", map_file=sent)
    out = tmp_path / "out"
    seen: list[bytes] = []
    real_replace = os.replace

    def replace_and_look(src, dst):  # the moment another robot could read the file
        seen.append((out / "map" / "grid16.json").read_bytes() if (out / "map" / "grid16.json").exists() else b"")
        real_replace(src, dst)
        seen.append((out / "map" / "grid16.json").read_bytes())

    monkeypatch.setattr(join.os, "replace", replace_and_look)
    setups = [join.setup_of(welcome, robot, out) for robot in ("r1", "r2")]
    assert seen == [b"", sent, sent, sent]  # never a truncated or half-written copy, before or after a rename
    assert all(s.scenario.map.file == str(out / "map" / "grid16.json") for s in setups)
    assert sorted(p.name for p in (out / "map").iterdir()) == ["grid16.json"]  # no partial copy left behind
