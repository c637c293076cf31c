"""The Ray backend: each worker shard a Ray actor (`ShardActor`) that runs the same `Worker`
and loop as a worker process, on a local Ray instance or the nodes of a cluster.

Commands cross as the pipes carry them, the protocol's msgspec structs pickled, a batch
per call: one sender thread per shard pushes the commands queued since its last push,
numbered, without waiting for the last one (a call costs a round trip of a millisecond
or more); the actor queues them in their order. One reader thread per
shard polls the actor's records back (the poll waits in the actor until a batch is out,
`POLL_WAIT_S` at most). A poll that finds the actor dead (its process killed, its node
gone) is the shard's death: a new actor takes the slot, wherever Ray finds room, and the
fleet restores its robots from their checkpoints on it (`worker_failed`), as the pool does.
"""

from __future__ import annotations

import asyncio
import collections
import logging
import os
import queue
import signal
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from service.workers.backend import FleetSink, SimBackend
from service.workers.loop import run_worker
from service.workers.process import Worker, WorkerConfig
from service.workers.protocol import Command, Record, Stop
from service.workers.shards import ShardedBackend, ShardHandle

if TYPE_CHECKING:
    from ray import ObjectRef
    from ray.actor import ActorHandle

log = logging.getLogger(__name__)

POLL_WAIT_S = 0.05  # [s] wall a poll waits in the actor for records (the loop sends at 40 Hz)
SILENT_S = 10.0  # [s] wall a poll may take before its shard counts as not ready
RETRY_S = 0.2  # [s] wall between polls of an actor Ray cannot reach for now
IN_FLIGHT = 16  # pushes to an actor unanswered at most: a sender waits beyond
STOP_WAIT_S = 5.0  # [s] wall a stop waits for an actor's loop to flush its last records
LOCAL_OBJECT_STORE_B = 200 * 1024**2  # [B] a local instance's object store (records are small)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)  # the service's own to handle
CONNECT_TIMEOUT_S = 5.0  # [s] wall to reach a cluster's address before ray.init is tried


class RayUnavailable(RuntimeError):
    """Ray is not installed, or the cluster at the address given does not answer."""


def check_ray(address: str | None, timeout_s: float = CONNECT_TIMEOUT_S) -> None:
    """Raise `RayUnavailable`, with what to do, unless Ray imports and a TCP connection to
    `address` (host:port, a cluster's GCS; None: a local instance is started) succeeds."""
    try:
        import ray  # noqa: F401
    except ImportError:
        raise RayUnavailable(
            "--workers-on ray needs Ray: install ontime with its extra, pip install 'ontime[ray]'."
        ) from None
    if address is None:
        return
    host, port = split_address(address)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        raise RayUnavailable(
            f"--ray-address {address}: no Ray cluster answers there ({exc.strerror or exc}). "
            "Start one with 'ray start --head --port PORT' and give its address, or leave "
            "--ray-address out to start a local instance."
        ) from None


def split_address(address: str) -> tuple[str, int]:
    """A cluster address `host:port` as its host and port; ValueError naming what is wrong."""
    host, sep, port_s = address.strip().rpartition(":")
    host = host.strip("[]")
    if "://" in address or not sep or not host or not port_s.isdigit():
        raise ValueError(
            f"--ray-address {address!r} must be a Ray cluster's host:port, as "
            "127.0.0.1:6379 (the address 'ray start --head' prints; ray:// is not supported)."
        )
    port = int(port_s)
    if not 1 <= port <= 65535:
        raise ValueError(f"--ray-address {address!r}: the port must be from 1 to 65535.")
    return host, port


# --- in the actor ----------------------------------------------------------------------


class _Inbox:
    """An actor's commands as `push` queued them, read by the loop (`loop.Inbox`). The
    pushes of one sender may run out of order on the actor's threads: each carries its
    sequence number, and one that comes early waits here for those before it."""

    def __init__(self) -> None:
        self._queue: collections.deque[Command] = collections.deque()
        self._early: dict[int, list[Command]] = {}
        self._next = 0  # the sequence number of the next push to queue
        self._ready = threading.Condition()

    def put(self, seq: int, commands: list[Command]) -> None:
        with self._ready:
            self._early[seq] = commands
            while self._next in self._early:
                self._queue.extend(self._early.pop(self._next))
                self._next += 1
            self._ready.notify_all()

    def poll(self, timeout: float | None = 0.0) -> bool:
        with self._ready:
            if not self._queue and (timeout is None or timeout > 0):
                self._ready.wait(timeout)
            return bool(self._queue)

    def recv(self) -> Command:
        with self._ready:
            return self._queue.popleft()


