"""The loop around a `service.workers.process.Worker` (commands in, robots stepped, records
out in batches), and the worker process that runs it over two pipes and ends with the API."""

from __future__ import annotations

import gc
import os
import threading
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Protocol

from service.workers.backend import SimBackend
from service.workers.process import Worker, WorkerConfig
from service.workers.protocol import (
    CheckpointRec,
    Command,
    Record,
    RobotStateRec,
    StatsRec,
    TelemetryRec,
)

STATS_EVERY_S = 1.0  # [s] wall
# [s] wall: telemetry and checkpoints of a few loop turns go in one pipe message, so that
# the API process wakes 40 times a second per worker, not once per control period (each
# write wakes it, and the writer may lose its core to it); any other record (an event, a
# start) goes at once, with what waited before it
OUTPUT_EVERY_S = 0.025

_ROUTINE = (TelemetryRec, CheckpointRec, RobotStateRec, StatsRec)
FREEZE_GROWTH = 1.25  # the heap is frozen again once the robots grew by a quarter


class HeapFreeze:
    """A worker's long-lived objects (its robots, their missions as they stood) kept out of
    the cyclic garbage collector's full passes: collected once, then `gc.freeze`d, when
    the robots first came and again each time they grew by `FREEZE_GROWTH`.

    A full pass walks every object of the process: at 1000 robots some 175,000, about
    0.1 s, and 3-4 passes per 100,000 robot-periods (a second of 1000 robots), since a
    worker's periods leave many objects that outlive a young pass (the workers bench's
    fleet, counted by `gc.get_stats`). A worker's periods make no reference cycles (a
    collection after 400,000 robot-periods of that fleet found none), so what is frozen
    is freed by its reference count as before when it is dropped; only a cycle among
    frozen objects would outlive its last use.
    """

    def __init__(self, growth: float = FREEZE_GROWTH) -> None:
        self.growth = growth
        self.robots = 0  # robots at the last freeze

    def update(self, robots: int) -> bool:
        """Freeze the heap if `robots` (the worker's count now) calls for it; whether it
        did."""
        if robots <= self.robots * self.growth:
            return False
        gc.collect()
        gc.freeze()
        self.robots = robots
        return True

    def thaw(self) -> None:
        """Everything frozen back in the collector's care (a process that goes on to other
        work: a bench, a test)."""
        gc.unfreeze()
        self.robots = 0


def routine(records: list[Record]) -> bool:
    """Whether every record may wait for the next regular send (telemetry, checkpoints)."""
    return all(isinstance(rec, _ROUTINE) for rec in records)


def exit_when_orphaned(lifeline: Connection) -> threading.Thread:
    """Watch `lifeline`, a pipe whose only write end the API process holds, and end this
    process the moment it reads EOF: the API is gone, however it ended (kill -9 included).

    A thread, so that a worker in the middle of a long turn (hundreds of robots catching
    up) or stuck in a step still notices at once; nothing is left to flush, since the
    records' only reader went with the API.
    """

    def watch() -> None:
        try:
            while True:
                lifeline.recv_bytes()  # nothing is ever sent: this returns only at EOF
        except (EOFError, OSError):
            os._exit(0)

    thread = threading.Thread(target=watch, name="ontime-lifeline", daemon=True)
    thread.start()
    return thread


class Inbox(Protocol):
    """Where a worker's commands come from: a pipe's read end, or an actor's queue."""

    def poll(self, timeout: float | None = 0.0) -> bool:
        """Whether a command waits, after waiting up to `timeout` [s] wall for one."""
        ...

    def recv(self) -> Command:
        """The next command (one waits: `poll` said so)."""
        ...


def run_worker(worker: Worker, inbox: Inbox, send: Callable[[list[Record]], None]) -> None:
    """The worker's loop until it is told to stop: commands handled as they come, its
    robots stepped as their periods come, its records handed to `send` in batches (at most
    every `OUTPUT_EVERY_S`, at once for one that is not routine), its stats every
    `STATS_EVERY_S`. A `send` that raises ends it (the API is gone)."""
    heap = HeapFreeze()
    clock = worker.config.clock
    last_send = time.monotonic()
    last_stats = last_send - STATS_EVERY_S  # the first stats go at once: the API hears it is up
    send_blocked_s = 0.0  # [s] wall in `send`: the API not reading fast enough
    while worker.running:
        while inbox.poll(0):
            worker.handle(inbox.recv())
        if not worker.running:
            break
        heap.update(len(worker.robots))
        due = worker.step_due()
        now_mono = time.monotonic()
        if now_mono >= worker.next_prune_wall:
            worker.prune_obstacles()
            worker.next_prune_wall = now_mono + 1.0
        if now_mono - last_stats >= STATS_EVERY_S:
            worker.out.append(worker.stats(send_blocked_s))
            last_stats = now_mono
        if worker.out and (now_mono - last_send >= OUTPUT_EVERY_S or not routine(worker.out)):
            send(worker.take_output())
            last_send = time.monotonic()
            send_blocked_s += last_send - now_mono
        wait = 0.05 if due is None else (due - clock.now()) / clock.speed
        if wait > 0:
            inbox.poll(min(wait, 0.05))
    if worker.out:
        send(worker.take_output())  # told to stop: what is left goes too


def worker_main(
    config: WorkerConfig,
    cmd_conn: Connection,
    out_conn: Connection,
    sim: SimBackend,
    lifeline: Connection | None = None,
) -> None:
    """The worker process's entry point: loop until told to stop or the API goes away."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the API process's to handle
    if lifeline is not None:
        exit_when_orphaned(lifeline)
    worker = Worker(config, sim, sim.load_map(config.map_name))
    try:
        run_worker(worker, cmd_conn, out_conn.send)
    except (EOFError, BrokenPipeError, ConnectionResetError):
        pass  # the API process is gone: nothing left to do
    finally:
        out_conn.close()
        cmd_conn.close()
