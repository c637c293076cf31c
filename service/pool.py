"""The worker pool: processes that run the robots, the pipes to them, restarts on death."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing as mp
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

from service.worker import WorkerConfig, worker_main

log = logging.getLogger(__name__)

OnBatch = Callable[[int, int, list[tuple[Any, ...]]], None]  # (index, generation, records)
OnDeath = Callable[[int, int, int | None], None]  # (index, generation, exit code)

_PRELOAD = ["service.worker", "sim.robot", "sim.world", "sim.planning", "numpy"]


@dataclass(eq=False)
class WorkerHandle:
    """The API side of one worker process (one generation of it)."""

    index: int
    generation: int
    process: Any
    cmd_conn: Connection
    out_conn: Connection
    commands: queue.SimpleQueue[Any]
    robots: set[str] = field(default_factory=set)
    steps: int = 0
    late_steps: int = 0
    alive: bool = True

    @property
    def pid(self) -> int | None:
        pid: int | None = self.process.pid
        return pid


class WorkerPool:
    """`n` worker processes. Never blocks the event loop: a sender thread per worker
    writes its commands, a reader thread per worker hands its records to the loop."""

    def __init__(
        self,
        n: int,
        make_config: Callable[[int], WorkerConfig],
        loop: asyncio.AbstractEventLoop,
        on_batch: OnBatch,
        on_death: OnDeath,
        sim_spec: str = "service.worker:default_sim",
    ) -> None:
        self.n = n
        self._make_config = make_config
        self._loop = loop
        self._on_batch = on_batch
        self._on_death = on_death
        self._sim_spec = sim_spec
        self._ctx = mp.get_context("forkserver")
        # Modules imported once in the fork server, so that a restart costs a fork, not
        # an interpreter start and a numpy import.
        preload = [m for m in _PRELOAD if _importable(m)]
        self._ctx.set_forkserver_preload(preload)
        self.workers: list[WorkerHandle] = []
        self.restarts = [0] * n
        self._stopping = False
        # Every worker holds the read end of this pipe and nothing ever comes down it: the
        # write end lives in this process alone (forkserver children do not inherit it), so
        # the workers read EOF the moment this process is gone, however it ended.
        self._lifeline_r, self._lifeline_w = self._ctx.Pipe(duplex=False)

    def begin_stop(self) -> None:
        """The service is stopping (a stop signal came): from now on a worker that dies was
        stopped, not crashed, and is never restarted. `stop` then ends the rest."""
        self._stopping = True

    def start(self) -> None:
        self.workers = [self._spawn(i, 0) for i in range(self.n)]

    def _spawn(self, index: int, generation: int) -> WorkerHandle:
        cmd_parent, cmd_child = self._ctx.Pipe(duplex=False)  # (reader, writer)
        out_parent, out_child = self._ctx.Pipe(duplex=False)
        process = self._ctx.Process(
            target=worker_main,
            args=(
                self._make_config(index),
                cmd_parent,
                out_child,
                self._sim_spec,
                self._lifeline_r,
            ),
            name=f"ontime-worker-{index}",
            daemon=True,
        )
        process.start()
        # Close our copies of the child's ends: the reader then sees EOF when it dies.
        cmd_parent.close()
        out_child.close()
        handle = WorkerHandle(
            index=index,
            generation=generation,
            process=process,
            cmd_conn=cmd_child,
            out_conn=out_parent,
            commands=queue.SimpleQueue(),
        )
        threading.Thread(
            target=self._send_loop, args=(handle,), name=f"ontime-send-{index}", daemon=True
        ).start()
        threading.Thread(
            target=self._read_loop, args=(handle,), name=f"ontime-read-{index}", daemon=True
        ).start()
        return handle

    def send(self, index: int, cmd: tuple[Any, ...]) -> None:
        self.workers[index].commands.put(cmd)

    def least_loaded(self) -> int:
        return min(range(self.n), key=lambda i: (len(self.workers[i].robots), i))

    def restart(self, index: int) -> WorkerHandle:
        """Start a new process in slot `index`; the caller then sends it its whole state.

        Commands queued for the dead process and not yet written are dropped.
        """
        if self._stopping:
            raise RuntimeError("The worker pool is stopping: no worker is restarted.")
        old = self.workers[index]
        old.alive = False
        self.restarts[index] += 1
        new = self._spawn(index, old.generation + 1)
        new.robots = set(old.robots)
        self.workers[index] = new
        return new

    def stop(self, timeout_s: float = 5.0) -> None:
        self.begin_stop()
        for w in self.workers:
            w.commands.put(("stop",))
            w.commands.put(None)
        for w in self.workers:
            w.process.join(timeout_s)
            if w.process.is_alive():
                w.process.kill()
                w.process.join(1.0)
            w.alive = False
            for conn in (w.cmd_conn, w.out_conn):
                with contextlib.suppress(OSError):
                    conn.close()
        for conn in (self._lifeline_w, self._lifeline_r):
            with contextlib.suppress(OSError):
                conn.close()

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
            self._call(self._on_batch, w.index, w.generation, batch)
        w.alive = False
        w.process.join(1.0)
        self._call(self._died, w, w.process.exitcode)
        w.commands.put(None)

    def _died(self, w: WorkerHandle, exitcode: int | None) -> None:
        # On the event loop, where a stop signal's handler has already run: a worker that
        # died of the signal that stops the service (a process group's SIGTERM) is not a
        # crash, and neither is one of an older generation.
        if self._stopping or self.workers[w.index] is not w:
            return
        self._on_death(w.index, w.generation, exitcode)

    def _call(self, fn: Callable[..., None], *args: Any) -> None:
        with contextlib.suppress(RuntimeError):  # a closed loop: we are shutting down
            self._loop.call_soon_threadsafe(fn, *args)


def _importable(module: str) -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False