class _Outbox:
    """The batches the loop sent, until a poll takes them."""

    def __init__(self) -> None:
        self._records: list[Record] = []
        self._ready = threading.Condition()
        self.closed = False  # the loop has ended: nothing more comes

    def send(self, records: list[Record]) -> None:
        with self._ready:
            self._records.extend(records)
            self._ready.notify_all()

    def close(self) -> None:
        with self._ready:
            self.closed = True
            self._ready.notify_all()

    def take(self, wait_s: float) -> list[Record]:
        with self._ready:
            if not self._records and not self.closed:
                self._ready.wait(wait_s)
            out, self._records = self._records, []
            return out


class ShardActor:
    """One worker shard in a Ray actor: its `Worker` and loop in a thread of their own,
    fed by `push`, emptied by `poll`. A loop that fails ends the actor's process, as it
    would end a worker process: the backend sees the actor die and replaces it."""

    def __init__(self, config: WorkerConfig, sim: SimBackend) -> None:
        self._inbox = _Inbox()
        self._outbox = _Outbox()
        self._worker = Worker(config, sim, sim.load_map(config.map_name))
        self._loop = threading.Thread(target=self._run, name="ontime-shard", daemon=True)
        self._loop.start()

    def _run(self) -> None:
        try:
            run_worker(self._worker, self._inbox, self._outbox.send)
        except BaseException:
            log.exception("Worker shard %d failed.", self._worker.config.index)
            os._exit(1)
        self._outbox.close()

    def where(self) -> tuple[int, str]:
        """This actor's process id and its Ray node's id (hex)."""
        import ray

        return os.getpid(), ray.get_runtime_context().get_node_id()

    def push(self, seq: int, commands: list[Command]) -> None:
        """Queue `commands` for the loop, after every push numbered below `seq`."""
        self._inbox.put(seq, commands)

    def poll(self, wait_s: float) -> list[Record]:
        """The records sent since the last poll, after waiting up to `wait_s` [s] for one."""
        return self._outbox.take(wait_s)

    def finish(self, timeout_s: float) -> bool:
        """Wait up to `timeout_s` [s] for the loop to end (told to stop); whether it did."""
        self._loop.join(timeout_s)
        return not self._loop.is_alive()


# --- in the API process ----------------------------------------------------------------


@dataclass(eq=False)
class ActorShard(ShardHandle):
    """The API side of one shard actor (one generation of it)."""

    actor: ActorHandle = field(kw_only=True)  # of a ShardActor
    process_id: int | None = None  # the actor's process, once it answered
    node_id: str | None = None  # the Ray node it runs on (hex), once it answered
    sender: threading.Thread | None = None
    reader: threading.Thread | None = None

    @property
    def pid(self) -> int | None:
        return self.process_id


