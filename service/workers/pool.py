"""The worker pool: processes that run the robots, the pipes to them, restarts on death."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing as mp
import queue
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import TYPE_CHECKING

from service.workers.backend import (
    FleetSink,
    Placement,
    SimBackend,
    WorkerRestart,
    WorkerStatus,
    worlds_for,
)
from service.workers.loop import worker_main
from service.workers.process import WorkerConfig
from service.workers.protocol import (
    AddRobot,
    CancelMission,
    Checkpoint,
    Command,
    ObstaclesChanged,
    Record,
    RemoveRobot,
    ResetRobot,
    RestoreRobot,
    StartMission,
    StatsRec,
    Stop,
    TrafficOrder,
)

if TYPE_CHECKING:
    from sim.planning import MissionPlan
    from sim.shared import RobotState
    from sim.types import MissionSpec, Pose

log = logging.getLogger(__name__)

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
class WorkerHandle:
    """The API side of one worker process (one generation of it)."""

    index: int
    generation: int
    process: BaseProcess
    cmd_conn: Connection
    out_conn: Connection
    commands: queue.SimpleQueue[Command | None]
    stats: StatsRec = field(default_factory=lambda: StatsRec(0, 0))
    alive: bool = True
    heard: bool = False  # a batch came from this process: it is up and running its loop
    reader: threading.Thread | None = None  # hands its records to the loop

    @property
    def pid(self) -> int | None:
        return self.process.pid


class WorkerPool:
    """`n` worker processes. Never blocks the event loop: a sender thread per worker
    writes its commands, a reader thread per worker hands its records to the loop."""

    def __init__(
        self,
        n: int,
        make_config: Callable[[int], WorkerConfig],
        loop: asyncio.AbstractEventLoop,
        sim: SimBackend,
    ) -> None:
        self.n = n
        self._make_config = make_config
        self._loop = loop
        self._sim = sim
        self._sink: FleetSink | None = None
        self._ctx = mp.get_context("forkserver")
        # Modules imported once in the fork server, so that a restart costs a fork, not
        # an interpreter start and a numpy import.
        preload = [m for m in PRELOAD if _importable(m)]
        self._ctx.set_forkserver_preload(preload)
        self._workers: list[WorkerHandle] = []
        self._placement = Placement(n)
        self._restarts = [0] * n
        self._earlier = [StatsRec(0, 0) for _ in range(n)]  # the dead processes' last stats
        self._stopping = False
        # Every worker holds the read end of this pipe and nothing ever comes down it: the
        # write end lives in this process alone (forkserver children do not inherit it), so
        # the workers read EOF the moment this process is gone, however it ended.
        self._lifeline_r, self._lifeline_w = self._ctx.Pipe(duplex=False)

    # --- WorkerBackend -------------------------------------------------------------

    def start(self, sink: FleetSink) -> None:
        self._sink = sink
        self._workers = [self._spawn(i, 0) for i in range(self.n)]

    def add_robot(self, robot_id: str, pose: Pose) -> int:
        index = self._placement.place(robot_id)
        self._send(index, AddRobot(robot_id, pose))
        return index

    def restore_robot(self, robot_id: str, checkpoint: Checkpoint, mission_id: str | None) -> None:
        self._to_robot(robot_id, RestoreRobot(robot_id, checkpoint, mission_id))

    def reset_robot(self, robot_id: str, pose: Pose) -> None:
        self._to_robot(robot_id, ResetRobot(robot_id, pose))

    def remove_robot(self, robot_id: str) -> None:
        index = self._placement.remove(robot_id)
        if index is not None:
            self._send(index, RemoveRobot(robot_id))

    def start_mission(
        self,
        robot_id: str,
        mission_id: str,
        spec: MissionSpec,
        plan: MissionPlan,
        deadline_world_s: float,
        at_world_s: float,
    ) -> None:
        self._to_robot(
            robot_id,
            StartMission(robot_id, mission_id, spec, plan, deadline_world_s, at_world_s),
        )

    def cancel_mission(self, robot_id: str, mission_id: str | None) -> None:
        self._to_robot(robot_id, CancelMission(robot_id, mission_id))

    def change_obstacles(self, change: ObstaclesChanged) -> None:
        for w in self._workers:
            self._send(w.index, change)

    def share_world(
        self, states: tuple[RobotState, ...], orders: Mapping[str, TrafficOrder]
    ) -> None:
        worlds = worlds_for(self._placement, len(self._workers), states, orders)
        for w in self._workers:
            self._send(w.index, worlds[w.index])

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
        """The service is stopping (a stop signal came): from now on a worker that dies was
        stopped, not crashed, and is never restarted. `stop` then ends the rest."""
        self._stopping = True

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

    def _send(self, index: int, cmd: Command) -> None:
        self._workers[index].commands.put(cmd)

    def _to_robot(self, robot_id: str, cmd: Command) -> None:
        index = self._placement.worker_of(robot_id)
        if index is not None:
            self._send(index, cmd)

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
        handle.reader = threading.Thread(
            target=self._read_loop, args=(handle,), name=f"ontime-read-{index}", daemon=True
        )
        handle.reader.start()
        return handle

    def _restart(self, index: int) -> WorkerHandle:
        """Start a new process in slot `index`; commands queued for the dead one and not
        yet written are dropped (the fleet sends the new one the whole state)."""
        if self._stopping:
            raise RuntimeError("The worker pool is stopping: no worker is restarted.")
        old = self._workers[index]
        old.alive = False
        self._restarts[index] += 1
        before = self._earlier[index]
        self._earlier[index] = StatsRec(
            before.steps + old.stats.steps, before.late_steps + old.stats.late_steps
        )
        new = self._spawn(index, old.generation + 1)
        self._workers[index] = new
        return new

    # --- on the event loop ---------------------------------------------------------

    def _on_batch(self, w: WorkerHandle, batch: list[Record]) -> None:
        if self._workers[w.index] is not w:
            return  # from a process that has since been replaced
        w.heard = True
        records = []
        for rec in batch:
            if isinstance(rec, StatsRec):
                w.stats = rec
            else:
                records.append(rec)
        if records and self._sink is not None:
            self._sink.on_records(w.index, records)

    def _on_death(self, w: WorkerHandle, exitcode: int | None) -> None:
        # On the event loop, where a stop signal's handler has already run: a worker that
        # died of the signal that stops the service (a process group's SIGTERM) is not a
        # crash, and neither is one of an older generation.
        if self._stopping or self._workers[w.index] is not w:
            return
        new = self._restart(w.index)
        log.warning(
            "Worker %d (pid %s) died with exit code %s; restarted as pid %s.",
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

    def _call(self, fn: Callable[..., None], *args: object) -> None:
        with contextlib.suppress(RuntimeError):  # a closed loop: we are shutting down
            self._loop.call_soon_threadsafe(fn, *args)


def _importable(module: str) -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False
