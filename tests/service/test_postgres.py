"""The history on PostgreSQL: the same tables and columns as SQLite's, the same answers to
the lateness report, its rollups kept by the triggers through rewrites and deletes, and a
history copied from SQLite (`ontime db copy`) that answers as the file did."""

from __future__ import annotations

import asyncio
import sqlite3
import threading
from pathlib import Path
from typing import Any

import pytest

from cli.main import main
from service.store import Store, postgres, rollup_schema
from service.store.db import MIGRATIONS, SCHEMA_VERSION, DatabaseUnusable, _statements, connect
from tests.service.test_rollups import (  # the generated history, and its checks
    _check,
    _churn,
)


def _columns_sqlite(path: Path) -> dict[str, list[tuple[str, bool]]]:
    conn = sqlite3.connect(path)
    tables = [r[0] for r in conn.execute("SELECT name FROM sqlite_schema WHERE type = 'table' "
                                         "AND name NOT LIKE 'sqlite_%'")]  # fmt: skip
    out = {
        t: sorted((r[1], bool(r[3] or r[5])) for r in conn.execute(f"PRAGMA table_info({t})"))
        for t in tables
    }
    conn.close()
    return out


def _columns_pg(url: str) -> dict[str, list[tuple[str, bool]]]:
    conn = postgres.connect(url)
    out: dict[str, list[tuple[str, bool]]] = {}
    for table, column, nullable in conn.execute(
        "SELECT table_name, column_name, is_nullable FROM information_schema.columns "
        "WHERE table_schema = 'public'"
    ).fetchall():
        out.setdefault(table, []).append((column, nullable == "NO"))
    conn.close()
    return {t: sorted(c) for t, c in out.items()}


def test_postgres_gets_the_tables_and_columns_of_sqlite(tmp_path: Path, pg_url: str) -> None:
    """The same numbered steps give the same tables and columns (NOT NULL alike), besides
    the version table and the rowid that SQLite keeps implicit."""
    connect(tmp_path / "h.db").close()
    lite, pg = _columns_sqlite(tmp_path / "h.db"), _columns_pg(pg_url)
    assert pg.pop("ontime_schema") == [("version", True)]
    for table in postgres.ROWID_TABLES:
        pg[table].remove(("rowid", True))
    assert pg == lite
    conn = postgres.connect(pg_url)  # again: nothing to apply
    assert conn.execute("SELECT version FROM ontime_schema").fetchall() == [(SCHEMA_VERSION,)]
    triggers = {r[0] for r in conn.execute(
        "SELECT DISTINCT trigger_name FROM information_schema.triggers")}  # fmt: skip
    assert triggers == set(rollup_schema.TRIGGERS)
    conn.close()


def test_a_newer_schema_is_refused_with_a_message(pg_url: str) -> None:
    postgres.connect(pg_url).close()
    conn = postgres.connect(pg_url)
    conn.execute("UPDATE ontime_schema SET version = ?", (SCHEMA_VERSION + 1,))
    conn.close()
    with pytest.raises(DatabaseUnusable, match="newer than this ontime"):
        postgres.connect(pg_url)


def test_no_server_is_a_message_that_names_the_url_without_its_password() -> None:
    from tests.service.conftest import free_port

    url = f"postgresql://ontime:secret@127.0.0.1:{free_port()}/ontime"
    with pytest.raises(DatabaseUnusable, match="cannot connect") as caught:
        postgres.connect(url)
    assert "secret" not in str(caught.value) and "ontime:***@127.0.0.1" in str(caught.value)


@pytest.fixture
def copied(generated: Path, tmp_path: Path, pg_url: str) -> tuple[Path, str]:
    """The generated history of test_rollups, in a file of this test and copied to
    PostgreSQL by `ontime db copy`."""
    path = tmp_path / "h.db"
    src, dst = sqlite3.connect(generated), sqlite3.connect(path)
    src.backup(dst)
    src.close()
    dst.close()
    assert main(["db", "copy", "--from", str(path), "--to", pg_url]) == 0
    return path, pg_url


def test_the_copied_history_answers_the_report_the_missions_sum_to(
    copied: tuple[Path, str],
) -> None:
    path, url = copied
    store = Store(url)
    store.start()
    try:
        _check(store, path)
    finally:
        store.close()


def _rollups(conn: Any) -> dict[str, list[tuple[Any, ...]]]:
    return {
        t: sorted(
            tuple(round(v, 6) if isinstance(v, float) else v for v in row)
            for row in conn.execute(f"SELECT * FROM {t}").fetchall()
        )
        for t in rollup_schema.TABLES
    }


