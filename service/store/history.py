"""The events, alerts and telemetry tables: typed writes, and the reads of the reports."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from service.fleet.status import ENDED, MissionStatus
from service.messages import AlertMsg
from service.store import deliveries
from service.store.db import Connection, Row, conditions, dumps, loads, one
from service.store.deliveries import Target
from service.store.dialect import dialect_of
from service.store.records import (
    ALERT_COLUMNS,
    CauseShare,
    CompletedRoute,
    EndedMission,
    EventRecord,
    ObstacleDelay,
    StoredAlert,
    TelemetryRecord,
)

Conn = Connection


def insert_event(conn: Conn, e: EventRecord) -> None:
    conn.execute(
        "INSERT INTO events (mission_id, robot_id, t_s, time, kind, data_json) "
        "VALUES (?, ?, ?, ?, ?, ?)",
        (e.mission_id, e.robot_id, e.t_s, e.time, e.kind, dumps(e.data)),
    )


def insert_alert(conn: Conn, a: AlertMsg, webhooks: Iterable[Target] = ()) -> int:
    """An alert, as it went out on /ws/alerts, and its pending delivery to each webhook
    (in the same job: an alert is never kept without them); its id."""
    cursor = conn.execute(
        "INSERT INTO alerts (type, robot_id, mission_id, t_s, time, margin_s, "
        "predicted_lateness_s, message, waiting_for, mode, still_s, x, y) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?) RETURNING id",
        (
            a.type,
            a.robot_id,
            a.mission_id,
            a.t_s,
            a.time,
            a.margin_s,
            a.predicted_lateness_s,
            a.message,
            a.waiting_for,
            a.mode,
            a.still_s,
            a.x,
            a.y,
        ),
    )
    alert_id = int(one(cursor)[0])
    deliveries.insert_pending(conn, alert_id, a.robot_id, webhooks)
    return alert_id


def insert_telemetry(conn: Conn, t: TelemetryRecord) -> None:
    conn.execute(
        "INSERT INTO telemetry (mission_id, robot_id, t_s, time, unix, x, y, theta, "
        "speed_mps, mode, leg, margin_s, lateness_s, v_ref_mps) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (
            t.mission_id,
            t.robot_id,
            t.t_s,
            t.time,
            t.unix,
            t.x,
            t.y,
            t.theta,
            t.speed_mps,
            t.mode,
            t.leg,
            t.margin_s,
            t.lateness_s,
            t.v_ref_mps,
        ),
    )


@dataclass(frozen=True, slots=True)
class EndedWindow:
    robot_id: str | None = None
    since_unix: float | None = None  # ended at or after
    until_unix: float | None = None  # ended before


def ended_missions(
    conn: Conn, window: EndedWindow
) -> tuple[list[EndedMission], list[ObstacleDelay]]:
    """Missions that ended in the window, and the obstacle delays of their events."""
    ended = ", ".join(f"'{s.value}'" for s in sorted(ENDED))
    where, params = conditions(
        # `+`: not by the status's index (every ended mission) but by the end's, the window
        (f"+m.status IN ({ended})", None),
        ("m.robot_id = ?", window.robot_id),
        ("m.ended_unix >= ?", window.since_unix),
        ("m.ended_unix < ?", window.until_unix),
    )
    missions = [
        EndedMission(
            r["id"],
            r["robot_id"],
            MissionStatus(r["status"]),
            r["lateness_s"],
            tuple(CauseShare.of_json(c) for c in loads(r["causes_json"]) or []),
        )
        for r in conn.execute(
            f"SELECT id, robot_id, status, lateness_s, causes_json FROM missions m WHERE {where}",
            params,
        ).fetchall()
    ]
    delays = []
    for robot_id, data_json in conn.execute(
        # from the window's missions (by their end's index) to their events, never the
        # other way round (every obstacle_cleared event ever stored)
        "SELECT m.robot_id, e.data_json FROM missions m CROSS JOIN events e "
        f"ON e.mission_id = m.id WHERE e.kind = 'obstacle_cleared' AND {where}",
        params,
    ).fetchall():
        data = loads(data_json) or {}
        delays.append(
            ObstacleDelay(robot_id, str(data.get("action", "")), float(data.get("delay_s") or 0.0))
        )
    return missions, delays


OBSTACLE_EVENT_KINDS = ("obstacle_detected", "obstacle_action", "obstacle_cleared")


def completed_routes(conn: Conn) -> list[CompletedRoute]:
    """Every completed mission's route and its obstacle events, in the order they happened
    (what the obstacle model learns from), all at once: the whole history the stored model
    (`service.store.learned`, read at start page by page) is checked against. A row that
    cannot be read is left out."""
    kinds = ", ".join(f"'{k}'" for k in OBSTACLE_EVENT_KINDS)
    events: dict[str, list[EventRecord]] = {}
    for r in conn.execute(
        "SELECT e.mission_id, e.robot_id, e.t_s, e.time, e.kind, e.data_json FROM events e "
        "JOIN missions m ON m.id = e.mission_id "
        f"WHERE m.status = 'completed' AND e.kind IN ({kinds}) ORDER BY e.id"
    ).fetchall():
        events.setdefault(r["mission_id"], []).append(event_of_row(r))
    out = []
    for r in conn.execute(
        "SELECT id, start_json, waypoints_json FROM missions WHERE status = 'completed' "
        "ORDER BY seq"
    ).fetchall():
        points = route_of_row(r)
        if points is not None:
            out.append(CompletedRoute(points, tuple(events.get(r["id"], ())), r["id"]))
    return out


def event_of_row(r: Row) -> EventRecord:
    """An event from its row (mission_id, robot_id, t_s, time, kind, data_json)."""
    data = loads(r["data_json"])
    return EventRecord(
        r["mission_id"],
        r["robot_id"],
        r["t_s"],
        r["time"],
        r["kind"],
        data if isinstance(data, dict) else {},
    )


def route_of_row(r: Row) -> tuple[tuple[float, float], ...] | None:
    """[m] a mission's start and waypoints from its row (start_json, waypoints_json); None
    when they cannot be read."""
    try:
        start = loads(r["start_json"])
        points = [(float(start["x"]), float(start["y"]))]
        points += [(float(w["x"]), float(w["y"])) for w in loads(r["waypoints_json"])]
    except (ValueError, TypeError, KeyError):
        return None
    return tuple(points)


_TELEMETRY_COLUMNS = (
    "mission_id, robot_id, t_s, time, unix, x, y, theta, speed_mps, mode, leg, margin_s, "
    "lateness_s, v_ref_mps"
)


def trace(conn: Conn, mission_id: str) -> list[TelemetryRecord]:
    """The stored samples of a mission, in time order, all at once (see `trace_page`)."""
    rows = conn.execute(
        f"SELECT {_TELEMETRY_COLUMNS} FROM telemetry WHERE mission_id = ? "
        f"ORDER BY {dialect_of(conn).nulls_first('t_s')}, rowid",
        (mission_id,),
    ).fetchall()
    return [TelemetryRecord(*row) for row in rows]


TraceKey = tuple[float | None, int]
"""Where a page of a trace ended: the last sample's t_s (None sorts first) and rowid."""


