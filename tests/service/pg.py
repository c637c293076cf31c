"""A real PostgreSQL for the tests: Debian's server in a temporary cluster on a free
loopback port, run as the `postgres` user when the tests run as root (PostgreSQL refuses
root), trusting 127.0.0.1, stopped at the end; a fresh database per test."""

from __future__ import annotations

import glob
import itertools
import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from tests.service.conftest import free_port


def pg_bindir() -> Path | None:
    """The folder of Debian's PostgreSQL programs (initdb, pg_ctl), or None."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if found:
        return Path(found[-1]).parent
    initdb = shutil.which("initdb")
    return Path(initdb).resolve().parent if initdb else None


class PgCluster:
    """A running cluster: `new_database()` gives a URL of an empty database of its own."""

    def __init__(self, port: int) -> None:
        self.port = port
        self._names = itertools.count()

    @property
    def admin_url(self) -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}/postgres"

    def url(self, name: str) -> str:
        return f"postgresql://postgres@127.0.0.1:{self.port}/{name}"

    def new_database(self) -> str:
        import psycopg

        name = f"ontime_{os.getpid()}_{next(self._names)}"
        with psycopg.connect(self.admin_url, autocommit=True) as conn:
            conn.execute(f"CREATE DATABASE {name}")
        return self.url(name)


def _as_postgres(args: list[str]) -> list[str]:
    if os.geteuid() != 0:
        return args
    return ["runuser", "-u", "postgres", "--", *args]


@contextmanager
def pg_cluster(bindir: Path) -> Iterator[PgCluster]:
    """initdb in a temporary folder, the server on a free 127.0.0.1 port; stopped and
    removed after."""
    root = Path(tempfile.mkdtemp(prefix="ontime-pg-"))
    data, sockets = root / "data", root / "sockets"
    sockets.mkdir()
    if os.geteuid() == 0:
        shutil.chown(root, "postgres", "postgres")
        shutil.chown(sockets, "postgres", "postgres")
    port = free_port()
    run = {"check": True, "capture_output": True, "text": True}
    subprocess.run(
        _as_postgres(
            [str(bindir / "initdb"), "-D", str(data), "-A", "trust", "-U", "postgres",
             "-E", "UTF8", "--locale=C"]
        ),
        **run,  # type: ignore[call-overload]
    )  # fmt: skip
    options = (
        f"-c listen_addresses=127.0.0.1 -p {port} -k {sockets} -c fsync=off "
        "-c synchronous_commit=off -c full_page_writes=off"
    )
    ctl = str(bindir / "pg_ctl")
    log = root / "server.log"
    try:
        subprocess.run(
            _as_postgres([ctl, "-D", str(data), "-l", str(log), "-o", options, "-w", "start"]),
            **run,  # type: ignore[call-overload]
        )
        yield PgCluster(port)
    finally:
        subprocess.run(
            _as_postgres([ctl, "-D", str(data), "-m", "fast", "-w", "stop"]),
            capture_output=True,
        )
        shutil.rmtree(root, ignore_errors=True)