def test_the_triggers_keep_the_rollups_through_rewrites_deletes_and_retention(
    copied: tuple[Path, str],
) -> None:
    """The same churn on the file and on its copy: the rollups the triggers keep are the
    same rows, and PostgreSQL's report is the sum of its missions."""
    path, url = copied

    for where in (path, url):
        store = Store(where)
        store.start()
        try:
            store.call_blocking(_churn)
        finally:
            store.close()
    lite = sqlite3.connect(path)
    pg = postgres.connect(url)
    try:
        assert _rollups(pg) == _rollups(lite)
        for table in ("missions", "events", "telemetry", "alerts", "legs"):
            q = f"SELECT COUNT(*) FROM {table}"
            assert pg.execute(q).fetchone()[0] == lite.execute(q).fetchone()[0], table
    finally:
        pg.close()
        lite.close()
    store = Store(url)
    store.start()
    try:
        _check(store, path)
    finally:
        store.close()


def test_a_copy_into_a_database_that_holds_a_history_is_refused(
    copied: tuple[Path, str], capsys: pytest.CaptureFixture[str]
) -> None:
    path, url = copied
    assert main(["db", "copy", "--from", str(path), "--to", url]) == 1
    assert "already holds a history" in capsys.readouterr().err
    assert main(["db", "copy", "--from", str(path / "nope"), "--to", url]) == 1
    assert main(["db", "copy", "--from", str(path), "--to", str(path)]) == 2


def test_a_copy_leaves_its_source_file_as_it_was(tmp_path: Path, pg_url: str) -> None:
    """`db copy` only reads the file: one at the schema before this version's (written by
    the ontime before) keeps its bytes and its version, and the copy is at this version's
    schema with the file's rows (before, the copy brought the file itself up to date)."""
    path = tmp_path / "old.db"
    old = sqlite3.connect(path, isolation_level=None)
    for version, script in enumerate(MIGRATIONS[:-1], start=1):
        for statement in _statements(script):
            old.execute(statement)
        old.execute(f"PRAGMA user_version = {version}")
    old.execute(
        "INSERT INTO robots (id, x, y, theta, created_at) VALUES ('r1', 1, 2, 0, '2026-12-25')"
    )
    old.close()
    before = path.read_bytes()
    assert main(["db", "copy", "--from", str(path), "--to", pg_url]) == 0
    assert path.read_bytes() == before
    check = sqlite3.connect(path)
    try:
        assert check.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION - 1
    finally:
        check.close()
    pg = postgres.connect(pg_url)
    try:
        assert pg.execute("SELECT id, x, y FROM robots").fetchall() == [("r1", 1.0, 2.0)]
    finally:
        pg.close()


def test_the_writer_connects_again_when_the_server_drops_it_and_loses_no_write(
    pg_url: str,
) -> None:
    """The writer's backend terminated on the server (as a restart or a failover would end
    it) while writes keep coming: the writer connects again, runs again the batch it was
    running, and every write submitted before and after is there; a bad job still only
    fails itself. (Before, the writer's thread died with the connection, and every later
    write was lost.)"""
    store = Store(pg_url)
    store.start()
    insert = "INSERT INTO robots (id, x, y, theta, created_at) VALUES (?, 0, 0, 0, 'now')"

    def count(c: Any) -> int:
        return int(c.execute("SELECT COUNT(*) FROM robots").fetchone()[0])

    try:
        for i in range(100):
            store.submit_sql(insert, (f"a{i}",))
        assert store.call_blocking(count) == 100
        pid = store.call_blocking(lambda c: c.execute("SELECT pg_backend_pid()").fetchone()[0])
        admin = postgres.connect(pg_url)
        try:
            admin.execute("SELECT pg_terminate_backend(?)", (pid,))
        finally:
            admin.close()
        for i in range(100):
            store.submit_sql(insert, (f"b{i}",))
        store.submit_sql(insert, ("a0",))  # a duplicate: that job alone fails
        # asked from a thread of its own: a writer that died with its connection never
        # answers, and the test must fail, not hang
        answers: list[int] = []
        asking = threading.Thread(target=lambda: answers.append(store.call_blocking(count)))
        asking.daemon = True
        asking.start()
        asking.join(timeout=120)
        assert answers == [200], "the writer did not answer after its connection was lost"
        assert store.reconnects == 1 and store.writer_alive
        again = store.call_blocking(lambda c: c.execute("SELECT pg_backend_pid()").fetchone()[0])
        assert again != pid
    finally:
        store.close()


