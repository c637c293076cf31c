"""The batch bench: its figures for each fleet size and backend, and numba's cache."""

from __future__ import annotations

import pytest

from cli.benchmarks.batch import bench_batch, numba_cache
from sim.batch import numba_available


def test_the_bench_reports_each_variant_for_each_fleet_size() -> None:
    got = bench_batch(sizes=(1, 3), samples=1, robot_periods=6, cache=False)
    variants = ["scalar", "numpy", *(["numba"] if numba_available() else [])]
    want = {
        f"{part}_us_{v}_{n}" for part in ("continuous", "period") for v in variants for n in (1, 3)
    }
    assert set(got) == want
    assert all(us > 0 for us in got.values())


@pytest.mark.skipif(not numba_available(), reason="numba is not installed")
def test_a_second_process_loads_the_kernels_from_numbas_cache() -> None:
    got = numba_cache()
    assert got["numba_cache_works"] is True
