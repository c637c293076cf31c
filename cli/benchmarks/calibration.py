"""Benchmarks of the forecasts judged from the history: GET /history/forecast's report over a
long history beside GET /history/lateness's over the same missions, and the cost of the
forecast made at each mission's start."""

from __future__ import annotations

import asyncio
import random
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

MISSIONS = 100_000
REPEATS = 3
START_FORECASTS = 20


def bench_calibration(missions: int = MISSIONS) -> dict[str, Any]:
    out = bench_report(missions)
    out.update(bench_start_forecast())
    return out


def _fill(db: Path, missions: int) -> None:
    """`missions` completed missions (seeded lateness, a third late) with their forecasts at
    submit and at start, written straight into the file as a long run would have."""
    from service.store import db as dbm

    rng = random.Random(7)
    conn = dbm.connect(db)
    try:
        conn.execute("BEGIN")
        mission_rows = []
        forecast_rows = []
        for i in range(missions):
            mid = f"m-{i:012x}"
            p = rng.random()
            late = rng.random() < p
            lateness = rng.expovariate(1 / 8.0) if late else 0.0
            mission_rows.append(
                (mid, f"r{i % 100:03d}", lateness, 1.7e9 + i, "2025-01-01T00:00:00.000Z")
            )
            for at in ("submit", "start"):
                forecast_rows.append((mid, at, 1.7e9 + i, p, 0.0, 20.0 * p, 1000, i, "bench"))
        conn.executemany(
            "INSERT INTO missions (id, robot_id, status, policy, start_json, waypoints_json, "
            "disturbances_json, deadline_s, margin_start_s, speed, created_at, created_unix, "
            "lateness_s, ended_unix, ended_at) VALUES (?, ?, 'completed', 'asap', "
            "'{\"x\": 0, \"y\": 0, \"theta\": 0}', '[]', '[]', 60, 1, 1, "
            "'2025-01-01T00:00:00.000Z', 1.7e9, ?, ?, ?)",
            mission_rows,
        )
        conn.executemany(
            "INSERT INTO forecasts (mission_id, at, made_unix, p_late, lateness_p50_s, "
            "lateness_p90_s, samples, model_missions, ontime_version) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            forecast_rows,
        )
        conn.execute("COMMIT")
    finally:
        conn.close()


def bench_report(missions: int = MISSIONS, repeats: int = REPEATS) -> dict[str, Any]:
    """The two reports over the whole history, one after the other, each the best of
    `repeats` (the store's writer thread runs each, as in the service)."""
    from service.fleet.calibration import forecast_report
    from service.fleet.reports import lateness_report
    from service.store import Store

    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "c.db"
        _fill(db, missions)
        store = Store(db)
        store.start()
        try:

            async def timed() -> tuple[list[float], list[float], Any]:
                forecast_s, lateness_s = [], []
                report = None
                for _ in range(repeats):
                    t0 = time.perf_counter()
                    report = await forecast_report(store, None, None, None)
                    forecast_s.append(time.perf_counter() - t0)
                    t0 = time.perf_counter()
                    await lateness_report(store, None, None, None)
                    lateness_s.append(time.perf_counter() - t0)
                return forecast_s, lateness_s, report

            forecast_s, lateness_s, report = asyncio.run(timed())
        finally:
            store.close()
    assert report is not None and report.at_submit.n == missions
    return {
        "history_missions": missions,
        "history_forecast_report_ms": round(1e3 * min(forecast_s), 1),
        "history_lateness_report_ms": round(1e3 * min(lateness_s), 1),
        "history_forecast_skill_at_submit": report.at_submit.brier_skill,
    }


def bench_start_forecast(repeats: int = START_FORECASTS) -> dict[str, Any]:
    """The forecast made at a mission's start, as the pool's process makes it: the paper's
    mission (3 legs, 1000 draws) on the prior, from its real start; the median of `repeats`."""
    from service.fleet.forecasts import Step, forecast_chain
    from sim.fabmap import load_map
    from sim.forecast import DEFAULT_SAMPLES
    from sim.obstacle_model import ObstacleModel
    from sim.planning import plan_mission
    from sim.scenarios import paper_mission
    from sim.zones import ZoneGrid

    fab_map = load_map("paper")
    model = ObstacleModel(ZoneGrid.of_map(fab_map))
    plan = plan_mission(paper_mission(1))
    took = []
    for k in range(repeats):
        step = Step(f"m-{k}", f"key-{k}", plan, plan.deadline_s, 0.0)
        t0 = time.perf_counter()
        forecast_chain(fab_map, model, DEFAULT_SAMPLES, 0.0, [step])
        took.append(time.perf_counter() - t0)
    return {"start_forecast_ms_median": round(1e3 * statistics.median(took), 2)}
