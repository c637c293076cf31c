"""GET /history/lateness from the rollups equals the sums over the missions one by one: at
window edges, for cancelled and failed missions, after rewrites, deletes, a restart and
the migration that adds the rollups to a database written before them; its top causes are
the direct computation's first ones, the rest row their others summed, and the paged
causes walked to the end are the whole list."""

from __future__ import annotations

import asyncio
import itertools
import math
import sqlite3
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from service.alerts import ON_TIME_TOLERANCE_S
from service.fleet.reports import cause_page, lateness_report
from service.fleet.status import ENDED, MissionStatus
from service.store import Store, history, rollup_schema, rollups
from service.store.db import MIGRATIONS, SCHEMA_VERSION, connect
from service.util import percentile
from tests.service.conftest import HISTORY_NOW

NOW = HISTORY_NOW  # [s] Unix: the generated history ends here
TOP = 7  # causes the report under test lists by name


def direct_report(conn: sqlite3.Connection, window: history.EndedWindow) -> dict[str, Any]:
    """The report summed over the missions one by one (the computation before the rollups)."""
    ended, delays = history.ended_missions(conn, window)
    count: dict[str, int] = {}
    lateness: dict[str, list[float]] = {}
    for m in ended:
        count[m.robot_id] = count.get(m.robot_id, 0) + 1
        lat = lateness.setdefault(m.robot_id, [])
        if m.status is MissionStatus.COMPLETED:
            lat.append(m.lateness_s or 0.0)
    by_cause: dict[str, dict[str, float]] = {}
    for d in delays:
        bucket = by_cause.setdefault(d.robot_id, {"bypass": 0.0, "wait": 0.0})
        cause = rollups.delay_cause(d.action)
        bucket[cause] = bucket.get(cause, 0.0) + d.delay_s
    by_robot_kind: dict[str, dict[str, float]] = {}
    causes: dict[str, list[float]] = {}
    zones: dict[str | None, list[float]] = {}
    zone_kinds: dict[str | None, dict[str, float]] = {}
    for m in ended:
        if m.status is not MissionStatus.COMPLETED:
            continue
        seen: set[str | None] = set()
        for c in m.causes:
            kind = c.cause.partition(":")[0]
            mine = by_robot_kind.setdefault(m.robot_id, {})
            mine[kind] = mine.get(kind, 0.0) + c.lateness_share_s
            row = causes.setdefault(c.cause, [0, 0.0, 0.0])
            row[0] += 1
            row[1] += c.lateness_share_s
            row[2] += c.delay_s
            z = zones.setdefault(c.zone, [0, 0.0, 0.0])
            if c.zone not in seen:
                z[0] += 1
                seen.add(c.zone)
            z[1] += c.lateness_share_s
            z[2] += c.delay_s
            kinds = zone_kinds.setdefault(c.zone, {})
            kinds[kind] = kinds.get(kind, 0.0) + c.lateness_share_s
    robots = {}
    for rid in sorted(count):
        lat = lateness[rid]
        late = [x for x in lat if x > ON_TIME_TOLERANCE_S]
        robots[rid] = {
            "missions": count[rid],
            "completed": len(lat),
            "on_time": len(lat) - len(late),
            "late": len(late),
            "mean_lateness_s": (sum(lat) / len(lat)) if lat else None,
            "p95_lateness_s": percentile(lat, 95.0) if lat else None,
            "max_lateness_s": max(lat) if lat else None,
            "delay_by_cause_s": by_cause.get(rid, {"bypass": 0.0, "wait": 0.0}),
            "lateness_by_kind_s": by_robot_kind.get(rid, {}),
        }
    return {
        "robots": robots,
        "by_cause": sorted(([c, *v] for c, v in causes.items()), key=lambda r: (-r[2], r[0])),
        "by_zone": {z: [*v, zone_kinds.get(z, {})] for z, v in zones.items()},
    }


