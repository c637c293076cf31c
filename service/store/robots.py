"""The robots table: typed reads and writes, the only SQL about robots."""

from __future__ import annotations

from service.store.db import Connection
from service.store.records import RobotRecord
from service.vda5050.ids import VehicleId
from sim.types import Pose

Conn = Connection


def upsert(conn: Conn, robot: RobotRecord) -> None:
    """Add a robot, or bring back a removed one of the same id."""
    p, v = robot.pose, robot.vehicle
    conn.execute(
        "INSERT INTO robots (id, x, y, theta, created_at, manufacturer, serial_number) "
        "VALUES (?, ?, ?, ?, ?, ?, ?) "
        "ON CONFLICT (id) DO UPDATE SET x = excluded.x, y = excluded.y, "
        "theta = excluded.theta, created_at = excluded.created_at, removed_at = NULL, "
        "manufacturer = excluded.manufacturer, serial_number = excluded.serial_number",
        (
            robot.id,
            p.x,
            p.y,
            p.theta,
            robot.created_at,
            v.manufacturer if v is not None else None,
            v.serial_number if v is not None else None,
        ),
    )


def mark_removed(conn: Conn, robot_id: str, removed_at: str) -> None:
    conn.execute("UPDATE robots SET removed_at = ? WHERE id = ?", (removed_at, robot_id))


def update_pose(conn: Conn, robot_id: str, pose: Pose) -> None:
    conn.execute(
        "UPDATE robots SET x = ?, y = ?, theta = ? WHERE id = ?",
        (pose.x, pose.y, pose.theta, robot_id),
    )


def active(conn: Conn) -> list[RobotRecord]:
    """The robots not removed, oldest first."""
    rows = conn.execute(
        "SELECT id, x, y, theta, created_at, manufacturer, serial_number FROM robots "
        "WHERE removed_at IS NULL ORDER BY created_at"
    ).fetchall()
    return [
        RobotRecord(
            r["id"],
            Pose(r["x"], r["y"], r["theta"]),
            r["created_at"],
            None
            if r["manufacturer"] is None
            else VehicleId(r["manufacturer"], r["serial_number"] or ""),
        )
        for r in rows
    ]
