"""Past --history-detail-days the traces go, and the events that restate other rows; the
missions, legs, forecasts, alerts, the other events and the lateness report stay."""

from __future__ import annotations

import asyncio
import sqlite3
from pathlib import Path

from cli.benchmarks.history_scale import build
from service.clock import iso_from_unix
from service.fleet.retention import decimate_history, thin_details
from service.store import Store, details, history, rollups

NOW = 1_800_000_000.0
KEPT_TABLES = ("missions", "legs", "forecasts", "alerts", "robots")


def _counts(path: Path) -> dict[str, int]:
    conn = sqlite3.connect(path)
    try:
        return {t: conn.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in KEPT_TABLES}
    finally:
        conn.close()


def _events(path: Path) -> list[tuple[object, ...]]:
    conn = sqlite3.connect(path)
    try:
        return conn.execute(
            "SELECT mission_id, t_s, time, kind, data_json FROM events ORDER BY mission_id, id"
        ).fetchall()
    finally:
        conn.close()


def test_the_detail_past_the_window_goes_and_the_rest_stays(tmp_path: Path) -> None:
    path = tmp_path / "h.db"
    build(path, robots=3, days=0.5, now_unix=NOW, full_hours=100.0, detail_days=100.0)
    before_counts, before_events = _counts(path), _events(path)
    window = history.EndedWindow(since_unix=NOW - 86400.0, until_unix=NOW)
    store = Store(path)
    store.start()
    try:
        report = store.call_blocking(lambda c: rollups.lateness_sums(c, window))
        detail_days = 0.2
        events, samples = asyncio.run(thin_details(store, NOW, detail_days))
        assert events > 0 and samples > 0
        assert asyncio.run(thin_details(store, NOW, detail_days)) == (0, 0)  # from the mark
        after = store.call_blocking(lambda c: rollups.lateness_sums(c, window))
    finally:
        store.close()
    assert after == report  # the obstacle_cleared events the report reads stay
    assert _counts(path) == before_counts
    cutoff = NOW - detail_days * 86400.0
    cutoff_iso = iso_from_unix(cutoff)
    expected = [
        e for e in before_events if e[2] >= cutoff_iso or e[3] not in details.RESTATED_KINDS
    ]
    assert _events(path) == expected
    assert len(expected) == len(before_events) - events
    conn = sqlite3.connect(path)
    try:
        oldest = conn.execute("SELECT MIN(unix) FROM telemetry").fetchone()[0]
        assert oldest >= cutoff
        assert conn.execute("SELECT COUNT(*) FROM telemetry").fetchone()[0] > 0
    finally:
        conn.close()


def test_the_generator_leaves_what_the_retention_jobs_leave(tmp_path: Path) -> None:
    """The same history kept whole and thinned by the service's two jobs equals the one the
    generator writes by the rule (the windows' starts in the middle of missions)."""
    whole = build(tmp_path / "a.db", robots=2, days=0.3, now_unix=NOW, full_hours=100.0,
                  detail_days=100.0)  # fmt: skip
    ruled = build(tmp_path / "b.db", robots=2, days=0.3, now_unix=NOW, full_hours=1.5,
                  detail_days=0.15)  # fmt: skip
    store = Store(whole.path)
    store.start()
    try:
        # in the order a running service meets them: a sample is decimated once it is
        # older than the full-rate window, long before it leaves the detail window
        asyncio.run(decimate_history(store, NOW, 1.5, 60.0))
        asyncio.run(thin_details(store, NOW, 0.15))
    finally:
        store.close()
    query = "SELECT mission_id, t_s, unix, mode, leg FROM telemetry ORDER BY mission_id, t_s"
    a = sqlite3.connect(whole.path).execute(query).fetchall()
    b = sqlite3.connect(ruled.path).execute(query).fetchall()
    assert 0 < len(b) < whole.rows["telemetry"] / 2  # thinned, and by the same rule:
    assert a == b
    assert _events(whole.path) == _events(ruled.path)
