"""The causes of the lateness over a window, one by one, summed in SQL: the largest shares
first, a page at a time, with how many there are and their sums in all.

An obstacle's id is new for each disturbance, so a month of history holds as many causes
as disturbances; a window's causes are summed by one GROUP BY over the rollups' rows of
its whole buckets and the cause entries of its ragged ends' missions (the pieces of
`service.store.rollups.pieces`), and only the rows asked for leave SQLite."""

from __future__ import annotations

from dataclasses import dataclass

from service.store.db import Connection
from service.store.dialect import Dialect, dialect_of
from service.store.history import EndedWindow
from service.store.rollup_schema import (
    cause_delay_sql,
    cause_sql,
    causes_sql,
    kind_sql,
    share_sql,
)
from service.store.rollups import Piece, bucket_where, pieces

Conn = Connection

CauseKey = tuple[float, str]
"""Where a page of causes ended: the last cause's lateness share [s] and its name."""


@dataclass(frozen=True, slots=True)
class CauseSum:
    """One cause over a window: its entries (a completed mission each, per zone), its
    share of their lateness [s] and the delay it caused [s]."""

    cause: str
    missions: int
    lateness_share_s: float
    delay_s: float


@dataclass(frozen=True, slots=True)
class CauseRows:
    """A page of a window's causes, in order (share desc, then cause), and the window's
    causes in all: how many distinct, their entries, shares [s] and delays [s]."""

    rows: list[CauseSum]
    total: CauseSum  # `cause` is empty; `missions` the entries summed
    distinct: int


def _entries(window: EndedWindow, d: Dialect) -> tuple[str, list[str | float]]:
    """A SELECT of rows (cause, entries, share_s, delay_s) whose sums per cause are the
    window's: the rollups for its whole buckets, its ragged ends from the missions."""
    unbounded = window.since_unix is None and window.until_unix is None
    ranges: list[Piece] = []
    parts: list[str] = []
    params: list[str | float] = []
    for span, lo, hi in pieces(window.since_unix, window.until_unix):
        if span != 0:
            ranges += [(span, lo, hi), *([(0, None, None)] if unbounded else [])]
            continue
        cond = "+m.status = 'completed'"  # by the end's index, as `ended_missions`
        for clause, value in (
            ("m.robot_id = ?", window.robot_id),
            ("m.ended_unix >= ?", lo),
            ("m.ended_unix < ?", hi),
        ):
            if value is not None:
                cond += f" AND {clause}"
                params.append(value)
        parts.append(
            f"SELECT {cause_sql(d)} AS cause, 1 AS entries, {share_sql(d)} AS share_s, "
            f"{cause_delay_sql(d)} AS delay_s FROM missions m, {causes_sql('m', d)} "
            f"WHERE {cond} AND {cause_sql(d)} IS NOT NULL"
        )
    if ranges:
        where, bucket_params = bucket_where(ranges, window.robot_id)
        parts.insert(0, f"SELECT cause, entries, share_s, delay_s FROM cause_rollup WHERE {where}")
        params[:0] = bucket_params
    if not parts:  # an empty window
        return (
            f"SELECT '' AS cause, 0 AS entries, 0.0 AS share_s, 0.0 AS delay_s WHERE {d.false}",
            [],
        )
    return " UNION ALL ".join(parts), params


def cause_rows(
    conn: Conn,
    window: EndedWindow,
    limit: int,
    kind: str | None = None,
    after: CauseKey | None = None,
) -> CauseRows:
    """Up to `limit` causes of the window (of `kind` only, when given), the largest share
    first and by name among equal shares, those after `after`; and the window's causes
    (of that kind) in all, after or not."""
    d = dialect_of(conn)
    entries, params = _entries(window, d)
    where = ""
    if kind is not None:
        where = f" WHERE {kind_sql('cause', d)} = ?"
        params.append(kind)
    grouped = (
        "SELECT cause, SUM(entries) AS n, SUM(share_s) AS share, SUM(delay_s) AS delay "
        f"FROM ({entries}) AS e{where} GROUP BY cause"
    )
    keyed = ""
    if after is not None:
        keyed = " WHERE share < ? OR (share = ? AND cause > ?)"
        params += [after[0], after[0], after[1]]
    # the window functions run over every cause (before the key and the limit): the count
    # and the sums in all come from the same pass as the page
    sql = (
        "SELECT cause, n, share, delay, total_n, total_share, total_delay, distinct_n FROM "
        "(SELECT cause, n, share, delay, SUM(n) OVER () AS total_n, SUM(share) OVER () AS "
        "total_share, SUM(delay) OVER () AS total_delay, COUNT(*) OVER () AS distinct_n "
        f"FROM ({grouped}) AS g) AS w{keyed} ORDER BY share DESC, cause LIMIT ?"
    )
    rows = conn.execute(sql, [*params, max(limit, 1)]).fetchall()
    total, distinct = CauseSum("", 0, 0.0, 0.0), 0
    if rows:
        r = rows[0]
        total = CauseSum("", int(r[4]), float(r[5]), float(r[6]))
        distinct = int(r[7])
    elif after is not None:  # past the last cause: the sums in all without the key
        whole = cause_rows(conn, window, 1, kind)
        total, distinct = whole.total, whole.distinct
    return CauseRows(
        [CauseSum(r[0], int(r[1]), float(r[2]), float(r[3])) for r in rows[:limit]],
        total,
        distinct,
    )
