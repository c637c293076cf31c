"""`ontime bench --only vda5050` runs end to end on a small fleet and gives its figures."""

from __future__ import annotations

import math

import pytest

from cli.benchmarks.vda5050 import bench_vda5050

pytestmark = pytest.mark.e2e


def test_the_bench_matches_the_vehicles_messages_with_their_poses() -> None:
    out = bench_vda5050(n=3, window_s=4.0)
    assert out["vehicles"] == 3
    # three vehicles, a visualization a second each, for 4 s
    assert out["poses_matched"] >= 6
    p50, p99 = out["message_to_websocket_p50_ms"], out["message_to_websocket_p99_ms"]
    assert math.isfinite(p50) and 0 < p50 <= p99
    assert out["api_cpu_percent_of_one_core"] > 0
