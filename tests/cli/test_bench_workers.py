"""The workers bench: a figure per stepper and fleet size, the fleets still driving."""

from __future__ import annotations

import gc

from cli.benchmarks.workers import bench_workers
from sim.batch import numba_available


def test_the_bench_reports_each_stepper_for_each_fleet_size() -> None:
    got = bench_workers(sizes=(12,), samples=1, robot_periods=120)
    backends = [*(["numba"] if numba_available() else []), "numpy"]
    steppers = ["one_by_one", *(f"batched_{b}" for b in backends)]
    assert {f"period_us_{s}_12" for s in steppers} <= set(got)
    assert all(got[f"period_us_{s}_12"] > 0 for s in steppers)
    assert {f"speedup_{b}_12" for b in backends} <= set(got)
    assert got["moving_at_end_12"] == 12  # the samples timed robots on their missions
    assert gc.get_freeze_count() == 0  # the heap it froze given back
