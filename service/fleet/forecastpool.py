"""The schedule forecasts in processes of their own: CPU-bound Python off the event loop.

Each process is started from the fork server with the forecast's modules imported and the
fab's map given once (its initializer); a job carries the steps, the draws the robot is
free at, and the obstacle model (pickled once per version, unpickled once per version in
each process). A forecast is a pure function of these: the pool's result is the one this
process would compute (`tests/service/test_forecastpool.py`).
"""

from __future__ import annotations

import asyncio
import contextlib
import multiprocessing as mp
import pickle
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing.connection import Connection

from service.fleet.forecasts import ChainJob, forecast_chain
from service.workers.loop import exit_when_orphaned
from sim.fabmap import FabMap
from sim.forecast import Forecast
from sim.obstacle_model import ObstacleModel

# imported once in the fork server, so that a process of the pool starts with them
PRELOAD = ["service.fleet.forecasts", "sim.forecast", "sim.lookout", "numpy"]

Result = tuple[list[Forecast], list[float]]  # the forecasts of a chain, and their wall times


@dataclass(frozen=True, slots=True)
class ModelBlob:
    """An obstacle model as sent to the pool: pickled once per model."""

    version: int  # the pool's count of the models it was given
    data: bytes


@dataclass(slots=True)
class _Loaded:
    """What one process of the pool holds: set once by its initializer, then read by its
    jobs (the process's own state; nothing else runs in it)."""

    fab_map: FabMap | None = None
    version: int = -1
    model: ObstacleModel | None = None


_LOADED = _Loaded()


def _init(fab_map: FabMap, lifeline: Connection) -> None:
    _LOADED.fab_map = fab_map
    exit_when_orphaned(lifeline)  # the API killed: its pool's processes end with it


def _model_of(blob: ModelBlob) -> ObstacleModel:
    if _LOADED.model is None or _LOADED.version != blob.version:
        _LOADED.model = pickle.loads(blob.data)
        _LOADED.version = blob.version
    return _LOADED.model


def run_chains(blob: ModelBlob, samples: int, jobs: Sequence[ChainJob]) -> list[Result]:
    """A pool's job: the chains of `jobs` on the process's map and the model of `blob`."""
    fab_map = _LOADED.fab_map
    if fab_map is None:
        raise RuntimeError("run_chains runs in a process of a ForecastPool, started with a map")
    model = _model_of(blob)
    return [forecast_chain(fab_map, model, samples, j.free_world_s, j.steps) for j in jobs]


Job = Callable[[ModelBlob, int, Sequence[ChainJob]], list[Result]]


class ForecastPool:
    """`n` processes that forecast schedules; `run` is awaited on the event loop.

    `job` is what a process runs for a batch of chains (`run_chains`; a test gives a
    slower one). A dispatch's chains are spread over the processes; one chain stays in
    one process (each mission's draws start from the one ahead of it)."""

    def __init__(self, fab_map: FabMap, n: int, job: Job = run_chains) -> None:
        if n < 1:
            raise ValueError(f"a forecast pool needs at least 1 process; got {n}")
        self.n = n
        self._job = job
        ctx = mp.get_context("forkserver")
        # The fork server may already run (the worker pool's, with its own preload): then
        # these modules are imported by each process as it starts.
        from service.workers.pool import PRELOAD as WORKER_PRELOAD

        ctx.set_forkserver_preload(sorted({*WORKER_PRELOAD, *PRELOAD}))
        # Its only write end stays here: a process of the pool reads EOF once this one is
        # gone, however it ended (a pool's own queues keep both ends in every process).
        self._lifeline_r, self._lifeline_w = ctx.Pipe(duplex=False)
        self._pool = ProcessPoolExecutor(
            n, mp_context=ctx, initializer=_init, initargs=(fab_map, self._lifeline_r)
        )
        self._model: ObstacleModel | None = None  # the model last sent, and as it was sent
        self._blob = ModelBlob(-1, b"")

    def _blob_of(self, model: ObstacleModel) -> ModelBlob:
        """The model as sent: pickled again only for another model object (the service
        makes a new one for every change, never changing one in place)."""
        if model is not self._model:
            data = pickle.dumps(model, pickle.HIGHEST_PROTOCOL)
            self._model, self._blob = model, ModelBlob(self._blob.version + 1, data)
        return self._blob

    async def run(
        self, model: ObstacleModel, samples: int, jobs: Sequence[ChainJob]
    ) -> list[Result]:
        """The forecasts of `jobs`, in order: one batch per process at most."""
        if not jobs:
            return []
        blob = self._blob_of(model)
        loop = asyncio.get_running_loop()
        k = min(self.n, len(jobs))
        batches = [list(jobs[i::k]) for i in range(k)]
        done = await asyncio.gather(
            *(loop.run_in_executor(self._pool, self._job, blob, samples, b) for b in batches)
        )
        out: list[Result | None] = [None] * len(jobs)
        for i, results in enumerate(done):
            out[i::k] = results
        assert all(r is not None for r in out)
        return [r for r in out if r is not None]

    def warm(self) -> None:
        """Start every process now (each imports and unpickles its map once), not at the
        first forecast."""
        for f in [self._pool.submit(_ready) for _ in range(self.n)]:
            f.result()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
        for conn in (self._lifeline_w, self._lifeline_r):
            with contextlib.suppress(OSError):
                conn.close()


def _ready() -> bool:
    return _LOADED.fab_map is not None
