"""The authority's input log (authority/storage.py): WAL mode, commit before the core acts, replay = same state."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from trustpatrol.authority.core import AuthorityCore
from trustpatrol.authority.core.authority_core import RobotBack, RobotLost
from trustpatrol.authority.storage import AuthorityStore, DurableCore, StorageError, replay
from trustpatrol.common.model.config import default_scenario_path, load_scenario, override
from trustpatrol.common.wire.keys import AUTHORITY_ID
from trustpatrol.common.wire.messages import Ack, VisitReport
from trustpatrol.deploy.inprocess import InProcessRun


def state(core: AuthorityCore) -> dict:
    """Everything that must survive a restart, as plain values."""
    return {
        "trust": [(s.robot, s.alpha, s.beta, s.trusted) for s in core.ledger.snapshots()],
        "assistors": sorted((r, sorted(core.ledger.assisting(r))) for r in core.robots),
        "owners": core.owners(),
        "dedup": core.dedup.state(),
        "duplicates": core.dedup.duplicates,
        "records": core.records.csv_tables(),
        "next_seq": core.stamper.next_seq,
        "version": core.version,
        "pending": [(a.to, a.msg) for a in core.sender.pending_actions()],
        "deadline": core.next_deadline(),
        "start": core.run_start,
        "awaiting_start": core.awaiting_start(),
        "failed": dict(core.failed),
        "counters": dict(core.counters),
        "rejected": dict(core.rejected),
    }


def durable_run(tmp_path: Path, strategy: str, duration: float) -> tuple[InProcessRun, AuthorityStore]:
    scenario = override(load_scenario(default_scenario_path()), {"strategy": strategy, "duration_s": duration})
    run = InProcessRun(scenario)
    store = AuthorityStore(tmp_path / "authority.db", run.run_id, resume=False)
    durable = DurableCore(run.authority, store)
    run.authority = durable  # the driver calls the authority through these two names
    run.cores[AUTHORITY_ID] = durable
    return run, store


def fresh_core(run: InProcessRun) -> AuthorityCore:
    return AuthorityCore(run.world.graph, run.world.partition, run.scenario)


def test_wal_mode_is_on(tmp_path: Path) -> None:
    store = AuthorityStore(tmp_path / "authority.db", "run-x", resume=False)
    assert store.journal_mode == "wal"
    with sqlite3.connect(tmp_path / "authority.db") as other:
        assert other.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    store.close()


@pytest.mark.pure_python
@pytest.mark.parametrize("strategy", ["local", "central"])
def test_replay_rebuilds_the_same_state(tmp_path: Path, strategy: str) -> None:
    run, store = durable_run(tmp_path, strategy, 900.0)
    run.run()
    live = run.authority.core
    assert store.count() > 100
    store.close()
    again = AuthorityStore(tmp_path / "authority.db", run.run_id, resume=True)
    rebuilt = fresh_core(run)
    counts = replay(again, rebuilt)
    assert counts["errors"] == 0 and counts["message"] > 0 and counts["timer"] > 0 and counts["announce"] == 1
    if strategy == "local":
        assert counts["ask"] > 0 and live.ledger.record("r3").n_observations > 0
    assert state(rebuilt) == state(live)
    again.close()


@pytest.mark.pure_python
def test_replay_includes_a_lost_robot(tmp_path: Path) -> None:
    run, store = durable_run(tmp_path, "central", 300.0)
    run.run()
    durable = run.authority
    durable.on_message(RobotLost("r6"), 250.0)
    durable.on_message(VisitReport(sender="r4", seq=10_000, t=251.0, node=20), 251.0)
    store.close()
    again = AuthorityStore(tmp_path / "authority.db", run.run_id, resume=True)
    rebuilt = fresh_core(run)
    assert replay(again, rebuilt)["lost"] == 1
    assert rebuilt.failed == {"r6": 250.0}
    assert state(rebuilt) == state(durable.core)
    again.close()


@pytest.mark.pure_python
def test_replay_includes_a_robot_that_came_back(tmp_path: Path) -> None:
    run, store = durable_run(tmp_path, "central", 300.0)
    run.run()
    durable = run.authority
    durable.on_message(RobotLost("r6"), 250.0)
    durable.on_message(RobotBack("r6"), 280.0)
    store.close()
    again = AuthorityStore(tmp_path / "authority.db", run.run_id, resume=True)
    rebuilt = fresh_core(run)
    counts = replay(again, rebuilt)
    assert counts["lost"] == 1 and counts["back"] == 1
    assert rebuilt.failed == {} and rebuilt.owners() == durable.core.owners()
    assert state(rebuilt) == state(durable.core)
    again.close()


def test_replay_restores_the_run_start_resend_timer(tmp_path: Path) -> None:
    scenario = override(load_scenario(default_scenario_path()), {"strategy": "central", "duration_s": 300.0})
    run = InProcessRun(scenario)
    store = AuthorityStore(tmp_path / "authority.db", "run-z", resume=False)
    durable = DurableCore(run.authority, store)
    (start,) = durable.announce("run-z", 1000.0, 100.0, now=-30.0)  # before the epoch; resent every 20 sim s
    assert [a.msg for a in durable.on_timer(-10.0)] == [start.msg]
    durable.on_message(Ack(sender="r1", seq=0, t=0.0, of_sender=AUTHORITY_ID, of_seq=start.msg.seq), 0.0)
    store.close()
    again = AuthorityStore(tmp_path / "authority.db", "run-z", resume=True)
    rebuilt = fresh_core(run)
    counts = replay(again, rebuilt)
    assert (counts["announce"], counts["timer"], counts["message"], counts["errors"]) == (1, 1, 1, 0)
    assert rebuilt.awaiting_start() == set(rebuilt.robots) - {"r1"}
    assert rebuilt.next_deadline() == pytest.approx(10.0) and rebuilt.counters["start_resends"] == 1
    assert state(rebuilt) == state(durable.core)
    again.close()


def test_every_input_is_committed_before_the_core_acts(tmp_path: Path) -> None:
    db = tmp_path / "authority.db"
    scenario = override(load_scenario(default_scenario_path()), {"strategy": "central", "duration_s": 300.0})
    run = InProcessRun(scenario)
    store = AuthorityStore(db, "run-y", resume=False)
    reader = sqlite3.connect(db)  # another connection sees only committed rows
    seen: list[int] = []

    class Spy:
        def __init__(self, core: AuthorityCore) -> None:
            self.core = core

        def __getattr__(self, name: str):
            return getattr(self.core, name)

        def on_message(self, msg, now):
            seen.append(reader.execute("SELECT COUNT(*) FROM inputs").fetchone()[0])
            return self.core.on_message(msg, now)

    durable = DurableCore(Spy(run.authority), store)  # type: ignore[arg-type]
    durable.announce("run-y", 0.0, 1.0)
    for i in range(3):
        durable.on_message(VisitReport(sender="r1", seq=i, t=float(i + 1), node=0), float(i + 1))
    assert seen == [2, 3, 4]  # the announce and this visit were already committed
    reader.close()
    store.close()


def test_resume_needs_the_same_runs_log(tmp_path: Path) -> None:
    with pytest.raises(StorageError, match="no authority log"):
        AuthorityStore(tmp_path / "authority.db", "run-a", resume=True)
    AuthorityStore(tmp_path / "authority.db", "run-a", resume=False).close()
    with pytest.raises(StorageError, match="run_id"):
        AuthorityStore(tmp_path / "authority.db", "run-b", resume=True)
    # a new run replaces an old log
    store = AuthorityStore(tmp_path / "authority.db", "run-b", resume=False)
    assert store.count() == 0 and store.meta("run_id") == "run-b"
    store.close()
