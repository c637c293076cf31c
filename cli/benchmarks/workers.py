"""A worker's whole control period, its robots stepped one by one and as one batch.

`ontime bench --only workers`: µs per robot-period of `Worker.step_due` (lasers,
navigators, the shared world's views, telemetry, checkpoints and shared states: all a
worker process does per period but reading and writing its pipes) for 100 and 1000 robots
in parallel lanes on the open map, 1.4 m apart (each sees its neighbours), driving 20 m
east and back: `OneByOne`, and `Batched` with the numba and the numpy kernels. The
variants run identical fleets on workers of their own, sample by sample in turn, so that
a load on the machine falls on all alike; the heap is frozen once the fleets are built,
as a worker process freezes it once its robots came (`service.workers.loop.HeapFreeze`).
The figures are the thread's CPU time (the stepping is single-threaded and CPU bound, so
other work on the machine inflates it far less than wall time): each the least of its
samples, with the median beside it.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from service.clock import ManualClock
from service.workers.loop import HeapFreeze
from service.workers.process import Worker, WorkerConfig
from service.workers.protocol import AddRobot, StartMission, TrafficOrder, WorldShared
from service.workers.sim import REAL_SIM
from service.workers.stepping import MIN_BATCH, Batched, OneByOne, Stepper
from sim.batch import numba_available
from sim.fabmap import load_map
from sim.planning import plan_mission
from sim.types import MissionSpec, Pose, Waypoint

SIZES = (100, 1000)
SAMPLES = 9  # per variant and size, in turn
ROBOT_PERIODS = 20_000  # per sample (periods = this / robots, at least 10)
WARMUP_S = 2.0  # [s] world time each worker runs before the samples (past the start)


def _lanes(n: int) -> list[MissionSpec]:
    """`n` robots in lanes 1.4 m apart, in blocks 25 m long, 20 m east and back."""
    out = []
    for i in range(n):
        block, lane = divmod(i, 195)
        x, y = -140.0 + 25.0 * block, -136.0 + 1.4 * lane
        wps = (Waypoint(x + 20.0, y, 0.0, 30.0), Waypoint(x, y, 0.0, 30.0))
        out.append(MissionSpec(Pose(x, y, 0.0), wps))
    return out


def _worker(specs: list[MissionSpec], stepper: Stepper) -> Worker:
    """A worker with the fleet `specs` started at world time 0 and `WARMUP_S` stepped."""
    clock = ManualClock()
    worker = Worker(WorkerConfig(0, "open", clock, 10.0, 2.0, 1.0, (0.0, 0.5)), REAL_SIM, _MAP)
    worker.stepper = stepper
    for i, spec in enumerate(specs):
        worker.handle(AddRobot(f"r{i}", spec.start))
        worker.handle(StartMission(f"r{i}", f"m{i}", spec, plan_mission(spec), 70.0, 0.0))
    orders = tuple(TrafficOrder(f"r{i}", None, (), 0.005) for i in range(len(specs)))
    worker.handle(WorldShared((), orders, 0))
    _run(worker, round(WARMUP_S / 0.01))
    return worker


def _run(worker: Worker, periods: int) -> None:
    clock = worker.config.clock
    assert isinstance(clock, ManualClock)
    for _ in range(periods):
        clock.advance(0.01)
        worker.step_due()
        worker.take_output()


_MAP = load_map("open")


def bench_workers(
    sizes: tuple[int, ...] = SIZES, samples: int = SAMPLES, robot_periods: int = ROBOT_PERIODS
) -> dict[str, Any]:
    """`period_us_<variant>_<n>` [µs per robot-period] of each variant for each size n
    (the least sample; `period_us_median_...` the median), and the speed-up of each
    batched variant over one by one (of the least samples)."""
    backends = [*(["numba"] if numba_available() else []), "numpy"]
    out: dict[str, Any] = {"batch_min_robots": MIN_BATCH}
    heap = HeapFreeze()
    try:
        for n in sizes:
            specs = _lanes(n)
            periods = max(10, robot_periods // n)
            workers = {"one_by_one": _worker(specs, OneByOne())}
            for b in backends:
                workers[f"batched_{b}"] = _worker(specs, Batched(MIN_BATCH, b))
            heap.update(sum(len(w.robots) for w in workers.values()))
            times: dict[str, list[float]] = {k: [] for k in workers}
            for _ in range(samples):
                for name, w in workers.items():
                    t0 = time.thread_time()
                    _run(w, periods)
                    times[name].append((time.thread_time() - t0) / (periods * n) * 1e6)
            for name, ts in times.items():
                out[f"period_us_{name}_{n}"] = round(min(ts), 2)
                out[f"period_us_median_{name}_{n}"] = round(statistics.median(ts), 2)
            one = out[f"period_us_one_by_one_{n}"]
            for b in backends:
                out[f"speedup_{b}_{n}"] = round(one / out[f"period_us_batched_{b}_{n}"], 2)
            moving = [sum(r.sim.moving for r in w.robots.values()) for w in workers.values()]
            out[f"moving_at_end_{n}"] = min(moving)
    finally:
        heap.thaw()  # the process as it was
    return out