def _served(store: Store, window: history.EndedWindow) -> dict[str, Any]:
    def dt(unix: float | None) -> datetime | None:
        return None if unix is None else datetime.fromtimestamp(unix, UTC)

    report = asyncio.run(
        lateness_report(store, window.robot_id, dt(window.since_unix), dt(window.until_unix), TOP)
    )
    o = report.other_causes
    return {
        "robots": {r.robot_id: r.model_dump(exclude={"robot_id"}) for r in report.robots},
        "by_cause": [[c.cause, c.missions, c.lateness_share_s, c.delay_s] for c in report.by_cause],
        "other_causes": [o.causes, o.missions, o.lateness_share_s, o.delay_s],
        "by_zone": {
            z.zone: [z.missions, z.lateness_share_s, z.delay_s, z.causes] for z in report.by_zone
        },
    }


def _walked(
    store: Store, window: history.EndedWindow, limit: int, kind: str | None = None
) -> tuple[list[list[Any]], set[int]]:
    """Every cause of the window, page by page; and the totals the pages said."""
    rows: list[list[Any]] = []
    totals: set[int] = set()
    after = None
    while True:
        page, total, after = asyncio.run(cause_page(store, window, kind, limit, after))
        assert len(page) <= limit
        rows += [[c.cause, c.missions, c.lateness_share_s, c.delay_s] for c in page]
        totals.add(total)
        if after is None:
            return rows, totals


def _same_causes(direct: dict[str, Any], served: dict[str, Any], where: str) -> None:
    """The served top TOP are the direct list's first TOP; the rest row sums the others."""
    listed = direct["by_cause"]
    _same(listed[:TOP], served["by_cause"], where + ".by_cause")
    rest = listed[TOP:]
    others = [
        len(rest),
        sum(r[1] for r in rest),
        math.fsum(r[2] for r in rest),
        math.fsum(r[3] for r in rest),
    ]
    if not rest:
        others = [0, 0, 0.0, 0.0]
    _same(others, served["other_causes"], where + ".other_causes")


