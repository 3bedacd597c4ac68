"""The authority's durable storage: an input log in sqlite3 (WAL), replayed through a fresh core on restart.

The authority core is deterministic: its state (trust ledger, owner table, the processed (sender, seq) set,
records, stamper sequence number, outstanding reliable messages, the RunStart and its epoch) is a function
of the inputs it processed, in order. So the store keeps those inputs (event sourcing) instead of snapshots:

* ``announce`` (run id, epoch, time scale), ``message`` (the message's MessagePack bytes), ``lost`` and
  ``back`` (a robot whose liveliness token disappeared, or came back), ``timer`` (which also resends
  RunStart) and ``ask`` (target and request bytes), each with the sim time ``now`` it was processed at;
* every input is committed *before* the core sees it, so before any action it causes (an Ack, a task, an
  answer) leaves the process: nothing acknowledged is ever lost. An input committed but whose actions were
  never sent (a kill -9 in between) is harmless: the robot still waits for its Ack and resends; the replayed
  core recognises the duplicate and acknowledges it.

``python -m authority ... --resume`` opens the run folder's ``authority.db``, replays it through a new
``AuthorityCore`` (its actions are discarded: they were sent, or will be retransmitted from the rebuilt
pending set), and continues live without announcing the run again.

Cost: one INSERT and one COMMIT per input; WAL with ``synchronous=NORMAL`` does not fsync on commit, which
survives a killed process (the WAL is in the OS page cache) but not a power cut; ``synchronous=FULL`` would
survive that too, at one fsync per input.
"""

from __future__ import annotations

import contextlib
import json
import logging
import sqlite3
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from trustpatrol.authority.core.authority_core import AuthorityCore, RobotBack, RobotLost
from trustpatrol.authority.options import DB_NAME
from trustpatrol.common.wire.messages import MessageDecodeError, decode, encode
from trustpatrol.common.wire.contract import Action

log = logging.getLogger(__name__)

__all__ = ["DB_NAME", "StorageError", "StoredInput", "AuthorityStore", "DurableCore", "replay"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS inputs (
    id INTEGER PRIMARY KEY,
    kind TEXT NOT NULL,
    now REAL NOT NULL,
    target TEXT,
    payload BLOB
);
"""
KINDS = ("announce", "message", "lost", "back", "timer", "ask")


class StorageError(ValueError):
    """A store that cannot be created or resumed (the message names the file and the problem)."""


@dataclass(frozen=True, slots=True)
class StoredInput:
    """One logged input of the core."""

    id: int
    kind: str
    now: float
    target: str | None
    payload: bytes | None


class AuthorityStore:
    """The input log of one run's authority (``<run folder>/authority.db``)."""

    def __init__(self, path: Path, run_id: str, *, resume: bool) -> None:
        """Create a new log (``resume=False``, an old one is replaced) or open the run's log to resume it.

        Raises:
            StorageError: resuming a missing log or another run's log.
        """
        self.path = Path(path)
        if resume and not self.path.exists():
            raise StorageError(f"{self.path}: --resume: no authority log to resume")
        if not resume:
            for suffix in ("", "-wal", "-shm"):
                Path(f"{self.path}{suffix}").unlink(missing_ok=True)
            self.path.parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, isolation_level=None)  # autocommit; explicit transactions
        self.journal_mode = self._db.execute("PRAGMA journal_mode=WAL").fetchone()[0]
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(_SCHEMA)
        stored = self.meta("run_id")
        if resume and stored != run_id:
            self.close()
            raise StorageError(f"{self.path}: run_id: the log is of run {stored!r}, not {run_id!r}")
        if not resume:
            self._db.execute("INSERT INTO meta VALUES ('run_id', ?)", (run_id,))
        self.appended = 0
        self.commit_s = 0.0

    @staticmethod
    def run_id_of(path: Path) -> str:
        """The run id of the log at ``path`` (what ``--resume`` without ``--run-id`` resumes).

        Raises:
            StorageError: no log there, or one without a run id.
        """
        if not Path(path).exists():
            raise StorageError(f"{path}: --resume: no authority log to resume")
        with contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True)) as db:
            try:
                row = db.execute("SELECT value FROM meta WHERE key = 'run_id'").fetchone()
            except sqlite3.DatabaseError as err:
                raise StorageError(f"{path}: --resume: not an authority log ({err})") from None
        if not row:
            raise StorageError(f"{path}: --resume: the log holds no run id")
        return str(row[0])

    def meta(self, key: str) -> str | None:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return row[0] if row else None

    def append(self, kind: str, now: float, target: str | None = None, payload: bytes | None = None) -> None:
        """Log one input and commit it (returns once it is in the WAL)."""
        if kind not in KINDS:
            raise ValueError(f"authority/storage.py: kind {kind!r} is not one of {', '.join(KINDS)}")
        started = time.perf_counter()
        self._db.execute("INSERT INTO inputs (kind, now, target, payload) VALUES (?, ?, ?, ?)",
                         (kind, float(now), target, payload))
        self.commit_s += time.perf_counter() - started
        self.appended += 1

    def inputs(self) -> Iterator[StoredInput]:
        """Every logged input, in order."""
        for row in self._db.execute("SELECT id, kind, now, target, payload FROM inputs ORDER BY id"):
            yield StoredInput(*row)

    def count(self) -> int:
        return self._db.execute("SELECT COUNT(*) FROM inputs").fetchone()[0]

    def close(self) -> None:
        """Close the database (idempotent)."""
        if self._db is not None:
            self._db.close()
            self._db = None  # type: ignore[assignment]


