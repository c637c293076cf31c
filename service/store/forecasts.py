"""The forecasts table: each mission's forecast at submit and at start, and the reads that
judge them against the missions' outcomes."""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass
from enum import StrEnum

from service.fleet.status import ENDED, MissionStatus
from service.store.db import Value, conditions
from service.store.history import EndedWindow

Conn = sqlite3.Connection


class ForecastAt(StrEnum):
    """When a stored forecast was made."""

    SUBMIT = "submit"  # the forecast of the 201 (from the predicted start, behind the queue)
    START = "start"  # made from the mission's real start, when its robot began it


@dataclass(frozen=True, slots=True)
class ForecastRecord:
    """One stored forecast of a mission."""

    mission_id: str
    at: ForecastAt
    made_unix: float  # [s] Unix wall time it was made
    p_late: float  # share of the draws more than ON_TIME_TOLERANCE_S late
    lateness_p50_s: float  # [s]
    lateness_p90_s: float  # [s]
    samples: int  # draws
    model_missions: int  # completed missions the obstacle model had learned from
    ontime_version: str  # of the service that made it


def insert(conn: Conn, f: ForecastRecord) -> None:
    """Store a forecast; the first one of a mission at each `at` is kept (a replay or a
    second report of a start writes nothing)."""
    conn.execute(
        "INSERT INTO forecasts (mission_id, at, made_unix, p_late, lateness_p50_s, "
        "lateness_p90_s, samples, model_missions, ontime_version) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?) ON CONFLICT (mission_id, at) DO NOTHING",
        (
            f.mission_id,
            f.at.value,
            f.made_unix,
            f.p_late,
            f.lateness_p50_s,
            f.lateness_p90_s,
            f.samples,
            f.model_missions,
            f.ontime_version,
        ),
    )


def of_mission(conn: Conn, mission_id: str) -> dict[ForecastAt, ForecastRecord]:
    """A mission's stored forecasts, by when they were made."""
    rows = conn.execute(
        "SELECT mission_id, at, made_unix, p_late, lateness_p50_s, lateness_p90_s, samples, "
        "model_missions, ontime_version FROM forecasts WHERE mission_id = ?",
        (mission_id,),
    ).fetchall()
    return {ForecastAt(r[1]): ForecastRecord(r[0], ForecastAt(r[1]), *r[2:]) for r in rows}


def _window(window: EndedWindow, *extra: tuple[str, Value]) -> tuple[str, list[Value]]:
    ended = ", ".join(f"'{s.value}'" for s in sorted(ENDED))
    return conditions(
        (f"m.status IN ({ended})", None),
        ("m.robot_id = ?", window.robot_id),
        ("m.ended_unix >= ?", window.since_unix),
        ("m.ended_unix < ?", window.until_unix),
        *extra,
    )


def ended_by_status(conn: Conn, window: EndedWindow) -> dict[MissionStatus, int]:
    """How many missions ended in the window, by how they ended."""
    where, params = _window(window)
    rows = conn.execute(
        f"SELECT m.status, COUNT(*) FROM missions m WHERE {where} GROUP BY m.status", params
    ).fetchall()
    return {MissionStatus(r[0]): int(r[1]) for r in rows}


@dataclass(frozen=True, slots=True)
class Judged:
    """A completed mission and one of its forecasts: what the forecast said, what came."""

    at: ForecastAt
    p_late: float
    lateness_p90_s: float  # [s] the forecast's
    lateness_s: float  # [s] the mission's final lateness


def judged(conn: Conn, window: EndedWindow) -> Iterator[Judged]:
    """Each forecast of each mission completed in the window, read row by row."""
    where, params = _window(window, ("m.status = 'completed'", None))
    for r in conn.execute(
        "SELECT f.at, f.p_late, f.lateness_p90_s, m.lateness_s FROM missions m "
        f"JOIN forecasts f ON f.mission_id = m.id WHERE {where} AND m.lateness_s IS NOT NULL",
        params,
    ):
        yield Judged(ForecastAt(r[0]), float(r[1]), float(r[2]), float(r[3]))
