"""The SQLite file: WAL, versioned migrations, and the JSON of its JSON columns; the
connection every reader takes, whichever database holds the history."""

from __future__ import annotations

import json
import os
import sqlite3
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol, overload

from service.store import rollup_schema
from service.store.dialect import SQLITE, Dialect

# Each entry migrates the schema from version i to i + 1 (PRAGMA user_version): a script
# of statements split at `;`, or the statements themselves (a trigger has `;` inside).
MIGRATIONS: tuple[str | tuple[str, ...], ...] = (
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
    # due times, the schedule's predictions and the causes of lateness; the indexes that
    # the retention job and GET /alerts read by
    """
    ALTER TABLE missions ADD COLUMN due_at TEXT;
    ALTER TABLE missions ADD COLUMN deadline_unix REAL;
    ALTER TABLE missions ADD COLUMN submitted_start_unix REAL;
    ALTER TABLE missions ADD COLUMN submitted_margin_s REAL;
    ALTER TABLE missions ADD COLUMN predicted_end_unix REAL;
    ALTER TABLE missions ADD COLUMN predicted_lateness_s REAL;
    ALTER TABLE missions ADD COLUMN causes_json TEXT NOT NULL DEFAULT '[]';
    ALTER TABLE telemetry ADD COLUMN v_ref_mps REAL;
    UPDATE missions SET deadline_unix =
        COALESCE(started_unix, expected_start_unix, created_unix) + deadline_s / speed
        WHERE speed > 0;
    CREATE INDEX missions_ended ON missions (ended_unix);
    CREATE INDEX telemetry_unix ON telemetry (unix);
    CREATE INDEX events_time ON events (time);
    CREATE INDEX alerts_time ON alerts (time);
    """,
    # robot_stuck: whom the robot waits for, its mode, how long and where it stands
    """
    ALTER TABLE alerts ADD COLUMN waiting_for TEXT;
    ALTER TABLE alerts ADD COLUMN mode TEXT;
    ALTER TABLE alerts ADD COLUMN still_s REAL;
    ALTER TABLE alerts ADD COLUMN x REAL;
    ALTER TABLE alerts ADD COLUMN y REAL;
    """,
    # alert webhooks: one delivery per alert and webhook, the outbox a restart resumes; a
    # webhook is named by a digest of its URL (the URL may carry a credential)
    """
    CREATE TABLE deliveries (
        id TEXT PRIMARY KEY,
        alert_id INTEGER NOT NULL REFERENCES alerts (id) ON DELETE CASCADE,
        webhook TEXT NOT NULL,
        host TEXT NOT NULL,
        robot_id TEXT NOT NULL,
        state TEXT NOT NULL,
        attempts INTEGER NOT NULL DEFAULT 0,
        last_error TEXT,
        last_attempt_at TEXT,
        delivered_at TEXT,
        given_up_reason TEXT,
        UNIQUE (alert_id, webhook)
    );
    CREATE INDEX deliveries_pending ON deliveries (webhook, state, robot_id, alert_id);
    """,
    # the jobs' marks: how far the traces have been decimated
    """
    CREATE TABLE marks (name TEXT PRIMARY KEY, unix REAL NOT NULL);
    """,
    # each mission's forecast as its 201 said it (at = 'submit') and as made from its real
    # start (at = 'start'), with what the obstacle model had learned from; its outcome is
    # the mission's own row (status, lateness_s, ended_unix); deleted with the mission
    """
    CREATE TABLE forecasts (
        mission_id TEXT NOT NULL REFERENCES missions (id) ON DELETE CASCADE,
        at TEXT NOT NULL,
        made_unix REAL NOT NULL,
        p_late REAL NOT NULL,
        lateness_p50_s REAL NOT NULL,
        lateness_p90_s REAL NOT NULL,
        samples INTEGER NOT NULL,
        model_missions INTEGER NOT NULL,
        ontime_version TEXT NOT NULL,
        PRIMARY KEY (mission_id, at)
    );
    """,
    # GET /history/lateness's sums per robot and bucket of ended time (a day, an hour, five
    # minutes), kept by triggers, and each robot's completed missions by lateness
    tuple(rollup_schema.migration()),
    # what the obstacle model has learned (service.store.learned): each completed mission
    # marked once its lesson is in the sums, and the sums per zone; the first start learns
    # the history kept (it knows the map's zones)
    """
    ALTER TABLE missions ADD COLUMN model_learned INTEGER;
    CREATE INDEX missions_unlearned ON missions (seq)
        WHERE status = 'completed' AND model_learned IS NULL;
    CREATE TABLE model_state (
        id INTEGER PRIMARY KEY CHECK (id = 1),
        key TEXT NOT NULL,
        missions INTEGER NOT NULL
    );
    CREATE TABLE model_zones (
        zone TEXT PRIMARY KEY,
        metres_json TEXT NOT NULL,
        obstacles INTEGER NOT NULL
    ) WITHOUT ROWID;
    CREATE TABLE model_blockings (
        zone TEXT NOT NULL,
        whole INTEGER NOT NULL,
        blocked_s REAL NOT NULL
    );
    CREATE TABLE model_blocking_packs (
        zone TEXT NOT NULL,
        whole INTEGER NOT NULL,
        times BLOB NOT NULL,
        PRIMARY KEY (zone, whole)
    ) WITHOUT ROWID;
    """,
    # a robot that is a VDA 5050 vehicle, named by its manufacturer and serial number (both
    # NULL: a simulated robot)
    """
    ALTER TABLE robots ADD COLUMN manufacturer TEXT;
    ALTER TABLE robots ADD COLUMN serial_number TEXT;
    """,
)
SCHEMA_VERSION = len(MIGRATIONS)


