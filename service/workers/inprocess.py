"""The worker backend in this process, on a clock the caller moves: the real `Worker` loop
and simulation without processes or pipes, so the fleet's logic is testable in milliseconds."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from service.clock import ManualClock
from service.workers.backend import (
    FleetSink,
    Placement,
    SimBackend,
    WorkerRestart,
    WorkerStatus,
)
from service.workers.commands import ShardCommands
from service.workers.process import Worker, WorkerConfig
from service.workers.protocol import (
    Command,
    Stop,
)

if TYPE_CHECKING:
    pass

LOOP_TURN_S = 0.05  # [s] world time a worker loop turn covers, as a real worker's does


@dataclass(eq=False)
class _Slot:
    index: int
    worker: Worker
    inbox: list[Command] = field(default_factory=list)
    restarts: int = 0
    earlier_steps: int = 0  # what the slot's earlier workers stepped
    earlier_late_steps: int = 0


class InProcessBackend(ShardCommands):
    """`WorkerBackend` with `n` workers in this process. Nothing moves until the caller
    calls `pump` (deliver commands and records) or `advance` (move the clock and step)."""

    def __init__(self, clock: ManualClock, sim: SimBackend, config: WorkerConfig, n: int = 1):
        self.clock = clock
        self._sim = sim
        self._config = config
        self._n = n
        self._sink: FleetSink | None = None
        self._slots: list[_Slot] = []
        self._placement = Placement(n)
        self._stopping = False

    def _new_worker(self, index: int) -> Worker:
        config = WorkerConfig(
            index=index,
            map_name=self._config.map_name,
            clock=self.clock,
            telemetry_hz=self._config.telemetry_hz,
            history_hz=self._config.history_hz,
            checkpoint_s=self._config.checkpoint_s,
            margin_thresholds=self._config.margin_thresholds,
            batch_min_robots=self._config.batch_min_robots,
        )
        return Worker(config, self._sim, self._sim.load_map(config.map_name))

    # --- WorkerBackend -------------------------------------------------------------

    def start(self, sink: FleetSink) -> None:
        self._sink = sink
        self._slots = [_Slot(i, self._new_worker(i)) for i in range(self._n)]

    def begin_stop(self) -> None:
        self._stopping = True

    def stop(self) -> None:
        self._stopping = True
        for slot in self._slots:
            slot.worker.handle(Stop())

    def status(self) -> list[WorkerStatus]:
        return [
            WorkerStatus(
                index=s.index,
                pid=None,
                alive=s.worker.running,
                restarts=s.restarts,
                robots=self._placement.robots_on(s.index),
                steps=s.worker.steps,
                late_steps=s.worker.late_steps,
                ready=s.worker.running,
                earlier_steps=s.earlier_steps,
                earlier_late_steps=s.earlier_late_steps,
            )
            for s in self._slots
        ]

    @property
    def _shards(self) -> int:
        return len(self._slots)

    def _send(self, index: int, cmd: Command) -> None:
        self._slots[index].inbox.append(cmd)

    # --- driven by the caller ------------------------------------------------------

    def pump(self) -> None:
        """One loop turn of every worker without moving the clock: commands in, records out
        (and what a command makes the fleet send next, until nothing is left)."""
        for _ in range(100):
            busy = False
            for slot in self._slots:
                inbox, slot.inbox = slot.inbox, []
                for cmd in inbox:
                    slot.worker.handle(cmd)
                busy = self._deliver(slot) or busy or bool(inbox)
            if not busy:
                return

    def advance(self, seconds: float) -> None:
        """Move the world clock by `seconds`, one worker loop turn at a time, stepping every
        robot whose periods have come and delivering the records after each turn."""
        left = seconds
        while left > 1e-12:
            dt = min(LOOP_TURN_S, left)
            self.clock.advance(dt)
            left -= dt
            self.pump()
            for slot in self._slots:
                slot.worker.step_due()
                slot.worker.prune_obstacles()
                self._deliver(slot)
            self.pump()

    def kill(self, index: int) -> None:
        """The worker in slot `index` dies: a fresh one takes the slot, and the fleet is
        told, as the process pool tells it after a kill -9."""
        if self._stopping:
            return
        slot = self._slots[index]
        slot.earlier_steps += slot.worker.steps
        slot.earlier_late_steps += slot.worker.late_steps
        slot.worker = self._new_worker(index)
        slot.inbox.clear()
        slot.restarts += 1
        if self._sink is not None:
            self._sink.on_worker_restarted(
                WorkerRestart(index, None, None, -9, self._placement.robots_on(index))
            )
        self.pump()

    def _deliver(self, slot: _Slot) -> bool:
        records = slot.worker.take_output()
        if records and self._sink is not None:
            self._sink.on_records(slot.index, records)
        return bool(records)
