"""The history at fab scale: a database as ROBOTS robots over DAYS days would leave it,
its size by table, and the read endpoints' latency through a real `ontime serve` on it.

The rows are the store's own: missions and legs built as `MissionRecord` and `LegRecord`
(their `column` and `row`), events with the data `sim.events.wire` gives each kind, the
alerts and forecasts the service keeps, and the trace samples at the history rate (2 Hz of
mission time) for the full-rate window, thinned by the rule of `service.store.decimate`
before it (`kept`, cross-checked against the job in the tests). Every robot runs missions
back to back: 2 to 4 legs of 40 to 150 s each (2 to 10 min a mission), an obstacle on a
leg with probability OBSTACLE_P (a bypass of 5 to 15 s or a wait of 10 to 60 s), a yield
to another robot on a mission with probability YIELD_P; a mission is late when its delays
exceed its slack, cancelled or failed now and then.
"""

from __future__ import annotations

import math
import random
import sqlite3
import tempfile
import time
from collections.abc import Iterator
from contextlib import ExitStack
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cli.benchmarks import history_reads
from service.clock import iso_from_unix
from service.fleet.status import MissionStatus
from service.store import decimate, details, rollup_schema
from service.store.db import connect, dumps
from service.store.records import COLUMN_OF, MISSION_FIELDS, CauseShare, LegRecord, MissionRecord
from sim.events import (
    LegCompleted,
    MissionCompleted,
    ObstacleAction,
    ObstacleCleared,
    ObstacleDetected,
    Replanned,
    YieldEnded,
    YieldStarted,
    wire,
)
from sim.types import Pose, Waypoint

ROBOTS = 100  # the bench's size; 1000 x 30 days is extrapolated per robot-hour from it
DAYS = 30.0
FULL_HOURS = 1.0  # [h] the full-rate window (the service's default --history-full-hours)
DETAIL_DAYS = 2.0  # [days] traces and restating events kept (--history-detail-days)
KEEP_EVERY_S = 60.0  # [s] a decimated trace's spacing (--history-keep-every-s)
TARGET_BYTES = 20e9  # 1000 robots x 30 days must stay under this
HISTORY_HZ = 2.0  # [Hz] of mission time: the trace's rate
OBSTACLE_P = 0.25  # an obstacle on a leg
YIELD_P = 0.15  # a yield to another robot on a mission
CANCEL_P = 0.01
FAIL_P = 0.005
ZONES = tuple(f"bay-{i:02d}" for i in range(24))

_MISSION_COLS = [COLUMN_OF.get(f, f) for f in MISSION_FIELDS]
_TELEMETRY_SQL = (
    "INSERT INTO telemetry (mission_id, robot_id, t_s, time, unix, x, y, theta, speed_mps, "
    "mode, leg, margin_s, lateness_s, v_ref_mps) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
)


def kept(t_s: np.ndarray, mode: np.ndarray, leg: np.ndarray, keep_every_s: float) -> np.ndarray:
    """Which samples of one whole mission (in time order) the decimation keeps: the first
    and the last, the first of each run of one mode and one leg, the first of each bucket of
    `keep_every_s` of mission time (the rule of `service.store.decimate`); shape (n,)."""
    n = len(t_s)
    keep = np.zeros(n, dtype=bool)
    if n == 0:
        return keep
    keep[0] = keep[-1] = True
    bucket = np.floor(t_s / keep_every_s)
    keep[1:] |= (mode[1:] != mode[:-1]) | (leg[1:] != leg[:-1]) | (bucket[1:] != bucket[:-1])
    return keep


@dataclass(frozen=True, slots=True)
class Built:
    """What the generator wrote."""

    path: Path
    robots: int
    hours: float  # [h] of history per robot
    rows: dict[str, int]  # rows per table
    build_s: float  # [s] wall time


