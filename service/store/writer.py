"""The one writer of the history (SQLite or PostgreSQL): a thread that runs every job in
order, batched."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import queue
import sqlite3
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import Future
from pathlib import Path
from typing import Any, TypeVar

from service.store.db import Connection, Params, connect
from service.store.location import Location, is_postgres

T = TypeVar("T")
log = logging.getLogger(__name__)

Job = Callable[[Connection], object]  # its result is the caller's (`call`), or dropped
_STOP = object()
RECONNECT_FIRST_S = 0.2  # [s] the first wait before connecting again to a lost server
RECONNECT_MAX_S = 5.0  # [s] and the longest, the waits doubling in between


class Store:
    """Owns the one connection; every statement runs on its writer thread, in order.

    `submit` queues a write and returns at once; the writer drains what is queued and runs
    it in one transaction (batched inserts). `call` queues a job and awaits its result, so
    a read sees every write submitted before it.

    A PostgreSQL server that goes away (restarted, the backend terminated, the network
    broken) loses no write: the batch it was running is not committed, so the writer
    connects again (waits doubling from RECONNECT_FIRST_S to RECONNECT_MAX_S) and runs the
    whole batch again; what is submitted meanwhile waits in the queue, and a `call` waits
    for its answer.
    """

    def __init__(self, location: Location, max_batch: int = 2000) -> None:
        self.location = location
        self._max_batch = max_batch
        self._jobs: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._conn: Connection
        self._wal = not is_postgres(location)  # SQLite's file: its WAL is checkpointed
        if is_postgres(location):
            from service.store import postgres

            self._conn = postgres.connect(location)
            self._cursor_type: type = self._conn.cursor_type
        else:
            self._conn = connect(Path(location))
            self._cursor_type = sqlite3.Cursor
            # The writer never checkpoints the WAL itself (that fsyncs, and would stall the
            # commit a request waits on): a second connection does it in the background.
            self._conn.execute("PRAGMA wal_autocheckpoint = 0")
        self._thread = threading.Thread(target=self._run, name="ontime-store", daemon=True)
        self._stop_ckpt = threading.Event()
        self._ckpt_thread = threading.Thread(
            target=self._checkpoint_loop, name="ontime-wal-checkpoint", daemon=True
        )
        self._closed = False
        self.reconnects = 0  # connections made again after the server went away
        # [s] (time.monotonic) since the server went away, while the writer waits for it
        self.away_since: float | None = None
        self.batches = 0  # transactions committed
        self.rows_written = 0  # rows inserted, updated or deleted (the connection's count)

    @property
    def writer_alive(self) -> bool:
        """Whether the writer thread runs and takes jobs (False once closed or dead)."""
        return self._thread.is_alive() and not self._closed

    @property
    def queued(self) -> int:
        """Jobs waiting for the writer (approximate, as a queue's size is)."""
        return self._jobs.qsize()

    @property
    def path(self) -> Path:
        """The SQLite file (a PostgreSQL history has none)."""
        if not isinstance(self.location, Path):
            raise AttributeError("A PostgreSQL history has no file; see `location`.")
        return self.location

    def start(self) -> None:
        self._thread.start()
        if self._wal:
            self._ckpt_thread.start()

    def _checkpoint_loop(self, period_s: float = 2.0) -> None:
        conn = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        try:
            while not self._stop_ckpt.wait(period_s):
                try:
                    conn.execute("PRAGMA wal_checkpoint(PASSIVE)")
                except sqlite3.OperationalError:
                    log.warning("A WAL checkpoint failed; the next one will catch up.")
        finally:
            conn.close()

    def close(self) -> None:
        """Flush what is queued, then close the connection."""
        if self._closed:
            return
        self._closed = True
        self._stop_ckpt.set()
        if self._ckpt_thread.is_alive():
            self._ckpt_thread.join(timeout=30)
        self._jobs.put(_STOP)
        if self._thread.is_alive():
            self._thread.join(timeout=30)
        if self._wal:
            self._conn.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        self._conn.close()

    def submit(self, job: Job) -> None:
        if self._closed:
            return
        self._jobs.put((job, None))

    def submit_sql(self, sql: str, params: Params = ()) -> None:
        self.submit(lambda conn: conn.execute(sql, params))

    def submit_many(self, sql: str, rows: Sequence[Params]) -> None:
        self.submit(lambda conn: conn.executemany(sql, rows))

    def call_blocking(self, job: Callable[[Connection], T]) -> T:
        """Run `job` on the writer thread and wait for it (not from the event loop)."""
        fut: Future[T] = Future()
        self._jobs.put((job, fut))
        return fut.result()

    async def call(self, job: Callable[[Connection], T]) -> T:
        if self._closed:
            raise RuntimeError("The store is closed.")
        fut: Future[T] = Future()
        self._jobs.put((job, fut))
        return await asyncio.wrap_future(fut)

    def _run(self) -> None:
        stop = False
        while not stop:
            batch = [self._jobs.get()]
            while len(batch) < self._max_batch:
                try:
                    batch.append(self._jobs.get_nowait())
                except queue.Empty:
                    break
            while True:
                try:
                    stop, done = self._apply(batch)
                    break
                except Exception:
                    if not self._lost():
                        raise
                    if not self._reconnect():
                        return  # closed while the server was away: nothing more can be written
            for fut, result, error in done:
                if not fut.set_running_or_notify_cancel():
                    continue  # its caller was cancelled (at shutdown, say); the job ran
                if error is None:
                    fut.set_result(result)
                else:
                    fut.set_exception(error)

    def _apply(
        self, batch: list[Any]
    ) -> tuple[bool, list[tuple[Future[Any], Any, BaseException | None]]]:
        """Run `batch` in one transaction; whether it held the stop, and the answers due."""
        conn = self._conn
        stop = False
        done: list[tuple[Future[Any], Any, BaseException | None]] = []
        conn.execute("BEGIN")
        for item in batch:
            if item is _STOP:
                stop = True
                continue
            job, fut = item
            conn.execute("SAVEPOINT job")
            try:
                result = job(conn)
                if isinstance(result, self._cursor_type):
                    result = None
                conn.execute("RELEASE job")
                if fut is not None:
                    done.append((fut, result, None))
            except Exception as exc:  # one bad job must not lose the batch
                if self._lost():
                    raise  # not the job's fault: the whole batch again, on a new connection
                conn.execute("ROLLBACK TO job")
                conn.execute("RELEASE job")
                if fut is not None:
                    done.append((fut, None, exc))
                else:
                    log.exception("A queued database write failed and was skipped.")
        conn.execute("COMMIT")
        self.batches += 1
        self.rows_written = conn.total_changes
        return stop, done

    def _lost(self) -> bool:
        """Whether the connection is gone (a PostgreSQL server that went away)."""
        return bool(getattr(self._conn, "lost", False))

    def _reconnect(self) -> bool:
        """Connect again to the PostgreSQL server until it answers; False if the store was
        closed meanwhile and the server still does not answer."""
        from service.store import postgres

        log.warning("The history's PostgreSQL connection was lost; connecting again.")
        self.away_since = time.monotonic()
        wait = RECONNECT_FIRST_S
        with contextlib.suppress(Exception):
            self._conn.close()
        while True:
            try:
                conn = postgres.connect(str(self.location))
            except Exception as exc:
                if self._closed:
                    log.error(
                        "The history's PostgreSQL server is still away at shutdown: %d "
                        "queued writes are lost (%s).",
                        self._jobs.qsize(),
                        exc,
                    )
                    return False
                time.sleep(wait)
                wait = min(2 * wait, RECONNECT_MAX_S)
                continue
            conn.total_changes = self._conn.total_changes
            self._conn = conn
            self.reconnects += 1
            self.away_since = None
            log.warning("The history's PostgreSQL connection is back; the batch runs again.")
            return True
