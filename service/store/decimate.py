"""The trace's decimation: full rate for a recent window, sparser for what is older.

A mission's samples are stored at the history rate (2 Hz of sim time, and at every event).
Once they are older than the full-rate window, a sample is kept only when it is

- the first or the last of its mission,
- the first of its mission in a bucket of `keep_every_s` seconds of mission time, or
- the first of a run of one mode and one leg (where the mode or the leg changes),

so that an old trace still starts and ends where it did, still shows when each wait,
bypass and leg began (a run ends where the next begins, half a second after its last
sample), and keeps one sample per `keep_every_s` in between. Samples without a mission or
without a mission time are kept.

The job runs over slices of Unix time in order, one writer job per slice, from where the
last run ended (the mark `decimated_before`, kept in `marks`) to the window's start. A
slice's first and last samples of each mission are judged against their neighbours
outside the slice (read through the mission's index), so the result does not depend on
where the slices fall: a sample removed earlier had the mode, the leg and the bucket of
the sample before it, so the sample kept before it stands in for it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from service.store.db import Connection, Row, one
from service.store.dialect import dialect_of

MARK = "decimated_before"
DELETE_CHUNK = 500  # rowids per DELETE statement

_COLUMNS = "rowid, mission_id, t_s, mode, leg"  # of a sample's row, by position


@dataclass(frozen=True, slots=True)
class Slice:
    """What one writer job did: the samples it removed, and where the next one starts
    (None when the window's start has been reached)."""

    removed: int
    next_unix: float | None


def mark(conn: Connection) -> float | None:
    """[s] Unix: the samples before this have been decimated (None: none yet)."""
    row = conn.execute("SELECT unix FROM marks WHERE name = ?", (MARK,)).fetchone()
    return None if row is None else float(row[0])


def decimate_slice(
    conn: Connection,
    from_unix: float | None,
    until_unix: float,
    slice_s: float,
    keep_every_s: float,
) -> Slice:
    """Decimate the samples from the first at or after `from_unix` (the oldest when None)
    over `slice_s` seconds of Unix time, not past `until_unix`, and move the mark to the
    slice's end (a stretch without samples is skipped in one step)."""
    start = one(
        conn.execute(
            "SELECT MIN(unix) FROM telemetry WHERE unix >= ? AND unix < ?",
            (-math.inf if from_unix is None else from_unix, until_unix),
        )
    )[0]
    if start is None:  # nothing left before the window's start
        _set_mark(conn, until_unix)
        return Slice(0, None)
    end = min(start + slice_s, until_unix)
    rows: Sequence[Row] = conn.execute(
        f"SELECT {_COLUMNS} FROM telemetry WHERE unix >= ? AND unix < ? "
        "AND mission_id IS NOT NULL AND t_s IS NOT NULL ORDER BY mission_id, t_s, rowid",
        (start, end),
    ).fetchall()
    doomed: list[int] = []
    i = 0
    while i < len(rows):
        j = i
        while j < len(rows) and rows[j][1] == rows[i][1]:
            j += 1
        doomed += _doomed(conn, rows[i:j], keep_every_s)
        i = j
    for k in range(0, len(doomed), DELETE_CHUNK):
        chunk = doomed[k : k + DELETE_CHUNK]
        marks = ", ".join("?" * len(chunk))
        conn.execute(f"DELETE FROM telemetry WHERE rowid IN ({marks})", chunk)
    _set_mark(conn, end)
    return Slice(len(doomed), None if end >= until_unix else end)


def _doomed(conn: Connection, run: Sequence[Row], keep_every_s: float) -> list[int]:
    """The rowids of `run` (one mission's samples in the slice, in order) not kept."""
    mission, first, last = run[0][1], run[0], run[-1]
    before: Row | None = conn.execute(
        f"SELECT {_COLUMNS} FROM telemetry WHERE mission_id = ? AND t_s IS NOT NULL "
        "AND (t_s < ? OR (t_s = ? AND rowid < ?)) ORDER BY t_s DESC, rowid DESC LIMIT 1",
        (mission, first[2], first[2], first[0]),
    ).fetchone()
    after: Row | None = conn.execute(
        f"SELECT {_COLUMNS} FROM telemetry WHERE mission_id = ? AND t_s IS NOT NULL "
        "AND (t_s > ? OR (t_s = ? AND rowid > ?)) ORDER BY t_s, rowid LIMIT 1",
        (mission, last[2], last[2], last[0]),
    ).fetchone()
    seq: list[Row | None] = [before, *run, after]
    out = []
    for k in range(1, len(seq) - 1):
        prev, row, nxt = seq[k - 1], seq[k], seq[k + 1]
        assert row is not None
        if prev is None or nxt is None:
            continue  # the first or the last of its mission
        if (prev[3], prev[4]) != (row[3], row[4]):
            continue  # where the mode or the leg changes
        if math.floor(prev[2] / keep_every_s) != math.floor(row[2] / keep_every_s):
            continue  # the first of its bucket
        out.append(row[0])
    return out


def _set_mark(conn: Connection, unix: float) -> None:
    greater = dialect_of(conn).greatest("marks.unix", "excluded.unix")
    conn.execute(
        "INSERT INTO marks (name, unix) VALUES (?, ?) "
        f"ON CONFLICT (name) DO UPDATE SET unix = {greater}",
        (MARK, unix),
    )
