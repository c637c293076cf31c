"""The forecasts table: each mission's forecast at submit and at start, and the reads that
judge them against the missions' outcomes."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from service.fleet.status import ENDED, MissionStatus
from service.store.db import Connection, Value, conditions
from service.store.dialect import dialect_of
from service.store.history import EndedWindow

Conn = Connection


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
class BinSums:
    """The sums over the judged forecasts of one moment (`at`) whose P(late) fell in one
    reliability bin: what the figures of GET /history/forecast are made of."""

    at: ForecastAt
    bin: int  # 0 .. bins - 1: P(late) in [bin / bins, (bin + 1) / bins), 1 in the last
    n: int
    p_late: float  # sum of the forecasts' P(late)
    late: int  # how many ended late (more than the tolerance after their deadline)
    squared: float  # sum of (P(late) - late)^2, late 1 or 0
    within_p90: int  # how many ended at or below the forecast's p90, or on time


def judged(conn: Conn, window: EndedWindow, bins: int, tolerance_s: float) -> list[BinSums]:
    """The forecasts of the missions completed in the window against their lateness, summed
    per moment and reliability bin by SQLite itself (a long window is not read row by row
    into Python). Late is a lateness over `tolerance_s` [s]; a forecast on a bin's edge
    (0.3) is in the bin it opens, whatever its binary rounding."""
    where, params = _window(window, ("m.status = 'completed'", None))
    d = dialect_of(conn)
    late = d.num("m.lateness_s > ?")
    k = d.greatest("0", d.least(d.trunc("f.p_late * ? + 1e-9"), "?"))
    rows = conn.execute(
        f"SELECT f.at, {k} AS k, COUNT(*), "
        f"SUM(f.p_late), SUM({late}), SUM((f.p_late - {late}) * (f.p_late - {late})), "
        f"SUM({d.num('m.lateness_s <= ? OR m.lateness_s <= f.lateness_p90_s')}) "
        "FROM missions m JOIN forecasts f ON f.mission_id = m.id "
        f"WHERE {where} AND m.lateness_s IS NOT NULL GROUP BY f.at, k",
        [bins, bins - 1, tolerance_s, tolerance_s, tolerance_s, tolerance_s, *params],
    ).fetchall()
    return [BinSums(ForecastAt(r[0]), *r[1:]) for r in rows]
