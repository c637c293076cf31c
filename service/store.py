"""SQLite history: one file, WAL, one writer thread, batched writes, versioned migrations."""

from __future__ import annotations

import asyncio
import json
import logging
import os
import queue
import sqlite3
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from pathlib import Path
from typing import Any, TypeVar

from service.schemas import TIME_MAX_UNIX, TIME_MIN_UNIX

T = TypeVar("T")
log = logging.getLogger(__name__)

# Each entry migrates the schema from version i to i + 1 (PRAGMA user_version).
MIGRATIONS: tuple[str, ...] = (
    """
    CREATE TABLE robots (
        id TEXT PRIMARY KEY,
        x REAL NOT NULL, y REAL NOT NULL, theta REAL NOT NULL,
        created_at TEXT NOT NULL,
        removed_at TEXT
    );
    CREATE TABLE missions (
        seq INTEGER PRIMARY KEY AUTOINCREMENT,
        id TEXT NOT NULL UNIQUE,
        robot_id TEXT NOT NULL,
        status TEXT NOT NULL,
        policy TEXT NOT NULL,
        start_json TEXT NOT NULL,
        waypoints_json TEXT NOT NULL,
        disturbances_json TEXT NOT NULL,
        deadline_s REAL NOT NULL,
        margin_start_s REAL NOT NULL,
        speed REAL NOT NULL,
        margin_s REAL,
        lateness_s REAL,
        leg INTEGER,
        t_s REAL,
        created_at TEXT NOT NULL,
        created_unix REAL NOT NULL,
        start_at TEXT,
        expected_start_unix REAL,
        started_at TEXT,
        started_unix REAL,
        ended_at TEXT,
        ended_unix REAL,
        last_seen_at TEXT,
        reason TEXT,
        idempotency_key TEXT UNIQUE,
        body_hash TEXT
    );
    CREATE INDEX missions_robot ON missions (robot_id, seq);
    CREATE INDEX missions_status ON missions (status, seq);
    CREATE TABLE legs (
        mission_id TEXT NOT NULL,
        idx INTEGER NOT NULL,
        start_json TEXT NOT NULL,
        end_json TEXT NOT NULL,
        duration_s REAL NOT NULL,
        distance_m REAL NOT NULL,
        t_min_s REAL NOT NULL,
        t_min_max_s REAL NOT NULL,
        planned_start_s REAL NOT NULL,
        planned_end_s REAL NOT NULL,
        actual_end_s REAL,
        lateness_s REAL,
        PRIMARY KEY (mission_id, idx)
    );
    CREATE TABLE events (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        mission_id TEXT,
        robot_id TEXT NOT NULL,
        t_s REAL,
        time TEXT NOT NULL,
        kind TEXT NOT NULL,
        data_json TEXT NOT NULL
    );
    CREATE INDEX events_mission ON events (mission_id, id);
    CREATE TABLE alerts (
        id INTEGER PRIMARY KEY AUTOINCREMENT,
        type TEXT NOT NULL,
        robot_id TEXT NOT NULL,
        mission_id TEXT,
        t_s REAL,
        time TEXT NOT NULL,
        margin_s REAL,
        predicted_lateness_s REAL,
        message TEXT NOT NULL
    );
    CREATE TABLE telemetry (
        mission_id TEXT,
        robot_id TEXT NOT NULL,
        t_s REAL,
        time TEXT NOT NULL,
        unix REAL NOT NULL,
        x REAL NOT NULL, y REAL NOT NULL, theta REAL NOT NULL,
        speed_mps REAL NOT NULL,
        mode TEXT NOT NULL,
        leg INTEGER,
        margin_s REAL,
        lateness_s REAL
    );
    CREATE INDEX telemetry_mission ON telemetry (mission_id, t_s);
    """,
)
SCHEMA_VERSION = len(MIGRATIONS)


class DatabaseUnusable(RuntimeError):
    """The database file cannot hold the history; the message says why and what to do."""


def connect(path: Path) -> sqlite3.Connection:
    """Open the database file in WAL mode and bring its schema up to date."""
    conn = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
    conn.row_factory = sqlite3.Row
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA synchronous=NORMAL")
    conn.execute("PRAGMA foreign_keys=ON")
    migrate(conn)
    return conn


