"""The sums of GET /history/lateness over a window: read from the rollups for the whole
buckets inside it and from the missions themselves for its ragged ends (see
`service.store.rollup_schema`), and each robot's p95 and max lateness from the missions'
lateness index."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from service.fleet.status import MissionStatus
from service.store.db import Connection, one
from service.store.dialect import dialect_of
from service.store.history import EndedWindow, ended_missions
from service.store.rollup_schema import LATE_OVER_S, SPANS_S, kind_sql

Conn = Connection
P95 = 95.0


def delay_cause(action: str) -> str:
    """The cause an obstacle's delay counts under: the action the robot took (the rollups'
    triggers spell the same rule in SQL)."""
    return "wait" if action == "wait" else "bypass" if action.startswith("bypass") else action


@dataclass(slots=True)
class RobotSums:
    """One robot's missions ended in the window."""

    missions: int = 0
    completed: int = 0
    late: int = 0  # completed more than LATE_OVER_S late
    lateness_s: float = 0.0  # [s] the completed ones' lateness summed
    max_lateness_s: float | None = None  # [s] of the completed ones
    p95_lateness_s: float | None = None  # [s] linear between closest ranks


@dataclass(slots=True)
class LatenessSums:
    """What the lateness report is made of, summed over a window."""

    robots: dict[str, RobotSums] = field(default_factory=dict)
    # (robot, cause kind, zone) -> [cause entries, lateness share [s], delay [s]]; the
    # causes themselves, one by one, are read by `service.store.causes`
    kinds: dict[tuple[str, str, str | None], list[float]] = field(default_factory=dict)
    zones: dict[str | None, int] = field(default_factory=dict)  # completed missions per zone
    # (robot, delay cause) -> [obstacle_cleared events, delay [s]]
    delays: dict[tuple[str, str], list[float]] = field(default_factory=dict)


Piece = tuple[int, float | None, float | None]
"""A part of a window: (span, first bucket, end bucket) of the rollups, or (0, from, until)
[s Unix] of the missions themselves; None: unbounded."""


def pieces(
    since: float | None, until: float | None, spans: tuple[int, ...] = SPANS_S
) -> list[Piece]:
    """The window [since, until) as whole buckets of the coarsest span that fits and ragged
    ends at the finer spans, down to the missions themselves."""

    def split(a: float | None, b: float | None, level: int) -> list[Piece]:
        if a is not None and b is not None and a >= b:
            return []
        if level == len(spans):
            return [(0, a, b)]
        s = spans[level]
        lo = None if a is None else _first_at_or_after(a, s)
        hi = None if b is None else _last_at_or_before(b, s)
        if lo is not None and hi is not None and lo >= hi:
            return split(a, b, level + 1)
        left = [] if lo is None else split(a, float(lo * s), level + 1)
        right = [] if hi is None else split(float(hi * s), b, level + 1)
        return [*left, (s, lo, hi), *right]

    return split(since, until, 0)


def _first_at_or_after(a: float, span: int) -> int:
    k = math.floor(a / span)
    while k * span < a:
        k += 1
    while (k - 1) * span >= a:
        k -= 1
    return k


def _last_at_or_before(b: float, span: int) -> int:
    k = math.floor(b / span)
    while k * span > b:
        k -= 1
    while (k + 1) * span <= b:
        k += 1
    return k


def lateness_sums(conn: Conn, window: EndedWindow) -> LatenessSums:
    """The sums of the missions ended in `window`, equal to summing them one by one."""
    out = LatenessSums()
    unbounded = window.since_unix is None and window.until_unix is None
    for span, lo, hi in pieces(window.since_unix, window.until_unix):
        if span == 0:
            _add_missions(conn, out, EndedWindow(window.robot_id, lo, hi))
        else:
            _add_buckets(conn, out, [(span, lo, hi), *([(0, None, None)] if unbounded else [])],
                         window.robot_id)  # fmt: skip
    _add_tails(conn, out, window)
    return out


def cause_kind(cause: str) -> str:
    """The kind of a cause: `obstacle`, `robot`, `queue` (its text up to the first colon),
    `start` or `unknown` (all of it); `rollup_schema.kind_sql` spells it in SQL."""
    return cause.partition(":")[0]


def bucket_where(ranges: list[Piece], robot_id: str | None) -> tuple[str, list[str | float]]:
    """The WHERE clause of the rollups' rows in `ranges` (of `robot_id`, or all), and its
    parameters."""
    clauses: list[str] = []
    params: list[str | float] = []
    for span, lo, hi in ranges:
        part = ["span = ?"]
        params.append(span)
        if lo is not None:
            part.append("bucket >= ?")
            params.append(lo)
        if hi is not None:
            part.append("bucket < ?")
            params.append(hi)
        clauses.append("(" + " AND ".join(part) + ")")
    where = "(" + " OR ".join(clauses) + ")"
    if robot_id is not None:
        where += " AND robot_id = ?"
        params.append(robot_id)
    return where, params