class RayBackend(ShardedBackend[ActorShard]):
    """`n` worker shards as Ray actors, each wanting `cpus_per_shard` of a node's CPUs and
    spread over the nodes. `address`: a running cluster's host:port (None: a local Ray
    instance on 127.0.0.1 is started with the service and stopped with it); `node_ip`: this
    machine's address in it (None: the one Ray finds). This process is a Ray driver: it
    attaches to the Ray node of its own address and goes down with that node, so it runs on
    the head node or a node of its own, never on a node whose loss it should survive."""

    kind = "shard actor"

    def __init__(
        self,
        n: int,
        make_config: Callable[[int], WorkerConfig],
        loop: asyncio.AbstractEventLoop,
        sim: SimBackend,
        address: str | None = None,
        node_ip: str | None = None,
        cpus_per_shard: float = 1.0,
    ) -> None:
        super().__init__(n, loop)
        self._make_config = make_config
        self._sim = sim
        self._address = address
        self._node_ip = node_ip
        self._cpus = cpus_per_shard
        # ray.remote(ShardActor), an ActorClass once connected (Ray's overloads type it as a
        # remote function)
        self._actor_class: Any = None

    def connect(self) -> None:
        """Start the local Ray instance or join the cluster. On the main thread, the stop
        signals' handlers are kept: Ray's driver would otherwise take SIGTERM over (and
        abort on it) from the service's graceful stop."""
        import ray

        if self._actor_class is not None:
            return
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # nothing leaves the cluster
        main = threading.current_thread() is threading.main_thread()
        kept = {sig: signal.getsignal(sig) for sig in STOP_SIGNALS} if main else {}
        if self._address is None:
            ray.init(
                num_cpus=max(1, round(self.n * self._cpus)),
                include_dashboard=False,
                object_store_memory=LOCAL_OBJECT_STORE_B,
                _node_ip_address="127.0.0.1",
                namespace="ontime",
                configure_logging=False,
            )
        else:
            ray.init(
                address=self._address,
                _node_ip_address=self._node_ip,
                namespace="ontime",
                configure_logging=False,
            )
        for sig, handler in kept.items():
            signal.signal(sig, handler)
        self._actor_class = ray.remote(ShardActor)

    def start(self, sink: FleetSink) -> None:
        self.connect()
        super().start(sink)

    def stop(self, timeout_s: float = STOP_WAIT_S) -> None:
        import ray

        self.begin_stop()
        for w in self._workers:
            w.commands.put(Stop())
            w.commands.put(None)
        deadline = time.monotonic() + timeout_s
        for w in self._workers:
            if w.sender is not None:
                w.sender.join(max(0.0, deadline - time.monotonic()))
            if w.alive:
                try:
                    left = max(0.0, deadline - time.monotonic())
                    ray.get(w.actor.finish.remote(left), timeout=left + 1.0)
                except ray.exceptions.RayError:
                    pass  # dead already: nothing left to flush
        for w in self._workers:
            ray.kill(w.actor, no_restart=True)
            w.alive = False
        for w in self._workers:
            if w.reader is not None:
                w.reader.join(2 * POLL_WAIT_S + 1.0)
        ray.shutdown()

    def nodes(self) -> list[str | None]:
        """The Ray node (id, hex) each slot's actor runs on; None until it answered."""
        return [w.node_id for w in self._workers]

    # --- actors --------------------------------------------------------------------

    def _spawn(self, index: int, generation: int) -> ActorShard:
        actor = self._actor_class.options(
            name=None,
            num_cpus=self._cpus,
            max_concurrency=4,  # push, poll and finish run beside each other
            max_restarts=0,  # a dead shard is replaced by the backend, with its robots
            scheduling_strategy="SPREAD",
        ).remote(self._make_config(index), self._sim)
        handle = ActorShard(index, generation, actor=actor)
        handle.sender = threading.Thread(
            target=self._send_loop, args=(handle,), name=f"ontime-push-{index}", daemon=True
        )
        handle.reader = threading.Thread(
            target=self._read_loop, args=(handle,), name=f"ontime-poll-{index}", daemon=True
        )
        handle.sender.start()
        handle.reader.start()
        return handle

    # --- threads -------------------------------------------------------------------

    def _send_loop(self, w: ActorShard) -> None:
        """Push what was queued since the last push, without waiting for that one: each
        push numbered, the actor queues them in order. At most `IN_FLIGHT` unanswered."""
        import ray

        seq = 0
        sent: collections.deque[ObjectRef[None]] = collections.deque()
        while True:
            cmd = w.commands.get()
            batch: list[Command] = []
            end = False
            while cmd is not None:
                batch.append(cmd)
                try:
                    cmd = w.commands.get_nowait()
                except queue.Empty:  # all that waited is in the batch
                    break
            else:
                end = True
            try:
                if batch:
                    sent.append(w.actor.push.remote(seq, batch))
                    seq += 1
                while sent and (len(sent) > IN_FLIGHT or end):
                    ray.get(sent.popleft())
            except ray.exceptions.RayError:
                return  # dead: the reader reports it, the restart resends the state
            if end:
                return

    def _read_loop(self, w: ActorShard) -> None:
        import ray
        from ray.exceptions import ActorUnavailableError, GetTimeoutError, RayActorError, RayError

        try:
            w.process_id, w.node_id = ray.get(w.actor.where.remote())
            while True:
                try:
                    batch = ray.get(w.actor.poll.remote(POLL_WAIT_S), timeout=SILENT_S)
                except ActorUnavailableError:
                    time.sleep(RETRY_S)  # not known dead: unreachable for now
                    continue
                except GetTimeoutError:
                    # neither dead nor answering (this process's own raylet gone, say): not
                    # ready until it answers again
                    log.warning("Shard actor %d has not answered for %g s.", w.index, SILENT_S)
                    w.heard = False
                    continue
                if batch:
                    self._call(self._on_batch, w, batch)
        except RayActorError as exc:
            log.info("Shard actor %d ended: %s", w.index, str(exc).splitlines()[0])
        except RayError as exc:  # Ray itself going away (a stop)
            log.info("Shard actor %d unreachable: %s", w.index, str(exc).splitlines()[0])
        w.alive = False
        self._call(self._on_death, w, None)
        w.commands.put(None)
