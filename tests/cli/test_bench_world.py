"""`ontime bench --only world` runs on its layouts and finds what they were made for."""

from __future__ import annotations

from cli.benchmarks.world import bench_world


def test_the_world_bench_sees_none_apart_and_many_crossing() -> None:
    got = bench_world(rounds={"spread_50": 2, "crossing_100": 1, "crossing_1000": 1})
    assert got["spread_50_in_view_mean"] == 0.0  # 20 m apart: nobody in an 8 m view
    assert got["crossing_1000_in_view_mean"] > 10.0  # 3 m apart in rows and columns
    assert got["crossing_100_in_view_mean"] > 5.0
    assert got["spread_50_relay_states_per_worker"] == 0.0  # none near another worker's
    assert got["crossing_1000_relay_states_per_worker"] == 500.0  # all near
    for layout in ("spread_50", "crossing_100", "crossing_1000"):
        assert got[f"{layout}_laser_scan_us"] > got[f"{layout}_scene_us"] > 0.0
