"""The continuous part of a control period stepped robot by robot and as arrays.

`ontime bench --only batch`: µs per robot-period of the measurement, estimate, reference,
controller and plant (what `sim.batch.BatchedRobots` runs as two kernel calls) for 1, 100
and 1000 robots: `RobotSim`'s scalar code, the numpy kernels and the numba kernels,
interleaved sample by sample so that a load on the machine falls on all three alike;
then whole periods (navigators and lasers included) through `RobotSim.step` and
`BatchedRobots.step`; then numba's compile time in a fresh process and whether a second
process loads the kernels from its cache without compiling.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from typing import Any

from sim.batch import BatchedRobots, numba_available
from sim.fabmap import load_map
from sim.robot import RobotSim
from sim.types import MissionSpec, Pose, Waypoint

SIZES = (1, 100, 1000)
SAMPLES = 7  # per variant and size, interleaved
ROBOT_PERIODS = 20_000  # per sample (periods = this / robots, at least 5)


def _fleet(n: int) -> list[RobotSim]:
    """`n` robots in rows on the open map, each 1 s into a 100 m leg of 120 s."""
    fab = load_map("open")
    robots = []
    side = math.ceil(math.sqrt(n))
    for i in range(n):
        start = Pose(-140.0 + 2.0 * (i % side), -140.0 + 2.0 * (i // side), 0.0)
        r = RobotSim(start, fab, seed=i)
        wp = Waypoint(start.x + 100.0, start.y + 20.0, 0.0, 120.0)
        r.start_mission(MissionSpec(start, (wp,)), f"m{i}")
        robots.append(r)
    for k in range(100):
        for r in robots:
            r.step((), k * 0.01)
    return robots


def _copies(robots: list[RobotSim]) -> list[RobotSim]:
    fab = robots[0].fab_map
    return [RobotSim.restore(r.checkpoint(), fab) for r in robots]


def _scalar_continuous(robots: list[RobotSim]) -> Callable[[], None]:
    """One period of the continuous part of each robot, as `RobotSim.step` runs it."""
    dt = robots[0].config.dt_s
    parts = [(r._sensors, r._est, r._nav, r._controller, r._plant, r) for r in robots]
    tau = 1.0

    def period() -> None:
        for sensors, est, nav, controller, plant, r in parts:
            y = sensors.measure(plant.state)
            est.step(r._acc_cmd, y, dt)
            ref = nav.line.at(tau)
            cmd = controller.update(ref, est.x)
            x = plant.state
            r._track_err = math.hypot(x[0] - ref.x, x[1] - ref.y)
            plant.step(cmd.torques, dt)
            r._acc_cmd = cmd.accel
            r._ref = ref

    return period


def _batch_continuous(robots: list[RobotSim], backend: str) -> Callable[[], None]:
    group = BatchedRobots(robots, backend)
    group.step(None, 1.0)  # packs the lines
    taus = [1.0] * len(robots)

    def period() -> None:
        group.sense()
        group.act(taus)

    return period


def _whole_period(robots: list[RobotSim], backend: str | None) -> Callable[[], None]:
    """Whole periods (disturbances, lasers, navigators, bookkeeping) on their own robots."""
    clock = [1.0]
    if backend is None:

        def scalar() -> None:
            t = clock[0]
            for r in robots:
                r.step((), t)
            clock[0] = t + 0.01

        return scalar
    group = BatchedRobots(robots, backend)

    def batched() -> None:
        group.step(None, clock[0])
        clock[0] += 0.01

    return batched


def _interleaved(
    variants: dict[str, Callable[[], None]], n: int, periods: int, repeats: int
) -> dict[str, float]:
    """Median µs per robot-period of each variant, `repeats` samples taken in turn."""
    samples: dict[str, list[float]] = {k: [] for k in variants}
    for fn in variants.values():
        fn()  # the first call compiles or loads numba's kernels
    for _ in range(repeats):
        for name, fn in variants.items():
            t0 = time.perf_counter()
            for _ in range(periods):
                fn()
            samples[name].append((time.perf_counter() - t0) / (periods * n) * 1e6)
    return {k: round(statistics.median(v), 3) for k, v in samples.items()}


_WARM = """
import json, time
t0 = time.perf_counter()
from sim import batch_numba
t1 = time.perf_counter()
batch_numba.warm()
t2 = time.perf_counter()
hits = sum(sum(f.stats.cache_hits.values()) for f in (batch_numba._sense, batch_numba._act))
misses = sum(sum(f.stats.cache_misses.values()) for f in (batch_numba._sense, batch_numba._act))
print(json.dumps({"import_s": t1 - t0, "warm_s": t2 - t1, "hits": hits, "misses": misses}))
"""


def numba_cache() -> dict[str, Any]:
    """numba's kernels warmed in a fresh process with an empty cache, then in a second
    process on the cache the first one wrote."""
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        runs = []
        for _ in range(2):
            out = subprocess.run(
                [sys.executable, "-c", _WARM], env=env, capture_output=True, text=True, check=True
            )
            runs.append(json.loads(out.stdout))
    cold, warm = runs
    return {
        "numba_compile_s": round(cold["warm_s"], 2),
        "numba_cached_load_s": round(warm["warm_s"], 3),
        "numba_import_s": round(warm["import_s"], 3),
        "numba_cache_works": warm["misses"] == 0 and warm["hits"] > 0 and cold["misses"] > 0,
    }


def bench_batch(
    sizes: tuple[int, ...] = SIZES,
    samples: int = SAMPLES,
    robot_periods: int = ROBOT_PERIODS,
    cache: bool = True,
) -> dict[str, Any]:
    """The figures: `continuous_us_<variant>_<n>` and `period_us_<variant>_<n>` [µs per
    robot-period] for each fleet size n, and with numba (`cache`) its compile and load."""
    backends = ["numpy", *(["numba"] if numba_available() else [])]
    out: dict[str, Any] = {}
    for n in sizes:
        periods = max(5, robot_periods // n)
        fleet = _fleet(n)
        variants = {"scalar": _scalar_continuous(_copies(fleet))}
        for b in backends:
            variants[b] = _batch_continuous(_copies(fleet), b)
        for name, us in _interleaved(variants, n, periods, samples).items():
            out[f"continuous_us_{name}_{n}"] = us
        whole = {"scalar": _whole_period(_copies(fleet), None)}
        for b in backends:
            whole[b] = _whole_period(_copies(fleet), b)
        for name, us in _interleaved(whole, n, max(3, periods // 4), samples).items():
            out[f"period_us_{name}_{n}"] = us
    if cache and numba_available():
        out.update(numba_cache())
    return out
