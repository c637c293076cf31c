"""The start-up benchmark on a small history: each start comes up, and the stored model is
the whole history's."""

from __future__ import annotations

from pathlib import Path

from cli.benchmarks.history_scale import build
from cli.benchmarks.startup import bench_startup


def test_the_startup_bench_starts_the_service_twice_on_its_copy(tmp_path: Path) -> None:
    db = tmp_path / "h.db"
    build(db, robots=2, days=0.3, seed=1)
    got = bench_startup(db, starts=2)
    assert set(got["starts"]) == {"after"}
    runs = got["starts"]["after"]
    assert len(runs) == 2 and all(0 < r["healthz_s"] <= r["ready_s"] for r in runs)
    assert got["completed_missions"] > 50
    assert got["model_missions_stored"] == got["completed_missions"]
    assert db.stat().st_size == got["db_bytes"]