def test_readyz_says_the_history_is_away_while_its_server_refuses_and_is_ready_once_back(
    tmp_path: Path, pg: Any, pg_url: str
) -> None:
    """The history's server drops the writer and refuses it for a while (connections to its
    database not allowed): /readyz answers 503, `store` false and a reason that says the
    writes wait in memory; once the server lets it in again the writer connects, the
    queued write is there and /readyz is ready again."""
    import time

    import psycopg

    from tests.service.inprocess import InProcessService

    svc = InProcessService(tmp_path, db_url=pg_url)
    name = pg_url.rsplit("/", 1)[1].split("?")[0]
    admin = psycopg.connect(pg.admin_url, autocommit=True)
    try:
        assert svc.http.get("/readyz").json()["status"] == "ready"
        store = svc.fleet.store
        pid = store.call_blocking(lambda c: c.execute("SELECT pg_backend_pid()").fetchone()[0])
        admin.execute(f"ALTER DATABASE {name} ALLOW_CONNECTIONS false")
        admin.execute("SELECT pg_terminate_backend(%s)", (pid,))
        insert = "INSERT INTO robots (id, x, y, theta, created_at) VALUES (?, 0, 0, 0, 'now')"
        store.submit_sql(insert, ("queued",))  # the writer finds its connection gone
        deadline = time.monotonic() + 60.0
        while store.away_since is None:
            assert time.monotonic() < deadline, "the writer never noticed the server away"
            time.sleep(0.05)
        r = svc.http.get("/readyz")
        body = r.json()
        assert r.status_code == 503 and body["status"] == "not_ready" and body["store"] is False
        assert any("PostgreSQL server has not answered" in why for why in body["reasons"])
        admin.execute(f"ALTER DATABASE {name} ALLOW_CONNECTIONS true")
        while store.away_since is not None:
            assert time.monotonic() < deadline, "the writer never connected again"
            time.sleep(0.05)
        assert svc.http.get("/readyz").json()["status"] == "ready"
        rows = store.call_blocking(
            lambda c: c.execute("SELECT id FROM robots WHERE id = 'queued'").fetchall()
        )
        assert [tuple(r) for r in rows] == [("queued",)] and store.reconnects == 1
    finally:
        admin.execute(f"ALTER DATABASE {name} ALLOW_CONNECTIONS true")
        admin.close()
        svc.close()


def test_reads_see_the_writes_submitted_before_them_and_a_bad_job_spares_the_batch(
    store_location: Path | str,
) -> None:
    store = Store(store_location)
    store.start()
    try:
        for i in range(300):
            store.submit_sql(
                "INSERT INTO robots (id, x, y, theta, created_at) VALUES (?, 0, 0, 0, 'now')",
                (f"r{i}",),
            )

        def bad(c: Any) -> None:
            c.execute("INSERT INTO robots (id, x, y, theta, created_at) VALUES ('b', 0, 0, 0, 'x')")
            c.execute("INSERT INTO nowhere VALUES (1)")

        with pytest.raises(Exception, match="nowhere"):
            store.call_blocking(bad)
        n = asyncio.run(
            store.call(lambda c: c.execute("SELECT COUNT(*) FROM robots").fetchone()[0])
        )
        assert n == 300  # the bad job's first insert rolled back with it, the rest kept
        assert store.batches < 300
    finally:
        store.close()


def test_a_run_copied_to_postgresql_answers_the_same_as_its_file(
    tmp_path: Path, pg_url: str
) -> None:
    """A run on SQLite (missions completed, one running when it stopped, one cancelled),
    copied by `ontime db copy`: a service on the copy answers GET /missions, each mission,
    its trace, the alerts and the lateness report as a service on the file does."""
    from tests.service.inprocess import InProcessService
    from tests.service.test_fleet import PAPER_WAYPOINTS

    path = tmp_path / "run.db"
    run = InProcessService(tmp_path, db_path=path)  # on SQLite under --db postgresql too
    try:
        run.http.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": 0}})
        body = {"robot_id": "r1", "waypoints": PAPER_WAYPOINTS}
        back = {"robot_id": "r1", "waypoints": [{**w, "duration_s": 90} for w in reversed(
            [{"x": 0, "y": 0, "theta": 0}, *PAPER_WAYPOINTS[:2]])]}  # fmt: skip
        for b in (body, back, body):
            assert run.http.post("/missions", json=b).status_code == 201, b
        cancelled = run.http.post("/missions", json=back)
        assert cancelled.status_code == 201
        run.advance(400.0)
        done = run.http.post(f"/missions/{cancelled.json()['id']}/cancel", json={})
        assert done.status_code == 200, done.text
        run.advance(10.0)
    finally:
        run.close()
    assert main(["db", "copy", "--from", str(path), "--to", pg_url]) == 0

    def answers(svc: InProcessService) -> dict[str, Any]:
        listed = svc.http.get("/missions", params={"limit": 100}).json()
        out: dict[str, Any] = {"missions": listed, "alerts": svc.http.get("/alerts").json()}
        out["lateness"] = svc.http.get("/history/lateness").json()
        for m in listed["missions"]:
            out[m["id"]] = svc.http.get(f"/missions/{m['id']}").json()
            out[m["id"] + "/trace"] = svc.http.get(f"/missions/{m['id']}/trace").json()
        return out

    got: list[dict[str, Any]] = []
    for where in ({"db_path": path}, {"db_url": pg_url}):
        svc = InProcessService(tmp_path, **where)
        try:
            got.append(answers(svc))
        finally:
            svc.close()
    lite, pg = got
    assert len(lite["missions"]["missions"]) == 4
    assert {m["status"] for m in lite["missions"]["missions"]} >= {"completed", "cancelled"}
    assert any(len(v["samples"]) > 10 for k, v in lite.items() if k.endswith("/trace"))
    assert pg == lite


