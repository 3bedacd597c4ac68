"""``--fault`` specs: parsing and its one-line errors, the in-process driver's kill and partition, the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from trustpatrol.cli import main
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.model.faults import Fault, FaultError, parse_fault, parse_faults
from trustpatrol.common.wire.messages import SEQ_STRIDE
from trustpatrol.deploy.inprocess import InProcessRun

TEAM = [f"r{i}" for i in range(1, 9)]
SCENARIO = override(load_scenario(default_scenario_path()), {"strategy": "central", "duration_s": 900.0})


def test_good_specs_parse_into_faults_in_time_order() -> None:
    faults = parse_faults(["r8:partition@1200+150", "r6:kill@600", "authority:restart@900"], TEAM, 1800.0)
    assert faults == [Fault("r6", "kill", 600.0, 0.0, "r6:kill@600"),
                      Fault("authority", "restart", 900.0, 0.0, "authority:restart@900"),
                      Fault("r8", "partition", 1200.0, 150.0, "r8:partition@1200+150")]
    cut = faults[2]
    assert cut.end_s == 1350.0 and cut.active(1200.0) and cut.active(1349.9) and not cut.active(1350.0)
    assert not faults[0].active(600.0)  # only a partition holds over time


@pytest.mark.parametrize(("spec", "problem"), [
    ("r6-kill-600", "expected TARGET:ACTION@T"),
    ("r9:kill@600", "target 'r9' is neither 'authority' nor a robot of the team (r1..r8)"),
    ("r6:explode@600", "action 'explode' is not one of kill, restart, partition"),
    ("r6:kill@soon", "time 'soon' is not a number of sim seconds"),
    ("r6:kill@-5", "must be a finite number of sim seconds > 0"),
    ("r6:kill@inf", "must be a finite number of sim seconds > 0"),
    ("r6:kill@1800", "is not inside the run (duration 1800 s)"),
    ("r8:partition@1200", "a partition needs its length"),
    ("r8:kill@1200+150", "only a partition or a restart has a length"),
    ("r8:partition@1200+0", "length must be a finite number"),
    ("authority:kill@900", "killing the authority ends the run"),
])
def test_a_bad_spec_is_one_line_naming_it_and_the_problem(spec: str, problem: str) -> None:
    with pytest.raises(FaultError) as err:
        parse_fault(spec, TEAM, 1800.0)
    message = str(err.value)
    assert message.startswith(f"--fault {spec}: ") and problem in message and "\n" not in message


def test_faults_of_one_target_must_not_overlap() -> None:
    with pytest.raises(FaultError, match="r8:kill@1300: overlaps --fault r8:partition@1200"):
        parse_faults(["r8:partition@1200+150", "r8:kill@1300"], TEAM, 1800.0)
    with pytest.raises(FaultError, match="overlaps --fault r6:kill@600"):
        parse_faults(["r6:kill@600", "r6:restart@700"], TEAM, 1800.0)
    assert len(parse_faults(["r8:partition@100+50", "r8:restart@150"], TEAM, 1800.0)) == 2


def test_the_in_process_driver_injects_faults_of_robots_only() -> None:
    for spec in ("authority:restart@900", "authority:partition@100+10"):
        with pytest.raises(FaultError, match="the in-process driver injects kill, partition, restart of a robot only"):
            parse_fault(spec, TEAM, 1800.0, driver="inprocess")
    assert parse_fault("r6:restart@600", TEAM, 1800.0, driver="inprocess").action == "restart"
    with pytest.raises(FaultError, match="the in-process driver restarts a robot at once"):
        parse_fault("r6:restart@600+20", TEAM, 1800.0, driver="inprocess")


def test_a_restart_may_stay_down_for_its_length() -> None:
    down = parse_fault("authority:restart@300+20", TEAM, 1800.0)
    assert (down.action, down.at_s, down.span_s, down.end_s, down.active(310.0)) == ("restart", 300.0, 20.0, 320.0,
                                                                                      False)
    with pytest.raises(FaultError, match="r6:kill@310: overlaps --fault r6:restart@300"):
        parse_faults(["r6:restart@300+20", "r6:kill@310"], TEAM, 1800.0)


def test_an_in_process_kill_fails_the_robot_at_its_instant_and_hands_its_nodes_over() -> None:
    faults = parse_faults(["r6:kill@300"], TEAM, SCENARIO.duration_s, driver="inprocess")
    run = InProcessRun(SCENARIO, faults=faults).run()
    assert run.authority.failed == {"r6": 300.0}
    moved = [(m.node, m.from_robot) for m in run.authority.records.reassignments if m.reason == "failed"]
    assert sorted(n for n, _ in moved) == [20, 21, 22, 23] and {f for _, f in moved} == {"r6"}
    assert max(t for t, _ in run.robots["r6"].visit_log) <= 300.0  # nothing after its death
    assert run.fault_core is not None and run.fault_core.log[0]["killed_at_s"] == 300.0
    later = [t for rid in ("r4", "r7") for t, v in run.robots[rid].visit_log if v in (20, 21, 22, 23)]
    assert later and min(later) > 300.0  # its nodes are patrolled by the helpers


def test_an_in_process_partition_delays_a_robots_reports_and_loses_none() -> None:
    faults = parse_faults(["r2:partition@200+100"], TEAM, SCENARIO.duration_s, driver="inprocess")
    run = InProcessRun(SCENARIO, faults=faults).run()
    made = [t for t, _ in run.robots["r2"].visit_log]
    recorded = [v.t for v in run.authority.records.visits if v.robot == "r2"]
    assert sorted(recorded) == made  # every visit arrived, once: those of the partition resent after it
    assert any(200.0 <= t < 300.0 for t in made)
    assert run.robots["r2"].counters["retransmissions"] > 0
    assert run.fault_core is not None and run.fault_core.log[0]["dropped"] > 0
    assert run.authority.failed == {}  # a partition is no death


def test_an_in_process_restart_rejoins_counts_every_visit_once_and_gets_the_nodes_back() -> None:
    faults = parse_faults(["r6:restart@300"], TEAM, SCENARIO.duration_s, driver="inprocess")
    run = InProcessRun(SCENARIO, faults=faults).run()
    r6 = run.robots["r6"]  # the second life
    assert r6.stamper.next_seq > SEQ_STRIDE and r6.t_start == 300.0
    assert run.authority.joins is not None and run.authority.joins.incarnations["r6"] == 2
    assert run.authority.counters["robots_failed"] == 1 and run.authority.counters["robots_back"] == 1
    assert run.authority.failed == {} and sorted(run.authority.nodes_of("r6")) == [20, 21, 22, 23]
    recorded = [(v.t, v.node) for v in run.authority.records.visits if v.robot == "r6"]
    assert len(recorded) == len(set(recorded))  # nobody counted twice
    assert [x for x in recorded if x[0] > 300.0] == sorted(r6.visit_log)  # the second life's, all of them
    assert run.authority.dedup.duplicates == 0


def test_trustpatrol_run_refuses_a_bad_fault_before_writing_anything(tmp_path: Path, capsys) -> None:
    out = tmp_path / "run"
    code = main(["run", "--driver", "inprocess", "--duration", "600", "--out", str(out), "--fault", "r6:kill@900"])
    err = capsys.readouterr().err.strip()
    assert code == 2 and err == ("trustpatrol: error: --fault r6:kill@900: time 900 s is not inside the run "
                                 "(duration 600 s)")
    assert not out.exists()


def test_trustpatrol_run_in_process_with_a_kill_records_it_in_the_summary(tmp_path: Path) -> None:
    out = tmp_path / "run"
    assert main(["run", "--driver", "inprocess", "--duration", "600", "--out", str(out), "--quiet",
                 "--fault", "r6:kill@250"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["faults"] == [{"spec": "r6:kill@250", "target": "r6", "action": "kill", "at_s": 250.0,
                                  "killed_at_s": 250.0}]
    assert summary["robots"]["r6"]["failed"] is True and summary["robots"]["r6"]["failed_at"] == 250.0
