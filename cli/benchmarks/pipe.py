"""What a worker's telemetry record costs on its pipe: positional tuple, dataclass, struct.

`ontime bench --only pipe`: a batch of 100 telemetry records (one loop turn of a worker
with 100 robots publishing) is sent over a `multiprocessing` pipe to a reader thread and
decoded there, as the pool does; the protocol's msgspec structs (pickled) beside the
positional tuples they replaced, slotted dataclasses and msgpack.
"""

from __future__ import annotations

import pickle
import statistics
import threading
import time
from dataclasses import dataclass
from multiprocessing import Pipe
from typing import Any

import msgspec

from service.workers.process import sample_of
from service.workers.protocol import TelemetryRec
from sim.robot import Telemetry

N_RECORDS = 100
ROUNDS = 300


@dataclass(frozen=True, slots=True)
class DataclassRec:
    robot_id: str
    k: int
    telemetry: Telemetry
    flags: int


def _tel(i: int) -> Telemetry:
    return Telemetry(
        f"m-{i:012x}",
        12.34 + i,
        10.0 + i,
        20.0,
        0.1,
        1.2,
        0.3,
        0.0,
        1.24,
        1.3,
        "following",
        1,
        11.2,
        0.0,
    )


def batches() -> dict[str, tuple[Any, Any, Any]]:
    tels = [_tel(i) for i in range(N_RECORDS)]
    as_tuple = [
        ("tel", f"amr-{i}", 1000 + i, tuple(getattr(t, f) for f in Telemetry.__slots__), 3)
        for i, t in enumerate(tels)
    ]
    as_dataclass = [DataclassRec(f"amr-{i}", 1000 + i, t, 3) for i, t in enumerate(tels)]
    as_struct = [TelemetryRec(f"amr-{i}", 1000 + i, sample_of(t), 3) for i, t in enumerate(tels)]
    pickled = (lambda b: pickle.dumps(b, pickle.HIGHEST_PROTOCOL), pickle.loads)
    msgpack = (msgspec.msgpack.Encoder().encode, msgspec.msgpack.Decoder(list[TelemetryRec]).decode)
    return {
        "tuple (pickle)": (as_tuple, *pickled),
        "slotted dataclass (pickle)": (as_dataclass, *pickled),
        "msgspec struct (pickle)": (as_struct, *pickled),
        "msgspec struct (msgpack)": (as_struct, *msgpack),
    }


def measure(batch: Any, encode: Any, decode: Any) -> dict[str, float]:
    a, b = Pipe(duplex=False)  # (reader, writer)
    got: list[float] = []

    def reader() -> None:
        for _ in range(ROUNDS):
            decode(a.recv_bytes())
            got.append(time.perf_counter())

    t = threading.Thread(target=reader)
    t.start()
    sent: list[float] = []
    enc_us: list[float] = []
    for _ in range(ROUNDS):
        t0 = time.perf_counter()
        blob = encode(batch)
        enc_us.append((time.perf_counter() - t0) * 1e6)
        sent.append(t0)
        b.send_bytes(blob)
        time.sleep(0.0005)  # a worker sends one batch per loop turn, never back to back
    t.join()
    t0 = time.perf_counter()
    for _ in range(ROUNDS):
        decode(blob)
    dec_us = (time.perf_counter() - t0) / ROUNDS * 1e6
    return {
        "bytes_per_record": round(len(blob) / N_RECORDS, 1),
        "encode_us_per_record": round(statistics.median(enc_us) / N_RECORDS, 3),
        "decode_us_per_record": round(dec_us / N_RECORDS, 3),
        "pipe_latency_us_median": round(
            statistics.median(g - s for g, s in zip(got, sent, strict=True)) * 1e6
        ),
    }


def bench_pipe() -> dict[str, Any]:
    return {name: measure(*case) for name, case in batches().items()}
