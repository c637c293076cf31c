"""What the process pool and the Ray backend share: `n` worker slots, each run by one host
at a time (a process, an actor), the commands routed to a robot's slot through a queue per
host, the records handed to the fleet, and a dead host replaced and reported."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import queue
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Generic, TypeVar

from service.workers.backend import (
    FleetSink,
    Placement,
    WorkerRestart,
    WorkerStatus,
)
from service.workers.commands import ShardCommands
from service.workers.protocol import (
    Command,
    Record,
    StatsRec,
)

if TYPE_CHECKING:
    pass

log = logging.getLogger(__name__)


@dataclass(eq=False)
class ShardHandle:
    """The API side of one host of a slot (one generation of it). `commands` is drained by
    the host's sender; None ends the sender."""

    index: int
    generation: int
    commands: queue.SimpleQueue[Command | None] = field(default_factory=queue.SimpleQueue)
    stats: StatsRec = field(default_factory=lambda: StatsRec(0, 0))
    alive: bool = True
    heard: bool = False  # a batch came from this host: it is up and running its loop

    @property
    def pid(self) -> int | None:
        """The host's process id, where it has one on this machine's scale (None: unknown)."""
        return None


H = TypeVar("H", bound=ShardHandle)


class ShardedBackend(ShardCommands, Generic[H]):
    """`WorkerBackend` over `n` slots whose hosts a subclass starts (`_spawn`) and stops.
    Never blocks the event loop: the hosts' threads call `_call` to reach it."""

    kind = "worker"  # how the log names a host

    def __init__(self, n: int, loop: asyncio.AbstractEventLoop) -> None:
        self.n = n
        self._loop = loop
        self._sink: FleetSink | None = None
        self._workers: list[H] = []
        self._placement = Placement(n)
        self._restarts = [0] * n
        self._earlier = [StatsRec(0, 0) for _ in range(n)]  # the dead hosts' last stats
        self._stopping = False

    def _spawn(self, index: int, generation: int) -> H:
        """Start a host for slot `index` and the threads that feed it and read it."""
        raise NotImplementedError

    # --- WorkerBackend -------------------------------------------------------------

    def start(self, sink: FleetSink) -> None:
        self._sink = sink
        self._workers = [self._spawn(i, 0) for i in range(self.n)]

    def status(self) -> list[WorkerStatus]:
        return [
            WorkerStatus(
                index=w.index,
                pid=w.pid,
                alive=w.alive,
                restarts=self._restarts[w.index],
                robots=self._placement.robots_on(w.index),
                steps=w.stats.steps,
                late_steps=w.stats.late_steps,
                send_blocked_s=w.stats.send_blocked_s,
                ready=w.alive and w.heard,
                earlier_steps=self._earlier[w.index].steps,
                earlier_late_steps=self._earlier[w.index].late_steps,
            )
            for w in self._workers
        ]

    def begin_stop(self) -> None:
        """The service is stopping (a stop signal came): from now on a host that dies was
        stopped, not crashed, and is never replaced. `stop` then ends the rest."""
        self._stopping = True

    # --- routing -------------------------------------------------------------------

    @property
    def _shards(self) -> int:
        return len(self._workers)

    def _send(self, index: int, cmd: Command) -> None:
        self._workers[index].commands.put(cmd)

    def _restart(self, index: int) -> H:
        """Start a new host in slot `index`; commands queued for the dead one and not yet
        sent are dropped (the fleet sends the new one the whole state)."""
        if self._stopping:
            raise RuntimeError(f"The backend is stopping: no {self.kind} is restarted.")
        old = self._workers[index]
        old.alive = False
        old.commands.put(None)
        self._restarts[index] += 1
        before = self._earlier[index]
        self._earlier[index] = StatsRec(
            before.steps + old.stats.steps, before.late_steps + old.stats.late_steps
        )
        new = self._spawn(index, old.generation + 1)
        self._workers[index] = new
        return new

    # --- on the event loop ---------------------------------------------------------

    def _on_batch(self, w: H, batch: list[Record]) -> None:
        if self._workers[w.index] is not w:
            return  # from a host that has since been replaced
        w.heard = True
        records = []
        for rec in batch:
            if isinstance(rec, StatsRec):
                w.stats = rec
            else:
                records.append(rec)
        if records and self._sink is not None:
            self._sink.on_records(w.index, records)

    def _on_death(self, w: H, exitcode: int | None) -> None:
        # On the event loop, where a stop signal's handler has already run: a host that
        # died of the signal that stops the service (a process group's SIGTERM) is not a
        # crash, and neither is one of an older generation.
        if self._stopping or self._workers[w.index] is not w:
            return
        new = self._restart(w.index)
        log.warning(
            "%s %d (pid %s) died with exit code %s; restarted as pid %s.",
            self.kind.capitalize(),
            w.index,
            w.pid,
            exitcode,
            new.pid,
            extra={"worker": w.index, "robots": list(self._placement.robots_on(w.index))},
        )
        if self._sink is not None:
            self._sink.on_worker_restarted(
                WorkerRestart(w.index, w.pid, new.pid, exitcode, self._placement.robots_on(w.index))
            )

    def _call(self, fn: Callable[..., None], *args: object) -> None:
        with contextlib.suppress(RuntimeError):  # a closed loop: we are shutting down
            self._loop.call_soon_threadsafe(fn, *args)