def test_serve_keeps_its_history_on_postgresql_across_a_restart(pg_url: str) -> None:
    """`ontime serve --db postgresql://...` as a process: what it stored is there after a
    SIGTERM and a start on the same database (and no file is made for it)."""
    import subprocess

    import httpx

    from cli.benchmarks.service import stop_server, wait_up
    from tests.service.conftest import free_port
    from tests.service.test_serve import REPO, serve_command

    answers = []
    for _ in range(2):
        port = free_port()
        proc = subprocess.Popen(serve_command(port, pg_url), cwd=REPO)  # type: ignore[arg-type]
        base = f"http://127.0.0.1:{port}"
        try:
            wait_up(base, proc)
            if not answers:
                r = httpx.post(base + "/robots", json={"id": "r1", "pose": {"x": 3, "y": 4}})
                assert r.status_code == 201, r.text
            answers.append(httpx.get(base + "/robots").json())
        finally:
            stop_server(proc, 30)
        assert proc.returncode == 0
    assert answers[1] == answers[0] and [r["id"] for r in answers[0]] == ["r1"]
    assert not (REPO / "postgresql:").exists()


def test_serve_refuses_a_postgresql_that_does_not_answer_in_one_line() -> None:
    import subprocess

    from tests.service.conftest import free_port
    from tests.service.test_serve import REPO, serve_command

    url = f"postgresql://ontime:secret@127.0.0.1:{free_port()}/ontime"
    done = subprocess.run(
        serve_command(free_port(), url),  # type: ignore[arg-type]
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert lines[0].startswith("ontime serve: --db postgresql://ontime:***@127.0.0.1:")
    assert "cannot connect" in lines[0] and "secret" not in done.stderr


def test_a_statement_after_deferred_transaction_control_reads_its_own_result(
    pg_url: str,
) -> None:
    """BEGIN and RELEASE wait for the next statement and go with it in one round trip:
    that statement's rows and count are still its own."""
    conn = postgres.connect(pg_url)
    changes = conn.total_changes  # the migration's
    try:
        conn.execute("BEGIN")
        assert conn.execute("SELECT version FROM ontime_schema").fetchall() == [(SCHEMA_VERSION,)]
        conn.execute("SAVEPOINT job")
        conn.execute("INSERT INTO marks (name, unix) VALUES ('a', 1), ('b', 2)")
        conn.execute("RELEASE job")
        assert conn.execute("DELETE FROM marks").rowcount == 2
        conn.execute("COMMIT")
        assert conn.total_changes - changes == 4
    finally:
        conn.close()


def test_the_obstacle_model_learned_on_postgresql_is_read_back_at_a_restart(
    copied: tuple[Path, str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first start on the copied history learns every completed mission and stores
    the sums (bytea packs, the marks); the next start learns none, yet answers
    GET /history/obstacles and a forecast as that first start did, and as a start on the
    SQLite file does."""
    from tests.service.inprocess import InProcessService
    from tests.service.test_forecast import UPPER, add_robot
    from tests.service.test_learned import _answers, _count_lessons, _model

    path, url = copied
    got = []
    for where in ({"db_url": url}, {"db_path": path}):
        svc = InProcessService(tmp_path, **where)
        try:
            assert svc.fleet.zones.missions > 1000
            add_robot(svc, "h", *UPPER[0])
            got.append((_answers(svc), _model(svc.fleet.zones), svc.fleet.zones.missions))
        finally:
            svc.close()
    assert got[0] == got[1]
    lessons = _count_lessons(monkeypatch)
    again = InProcessService(tmp_path, db_url=url)
    try:
        answered = (_answers(again), _model(again.fleet.zones), again.fleet.zones.missions)
    finally:
        again.close()
    assert lessons == []  # read back, not learned again
    assert answered == got[0]