def migrate(conn: sqlite3.Connection) -> int:
    """Apply the migrations past the file's `user_version`; return the version reached."""
    version = int(conn.execute("PRAGMA user_version").fetchone()[0])
    if version > SCHEMA_VERSION:
        raise DatabaseUnusable(
            f"The database has schema version {version}, newer than this ontime "
            f"({SCHEMA_VERSION}): use a newer ontime or another --db file."
        )
    for target in range(version + 1, SCHEMA_VERSION + 1):
        conn.execute("BEGIN IMMEDIATE")
        try:
            for statement in _statements(MIGRATIONS[target - 1]):
                conn.execute(statement)
            conn.execute(f"PRAGMA user_version = {target}")
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
    return SCHEMA_VERSION


def check_database(path: Path) -> None:
    """Open `path` as the history (creating it if absent), bring it up to date and take its
    write lock once; raise `DatabaseUnusable` with one sentence naming what is wrong."""
    try:
        conn = connect(path)
    except sqlite3.Error as exc:
        raise DatabaseUnusable(_why_unusable(path, exc)) from exc
    try:
        conn.execute("BEGIN IMMEDIATE")  # a read-only file opens, but cannot take this lock
        conn.execute("ROLLBACK")
    except sqlite3.Error as exc:
        raise DatabaseUnusable(_why_unusable(path, exc)) from exc
    finally:
        conn.close()


def _why_unusable(path: Path, exc: sqlite3.Error) -> str:
    said = str(exc).rstrip(".")
    where = path.absolute().parent
    if path.is_dir():
        return f"--db {path} is a directory: give the path of a file, such as {path / 'ontime.db'}."
    if not where.is_dir():
        return (
            f"--db {path}: the directory {where} does not exist: create it "
            f"(mkdir -p {where}) or choose another --db."
        )
    if path.exists() and not os.access(path, os.W_OK):
        return f"--db {path} is read-only: make it writable (chmod u+w) or choose another --db."
    if not os.access(where, os.W_OK | os.X_OK):
        return (
            f"--db {path}: the directory {where} is read-only, and SQLite writes its "
            f"{path.name}-wal and {path.name}-shm files beside the database: make the "
            "directory writable or choose another --db."
        )
    if type(exc) is sqlite3.DatabaseError:  # "file is not a database", not an I/O error
        return (
            f"--db {path} is not an SQLite database ({said}): move it away or choose another --db."
        )
    return (
        f"--db {path} cannot be used ({said}): check the file, its directory and their "
        "permissions, or choose another --db."
    )


def _statements(script: str) -> list[str]:
    return [s.strip() for s in script.split(";") if s.strip()]


# The times a mission row derives its ISO times from: each, plus up to its deadline, must
# fall where the API can show it. Earlier versions stored some that did not (a far-future
# start_at), and every list that held such a row failed.
_UNSHOWABLE = """
    speed <= 0
    OR created_unix NOT BETWEEN :lo AND :hi
    OR ended_unix NOT BETWEEN :lo AND :hi
    OR expected_start_unix NOT BETWEEN :lo AND :hi
    OR expected_start_unix + deadline_s / speed NOT BETWEEN :lo AND :hi
    OR started_unix NOT BETWEEN :lo AND :hi
    OR started_unix + deadline_s / speed NOT BETWEEN :lo AND :hi
"""


def repair_unshowable_missions(conn: sqlite3.Connection, now_iso: str) -> list[str]:
    """Mark `failed`, with the reason, each mission whose times cannot be shown, and drop
    the estimate that cannot; return their ids. Idempotent: a repaired row is showable."""
    bounds = {"lo": TIME_MIN_UNIX, "hi": TIME_MAX_UNIX}
    rows = conn.execute(
        f"SELECT id, start_at, created_at FROM missions WHERE {_UNSHOWABLE}", bounds
    ).fetchall()
    for mission_id, start_at, created_at in rows:
        asked = f" (start_at {start_at})" if start_at else ""
        reason = (
            f"Stored by an earlier version with times out of the range the API shows{asked}; "
            f"marked failed on startup at {now_iso}."
        )
        conn.execute(
            "UPDATE missions SET status = 'failed', reason = :reason, lateness_s = NULL, "
            "speed = CASE WHEN speed > 0 THEN speed ELSE 1.0 END, "
            "expected_start_unix = NULL, "
            "started_unix = CASE WHEN started_unix BETWEEN :lo AND :hi - deadline_s / speed "
            "THEN started_unix END, "
            "created_unix = MIN(MAX(created_unix, :lo), :hi), "
            "ended_unix = MIN(MAX(COALESCE(ended_unix, created_unix), :lo), :hi), "
            "ended_at = COALESCE(ended_at, :created_at) WHERE id = :id",
            {**bounds, "reason": reason, "created_at": created_at, "id": mission_id},
        )
    return [r[0] for r in rows]