def _add_buckets(conn: Conn, out: LatenessSums, ranges: list[Piece], robot_id: str | None) -> None:
    where, params = bucket_where(ranges, robot_id)
    for rid, n, done, late, lateness in conn.execute(
        "SELECT robot_id, SUM(missions), SUM(completed), SUM(late), SUM(lateness_s) "
        f"FROM lateness_rollup WHERE {where} GROUP BY robot_id",
        params,
    ):
        r = out.robots.setdefault(rid, RobotSums())
        r.missions += n
        r.completed += done
        r.late += late
        r.lateness_s += float(lateness)
    kind_of = kind_sql("cause", dialect_of(conn))
    for rid, kind, zone_key, n, share, delay in conn.execute(
        f"SELECT robot_id, {kind_of}, zone_key, SUM(entries), SUM(share_s), "
        f"SUM(delay_s) FROM cause_rollup WHERE {where} GROUP BY 1, 2, 3",
        params,
    ):
        row = out.kinds.setdefault((rid, kind, zone_key[1:] if zone_key else None), [0, 0.0, 0.0])
        row[0] += n
        row[1] += float(share)
        row[2] += float(delay)
    for zone_key, n in conn.execute(
        f"SELECT zone_key, SUM(missions) FROM zone_rollup WHERE {where} GROUP BY zone_key", params
    ):
        zone = zone_key[1:] if zone_key else None
        out.zones[zone] = out.zones.get(zone, 0) + n
    for rid, cause, n, delay in conn.execute(
        "SELECT robot_id, cause, SUM(events), SUM(delay_s) "
        f"FROM delay_rollup WHERE {where} GROUP BY robot_id, cause",
        params,
    ):
        row = out.delays.setdefault((rid, cause), [0, 0.0])
        row[0] += n
        row[1] += float(delay)


def _add_missions(conn: Conn, out: LatenessSums, window: EndedWindow) -> None:
    """A ragged end of the window, summed from its missions one by one."""
    ended, delays = ended_missions(conn, window)
    for m in ended:
        r = out.robots.setdefault(m.robot_id, RobotSums())
        r.missions += 1
        if m.status is not MissionStatus.COMPLETED:
            continue
        lateness = m.lateness_s or 0.0
        r.completed += 1
        r.late += lateness > LATE_OVER_S
        r.lateness_s += lateness
        for c in m.causes:
            row = out.kinds.setdefault((m.robot_id, cause_kind(c.cause), c.zone), [0, 0.0, 0.0])
            row[0] += 1
            row[1] += c.lateness_share_s
            row[2] += c.delay_s
        for zone in {c.zone for c in m.causes}:
            out.zones[zone] = out.zones.get(zone, 0) + 1
    for d in delays:
        row = out.delays.setdefault((d.robot_id, delay_cause(d.action)), [0, 0.0])
        row[0] += 1
        row[1] += d.delay_s


def _add_tails(conn: Conn, out: LatenessSums, window: EndedWindow) -> None:
    """Each robot's max and p95 lateness, its two ranks around the 95th read from the top
    of its lateness index (a few percent of its missions, never all of them)."""
    cond, bounds = "", []
    if window.since_unix is not None:
        cond += " AND ended_unix >= ?"
        bounds.append(window.since_unix)
    if window.until_unix is not None:
        cond += " AND ended_unix < ?"
        bounds.append(window.until_unix)
    ranked = (
        "SELECT COALESCE(lateness_s, 0.0) FROM missions INDEXED BY missions_lateness "
        f"WHERE status = 'completed' AND robot_id = ?{cond} "
        "ORDER BY COALESCE(lateness_s, 0.0) DESC LIMIT ? OFFSET ?"
    )
    for rid, r in out.robots.items():
        n = r.completed
        if n == 0:
            continue
        pos = (n - 1) * P95 / 100.0
        lo = math.floor(pos)
        hi = min(lo + 1, n - 1)
        top = one(conn.execute(ranked, (rid, *bounds, 1, 0)))[0]
        near = [v for (v,) in conn.execute(ranked, (rid, *bounds, hi - lo + 1, n - 1 - hi))]
        at_hi, at_lo = near[0], near[-1]
        r.max_lateness_s = top
        r.p95_lateness_s = at_lo + (at_hi - at_lo) * (pos - lo)