def build(
    path: Path,
    robots: int = ROBOTS,
    days: float = DAYS,
    seed: int = 0,
    now_unix: float | None = None,
    full_hours: float = FULL_HOURS,
    keep_every_s: float = KEEP_EVERY_S,
    detail_days: float = DETAIL_DAYS,
) -> Built:
    """Write the history of `robots` robots over the `days` before `now_unix` into `path`
    (a new file): traces at the full rate for the last `full_hours`, decimated before, none
    before `detail_days`, nor the events `service.store.details` deletes as old."""
    t_start = time.perf_counter()
    now = time.time() if now_unix is None else now_unix
    t0, cutoff = now - days * 86400.0, now - full_hours * 3600.0
    detail = Detail(now - detail_days * 86400.0, iso_from_unix(now - detail_days * 86400.0))
    connect(path).close()  # the schema, through the store's own migrations
    conn = sqlite3.connect(path, isolation_level=None)
    conn.execute("PRAGMA journal_mode=WAL")
    conn.execute("PRAGMA synchronous=OFF")
    rollup_schema.suspend(conn)  # a bulk load: the rollups are summed once at its end
    rng = random.Random(seed)
    rows = {t: 0 for t in ("robots", "missions", "legs", "events", "alerts", "forecasts")}
    rows["telemetry"] = 0
    for r in range(robots):
        rid = f"r{r:04d}"
        conn.execute("BEGIN")
        conn.execute(
            "INSERT INTO robots (id, x, y, theta, created_at) VALUES (?, 0, 0, 0, ?)",
            (rid, iso_from_unix(t0)),
        )
        rows["robots"] += 1
        for batch in _robot_missions(rng, rid, robots, t0, now, cutoff, keep_every_s, detail):
            for table, sql, values in batch:
                conn.executemany(sql, values)
                rows[table] += len(values)
        conn.execute("COMMIT")
    conn.execute("BEGIN")
    rollup_schema.refill(conn)
    conn.execute("COMMIT")
    # the decimation job's mark, where the job running since would have left it
    conn.execute("INSERT INTO marks (name, unix) VALUES (?, ?)", (decimate.MARK, cutoff))
    conn.execute("INSERT INTO marks (name, unix) VALUES (?, ?)", (details.MARK, detail.unix))
    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    conn.close()
    return Built(path, robots, days * 24.0, rows, time.perf_counter() - t_start)


Batch = list[tuple[str, str, list[tuple[Any, ...]]]]


@dataclass(frozen=True, slots=True)
class Detail:
    """Where the detail window starts: older samples and restating events are not kept."""

    unix: float  # [s]
    iso: str  # the same instant as the events' times spell it


def _robot_missions(
    rng: random.Random,
    rid: str,
    robots: int,
    t0: float,
    now: float,
    cutoff: float,
    keep_every_s: float,
    detail: Detail,
) -> Iterator[Batch]:
    """One robot's missions back to back from `t0` until `now`, a batch of rows each."""
    t = t0 + rng.uniform(0.0, 300.0)
    x, y = rng.uniform(-40, 40), rng.uniform(-20, 20)
    while True:
        legs_n = rng.randint(2, 4)
        planned = [rng.uniform(40.0, 150.0) for _ in range(legs_n)]
        slack = rng.uniform(15.0, 90.0)  # [s] the plan's spare time against the deadline
        start_unix = t + rng.expovariate(1 / 20.0)  # queued a little while
        mid = f"m-{rng.getrandbits(48):012x}"
        delays: list[tuple[int, str, float, str]] = []  # leg, action, delay, zone
        for i in range(legs_n):
            if rng.random() < OBSTACLE_P:
                if rng.random() < 0.6:
                    action, d = rng.choice(("bypass_left", "bypass_right")), rng.uniform(5, 15)
                else:
                    action, d = "wait", rng.uniform(10.0, 60.0)
                delays.append((i + 1, action, d, rng.choice(ZONES)))
        yielded = rng.random() < YIELD_P
        if yielded:
            delays.append((rng.randint(1, legs_n), "yield", rng.uniform(3.0, 30.0), ""))
        total = sum(d for _, _, d, _ in delays)
        lateness = max(0.0, round(total - slack, 3))
        duration = sum(planned) + lateness
        end_unix = start_unix + duration
        if end_unix >= now:
            return
        u = rng.random()
        status = (
            MissionStatus.CANCELLED
            if u < CANCEL_P
            else MissionStatus.FAILED
            if u < CANCEL_P + FAIL_P
            else MissionStatus.COMPLETED
        )
        yield _mission_rows(
            rng, rid, robots, mid, status, (x, y), planned, slack, delays, lateness,
            (t, start_unix, end_unix), cutoff, keep_every_s, detail,
        )  # fmt: skip
        t = end_unix + rng.expovariate(1 / 30.0)


