"""Benchmarks of the history: a long mission's trace read through a real `ontime serve`.

A mission is created through the API (queued far ahead, so it never runs), the service
stopped, TRACE_ROWS samples of it written into the database file directly (as a long run
would have stored them), the service started again on that file, and the trace read as
JSON and as CSV by a streaming client while the service's resident memory (its process
and its workers) is sampled.
"""

from __future__ import annotations

import functools
import sqlite3
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import httpx

from cli.benchmarks.service import _rss_mib, _serve
from service.clock import iso_from_unix

TRACE_ROWS = 1_000_000
RSS_SAMPLE_S = 0.05  # [s] between two readings of the resident memory
WRITER_SAMPLES = 100_000
DECIMATE_ROBOTS = 50
DECIMATE_HOURS = 8.0  # [h] of mission time per robot, 2 Hz


def bench_history(rows: int = TRACE_ROWS) -> dict[str, Any]:
    out = bench_writer()
    out.update(bench_decimation())
    out.update(bench_trace(rows))
    return out


def bench_writer(samples: int = WRITER_SAMPLES, db: str | None = None) -> dict[str, Any]:
    """The writer's throughput as the service feeds it: per history sample, the jobs the
    API submits (the sample, the robot's pose, the mission's progress), queued as fast as
    they come, timed until the last is committed; on a new SQLite file, or on the empty
    PostgreSQL database `db` (a URL)."""
    from service.store import Store, history
    from service.store import robots as robots_db
    from service.store.records import TelemetryRecord
    from sim.types import Pose

    with tempfile.TemporaryDirectory() as tmp:
        store = Store(db if db is not None else Path(tmp) / "w.db")
        store.start()
        try:
            robots = [f"r{i:04d}" for i in range(1000)]
            for rid in robots:
                store.submit_sql(
                    "INSERT INTO robots (id, x, y, theta, created_at) VALUES (?, 0, 0, 0, 'x')",
                    (rid,),
                )
            store.call_blocking(lambda conn: None)
            t0 = time.perf_counter()
            for i in range(samples):
                rid = robots[i % len(robots)]
                row = TelemetryRecord(f"m-{rid}", rid, 0.5 * i, "x", 1e9 + i, 1.0, 2.0, 0.0, 1.0,
                                      "moving", 0, 10.0, 0.0, 1.0)  # fmt: skip
                pose = Pose(1.0, 2.0, 0.0)
                store.submit(functools.partial(history.insert_telemetry, t=row))
                store.submit(functools.partial(robots_db.update_pose, robot_id=rid, pose=pose))
                store.submit_sql("UPDATE missions SET margin_s = ? WHERE id = ?", (1.0, rid))
            store.call_blocking(lambda conn: None)
            wall = time.perf_counter() - t0
        finally:
            store.close()
    return {
        "writer_samples": samples,
        "writer_samples_per_s": round(samples / wall),
        "writer_jobs_per_s": round(3 * samples / wall),
    }


def bench_decimation(
    robots: int = DECIMATE_ROBOTS, hours: float = DECIMATE_HOURS
) -> dict[str, Any]:
    """`robots` robots' traces of `hours` at 2 Hz with a change of mode about every 85 s
    (42 a robot-hour, as the 20-robot random fleet of the traffic bench changes modes),
    decimated as the retention job does: bytes per robot-hour at the full rate and once
    decimated (the database's used pages, indexes included), and the job's samples per
    second."""
    import asyncio
    import random

    from service.fleet.retention import decimate_history
    from service.store import Store

    rng = random.Random(5)
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "d.db"
        store = Store(db)
        store.start()
        store.close()  # the schema
        conn = sqlite3.connect(db)
        n = int(hours * 7200)
        t0 = 1e9
        for r in range(robots):
            modes = ["moving"]
            for _ in range(n - 1):
                modes.append(
                    rng.choice(("moving", "waiting", "bypassing"))
                    if rng.random() < 1 / 170
                    else modes[-1]
                )
            with conn:
                conn.executemany(
                    "INSERT INTO telemetry (mission_id, robot_id, t_s, time, unix, x, y, theta, "
                    "speed_mps, mode, leg, margin_s, lateness_s, v_ref_mps) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    ((f"m-{r:04d}", f"r{r:04d}", 0.5 * i, iso_from_unix(t0 + 0.5 * i), t0 + 0.5 * i,
                      0.01 * i, 1.0, 0.0, 1.2, modes[i], i // 2400, 12.5, 0.0, 1.2)
                     for i in range(n)),
                )  # fmt: skip
        full = _used_bytes(conn)
        conn.close()
        store = Store(db)
        store.start()
        try:
            w0 = time.perf_counter()
            removed = asyncio.run(decimate_history(store, t0 + hours * 3600 + 1.0, 0.0, 60.0))
            wall = time.perf_counter() - w0
        finally:
            store.close()
        conn = sqlite3.connect(db)
        conn.execute("VACUUM")  # the pages the decimation freed, counted out
        thin = _used_bytes(conn)
        conn.close()
    robot_hours = robots * hours
    return {
        "decimate_samples": robots * n,
        "decimate_removed": removed,
        "decimate_samples_per_s": round(robots * n / wall),
        "bytes_per_robot_hour_full": round(full / robot_hours),
        "bytes_per_robot_hour_decimated": round(thin / robot_hours),
    }


