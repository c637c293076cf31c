"""Fixtures: a real server (uvicorn on a free 127.0.0.1 port, in a thread), one database each."""

from __future__ import annotations

import json
import socket
import threading
import time
import weakref
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import httpx
import pytest
import uvicorn
from websockets.sync.client import ClientConnection, connect

from cli.serve import web_dashboard
from service.app import create_app
from service.settings import Settings
from service.workers.backend import SimBackend
from service.workers.sim import REAL_SIM


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@dataclass
class Server:
    base: str
    settings: Settings
    http: httpx.Client

    def ws(self, path: str, headers: dict[str, str] | None = None) -> ClientConnection:
        return connect(
            self.base.replace("http", "ws", 1) + path,
            additional_headers=headers or {},
            open_timeout=10,
        )


class ThreadedServer:
    """uvicorn in a thread, so the test and the app share nothing but sockets."""

    def __init__(self, settings: Settings, sim: SimBackend) -> None:
        self.settings = settings
        config = uvicorn.Config(
            create_app(
                settings, sim, dashboard_factory=web_dashboard() if settings.dashboard else None
            ),
            host="127.0.0.1",
            port=settings.port,
            log_level="warning",
            lifespan="on",
            timeout_graceful_shutdown=2,
            ws_ping_interval=None,  # no keepalive: a test's client that stops reading stays
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> ThreadedServer:
        self.thread.start()
        deadline = time.monotonic() + 30
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("The test server did not start.")
            time.sleep(0.01)
        return self

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(30)


def resolve_sim(sim: SimBackend | str) -> SimBackend:
    """A `SimBackend`, or the "module:attr" name of one."""
    if not isinstance(sim, str):
        return sim
    import importlib

    module_name, _, attr = sim.partition(":")
    backend: SimBackend = getattr(importlib.import_module(module_name), attr)
    return backend


@pytest.fixture(scope="session")
def pg() -> Iterator[Any]:
    """A PostgreSQL cluster for the session (skipped, with the reason, when there is no
    PostgreSQL binary or no psycopg)."""
    from tests.service.pg import pg_bindir, pg_cluster

    bindir = pg_bindir()
    if bindir is None:
        pytest.skip(
            "No PostgreSQL binary (initdb) found: install Debian's postgresql "
            "(make test does, as root) to run the tests on PostgreSQL."
        )
    pytest.importorskip("psycopg", reason="psycopg 3 is missing: pip install 'ontime[postgresql]'")
    with pg_cluster(bindir) as cluster:
        yield cluster


@pytest.fixture
def pg_url(pg: Any) -> str:
    """The URL of an empty PostgreSQL database of this test's own."""
    url: str = pg.new_database()
    return url


@pytest.fixture
def svc(tmp_path: Path) -> Iterator[Any]:
    """An in-process service (tests.service.inprocess) with one worker, on its own
    history; a test file that needs another set-up defines its own `svc`."""
    from tests.service.inprocess import InProcessService

    s = InProcessService(tmp_path)
    yield s
    s.close()


@pytest.fixture
def history_backend(request: pytest.FixtureRequest) -> dict[str, Any]:
    """The settings' overrides that put the history where `pytest --db` says: nothing for
    SQLite (the test's own file), `db_url` of a database of its own for PostgreSQL."""
    if request.config.getoption("--db") == "postgresql":
        return {"db_url": request.getfixturevalue("pg_url")}
    return {}


@pytest.fixture(autouse=True)
def _in_process_on_postgresql(
    request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Under `pytest --db postgresql`, every InProcessService keeps its history in a
    PostgreSQL database of its folder's own (tests.service.inprocess)."""
    if request.config.getoption("--db") != "postgresql":
        return
    from tests.service.inprocess import InProcessService

    cluster = request.getfixturevalue("pg")
    made: dict[Path, str] = {}

    def database(folder: Path) -> str:
        if folder not in made:
            made[folder] = cluster.new_database()
        return made[folder]

    monkeypatch.setattr(InProcessService, "databases", staticmethod(database))


@pytest.fixture(params=["sqlite", "postgresql"])
def store_location(request: pytest.FixtureRequest, tmp_path: Path) -> Path | str:
    """Where a store test keeps its history: each test runs on both."""
    if request.param == "postgresql":
        url: str = request.getfixturevalue("pg_url")
        return url
    return tmp_path / "h.db"


@pytest.fixture
def make_server(tmp_path: Path, history_backend: dict[str, Any]) -> Iterator[Callable[..., Server]]:
    started: list[tuple[ThreadedServer, httpx.Client]] = []

    def make(sim: SimBackend | str = REAL_SIM, **overrides: Any) -> Server:
        settings = Settings(
            db_path=tmp_path / "ontime.db",
            port=free_port(),
            dashboard=False,
            workers=2,
            **history_backend,
        )
        settings = replace(settings, **overrides)
        ts = ThreadedServer(settings, resolve_sim(sim)).__enter__()
        base = f"http://127.0.0.1:{settings.port}"
        client = httpx.Client(base_url=base, timeout=30)
        started.append((ts, client))
        return Server(base, settings, client)

    yield make
    for ts, client in reversed(started):
        client.close()
        ts.__exit__(None, None, None)


HISTORY_NOW = 1_800_000_000.0  # [s] Unix: the generated history ends here


@pytest.fixture(scope="session")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A few thousand missions of 6 robots over 1.5 days, some ending on bucket edges (an
    SQLite file: a test copies it before it writes)."""
    import math
    import sqlite3

    from cli.benchmarks.history_scale import build
    from service.alerts import ON_TIME_TOLERANCE_S

    path = tmp_path_factory.mktemp("rollups") / "h.db"
    build(path, robots=6, days=1.5, seed=3, now_unix=HISTORY_NOW, full_hours=0.25)
    conn = sqlite3.connect(path)
    ids = [r[0] for r in conn.execute("SELECT id FROM missions ORDER BY seq")]
    day = math.floor(HISTORY_NOW / 86400) * 86400.0
    with conn:
        for i, edge in enumerate((day, day - 3600.0, day - 300.0, day - 86400.0, day + 600.0)):
            conn.execute("UPDATE missions SET ended_unix = ? WHERE id = ?", (edge, ids[7 * i]))
            conn.execute(  # and one a float's last bit before the edge
                "UPDATE missions SET ended_unix = ? WHERE id = ?",
                (math.nextafter(edge, 0.0), ids[7 * i + 1]),
            )
        for mid in ids[100:130]:
            conn.execute("UPDATE missions SET status = 'cancelled' WHERE id = ?", (mid,))
        for mid in ids[130:140]:
            conn.execute("UPDATE missions SET status = 'failed', lateness_s = NULL WHERE id = ?",
                         (mid,))  # fmt: skip
        conn.execute("UPDATE missions SET ended_unix = NULL WHERE id = ?", (ids[200],))
        conn.execute(  # one exactly at the tolerance: on time
            "UPDATE missions SET lateness_s = ? WHERE id = ?", (ON_TIME_TOLERANCE_S, ids[210])
        )
    conn.close()
    return path


_unread: weakref.WeakKeyDictionary[ClientConnection, deque[str]] = weakref.WeakKeyDictionary()


def receive(ws: ClientConnection, timeout_s: float = 60) -> dict[str, Any]:
    """The next message: a frame carries one or more, one JSON object per line."""
    lines = _unread.setdefault(ws, deque())
    if not lines:
        lines.extend(str(ws.recv(timeout=timeout_s)).split("\n"))
    msg: dict[str, Any] = json.loads(lines.popleft())
    return msg


def wait_for(
    ws: ClientConnection, accept: Callable[[dict[str, Any]], bool], timeout_s: float = 120
) -> dict[str, Any]:
    """The first message that `accept` takes, or a failure after `timeout_s` (a bound, not
    a measurement: it only stops a broken test from hanging)."""
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError("The awaited message never came.")
        msg = receive(ws, left)
        if accept(msg):
            return msg


def mission_status(mission_id: str, status: str) -> Callable[[dict[str, Any]], bool]:
    def accept(msg: dict[str, Any]) -> bool:
        m = msg.get("mission") if msg["type"] == "mission" else None
        return bool(m and m["id"] == mission_id and m["status"] == status)

    return accept
