"""The missions and legs tables: typed reads and writes, the only SQL about missions."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from service.store.db import Value, conditions, loads
from service.store.records import (
    COLUMN_OF,
    LEG_COLUMNS,
    MISSION_FIELDS,
    EventRecord,
    LegRecord,
    MissionRecord,
)

Conn = sqlite3.Connection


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


@dataclass(frozen=True, slots=True)
class StoredMission:
    mission: MissionRecord
    legs: list[LegRecord]
    events: list[EventRecord] | None


def get(conn: Conn, mission_id: str, with_events: bool) -> StoredMission | None:
    row = conn.execute("SELECT * FROM missions WHERE id = ?", (mission_id,)).fetchone()
    if row is None:
        return None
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
    return StoredMission(
        MissionRecord.from_row(row), _legs_of(conn, [mission_id])[mission_id], events
    )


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
    return MissionPageRecords(
        [StoredMission(MissionRecord.from_row(r), legs[r["id"]], None) for r in shown],
        rows[limit - 1]["seq"] if len(rows) > limit else None,
    )