def _mission_rows(
    rng: random.Random,
    rid: str,
    robots: int,
    mid: str,
    status: MissionStatus,
    at: tuple[float, float],
    planned: list[float],
    slack: float,
    delays: list[tuple[int, str, float, str]],
    lateness: float,
    times: tuple[float, float, float],
    cutoff: float,
    keep_every_s: float,
    detail: Detail,
) -> Batch:
    created, started, ended = times
    start = Pose(at[0], at[1], 0.0)
    waypoints = tuple(
        Waypoint(round(rng.uniform(-40, 40), 2), round(rng.uniform(-20, 20), 2), 0.0, round(d, 2))
        for d in planned
    )
    deadline_s = sum(planned) + slack
    causes: tuple[CauseShare, ...] = ()
    if lateness > 0 and status is MissionStatus.COMPLETED:
        total = sum(d for _, _, d, _ in delays)
        causes = tuple(
            CauseShare(
                f"robot:r{rng.randrange(robots):04d}"
                if action == "yield"
                else f"obstacle:o-{rng.getrandbits(24):06x}",
                round(lateness * d / total, 3),
                round(d, 3),
                zone or rng.choice(ZONES),
            )
            for _, action, d, zone in delays
        )
    done = status is MissionStatus.COMPLETED
    m = MissionRecord(
        id=mid, robot_id=rid, status=status, policy="asap", start=start, waypoints=waypoints,
        disturbances=(), deadline_s=round(deadline_s, 3), margin_start_s=round(slack, 3),
        speed=1.0, created_at=iso_from_unix(created), created_unix=created,
        margin_s=round(-lateness, 3) if done else None, lateness_s=lateness if done else None,
        leg=len(planned), t_s=round(ended - started, 3), expected_start_unix=started,
        started_at=iso_from_unix(started), started_unix=started, ended_at=iso_from_unix(ended),
        ended_unix=ended, last_seen_at=iso_from_unix(ended),
        reason=None if done else f"{status.value} by the MES", deadline_unix=started + deadline_s,
        submitted_start_unix=started, submitted_margin_s=round(slack, 3),
        predicted_end_unix=ended, predicted_lateness_s=lateness, causes=causes,
    )  # fmt: skip
    legs, events = [], []
    leg_results: list[dict[str, Any]] = []
    obstacles: list[dict[str, Any]] = []
    begin, prev = 0.0, start
    for i, (wp, d) in enumerate(zip(waypoints, planned, strict=True), 1):
        end = Pose(wp.x, wp.y, wp.theta)
        dist = math.hypot(wp.x - prev.x, wp.y - prev.y)
        leg_delay = sum(dd for leg, _, dd, _ in delays if leg == i)
        late_here = max(0.0, round(begin + d + leg_delay - (sum(planned[:i]) + slack), 3))
        legs.append(
            LegRecord(mid, i, prev, end, d, dist, 0.8 * d, 0.6 * d, begin, begin + d,
                      begin + d + leg_delay, late_here).row()
        )  # fmt: skip
        for leg, action, dd, _ in delays:
            if leg != i:
                continue
            ts = begin + rng.uniform(0.2, 0.6) * d
            if action == "yield":
                evs: list[Any] = [
                    YieldStarted(ts, i, f"r{rng.randrange(robots):04d}", "crossing",
                                 "a crossing is held", 2.0, ts + dd),
                    YieldEnded(ts + dd, None, round(dd, 3)),
                    Replanned(ts + dd, i, "yielded"),
                ]  # fmt: skip
            else:
                obstacles.append({"at_s": round(ts, 3), "action": action, "delay_s": dd})
                evs = [
                    ObstacleDetected(ts, i, 4.2, 1.3, 3.6, None, prev.x, prev.y),
                    ObstacleAction(ts + 2.0, i, action),  # type: ignore[arg-type]
                    ObstacleCleared(ts + dd, action, round(dd, 3)),  # type: ignore[arg-type]
                    Replanned(ts + dd, i, "bypassed" if action != "wait" else "obstacle_left"),
                ]
            events += [(e.t_s, *wire(e)) for e in evs]
        done_leg = LegCompleted(
            begin + d + leg_delay, i, begin + d, begin + d + leg_delay, late_here
        )
        leg_results.append(dict(wire(done_leg)[1]))
        events.append((done_leg.t_s, *wire(done_leg)))
        begin, prev = begin + d + leg_delay, end
    alerts = []
    if lateness > 0:
        ts = min(e[0] for e in events)
        events.append((ts, "margin_negative", {"margin_s": -lateness}))
        alerts.append(("margin_negative", rid, mid, ts, iso_from_unix(started + ts), -lateness,
                       lateness, f"{rid} is predicted {lateness:.1f} s late"))  # fmt: skip
    if done:
        events.append(
            (
                ended - started,
                *wire(
                    MissionCompleted(
                        ended - started, lateness, tuple(leg_results), tuple(obstacles)
                    )
                ),
            )
        )
    events.sort(key=lambda e: e[0])
    event_rows = [
        (mid, rid, ts, when, kind, dumps(data))
        for ts, kind, data in events
        if (when := iso_from_unix(started + ts)) >= detail.iso or kind not in details.RESTATED_KINDS
    ]
    forecasts = [
        (mid, at, made, round(rng.betavariate(1, 6), 3), 0.0, round(rng.uniform(0, 20), 3),
         1000, 5000, "0.1.0")
        for at, made in (("submit", created), ("start", started))
    ]  # fmt: skip
    marks = ", ".join("?" * len(_MISSION_COLS))
    return [
        ("missions", f"INSERT INTO missions ({', '.join(_MISSION_COLS)}) VALUES ({marks})",
         [tuple(m.column(f) for f in MISSION_FIELDS)]),
        ("legs", f"INSERT INTO legs VALUES ({', '.join('?' * 12)})", legs),
        ("events", "INSERT INTO events (mission_id, robot_id, t_s, time, kind, data_json) "
         "VALUES (?, ?, ?, ?, ?, ?)", event_rows),
        ("alerts", "INSERT INTO alerts (type, robot_id, mission_id, t_s, time, margin_s, "
         "predicted_lateness_s, message) VALUES (?, ?, ?, ?, ?, ?, ?, ?)", alerts),
        ("forecasts", "INSERT INTO forecasts VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)", forecasts),
        ("telemetry", _TELEMETRY_SQL,
         _trace(mid, rid, start, planned, delays, started, ended, cutoff, keep_every_s,
                detail.unix) if ended >= detail.unix else []),
    ]  # fmt: skip


