"""The forecasts in a pool of processes: the same results as in process, never holding the
event loop, and the schedule they were made on still the one they are applied to."""

from __future__ import annotations

import asyncio
import functools
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from service.fleet.forecastpool import ForecastPool
from service.fleet.forecasts import ChainJob, Step, forecast_chain
from service.workers.sim import REAL_SIM
from sim.forecast import Progress
from sim.obstacle_model import ObstacleModel, Sighting
from sim.planning import MissionPlan, plan_mission
from sim.types import MissionSpec, Pose, Waypoint
from sim.zones import ZoneGrid
from tests.service.inprocess import InProcessService
from tests.service.slowforecast import gated_chains

FAB = REAL_SIM.load_map("paper")
UPPER = ((50.0, 50.0), (70.0, 25.0))  # the aisle's upper half (tests/service/test_forecast.py)


def plan(start: tuple[float, float], *to: tuple[float, float, float]) -> MissionPlan:
    return plan_mission(
        MissionSpec(Pose(*start, 0.0), tuple(Waypoint(x, y, 0.0, d) for x, y, d in to))
    )


def leg_to(x: float, y: float, duration_s: float = 40.0) -> dict[str, float]:
    return {"x": x, "y": y, "theta": 0.0, "duration_s": duration_s}


@pytest.fixture(scope="module")
def pool() -> Iterator[ForecastPool]:
    p = ForecastPool(FAB, 2)
    p.warm()
    yield p
    p.close()


def test_a_pooled_forecast_is_the_one_made_in_process(pool: ForecastPool) -> None:
    grid = ZoneGrid.of_map(FAB)
    rng = np.random.default_rng(3)
    # a model with a history of its own: waits seen along the aisle, metres travelled
    seen = [Sighting(float(x), float(y), "wait", float(b)) for x, y, b in zip(
        rng.uniform(50, 70, 12), rng.uniform(25, 50, 12), rng.lognormal(2.5, 0.6, 12), strict=True
    )]  # fmt: skip
    model = ObstacleModel.learn(grid, {"z5-2": 120.0, "z6-4": 80.0}, seen)
    first = plan(UPPER[0], (*UPPER[1], 40.0), (90.0, 0.0, 40.0))
    back = plan((90.0, 0.0), (70.0, 25.0, 40.0), (*UPPER[0], 40.0))
    jobs = [
        ChainJob(
            100.0,
            [
                Step("a", "ka", first, 190.0, 100.0, None, Progress(1, 4.0, 0.9, 47.0)),
                Step("b", "kb", back, 300.0, 180.0),
                Step("c", "kc", first, 380.0, 260.0, 270.0),
            ],
        ),
        ChainJob(rng.uniform(10.0, 30.0, 500), [Step("d", "kd", back, 110.0, 20.0)]),
    ]
    pooled = asyncio.run(pool.run(model, 500, jobs))
    for job, (forecasts, took) in zip(jobs, pooled, strict=True):
        here, _ = forecast_chain(FAB, model, 500, job.free_world_s, job.steps)
        assert len(took) == len(forecasts) == len(here) == len(job.steps)
        for a, b in zip(forecasts, here, strict=True):
            np.testing.assert_array_equal(a.end_s, b.end_s)
            np.testing.assert_array_equal(a.lateness_s, b.lateness_s)
            assert a.public() == b.public()
    # another model reaches the pool's processes: the forecasts follow it
    quiet = ObstacleModel.learn(grid, {}, [])
    (again,) = asyncio.run(pool.run(quiet, 500, jobs[1:]))
    (alone,), _ = forecast_chain(FAB, quiet, 500, jobs[1].free_world_s, jobs[1].steps)
    np.testing.assert_array_equal(again[0][0].end_s, alone.end_s)
    assert again[0][0].p_late != pooled[1][0][0].p_late  # not the first model's draws


def gated_service(tmp_path: Path) -> tuple[InProcessService, Path]:
    gate = tmp_path / "gate"
    slow = ForecastPool(FAB, 1, job=functools.partial(gated_chains, str(gate)))
    return InProcessService(tmp_path, forecast_pool=slow), gate


async def until_entered(gate: Path) -> None:
    """Until a forecast waits at the gate (the loop turning meanwhile)."""
    entered = gate.with_name(gate.name + ".entered")
    for _ in range(3000):
        if entered.exists():
            return
        await asyncio.sleep(0.01)
    raise AssertionError("no forecast reached the gate")