class DurableCore:
    """An ``AuthorityCore`` whose every input is committed to an ``AuthorityStore`` before the core sees it.

    Everything else (``next_deadline``, ``records``, ``summary``, ...) is the wrapped core's.
    """

    def __init__(self, core: AuthorityCore, store: AuthorityStore) -> None:
        self.core = core
        self.store = store

    def __getattr__(self, name: str) -> Any:
        return getattr(self.core, name)

    def announce(self, run_id: str, epoch_wall: float, time_scale: float, now: float = 0.0) -> list[Action]:
        self.store.append("announce", now, run_id, json.dumps([epoch_wall, time_scale]).encode())
        return self.core.announce(run_id, epoch_wall, time_scale, now)

    def on_message(self, msg: Any, now: float) -> list[Action]:
        match msg:
            case RobotLost(robot=robot):
                self.store.append("lost", now, robot)
            case RobotBack(robot=robot):
                self.store.append("back", now, robot)
            case _:
                self.store.append("message", now, None, encode(msg))
        return self.core.on_message(msg, now)

    def on_robot_lost(self, robot: str, now: float) -> list[Action]:
        return self.on_message(RobotLost(robot), now)

    def on_robot_back(self, robot: str, now: float) -> list[Action]:
        return self.on_message(RobotBack(robot), now)

    def on_timer(self, now: float) -> list[Action]:
        self.store.append("timer", now)
        return self.core.on_timer(now)

    def on_ask(self, target: str, msg: Any, now: float) -> tuple[Any | None, list[Action]]:
        self.store.append("ask", now, target, encode(msg))
        return self.core.on_ask(target, msg, now)


def replay(store: AuthorityStore, core: AuthorityCore) -> dict[str, int]:
    """Feed every logged input to ``core`` (a fresh one) in order, discarding its actions.

    An input the core raised on (it would have ended the crashed process too) is counted and skipped.
    Returns counts by input kind, plus ``errors``.
    """
    counts = {kind: 0 for kind in KINDS}
    counts["errors"] = 0
    for item in store.inputs():
        try:
            match item.kind:
                case "announce":
                    epoch, scale = json.loads(item.payload or b"[]")
                    core.announce(item.target or "", epoch, scale, item.now)
                case "message":
                    core.on_message(decode(item.payload or b""), item.now)
                case "lost":
                    core.on_robot_lost(item.target or "", item.now)
                case "back":
                    core.on_robot_back(item.target or "", item.now)
                case "timer":
                    core.on_timer(item.now)
                case "ask":
                    core.on_ask(item.target or "", decode(item.payload or b""), item.now)
                case _:
                    raise StorageError(f"{store.path}: input {item.id}: unknown kind {item.kind!r}")
        except (MessageDecodeError, StorageError) as err:
            counts["errors"] += 1
            log.error("replay: input %d (%s) skipped: %s", item.id, item.kind, err)
            continue
        except Exception as err:  # noqa: BLE001 - the live core raised on it as well
            counts["errors"] += 1
            log.error("replay: input %d (%s) raised %r; skipped", item.id, item.kind, err)
            continue
        counts[item.kind] += 1
    return counts
