"""The SQLite file: WAL, versioned migrations, and the JSON of its JSON columns."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path
from typing import Any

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
        raise RuntimeError(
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


def _statements(script: str) -> list[str]:
    return [s.strip() for s in script.split(";") if s.strip()]


def dumps(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"), allow_nan=False)


def loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)
