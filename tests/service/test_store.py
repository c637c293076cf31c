"""The SQLite store: migrations, WAL, ordered batched writes, reads that see them."""

from __future__ import annotations

import asyncio
import sqlite3
from pathlib import Path

import pytest

from service import store as db


def test_migrations_reach_the_current_version_once(tmp_path: Path) -> None:
    path = tmp_path / "h.db"
    conn = db.connect(path)
    assert conn.execute("PRAGMA user_version").fetchone()[0] == db.SCHEMA_VERSION
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    conn.close()
    conn = db.connect(path)  # again: nothing to apply, nothing breaks
    tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    assert {"robots", "missions", "legs", "events", "alerts", "telemetry"} <= tables
    conn.close()


def test_a_newer_schema_is_refused_with_a_message(tmp_path: Path) -> None:
    path = tmp_path / "h.db"
    raw = sqlite3.connect(path)
    raw.execute(f"PRAGMA user_version = {db.SCHEMA_VERSION + 1}")
    raw.close()
    with pytest.raises(RuntimeError, match="newer than this ontime"):
        db.connect(path)


def test_reads_see_the_writes_submitted_before_them(tmp_path: Path) -> None:
    store = db.Store(tmp_path / "h.db")
    store.start()
    try:
        for i in range(500):
            store.submit_sql(
                "INSERT INTO robots (id, x, y, theta, created_at) VALUES (?, 0, 0, 0, 'now')",
                (f"r{i}",),
            )
        n = asyncio.run(
            store.call(lambda c: c.execute("SELECT COUNT(*) FROM robots").fetchone()[0])
        )
        assert n == 500
        assert store.batches < 500  # batched, not one transaction per row
    finally:
        store.close()


def test_a_failing_job_raises_in_its_caller_and_spares_the_batch(tmp_path: Path) -> None:
    store = db.Store(tmp_path / "h.db")
    store.start()
    try:
        store.submit_sql(
            "INSERT INTO robots (id, x, y, theta, created_at) VALUES ('a', 0, 0, 0, 'now')"
        )

        def bad(c: sqlite3.Connection) -> None:
            c.execute("INSERT INTO nowhere VALUES (1)")

        with pytest.raises(sqlite3.OperationalError):
            asyncio.run(store.call(bad))
        n = store.call_blocking(lambda c: c.execute("SELECT COUNT(*) FROM robots").fetchone()[0])
        assert n == 1
    finally:
        store.close()


def test_close_flushes_what_is_queued(tmp_path: Path) -> None:
    path = tmp_path / "h.db"
    store = db.Store(path)
    store.start()
    store.submit_sql("INSERT INTO robots (id, x, y, theta, created_at) VALUES ('a', 1, 2, 3, 'x')")
    store.close()
    conn = db.connect(path)
    assert tuple(conn.execute("SELECT x, y, theta FROM robots").fetchone()) == (1.0, 2.0, 3.0)
    conn.close()


def test_a_call_whose_caller_was_cancelled_still_writes_and_spares_the_writer(
    tmp_path: Path,
) -> None:
    """A task cancelled while its job waits (the retention job at shutdown, say): the job
    runs, and the writer thread goes on with the next ones."""
    import threading

    store = db.Store(tmp_path / "h.db")
    store.start()
    try:
        held = threading.Event()
        release = threading.Event()

        def hold(c: sqlite3.Connection) -> None:
            held.set()
            release.wait(30)

        store.submit(hold)
        assert held.wait(30)

        async def cancelled_call() -> None:
            task = asyncio.ensure_future(
                store.call(
                    lambda c: c.execute(
                        "INSERT INTO robots (id, x, y, theta, created_at) "
                        "VALUES ('a', 0, 0, 0, 'now')"
                    )
                )
            )
            await asyncio.sleep(0)  # its job is queued behind the one held
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task

        asyncio.run(cancelled_call())
        release.set()

        def count(c: sqlite3.Connection) -> int:
            n: int = c.execute("SELECT COUNT(*) FROM robots").fetchone()[0]
            return n

        # a bound, not a measurement: a dead writer would never answer
        assert asyncio.run(asyncio.wait_for(store.call(count), 30)) == 1
    finally:
        release.set()
        store.close()


def test_a_trace_read_in_pages_is_the_trace_read_whole(tmp_path: Path) -> None:
    """Samples without a t_s first, ties in t_s, other missions' samples in between, and
    samples stored while the pages are read: each page continues where the last ended,
    and the pages joined are the whole trace, in its order, each sample once."""
    from service.store import history
    from service.store.records import TelemetryRecord

    def sample(mission: str, t_s: float | None, x: float) -> TelemetryRecord:
        return TelemetryRecord(mission, "r1", t_s, "2025-01-01T00:00:00.000Z", 0.0, x, 0.0,
                               0.0, 0.0, "moving", 0, 1.0, 0.0, 0.5)  # fmt: skip

    conn = db.connect(tmp_path / "h.db")
    rng = __import__("random").Random(3)
    times: list[float | None] = [None, None, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0, 1.5]
    times += [round(rng.uniform(0, 50), 1) for _ in range(200)]  # many ties
    for i, t in enumerate(times):
        history.insert_telemetry(conn, sample("m-a", t, float(i)))
        history.insert_telemetry(conn, sample("m-b", t, -1.0))
    whole = history.trace(conn, "m-a")
    for limit in (1, 2, 7, 209, 500):
        got, after, n = [], None, 0
        while True:
            page, after = history.trace_page(conn, "m-a", after, limit)
            assert len(page) <= limit
            got += page
            n += 1
            if n == 3:  # stored while the trace is read: after what was read, so it comes
                history.insert_telemetry(conn, sample("m-a", 99.0, 1000.0 + limit))
            if after is None:
                break
        assert [s.x for s in got] == [s.x for s in whole] + ([1000.0 + limit] if n >= 3 else [])
        whole = history.trace(conn, "m-a")
    assert history.trace_page(conn, "m-none", None, 10) == ([], None)
    conn.close()