def _trace(
    mid: str,
    rid: str,
    start: Pose,
    planned: list[float],
    delays: list[tuple[int, str, float, str]],
    started: float,
    ended: float,
    cutoff: float,
    keep_every_s: float,
    detail_unix: float,
) -> list[tuple[Any, ...]]:
    """The mission's samples at the history rate, those before `cutoff` decimated, none
    before `detail_unix`."""
    t_s = np.arange(0.0, ended - started, 1.0 / HISTORY_HZ)
    n = len(t_s)
    leg = np.ones(n, dtype=np.int64)
    mode = np.zeros(n, dtype=np.int64)  # 0 moving, 1 waiting, 2 bypassing, 3 yielding
    begin = 0.0
    for i, d in enumerate(planned, 1):
        leg_delay = sum(dd for lg, _, dd, _ in delays if lg == i)
        leg[t_s >= begin] = i
        at = begin + 0.4 * d
        for lg, action, dd, _ in delays:
            if lg == i:
                kind = 3 if action == "yield" else 1 if action == "wait" else 2
                mode[(t_s >= at) & (t_s < at + dd)] = kind
                at += dd
        begin += d + leg_delay
    unix = started + t_s
    keep = (kept(t_s, mode, leg, keep_every_s) | (unix >= cutoff)) & (unix >= detail_unix)
    names = ("moving", "waiting", "bypassing", "yielding")
    total = ended - started
    out = []
    for k in np.flatnonzero(keep).tolist():
        ts, u = float(t_s[k]), float(unix[k])
        moving = mode[k] != 1 and mode[k] != 3
        out.append((mid, rid, ts, iso_from_unix(u), u, start.x + 0.01 * k, start.y, 0.0,
                    1.2 if moving else 0.0, names[mode[k]], int(leg[k]),
                    round(total - ts, 3), 0.0, 1.2 if moving else 0.0))  # fmt: skip
    return out