def _same(a: Any, b: Any, where: str = "") -> None:
    """Equal, counts exactly, sums [s] within 1e-9 (SQLite adds them in another order)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{where}: keys {set(a) ^ set(b)}"
        for k in a:
            _same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        assert a is not None and b is not None, f"{where}: {a} != {b}"
        assert math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9), f"{where}: {a} != {b}"
    else:
        assert a == b, f"{where}: {a} != {b}"


def _windows(conn: sqlite3.Connection) -> list[history.EndedWindow]:
    ends = [r[0] for r in conn.execute("SELECT ended_unix FROM missions ORDER BY ended_unix")]
    some = ends[len(ends) // 3]  # a window edge exactly on a mission's end
    other = ends[2 * len(ends) // 3]
    day = math.floor(NOW / 86400) * 86400.0
    return [
        history.EndedWindow(),
        history.EndedWindow(since_unix=some),
        history.EndedWindow(until_unix=other),
        history.EndedWindow(since_unix=some, until_unix=other),
        history.EndedWindow("r0001", some, other),
        history.EndedWindow(since_unix=NOW - 86400.0, until_unix=NOW),
        history.EndedWindow(since_unix=day - 86400.0, until_unix=day),  # whole buckets
        history.EndedWindow(since_unix=day - 3600.0 - 0.25, until_unix=day + 300.0 + 1e-6),
        history.EndedWindow(since_unix=some, until_unix=some + 1e-3),
        history.EndedWindow(since_unix=other, until_unix=some),  # empty
    ]


def _check(store: Store, path: Path) -> None:
    conn = sqlite3.connect(path)
    conn.row_factory = sqlite3.Row
    try:
        for w in _windows(conn):
            direct, served = direct_report(conn, w), _served(store, w)
            _same_causes(direct, served, repr(w))
            for part in ("robots", "by_zone"):
                _same(direct[part], served[part], f"{w!r}.{part}")
    finally:
        conn.close()


def _copy(generated: Path, path: Path) -> sqlite3.Connection:
    """A copy of the generated history at `path`, and a connection to it."""
    src = sqlite3.connect(generated)
    dst = sqlite3.connect(path)
    src.backup(dst)
    src.close()
    return dst


def test_the_generated_history_has_thousands_of_missions_of_every_end(generated: Path) -> None:
    conn = sqlite3.connect(generated)
    by_status = dict(conn.execute("SELECT status, COUNT(*) FROM missions GROUP BY status"))
    conn.close()
    assert sum(by_status.values()) > 2000
    assert {"completed", "cancelled", "failed"} <= set(by_status)


def test_the_rollups_answer_the_report_the_missions_sum_to(generated: Path) -> None:
    store = Store(generated)
    store.start()
    try:
        _check(store, generated)
    finally:
        store.close()
    store = Store(generated)  # after a restart, on the same file
    store.start()
    try:
        _check(store, generated)
    finally:
        store.close()


def _churn(conn: Any) -> None:
    """Rewrites, deletes and retention on the generated history: lateness, robot, status
    and causes of some missions changed, some events deleted, the old pruned."""
    ids = [r[0] for r in conn.execute("SELECT id FROM missions ORDER BY seq").fetchall()]
    conn.execute("UPDATE missions SET lateness_s = lateness_s + 7.5 WHERE id = ?",
                 (ids[300],))  # fmt: skip
    conn.execute("UPDATE missions SET robot_id = 'r0002' WHERE id = ?", (ids[301],))
    conn.execute("UPDATE missions SET status = 'running', ended_unix = NULL "
                 "WHERE id = ?", (ids[302],))  # fmt: skip
    conn.execute("UPDATE missions SET causes_json = '[]' WHERE lateness_s > 0 "
                 "AND seq % 5 = 0")  # fmt: skip
    conn.execute("DELETE FROM events WHERE kind = 'obstacle_cleared' AND id % 3 = 0")
    while history.prune(conn, NOW - 86400.0, "2027-01-15T08:00:00.000Z", 200):
        pass


def test_the_rollups_follow_rewrites_and_deletes(generated: Path, tmp_path: Path) -> None:
    path = tmp_path / "h.db"
    _copy(generated, path).close()
    store = Store(path)
    store.start()
    try:
        store.call_blocking(_churn)
        _check(store, path)
    finally:
        store.close()


def test_the_migration_fills_the_rollups_and_keeps_the_rows(
    generated: Path, tmp_path: Path
) -> None:
    path = tmp_path / "h.db"
    dst = _copy(generated, path)
    tables = ("missions", "legs", "events", "alerts", "forecasts", "telemetry", "robots")

    def counts() -> dict[str, int]:
        return {t: dst.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0] for t in tables}

    before = counts()
    # back to the schema before the rollups, as an earlier version left it
    for name, kind in dst.execute(
        "SELECT name, type FROM sqlite_schema WHERE name LIKE '%rollup%' "
        "OR name = 'missions_lateness'"
    ).fetchall():
        dst.execute(f"DROP {kind.upper()} IF EXISTS {name}")
    # and without what came after them: the obstacle model's stored state
    dst.execute("DROP INDEX missions_unlearned")
    dst.execute("ALTER TABLE missions DROP COLUMN model_learned")
    for table in ("model_state", "model_zones", "model_blockings", "model_blocking_packs"):
        dst.execute(f"DROP TABLE {table}")
    # and a robot's VDA 5050 names
    for column in ("manufacturer", "serial_number"):
        dst.execute(f"ALTER TABLE robots DROP COLUMN {column}")
    previous = next(i for i, m in enumerate(MIGRATIONS) if m == tuple(rollup_schema.migration()))
    dst.execute(f"PRAGMA user_version = {previous}")
    dst.commit()
    assert not dst.execute("SELECT 1 FROM sqlite_schema WHERE name = 'lateness_rollup'").fetchall()
    dst.close()
    connect(path).close()  # the migration
    dst = sqlite3.connect(path)
    assert dst.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    assert counts() == before
    dst.close()
    store = Store(path)
    store.start()
    try:
        _check(store, path)
    finally:
        store.close()


def test_a_refill_sums_what_the_triggers_kept(generated: Path, tmp_path: Path) -> None:
    path = tmp_path / "h.db"
    dst = _copy(generated, path)

    def rollups_now() -> dict[str, list[tuple[Any, ...]]]:
        return {
            t: [
                tuple(round(v, 6) if isinstance(v, float) else v for v in row)
                for row in dst.execute(f"SELECT * FROM {t} ORDER BY 1, 2, 3, 4, 5")
            ]
            for t in rollup_schema.TABLES
        }

    kept = rollups_now()
    assert all(kept.values())
    rollup_schema.refill(dst)
    dst.commit()
    assert rollups_now() == kept
    names = {r[0] for r in dst.execute("SELECT name FROM sqlite_schema WHERE type = 'trigger'")}
    assert names == set(rollup_schema.TRIGGERS)
    dst.close()


def test_the_schema_spells_the_rules_it_copies() -> None:
    assert rollup_schema.LATE_OVER_S == ON_TIME_TOLERANCE_S
    ended = "(" + ", ".join(f"'{s.value}'" for s in sorted(ENDED)) + ")"
    assert ended == rollup_schema.ENDED_SQL
    spans = rollup_schema.SPANS_S
    assert all(a % b == 0 for a, b in itertools.pairwise(spans))


def test_a_window_is_cut_into_whole_buckets_and_ragged_ends() -> None:
    day = 86400 * 20000
    assert rollups.pieces(day, day + 86400.0) == [(86400, 20000, 20001)]
    got = rollups.pieces(day - 301.5, day + 3600.0 + 10.0)
    assert got == [
        (0, day - 301.5, float(day - 300)),
        (300, (day - 300) // 300, day // 300),
        (3600, day // 3600, day // 3600 + 1),
        (0, float(day + 3600), day + 3610.0),
    ]
    assert rollups.pieces(None, None) == [(86400, None, None)]
    assert rollups.pieces(5.0, 5.0) == []


def test_the_causes_walked_page_by_page_are_the_whole_list(generated: Path) -> None:
    store = Store(generated)
    store.start()
    conn = sqlite3.connect(generated)
    conn.row_factory = sqlite3.Row
    try:
        for w in _windows(conn):
            listed = direct_report(conn, w)["by_cause"]
            rows, totals = _walked(store, w, 37)
            _same(listed, rows, f"{w!r} walked")
            assert totals == {len(listed)}
            obstacles = [r for r in listed if r[0].startswith("obstacle:")]
            rows, totals = _walked(store, w, 50, "obstacle")
            _same(obstacles, rows, f"{w!r} obstacles walked")
            assert totals == {len(obstacles)}
        whole = history.EndedWindow()
        listed = direct_report(conn, whole)["by_cause"]
        assert len(listed) > 400  # more than ten pages of 37
        rows, _ = _walked(store, whole, 1000)  # the largest page: the same list at once
        assert [r[0] for r in rows] == [r[0] for r in listed]
        page, _, after = asyncio.run(cause_page(store, whole, None, len(listed), None))
        assert len(page) == len(listed) and after is None  # a last page that is full
    finally:
        conn.close()
        store.close()


def test_no_cause_by_name_sums_them_all_in_the_rest_row(generated: Path) -> None:
    store = Store(generated)
    store.start()
    conn = sqlite3.connect(generated)
    conn.row_factory = sqlite3.Row
    try:
        listed = direct_report(conn, history.EndedWindow())["by_cause"]
        report = asyncio.run(lateness_report(store, None, None, None, 0))
        assert report.by_cause == []
        o = report.other_causes
        _same(
            [len(listed), sum(r[1] for r in listed), math.fsum(r[2] for r in listed)],
            [o.causes, o.missions, o.lateness_share_s],
        )
        by_kind = math.fsum(v for r in report.robots for v in r.lateness_by_kind_s.values())
        assert math.isclose(o.lateness_share_s, by_kind, rel_tol=1e-9)
    finally:
        conn.close()
        store.close()
