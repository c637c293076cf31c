"""The history's detail past --history-detail-days: the traces deleted, and the events that
restate what other rows keep deleted too.

A mission older than that keeps its row, its legs, its forecasts and alerts, and the
events that nothing else records (what it met and did about it: `obstacle_*`, `yield_*`,
`bypass_*`, `refuge_*`, `mission_failed`, `robot_stuck`), which the obstacle model, the
zone history and GET /history/lateness read. It loses its trace samples and the events of
RESTATED_KINDS: `leg_completed` (the legs table has each leg's end and lateness),
`mission_completed` (the mission's row, its legs and its obstacle events), `replanned`
and the margin alerts kept as events (the alerts table keeps each alert).

The events are thinned over slices of their time in order, one writer job per slice,
from where the last run ended (the mark `detailed_before` in `marks`); the samples are
deleted a batch per job from the oldest (none older stays).
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from service.clock import iso_from_unix
from service.store.db import Connection, one
from service.store.dialect import dialect_of

MARK = "detailed_before"
RESTATED_KINDS = (
    "leg_completed",
    "mission_completed",
    "replanned",
    "margin_negative",
    "margin_recovered",
)
SLICE_S = 60.0  # [s] of event time per writer job (at 1000 robots, about 1,300 events)
SAMPLES_PER_JOB = 5000  # trace samples deleted per writer job


@dataclass(frozen=True, slots=True)
class Step:
    """What one writer job did, and whether there is more to do before the cutoff."""

    events: int  # deleted
    samples: int  # deleted
    done: bool


def mark(conn: Connection) -> float | None:
    """[s] Unix: the events before this have been thinned (None: none yet)."""
    row = conn.execute("SELECT unix FROM marks WHERE name = ?", (MARK,)).fetchone()
    return None if row is None else float(row[0])


def thin_step(
    conn: Connection,
    until_unix: float,
    slice_s: float = SLICE_S,
    samples: int = SAMPLES_PER_JOB,
) -> Step:
    """Delete up to `samples` trace samples older than `until_unix`, and the events of
    RESTATED_KINDS in the next slice of `slice_s` of event time before it (from the mark;
    a stretch without events is skipped in one step); move the mark to the slice's end."""
    gone = conn.execute(
        "DELETE FROM telemetry WHERE rowid IN (SELECT rowid FROM telemetry WHERE unix < ? LIMIT ?)",
        (until_unix, samples),
    ).rowcount
    start = mark(conn)
    until_iso = iso_from_unix(until_unix)
    first = one(
        conn.execute(
            "SELECT MIN(time) FROM events WHERE time >= ? AND time < ?",
            ("" if start is None else iso_from_unix(start), until_iso),
        )
    )[0]
    if first is None:  # every event before the cutoff is thinned
        _set_mark(conn, until_unix)
        return Step(0, gone, gone < samples)
    end = min(_unix_of(first) + slice_s, until_unix)
    kinds = ", ".join("?" * len(RESTATED_KINDS))
    events = conn.execute(
        f"DELETE FROM events WHERE id IN (SELECT id FROM events WHERE time >= ? AND time < ? "
        f"AND kind IN ({kinds}))",
        (first, iso_from_unix(end), *RESTATED_KINDS),
    ).rowcount
    _set_mark(conn, end)
    return Step(events, gone, gone < samples and end >= until_unix)


def _unix_of(iso: str) -> float:
    return datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()


def _set_mark(conn: Connection, unix: float) -> None:
    greater = dialect_of(conn).greatest("marks.unix", "excluded.unix")
    conn.execute(
        "INSERT INTO marks (name, unix) VALUES (?, ?) "
        f"ON CONFLICT (name) DO UPDATE SET unix = {greater}",
        (MARK, unix),
    )
