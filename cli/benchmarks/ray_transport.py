"""What a round trip to a worker costs on Ray against a pipe: `ontime bench --only ray`.

A batch of 100 telemetry records (the protocol's msgspec structs, one loop turn of a worker
with 100 robots) goes to an echo and back: to a Ray actor (`ray.get` of a method call) and
to a process over a pair of pipes, as the pool's. A relay round sends such a batch to two
of them at once and waits for both, as the API relays the world to two shards. Ray runs
as a local instance on 127.0.0.1 (run it in a network namespace with loopback alone, e.g.
`unshare -rn`, to keep every socket off the network); ray must be installed (ontime[ray]).
"""

from __future__ import annotations

import os
import pickle
import statistics
import time
from multiprocessing import get_context
from multiprocessing.connection import Connection
from typing import Any

from cli.benchmarks.pipe import _tel
from service.workers.process import sample_of
from service.workers.protocol import TelemetryRec

N_RECORDS = 100
ROUNDS = 500


def _batch() -> list[TelemetryRec]:
    return [TelemetryRec(f"amr-{i}", 1000 + i, sample_of(_tel(i)), 3) for i in range(N_RECORDS)]


def _echo_main(conn: Connection) -> None:
    while True:
        try:
            conn.send(conn.recv())
        except EOFError:
            return


class Echo:
    def echo(self, batch: list[TelemetryRec]) -> list[TelemetryRec]:
        return batch


def _pcts(samples_s: list[float]) -> dict[str, float]:
    ms = sorted(s * 1000 for s in samples_s)
    return {
        "p50_ms": round(statistics.median(ms), 3),
        "p99_ms": round(ms[min(len(ms) - 1, int(len(ms) * 0.99))], 3),
    }


def _pipes(batch: list[TelemetryRec], n: int) -> dict[str, float]:
    ctx = get_context("forkserver")
    ends = []
    for _ in range(n):
        here, there = ctx.Pipe(duplex=True)
        proc = ctx.Process(target=_echo_main, args=(there,), daemon=True)
        proc.start()
        there.close()
        ends.append((here, proc))
    times = []
    try:
        for _ in range(ROUNDS):
            t0 = time.perf_counter()
            for conn, _p in ends:
                conn.send(batch)
            for conn, _p in ends:
                conn.recv()
            times.append(time.perf_counter() - t0)
    finally:
        for conn, proc in ends:
            conn.close()
            proc.join(5)
    return _pcts(times)


def _actors(batch: list[TelemetryRec], actors: list[Any]) -> dict[str, float]:
    import ray

    times = []
    for _ in range(ROUNDS):
        t0 = time.perf_counter()
        ray.get([a.echo.remote(batch) for a in actors])
        times.append(time.perf_counter() - t0)
    return _pcts(times)


def bench_ray() -> dict[str, Any]:
    import ray

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    batch = _batch()
    out: dict[str, Any] = {
        "records_per_batch": N_RECORDS,
        "batch_bytes": len(pickle.dumps(batch, pickle.HIGHEST_PROTOCOL)),
        "rounds": ROUNDS,
        "pipe_round_trip": _pipes(batch, 1),
        "pipe_relay_round_2": _pipes(batch, 2),
    }
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        object_store_memory=200 * 1024**2,
        _node_ip_address="127.0.0.1",
        configure_logging=False,
    )
    try:
        echo: Any = ray.remote(num_cpus=0)(Echo)
        actors = [echo.remote() for _ in range(2)]
        ray.get([a.echo.remote([]) for a in actors])  # both up before the clock starts
        out["actor_round_trip"] = _actors(batch, actors[:1])
        out["actor_relay_round_2"] = _actors(batch, actors)
    finally:
        ray.shutdown()
    return out
