"""A history moved from an SQLite file into an empty PostgreSQL database, whole: every
table row for row (ids and rowids kept, so pages, cursors and deliveries read the same),
the rollups summed afresh at the end, all in one transaction."""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass
from pathlib import Path

from service.store import postgres, rollup_schema
from service.store.db import DatabaseUnusable, connect

# In the order their references need; the rollups are summed from them (`refill`).
TABLES = (
    "robots",
    "missions",
    "legs",
    "events",
    "alerts",
    "deliveries",
    "telemetry",
    "marks",
    "forecasts",
    "model_state",
    "model_zones",
    "model_blockings",
    "model_blocking_packs",
)
# identity columns whose sequence must continue after the rows copied with their ids
IDENTITIES = (
    ("missions", "seq"),
    ("events", "id"),
    ("alerts", "id"),
    ("telemetry", "rowid"),
    ("deliveries", "rowid"),
)
BATCH = 5000  # rows read from SQLite at a time


@dataclass(frozen=True, slots=True)
class Copied:
    """Rows copied, per table."""

    rows: dict[str, int]


def copy_history(source: Path, target: str) -> Copied:
    """Copy the history in the SQLite file `source` (brought up to the current schema
    first, as a start of the service would) into the PostgreSQL database `target`, which
    must hold no history yet; raise `DatabaseUnusable` saying what to fix."""
    if not source.is_file():
        raise DatabaseUnusable(f"--from {source}: no such file: give the SQLite history to copy.")
    try:
        src = connect(source)
    except sqlite3.Error as exc:
        raise DatabaseUnusable(f"--from {source} cannot be read as a history ({exc}).") from exc
    dst = postgres.connect(target)
    try:
        held = [t for t in TABLES if dst.execute(f"SELECT 1 FROM {t} LIMIT 1").fetchone()]
        if held:
            raise DatabaseUnusable(
                f"--to {postgres.shown(target)} already holds a history (rows in "
                f"{', '.join(held)}): copy into an empty database (createdb a new one)."
            )
        counts: dict[str, int] = {}
        dst.execute("BEGIN")
        try:
            rollup_schema.suspend(dst)
            for table in TABLES:
                counts[table] = _copy_table(src, dst, table)
            for table, column in IDENTITIES:
                dst.execute(
                    f"SELECT setval(pg_get_serial_sequence('{table}', '{column}'), "
                    f"COALESCE((SELECT MAX({column}) FROM {table}), 0) + 1, false)"
                )
            rollup_schema.refill(dst)
            dst.execute("COMMIT")
        except BaseException:
            dst.execute("ROLLBACK")
            raise
        return Copied(counts)
    finally:
        dst.close()
        src.close()


def _copy_table(src: sqlite3.Connection, dst: postgres.PgConnection, table: str) -> int:
    columns = [r[1] for r in src.execute(f"PRAGMA table_info({table})").fetchall()]
    if table in postgres.ROWID_TABLES:
        columns = ["rowid", *columns]
    names = ", ".join(columns)
    cursor = src.execute(f"SELECT {names} FROM {table}")
    n = 0
    while rows := cursor.fetchmany(BATCH):
        dst.copy_rows(table, columns, rows)
        n += len(rows)
    return n
