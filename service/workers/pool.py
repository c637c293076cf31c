"""The worker pool: processes that run the robots, the pipes to them, restarts on death."""

from __future__ import annotations

import asyncio
import contextlib
import multiprocessing as mp
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess

from service.workers.backend import SimBackend
from service.workers.loop import worker_main
from service.workers.process import WorkerConfig
from service.workers.protocol import Stop
from service.workers.shards import ShardedBackend, ShardHandle

PRELOAD = [
    "service.workers.loop",
    "sim.batch_warm",  # the batch kernels compiled before the workers fork
    "sim.robot",
    "sim.fabmap",
    "sim.lasers",
    "sim.planning",
    "sim.forecast",  # the forecast pool's processes come from the same fork server
    "service.fleet.forecasts",
    "numpy",
]


READER_JOIN_S = 2.0  # [s] a stop waits this long for a reader to see the pipe's end


@dataclass(eq=False)
class WorkerHandle(ShardHandle):
    """The API side of one worker process (one generation of it)."""

    process: BaseProcess = field(kw_only=True)
    cmd_conn: Connection = field(kw_only=True)
    out_conn: Connection = field(kw_only=True)
    reader: threading.Thread | None = None  # hands its records to the loop

    @property
    def pid(self) -> int | None:
        return self.process.pid


class WorkerPool(ShardedBackend[WorkerHandle]):
    """`n` worker processes. Never blocks the event loop: a sender thread per worker
    writes its commands, a reader thread per worker hands its records to the loop."""

    def __init__(
        self,
        n: int,
        make_config: Callable[[int], WorkerConfig],
        loop: asyncio.AbstractEventLoop,
        sim: SimBackend,
    ) -> None:
        super().__init__(n, loop)
        self._make_config = make_config
        self._sim = sim
        self._ctx = mp.get_context("forkserver")
        # Modules imported once in the fork server, so that a restart costs a fork, not
        # an interpreter start and a numpy import.
        preload = [m for m in PRELOAD if _importable(m)]
        self._ctx.set_forkserver_preload(preload)
        # Every worker holds the read end of this pipe and nothing ever comes down it: the
        # write end lives in this process alone (forkserver children do not inherit it), so
        # the workers read EOF the moment this process is gone, however it ended.
        self._lifeline_r, self._lifeline_w = self._ctx.Pipe(duplex=False)

    def stop(self, timeout_s: float = 5.0) -> None:
        self.begin_stop()
        for w in self._workers:
            w.commands.put(Stop())
            w.commands.put(None)
        for w in self._workers:
            w.process.join(timeout_s)
            if w.process.is_alive():
                w.process.kill()
                w.process.join(1.0)
            w.alive = False
            # the process is gone, so its reader sees the end of the pipe: let it finish
            # before the pipe is closed under it
            if w.reader is not None:
                w.reader.join(READER_JOIN_S)
            for conn in (w.cmd_conn, w.out_conn):
                with contextlib.suppress(OSError):
                    conn.close()
        for conn in (self._lifeline_w, self._lifeline_r):
            with contextlib.suppress(OSError):
                conn.close()

    # --- processes -----------------------------------------------------------------

    def _spawn(self, index: int, generation: int) -> WorkerHandle:
        cmd_parent, cmd_child = self._ctx.Pipe(duplex=False)  # (reader, writer)
        out_parent, out_child = self._ctx.Pipe(duplex=False)
        process = self._ctx.Process(
            target=worker_main,
            args=(self._make_config(index), cmd_parent, out_child, self._sim, self._lifeline_r),
            name=f"ontime-worker-{index}",
            daemon=True,
        )
        process.start()
        # Close our copies of the child's ends: the reader then sees EOF when it dies.
        cmd_parent.close()
        out_child.close()
        handle = WorkerHandle(
            index, generation, process=process, cmd_conn=cmd_child, out_conn=out_parent
        )
        threading.Thread(
            target=self._send_loop, args=(handle,), name=f"ontime-send-{index}", daemon=True
        ).start()
        handle.reader = threading.Thread(
            target=self._read_loop, args=(handle,), name=f"ontime-read-{index}", daemon=True
        )
        handle.reader.start()
        return handle

    # --- threads -------------------------------------------------------------------

    def _send_loop(self, w: WorkerHandle) -> None:
        # When the process dies, what is left here is dropped: the restart sends the
        # successor the whole state (robots, obstacles, pending starts and cancels).
        while True:
            cmd = w.commands.get()
            if cmd is None:
                return
            try:
                w.cmd_conn.send(cmd)
            except (OSError, ValueError):
                return

    def _read_loop(self, w: WorkerHandle) -> None:
        while True:
            try:
                batch = w.out_conn.recv()
            except (EOFError, OSError):
                break
            except TypeError:
                if w.out_conn.closed:  # closed under it, by a stop that could not wait
                    break
                raise
            self._call(self._on_batch, w, batch)
        w.alive = False
        w.process.join(1.0)
        self._call(self._on_death, w, w.process.exitcode)
        w.commands.put(None)


def _importable(module: str) -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False