class DatabaseUnusable(RuntimeError):
    """The database cannot hold the history; the message says why and what to do."""


class Row(Protocol):
    """A row of a query: read by position and by column name (`sqlite3.Row`, or the same
    shape from `service.store.postgres`). A column's value is whatever the database holds
    there (text, a number, bytes, NULL): the reader knows which."""

    @overload
    def __getitem__(self, key: int | str, /) -> Any: ...
    @overload
    def __getitem__(self, key: slice, /) -> tuple[Any, ...]: ...

    def __iter__(self) -> Iterator[Any]: ...

    def __len__(self) -> int: ...

    def keys(self) -> list[str]: ...


Params = Sequence[object] | Mapping[str, object]
"""A statement's parameters: by position (`?`) or by name (`:name`)."""


class Cursor(Protocol):
    """What the readers use of a query's cursor."""

    @property
    def rowcount(self) -> int: ...

    def fetchone(self) -> Row | None: ...

    def fetchall(self) -> Sequence[Row]: ...

    def __iter__(self) -> Iterator[Row]: ...


class Connection(Protocol):
    """The history's connection as the readers and writers use it: SQLite's own, or
    `service.store.postgres.PgConnection`, which takes the same SQL (`?` placeholders)."""

    @property
    def total_changes(self) -> int: ...

    def execute(self, sql: str, parameters: Params = ..., /) -> Cursor: ...

    def executemany(self, sql: str, parameters: Iterable[Params], /) -> Cursor: ...

    def close(self) -> None: ...


def one(cursor: Cursor) -> Row:
    """The row of a query that always answers one (an aggregate, an INSERT's RETURNING)."""
    row = cursor.fetchone()
    if row is None:
        raise RuntimeError("The query answered no row, where it always answers one.")
    return row


class SqliteConnection(sqlite3.Connection):
    """SQLite's connection, naming its dialect."""

    dialect: Dialect = SQLITE


def connect(path: Path) -> SqliteConnection:
    """Open the database file in WAL mode and bring its schema up to date."""
    conn = sqlite3.connect(
        path, check_same_thread=False, isolation_level=None, factory=SqliteConnection
    )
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


def check_file(path: Path) -> None:
    """Open the SQLite file at `path` (created if absent), bring it up to date and take its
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


Value = str | int | float | None


def conditions(*parts: tuple[str, Value]) -> tuple[str, list[Value]]:
    """A WHERE clause: each (condition, value) whose value is set, a condition with no
    placeholder always; and the parameters, in order."""
    clauses: list[str] = []
    params: list[Value] = []
    for clause, value in parts:
        if "?" not in clause:
            clauses.append(clause)
        elif value is not None:
            clauses.append(clause)
            params.append(value)
    return " AND ".join(clauses), params


def _statements(script: str | tuple[str, ...]) -> list[str]:
    if isinstance(script, tuple):
        return list(script)
    return [s.strip() for s in script.split(";") if s.strip()]


def dumps(value: object) -> str:
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


def loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)
