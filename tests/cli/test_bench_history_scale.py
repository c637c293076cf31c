"""The history generator at a small size: the rows the store writes, thinned by the
decimation's own rule, its size report, and the reads' latency through `ontime serve`."""

from __future__ import annotations

import asyncio
import sqlite3
from pathlib import Path

import numpy as np

from cli.benchmarks.history_scale import bench_history_scale, build, kept, size_report
from service.fleet.retention import decimate_history
from service.store import Store, missions
from service.store.db import connect

NOW = 1_800_000_000.0


def test_the_generator_reports_its_size_by_table(tmp_path: Path) -> None:
    built = build(tmp_path / "h.db", robots=2, days=0.5, now_unix=NOW, full_hours=1.0)
    got = size_report(built)
    keys = {"robots", "days", "rows", "db_bytes", "bytes_per_robot_hour", "fab_1000x30d_gb",
            "bytes_per_robot_hour_by_table", "fab_under_20gb"}  # fmt: skip
    assert set(got) >= keys
    by_table = got["bytes_per_robot_hour_by_table"]
    assert {"missions", "legs", "events", "forecasts", "telemetry"} <= set(by_table)
    assert got["bytes_per_robot_hour"] >= sum(by_table.values()) - 100  # small tables aside
    # 2-10 min missions back to back: about 6 to 20 a robot-hour
    per_hour = got["rows"]["missions"] / (2 * 12.0)
    assert 6 <= per_hour <= 20
    conn = connect(built.path)
    try:  # every generated mission reads back as a record, as the API reads it
        page = missions.page(conn, missions.MissionFilter(), 1000)
        assert page.unreadable == 0 and len(page.missions) == got["rows"]["missions"]
    finally:
        conn.close()


def test_the_generated_old_traces_are_those_the_decimation_job_leaves(tmp_path: Path) -> None:
    """The same history at the full rate, decimated by the service's job, equals the one the
    generator thinned itself (the window's start in the middle of a mission as well)."""
    full = build(tmp_path / "full.db", robots=2, days=0.2, now_unix=NOW, full_hours=100.0)
    thin = build(tmp_path / "thin.db", robots=2, days=0.2, now_unix=NOW, full_hours=2.0)
    store = Store(full.path)
    store.start()
    try:
        asyncio.run(decimate_history(store, NOW, 2.0, 60.0))
    finally:
        store.close()
    query = "SELECT mission_id, t_s, unix, mode, leg FROM telemetry ORDER BY mission_id, t_s"
    a = sqlite3.connect(full.path).execute(query).fetchall()
    b = sqlite3.connect(thin.path).execute(query).fetchall()
    assert len(b) < full.rows["telemetry"] / 2  # thinned, and by the same rule:
    assert a == b


def test_kept_keeps_the_ends_the_changes_and_one_a_bucket() -> None:
    t = np.arange(0.0, 200.0, 0.5)
    mode = np.where((t >= 70) & (t < 90), 1, 0)
    leg = np.where(t >= 150, 2, 1)
    got = np.flatnonzero(kept(t, mode, leg, 60.0)).tolist()
    assert [float(t[k]) for k in got] == [0.0, 60.0, 70.0, 90.0, 120.0, 150.0, 180.0, 199.5]


def test_the_bench_serves_the_generated_database(tmp_path: Path) -> None:
    got = bench_history_scale(robots=2, days=0.3, db=tmp_path / "h.db", requests=3)
    assert set(got["latency"]) == {
        "missions_default", "missions_robot_completed", "trace_recent", "trace_old",
        "lateness_24h", "lateness_7d", "lateness_30d", "causes_24h", "causes_7d", "causes_30d",
    }  # fmt: skip
    for figures in got["latency"].values():
        assert 0 < figures["p50_ms"] <= figures["p99_ms"]