def trace_page(
    conn: Conn, mission_id: str, after: TraceKey | None, limit: int
) -> tuple[list[TelemetryRecord], TraceKey | None]:
    """Up to `limit` of a mission's samples in `trace`'s order, those after `after` (from
    the first with None), and the key of the last one (None when there are no more): a
    trace read in pages of bounded size, each a short query on the mission's index, that
    takes in the samples stored while it is read."""
    params: tuple[float | int, ...] = ()
    if after is None:
        key = ""
    elif after[0] is None:
        key, params = " AND (t_s IS NOT NULL OR rowid > ?)", (after[1],)
    else:
        key, params = " AND (t_s > ? OR (t_s = ? AND rowid > ?))", (after[0], after[0], after[1])
    rows = conn.execute(
        f"SELECT rowid, {_TELEMETRY_COLUMNS} FROM telemetry WHERE mission_id = ?{key} "
        f"ORDER BY {dialect_of(conn).nulls_first('t_s')}, rowid LIMIT ?",
        (mission_id, *params, limit),
    ).fetchall()
    records = [TelemetryRecord(*row[1:]) for row in rows]
    last = (rows[-1][3], rows[-1][0]) if len(rows) == limit else None
    return records, last


@dataclass(frozen=True, slots=True)
class AlertFilter:
    since_iso: str | None = None  # at or after
    until_iso: str | None = None  # before
    type: str | None = None
    robot_id: str | None = None
    mission_id: str | None = None
    after_id: int | None = None


def alerts(conn: Conn, where: AlertFilter, limit: int) -> list[StoredAlert]:
    """Stored alerts, oldest first, `limit` of them, each with its deliveries."""
    clause, params = conditions(
        ("1 = 1", None),
        ("time >= ?", where.since_iso),
        ("time < ?", where.until_iso),
        ("type = ?", where.type),
        ("robot_id = ?", where.robot_id),
        ("mission_id = ?", where.mission_id),
        ("id > ?", where.after_id),
    )
    rows = conn.execute(
        f"SELECT {ALERT_COLUMNS} FROM alerts WHERE {clause} ORDER BY id LIMIT ?",
        [*params, limit],
    ).fetchall()
    sent = deliveries.of_alerts(conn, [r["id"] for r in rows])
    return [StoredAlert.from_row(r, tuple(sent.get(r["id"], ()))) for r in rows]


def retention_cutoff(now_unix: float, history_days: float) -> float:
    """[s] Unix: the history older than this is deleted, and a delivery of an alert older
    than this is given up."""
    return now_unix - history_days * 86400.0


def prune(conn: Conn, before_unix: float, before_iso: str, limit: int) -> int:
    """Delete at most `limit` rows of each history table older than the cutoff (ended
    missions with their legs, telemetry, events, alerts with their deliveries); the rows
    deleted. Queued and running missions are never touched."""
    ended = ", ".join(f"'{s.value}'" for s in sorted(ENDED))
    ids = [
        r[0]
        for r in conn.execute(
            f"SELECT id FROM missions WHERE status IN ({ended}) AND ended_unix < ? LIMIT ?",
            (before_unix, limit),
        ).fetchall()
    ]
    n = 0
    if ids:
        marks = ", ".join("?" * len(ids))
        conn.execute(f"DELETE FROM legs WHERE mission_id IN ({marks})", ids)
        n += conn.execute(f"DELETE FROM missions WHERE id IN ({marks})", ids).rowcount
    for sql, cutoff in (
        (
            "DELETE FROM telemetry WHERE rowid IN (SELECT rowid FROM telemetry "
            "WHERE unix < ? LIMIT ?)",
            before_unix,
        ),
        (
            "DELETE FROM events WHERE id IN (SELECT id FROM events WHERE time < ? LIMIT ?)",
            before_iso,
        ),
        (
            "DELETE FROM alerts WHERE id IN (SELECT id FROM alerts WHERE time < ? LIMIT ?)",
            before_iso,
        ),
    ):
        n += conn.execute(sql, (cutoff, limit)).rowcount
    return n