def test_a_slow_forecast_holds_neither_healthz_nor_other_requests(tmp_path: Path) -> None:
    svc, gate = gated_service(tmp_path)
    try:
        r = svc.http.post("/robots", json={"id": "r1", "pose": {"x": 50.0, "y": 50.0}})
        assert r.status_code == 201
        body = {"robot_id": "r1", "waypoints": [leg_to(*UPPER[1])]}

        async def scene() -> dict[str, Any]:
            dry = asyncio.create_task(
                svc.client.post("/missions", params={"dry_run": "true"}, json=body)
            )
            await until_entered(gate)
            health = await svc.client.get("/healthz")
            robots = await svc.client.get("/robots")
            held = not dry.done()  # the forecast is still at the gate
            gate.touch()
            answer = await dry
            return {"health": health, "robots": robots, "held": held, "dry": answer}

        seen = svc.run(scene())
        assert seen["health"].status_code == 200 and seen["robots"].status_code == 200
        assert seen["held"]
        assert seen["dry"].status_code == 200, seen["dry"].text
        pooled = seen["dry"].json()
    finally:
        svc.close()
    # The same state in a service that forecasts on its loop: the same answer.
    (tmp_path / "here").mkdir()
    here = InProcessService(tmp_path / "here")
    try:
        here.http.post("/robots", json={"id": "r1", "pose": {"x": 50.0, "y": 50.0}})
        inline = here.http.post("/missions", params={"dry_run": "true"}, json=body).json()
    finally:
        here.close()
    assert pooled["forecast"] == inline["forecast"] and pooled["forecast"]["samples"] == 1000


def test_posts_queue_in_the_order_they_came_while_their_forecasts_run(tmp_path: Path) -> None:
    """Two missions for one robot and two without one, posted while the forecasts are
    held: each robot's queue is in the order they were posted; the dispatch whose robot
    took another mission meanwhile is chosen again on the queues as they are now."""
    svc, gate = gated_service(tmp_path)
    try:
        # along the aisle: a at its upper end, b a quarter of the way down
        for rid, x, y in (("a", 50.0, 50.0), ("b", 55.0, 43.75)):
            r = svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": y}})
            assert r.status_code == 201, r.text
        short = [leg_to(60.0, 37.5, 20.0), leg_to(55.0, 43.75, 20.0)]

        async def post(body: dict[str, Any]) -> httpx.Response:
            return await svc.client.post("/missions", json=body)

        async def scene() -> list[httpx.Response]:
            first = asyncio.create_task(post({"robot_id": "b", "waypoints": short}))
            await until_entered(gate)
            # Without a robot: a is free now, b's queue would make it late; held at the gate.
            anyone = asyncio.create_task(post({"waypoints": [leg_to(60.0, 37.5, 20.0)]}))
            for _ in range(5):
                await asyncio.sleep(0)
            # a takes a long mission meanwhile: the choice above was made on an idle a
            busy_a = asyncio.create_task(
                post({"robot_id": "a", "waypoints": [leg_to(*UPPER[1], 80.0)]})
            )
            second = asyncio.create_task(post({"robot_id": "b", "waypoints": short}))
            for _ in range(5):
                await asyncio.sleep(0)
            gate.touch()
            return list(await asyncio.gather(first, anyone, busy_a, second))

        first, anyone, busy_a, second = svc.run(scene())
        for r in (first, anyone, busy_a, second):
            assert r.status_code == 201, r.text
        fleet = svc.fleet
        b_order = [fleet.robots["b"].mission_id, *fleet.robots["b"].queue]
        assert b_order[:2] == [first.json()["id"], second.json()["id"]]
        chosen = anyone.json()
        a_order = [fleet.robots["a"].mission_id, *fleet.robots["a"].queue]
        if chosen["robot_id"] == "a":  # behind the long mission a took first
            assert a_order == [busy_a.json()["id"], chosen["id"]]
        else:
            assert b_order == [first.json()["id"], second.json()["id"], chosen["id"]]
        # the candidates it was chosen from are a's and b's queues as they ended up
        by_id = {c["robot_id"]: c for c in chosen["dispatch"]["candidates"]}
        assert by_id["a"]["predicted_start_at"] == busy_a.json()["predicted_end_at"]
    finally:
        svc.close()


def forecasts_made(svc: InProcessService) -> float:
    text = svc.http.get("/metrics").text
    line = next(x for x in text.splitlines() if x.startswith("ontime_forecast_seconds_count"))
    return float(line.split()[-1])


def test_a_mission_posted_behind_a_queue_is_forecast_alone(tmp_path: Path) -> None:
    """Each POST behind a running mission and a queue forecasts one mission, however long
    the queue and although the running one moved on; a read forecasts the schedule up to
    the mission read, not beyond."""
    svc = InProcessService(tmp_path)
    try:
        svc.http.post("/robots", json={"id": "r1", "pose": {"x": 50.0, "y": 50.0}})
        there_and_back = [leg_to(*UPPER[1], 40.0), leg_to(*UPPER[0], 40.0)]
        ids = []
        r = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": there_and_back})
        ids.append(r.json()["id"])
        svc.advance(1.0)  # it runs
        assert svc.http.get(f"/missions/{ids[0]}").json()["status"] == "running"
        for _ in range(6):
            svc.advance(1.2)  # the running mission moves on, and its margin with it
            before = forecasts_made(svc)
            r = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": there_and_back})
            assert r.status_code == 201 and r.json()["forecast"]["samples"] == 1000
            assert forecasts_made(svc) - before == 1
            ids.append(r.json()["id"])
        svc.advance(3.0)  # the kept forecasts are older than a read reuses
        before = forecasts_made(svc)
        read = svc.http.get(f"/missions/{ids[2]}").json()
        assert read["forecast"]["samples"] == 1000
        assert forecasts_made(svc) - before == 3  # the running one and two queued
    finally:
        svc.close()