def _used_bytes(conn: sqlite3.Connection) -> int:
    pages = conn.execute("PRAGMA page_count").fetchone()[0]
    free = conn.execute("PRAGMA freelist_count").fetchone()[0]
    size = conn.execute("PRAGMA page_size").fetchone()[0]
    return int((pages - free) * size)


def bench_trace(rows: int = TRACE_ROWS) -> dict[str, Any]:
    """The trace of `rows` samples read whole as JSON and as CSV: bytes, seconds, and the
    resident memory of the service before and at its peak [MiB]."""
    out: dict[str, Any] = {"trace_rows": rows}
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "h.db"
        with _serve(db) as (base, _), httpx.Client(base_url=base, timeout=30) as http:
            pose = {"x": -8.0, "y": -10.6, "theta": 0.0}  # the row fleet's first robot
            http.post("/robots", json={"id": "r1", "pose": pose}).raise_for_status()
            wps = [{"x": 32.0, "y": -10.6, "theta": 0.0, "duration_s": 60.0}]
            later = iso_from_unix(time.time() + 86400.0)
            m = http.post("/missions", json={"robot_id": "r1", "waypoints": wps, "start_at": later})
            m.raise_for_status()
            mission_id = m.json()["id"]
        _store_samples(db, mission_id, rows)
        out["db_mib"] = round(db.stat().st_size / 2**20, 1)
        with _serve(db) as (base, proc), httpx.Client(base_url=base, timeout=120) as http:
            for kind, accept in (("json", "application/json"), ("csv", "text/csv")):
                got = _read_streaming(http, f"/missions/{mission_id}/trace", accept, proc.pid)
                out.update({f"trace_{kind}_{k}": v for k, v in got.items()})
    return out


def _store_samples(db: Path, mission_id: str, rows: int) -> None:
    """`rows` samples of the mission at 2 Hz, written as the service writes them."""
    conn = sqlite3.connect(db)
    t0 = time.time()

    def sample(i: int) -> tuple[Any, ...]:
        t = 0.5 * i
        when = iso_from_unix(t0 + t)
        return (mission_id, "r1", t, when, t0 + t, 0.01 * i, 1.0, 0.0, 1.2, "moving", i // 1000,
                12.5, 0.0, 1.2)  # fmt: skip

    with conn:
        conn.executemany(
            "INSERT INTO telemetry (mission_id, robot_id, t_s, time, unix, x, y, theta, "
            "speed_mps, mode, leg, margin_s, lateness_s, v_ref_mps) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (sample(i) for i in range(rows)),
        )
    conn.close()


def _read_streaming(http: httpx.Client, path: str, accept: str, pid: int) -> dict[str, Any]:
    """Read `path` as a stream (never holding it whole here); its size, the time to the
    first byte and to the last, and the service's resident memory before and at its peak."""
    rss_before = _rss_mib(pid)
    peak = [rss_before]
    done = threading.Event()

    def watch() -> None:
        while not done.wait(RSS_SAMPLE_S):
            peak[0] = max(peak[0], _rss_mib(pid))

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    size, first_s = 0, None
    t0 = time.perf_counter()
    try:
        with http.stream("GET", path, headers={"Accept": accept}) as r:
            r.raise_for_status()
            for chunk in r.iter_bytes():
                if first_s is None:
                    first_s = time.perf_counter() - t0
                size += len(chunk)
    finally:
        done.set()
        watcher.join()
    return {
        "mib": round(size / 2**20, 1),
        "first_byte_s": round(first_s or 0.0, 3),
        "s": round(time.perf_counter() - t0, 2),
        "rss_before_mib": round(rss_before, 1),
        "rss_growth_mib": round(peak[0] - rss_before, 1),
    }