Job = Callable[[sqlite3.Connection], Any]
_STOP = object()


class Store:
    """Owns the one connection; every statement runs on its writer thread, in order.

    `submit` queues a write and returns at once; the writer drains what is queued and runs
    it in one transaction (batched inserts). `call` queues a job and awaits its result, so
    a read sees every write submitted before it.
    """

    def __init__(self, path: Path, max_batch: int = 2000) -> None:
        self.path = path
        self._max_batch = max_batch
        self._jobs: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._conn = connect(path)
        self._thread = threading.Thread(target=self._run, name="ontime-store", daemon=True)
        # The writer never checkpoints the WAL itself (that fsyncs, and would stall the
        # commit a request waits on): a second connection does it in the background.
        self._conn.execute("PRAGMA wal_autocheckpoint = 0")
        self._stop_ckpt = threading.Event()
        self._ckpt_thread = threading.Thread(
            target=self._checkpoint_loop, name="ontime-wal-checkpoint", daemon=True
        )
        self._closed = False
        self.batches = 0  # transactions committed

    def start(self) -> None:
        self._thread.start()
        self._ckpt_thread.start()

    def _checkpoint_loop(self, period_s: float = 2.0) -> None:
        conn = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        try:
            while not self._stop_ckpt.wait(period_s):
                try:
                    conn.execute("PRAGMA wal_checkpoint(PASSIVE)")
                except sqlite3.OperationalError:
                    log.warning("A WAL checkpoint failed; the next one will catch up.")
        finally:
            conn.close()

    def close(self) -> None:
        """Flush what is queued, then close the connection."""
        if self._closed:
            return
        self._closed = True
        self._stop_ckpt.set()
        self._ckpt_thread.join(timeout=30)
        self._jobs.put(_STOP)
        self._thread.join(timeout=30)
        self._conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        self._conn.close()

    def submit(self, job: Job) -> None:
        if self._closed:
            return
        self._jobs.put((job, None))

    def submit_sql(self, sql: str, params: Sequence[Any] = ()) -> None:
        self.submit(lambda conn: conn.execute(sql, params))

    def submit_many(self, sql: str, rows: Sequence[Sequence[Any]]) -> None:
        self.submit(lambda conn: conn.executemany(sql, rows))

    def call_blocking(self, job: Callable[[sqlite3.Connection], T]) -> T:
        """Run `job` on the writer thread and wait for it (not from the event loop)."""
        fut: Future[T] = Future()
        self._jobs.put((job, fut))
        return fut.result()

    async def call(self, job: Callable[[sqlite3.Connection], T]) -> T:
        if self._closed:
            raise RuntimeError("The store is closed.")
        fut: Future[T] = Future()
        self._jobs.put((job, fut))
        return await asyncio.wrap_future(fut)

    def _run(self) -> None:
        conn = self._conn
        stop = False
        while not stop:
            batch = [self._jobs.get()]
            while len(batch) < self._max_batch:
                try:
                    batch.append(self._jobs.get_nowait())
                except queue.Empty:
                    break
            done: list[tuple[Future[Any], Any, BaseException | None]] = []
            conn.execute("BEGIN")
            for item in batch:
                if item is _STOP:
                    stop = True
                    continue
                job, fut = item
                conn.execute("SAVEPOINT job")
                try:
                    result = job(conn)
                    if isinstance(result, sqlite3.Cursor):
                        result = None
                    conn.execute("RELEASE job")
                    if fut is not None:
                        done.append((fut, result, None))
                except Exception as exc:  # one bad job must not lose the batch
                    conn.execute("ROLLBACK TO job")
                    conn.execute("RELEASE job")
                    if fut is not None:
                        done.append((fut, None, exc))
                    else:
                        log.exception("A queued database write failed and was skipped.")
            conn.execute("COMMIT")
            self.batches += 1
            for fut, result, error in done:
                if error is None:
                    fut.set_result(result)
                else:
                    fut.set_exception(error)


def dumps(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


def loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)