def sizes(path: Path) -> dict[str, int]:
    """Bytes of each table, its indexes counted in (SQLite's dbstat)."""
    conn = sqlite3.connect(path)
    try:
        index_of = dict(
            conn.execute("SELECT name, tbl_name FROM sqlite_schema WHERE type = 'index'")
        )
        out: dict[str, int] = {}
        for name, size in conn.execute("SELECT name, SUM(pgsize) FROM dbstat GROUP BY name"):
            table = index_of.get(name, name)
            out[table] = out.get(table, 0) + int(size)
        return out
    finally:
        conn.close()


def size_report(built: Built) -> dict[str, Any]:
    """The database's size, per robot-hour by table, and 1000 robots x 30 days from it."""
    by_table = sizes(built.path)
    total = sum(by_table.values())
    robot_hours = built.robots * built.hours
    per_rh = {t: round(b / robot_hours) for t, b in sorted(by_table.items()) if b > 4096}
    fab = total / robot_hours * 1000 * 30 * 24
    return {
        "robots": built.robots,
        "days": round(built.hours / 24, 2),
        "rows": built.rows,
        "build_s": round(built.build_s, 1),
        "db_bytes": total,
        "bytes_per_robot_hour": round(total / robot_hours),
        "bytes_per_robot_hour_by_table": per_rh,
        "fab_1000x30d_gb": round(fab / 1e9, 2),
        "fab_under_20gb": fab < TARGET_BYTES,
    }


def bench_history_scale(
    robots: int = ROBOTS,
    days: float = DAYS,
    db: Path | None = None,
    requests: int = history_reads.REQUESTS,
    lateness_requests: int = history_reads.LATENESS_REQUESTS,
) -> dict[str, Any]:
    """Build the database (into a temporary directory unless `db` is given), report its
    size, then the reads' latency through a real `ontime serve` on it."""
    with ExitStack() as stack:
        if db is None:
            db = Path(stack.enter_context(tempfile.TemporaryDirectory())) / "fab.db"
        out = size_report(build(db, robots, days))
        with history_reads.serve(db) as base:
            windows = history_reads.WINDOWS
            reads = [f"{r}_{w}" for r in ("lateness", "causes") for w in windows]
            fewer = dict.fromkeys(reads, lateness_requests)
            out["latency"] = history_reads.latency(base, requests, fewer)
    return out
