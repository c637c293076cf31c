"""The events, alerts and telemetry tables: typed writes, and the reads of the reports."""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass

from service.fleet.status import ENDED, MissionStatus
from service.messages import AlertMsg
from service.store.db import conditions, dumps, loads
from service.store.records import EndedMission, EventRecord, ObstacleDelay, TelemetryRecord

Conn = sqlite3.Connection


def insert_event(conn: Conn, e: EventRecord) -> None:
    conn.execute(
        "INSERT INTO events (mission_id, robot_id, t_s, time, kind, data_json) "
        "VALUES (?, ?, ?, ?, ?, ?)",
        (e.mission_id, e.robot_id, e.t_s, e.time, e.kind, dumps(e.data)),
    )


def insert_alert(conn: Conn, a: AlertMsg) -> None:
    """An alert, as it went out on /ws/alerts."""
    conn.execute(
        "INSERT INTO alerts (type, robot_id, mission_id, t_s, time, margin_s, "
        "predicted_lateness_s, message) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        (
            a.type,
            a.robot_id,
            a.mission_id,
            a.t_s,
            a.time,
            a.margin_s,
            a.predicted_lateness_s,
            a.message,
        ),
    )


def insert_telemetry(conn: Conn, t: TelemetryRecord) -> None:
    conn.execute(
        "INSERT INTO telemetry (mission_id, robot_id, t_s, time, unix, x, y, theta, "
        "speed_mps, mode, leg, margin_s, lateness_s) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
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
        (f"m.status IN ({ended})", None),
        ("m.robot_id = ?", window.robot_id),
        ("m.ended_unix >= ?", window.since_unix),
        ("m.ended_unix < ?", window.until_unix),
    )
    missions = [
        EndedMission(r["id"], r["robot_id"], MissionStatus(r["status"]), r["lateness_s"])
        for r in conn.execute(
            f"SELECT id, robot_id, status, lateness_s FROM missions m WHERE {where}", params
        ).fetchall()
    ]
    delays = []
    for robot_id, data_json in conn.execute(
        "SELECT m.robot_id, e.data_json FROM events e JOIN missions m ON m.id = e.mission_id "
        f"WHERE e.kind = 'obstacle_cleared' AND {where}",
        params,
    ).fetchall():
        data = loads(data_json) or {}
        delays.append(
            ObstacleDelay(robot_id, str(data.get("action", "")), float(data.get("delay_s") or 0.0))
        )
    return missions, delays
