"""A history moved from an SQLite file into an empty PostgreSQL database, whole: every
table row for row (ids and rowids kept, so pages, cursors and deliveries read the same),
the rollups summed afresh at the end, all in one transaction. The file itself is only
read: a snapshot of it is what is brought up to the current schema and copied."""

from __future__ import annotations

import sqlite3
import tempfile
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
    """Copy the history in the SQLite file `source` into the PostgreSQL database `target`,
    which must hold no history yet; raise `DatabaseUnusable` saying what to fix. The file
    is left as it was (an older schema too, for the ontime that wrote it): a consistent
    snapshot of it (SQLite's backup, a service writing it meanwhile or not) is brought up
    to the current schema, as a start of the service would, and copied."""
    if not source.is_file():
        raise DatabaseUnusable(f"--from {source}: no such file: give the SQLite history to copy.")
    with tempfile.TemporaryDirectory(prefix="ontime-copy-") as scratch:
        snapshot = Path(scratch) / "history.db"
        try:
            _snapshot(source, snapshot)
            src = connect(snapshot)
        except sqlite3.Error as exc:
            raise DatabaseUnusable(f"--from {source} cannot be read as a history ({exc}).") from exc
        try:
            return _copy_into(src, target)
        finally:
            src.close()


def _snapshot(source: Path, to: Path) -> None:
    """`source` as it stands, into the new file `to`, opened read-only."""
    src = sqlite3.connect(f"{source.resolve().as_uri()}?mode=ro", uri=True)
    try:
        dst = sqlite3.connect(to)
        try:
            src.backup(dst)
        finally:
            dst.close()
    finally:
        src.close()


def _copy_into(src: sqlite3.Connection, target: str) -> Copied:
    """Every table of `src` into the PostgreSQL database `target`, in one transaction."""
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
