"""The missions and legs tables: typed reads and writes, the only SQL about missions."""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from service.schemas import TIME_MAX_UNIX, TIME_MIN_UNIX
from service.store.db import Connection, Row, Value, conditions, loads
from service.store.dialect import dialect_of
from service.store.records import (
    COLUMN_OF,
    LEG_COLUMNS,
    MISSION_FIELDS,
    EventRecord,
    LegRecord,
    MissionRecord,
)

Conn = Connection
log = logging.getLogger(__name__)


def _columns(fields: Iterable[str]) -> list[str]:
    return [COLUMN_OF.get(f, f) for f in fields]


def insert(conn: Conn, m: MissionRecord, legs: Sequence[LegRecord]) -> None:
    cols = _columns(MISSION_FIELDS)
    conn.execute(
        f"INSERT INTO missions ({', '.join(cols)}) VALUES ({', '.join('?' * len(cols))})",
        [m.column(f) for f in MISSION_FIELDS],
    )
    insert_legs(conn, legs)


def insert_legs(conn: Conn, legs: Sequence[LegRecord]) -> None:
    conn.executemany(
        f"INSERT INTO legs ({LEG_COLUMNS}) VALUES ({', '.join('?' * 12)})",
        [leg.row() for leg in legs],
    )


def replace_legs(conn: Conn, mission_id: str, legs: Sequence[LegRecord]) -> None:
    conn.execute("DELETE FROM legs WHERE mission_id = ?", (mission_id,))
    insert_legs(conn, legs)


def update(conn: Conn, m: MissionRecord, fields: Sequence[str] = ()) -> None:
    """Write `fields` of `m` (every field when empty)."""
    names = [f for f in (fields or MISSION_FIELDS) if f != "id"]
    sets = ", ".join(f"{c} = ?" for c in _columns(names))
    values: list[Value] = [m.column(f) for f in names]
    conn.execute(f"UPDATE missions SET {sets} WHERE id = ?", [*values, m.id])


def update_leg_result(conn: Conn, leg: LegRecord) -> None:
    conn.execute(
        "UPDATE legs SET actual_end_s = ?, lateness_s = ? WHERE mission_id = ? AND idx = ?",
        (leg.actual_end_s, leg.lateness_s, leg.mission_id, leg.idx),
    )


def robot_has_missions(conn: Conn, robot_id: str) -> bool:
    """Whether any mission of the robot is stored (a robot removed keeps its history)."""
    row = conn.execute("SELECT 1 FROM missions WHERE robot_id = ? LIMIT 1", (robot_id,))
    return row.fetchone() is not None


def unfinished(conn: Conn) -> list[MissionRecord]:
    """The missions still queued or running."""
    rows = conn.execute(
        "SELECT * FROM missions WHERE status IN ('queued', 'running') ORDER BY seq"
    ).fetchall()
    return [MissionRecord.from_row(r) for r in rows]


def idempotency_keys(conn: Conn) -> list[tuple[str, str, str]]:
    """(key, body hash, mission id) of every mission created with a key."""
    rows = conn.execute(
        "SELECT idempotency_key, body_hash, id FROM missions WHERE idempotency_key IS NOT NULL"
    ).fetchall()
    return [(r[0], r[1], r[2]) for r in rows]


def _legs_of(conn: Conn, ids: Sequence[str]) -> dict[str, list[LegRecord]]:
    out: dict[str, list[LegRecord]] = {i: [] for i in ids}
    if not ids:
        return out
    rows = conn.execute(
        f"SELECT * FROM legs WHERE mission_id IN ({', '.join('?' * len(ids))}) "
        "ORDER BY mission_id, idx",
        list(ids),
    ).fetchall()
    for row in rows:
        out[row["mission_id"]].append(LegRecord.from_row(row))
    return out


class Unreadable(Exception):
    """A stored mission this version cannot read (the log has the row's error)."""


def _record(row: Row) -> MissionRecord | None:
    try:
        return MissionRecord.from_row(row)
    except (ValueError, TypeError, KeyError):  # json.JSONDecodeError is a ValueError
        log.warning("Mission %r cannot be read; it was left out.", row["id"], exc_info=True)
        return None


@dataclass(frozen=True, slots=True)
class StoredMission:
    mission: MissionRecord
    legs: list[LegRecord]
    events: list[EventRecord] | None


def get(conn: Conn, mission_id: str, with_events: bool) -> StoredMission | None:
    """The mission, or None when there is none; raises Unreadable for a row that is."""
    row = conn.execute("SELECT * FROM missions WHERE id = ?", (mission_id,)).fetchone()
    if row is None:
        return None
    record = _record(row)
    if record is None:
        raise Unreadable(mission_id)
    events = None
    if with_events:
        events = [
            EventRecord(mission_id, e["robot_id"], e["t_s"], e["time"], e["kind"], loads(e[5]))
            for e in conn.execute(
                "SELECT mission_id, robot_id, t_s, time, kind, data_json FROM events "
                "WHERE mission_id = ? ORDER BY id",
                (mission_id,),
            ).fetchall()
        ]
    return StoredMission(record, _legs_of(conn, [mission_id])[mission_id], events)


@dataclass(frozen=True, slots=True)
class MissionFilter:
    robot_id: str | None = None
    status: str | None = None
    created_since_unix: float | None = None
    before_seq: int | None = None  # the page after the one that ended at this seq


@dataclass(frozen=True, slots=True)
class MissionPageRecords:
    missions: list[StoredMission]
    next_seq: int | None  # the seq the next page starts before; None: this was the last
    unreadable: int  # rows of this page that could not be read (each is logged)


def page(conn: Conn, where: MissionFilter, limit: int) -> MissionPageRecords:
    """Missions newest first, `limit` of them."""
    clause, params = conditions(
        ("1 = 1", None),
        ("robot_id = ?", where.robot_id),
        ("status = ?", where.status),
        ("created_unix >= ?", where.created_since_unix),
        ("seq < ?", where.before_seq),
    )
    rows = conn.execute(
        f"SELECT * FROM missions WHERE {clause} ORDER BY seq DESC LIMIT ?",
        [*params, limit + 1],
    ).fetchall()
    shown = rows[:limit]
    legs = _legs_of(conn, [r["id"] for r in shown])
    records = [(r, _record(r)) for r in shown]
    return MissionPageRecords(
        [StoredMission(rec, legs[r["id"]], None) for r, rec in records if rec is not None],
        rows[limit - 1]["seq"] if len(rows) > limit else None,
        sum(1 for _, rec in records if rec is None),
    )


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


def repair_unshowable(conn: Conn, now_iso: str) -> list[str]:
    """Mark `failed`, with the reason, each mission whose times cannot be shown, and drop
    the estimate that cannot; return their ids. Idempotent: a repaired row is showable."""
    bounds = {"lo": TIME_MIN_UNIX, "hi": TIME_MAX_UNIX}
    d = dialect_of(conn)
    ended = "COALESCE(ended_unix, created_unix)"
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
            f"created_unix = {d.least(d.greatest('created_unix', ':lo'), ':hi')}, "
            f"ended_unix = {d.least(d.greatest(ended, ':lo'), ':hi')}, "
            "ended_at = COALESCE(ended_at, :created_at) WHERE id = :id",
            {**bounds, "reason": reason, "created_at": created_at, "id": mission_id},
        )
    return [r[0] for r in rows]
