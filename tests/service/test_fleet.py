"""The fleet's logic in process: the real simulation stepped by the test, no server."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from service.fleet.status import ALLOWED, ENDED, MissionStatus, TransitionError, check_transition
from service.hub import Subscription
from service.store.records import disturbance_json
from sim.fabmap import load_map
from sim.runner import simulate
from sim.scenarios import paper_mission
from tests.service.fakesim import fake_sim
from tests.service.inprocess import InProcessService

PAPER_WAYPOINTS = [
    {"x": 50, "y": 50, "theta": 0, "duration_s": 60},
    {"x": 90, "y": 0, "theta": 0, "duration_s": 60},
    {"x": 150, "y": 1, "theta": 0, "duration_s": 60},
]


@pytest.fixture
def svc(tmp_path: Path, history_backend: dict[str, Any]) -> Iterator[InProcessService]:
    s = InProcessService(tmp_path, **history_backend)
    assert s.http.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": 0}}).status_code == 201
    yield s
    s.close()


def post_mission(svc: InProcessService, **extra: Any) -> dict[str, Any]:
    r = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": PAPER_WAYPOINTS, **extra})
    assert r.status_code == 201, r.text
    body: dict[str, Any] = r.json()
    return body


def decoded(sub: Subscription) -> list[dict[str, Any]]:
    """What a slow reader gets: the latest text per slot, one JSON object each."""
    return [json.loads(t) for t in sub.drain()]


def status_of(svc: InProcessService, mission_id: str) -> str:
    status: str = svc.http.get(f"/missions/{mission_id}").json()["status"]
    return status


def test_every_status_change_is_an_allowed_transition() -> None:
    for status in ENDED:
        assert ALLOWED[status] == frozenset()
        with pytest.raises(TransitionError):
            check_transition(status, MissionStatus.RUNNING)
    check_transition(MissionStatus.QUEUED, MissionStatus.RUNNING)
    with pytest.raises(TransitionError):
        check_transition(MissionStatus.RUNNING, MissionStatus.QUEUED)


def test_the_worker_runs_the_plan_the_api_made(svc: InProcessService) -> None:
    m = post_mission(svc)
    live = svc.fleet.missions.live[m["id"]]
    planned = live.plan
    assert live.running  # the start went out and came back within one pump
    assert live.plan is planned  # not planned a second time by the worker
    assert [leg.idx for leg in live.legs] == [1, 2, 3]


def test_a_queued_mission_is_planned_again_from_where_a_cancel_left_the_robot(
    svc: InProcessService,
) -> None:
    first = post_mission(svc, waypoints=[PAPER_WAYPOINTS[0]])  # out to (50, 50)
    back = [{"x": 0, "y": 0, "theta": 0, "duration_s": 100}]  # and back along the same line
    second = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": back}).json()
    assert second["start"] == {"x": 50, "y": 50, "theta": 0}  # planned from the queue's end
    svc.advance(20.0)
    assert svc.http.post(f"/missions/{first['id']}/cancel", json={}).status_code == 200
    svc.until(lambda: status_of(svc, second["id"]) == "running", within_s=5)
    now = svc.http.get(f"/missions/{second['id']}").json()
    start = now["start"]
    assert math.hypot(start["x"] - 50, start["y"] - 50) > 30  # from the robot, not (50, 50)
    assert now["legs"][0]["start"] == start
    assert now["legs"][0]["distance_m"] == pytest.approx(math.hypot(start["x"], start["y"]), 1e-6)


def test_an_obstacle_ahead_near_a_legs_end_stands_on_the_next_leg(svc: InProcessService) -> None:
    post_mission(svc)
    # leg 1 runs from (0, 0) to (50, 50): wait until the robot is 2 m from its end
    svc.until(
        lambda: (
            math.hypot(50 - svc.fleet.robots["r1"].pose.x, 50 - svc.fleet.robots["r1"].pose.y) < 2.0
        ),
        within_s=70,
        step_s=0.1,
    )
    r = svc.http.post("/obstacles", json={"robot_id": "r1", "ahead_m": 3, "depth_m": 0.5})
    assert r.status_code == 201, r.text
    o = r.json()
    # on leg 2, from (50, 50) to (90, 0): on its line, facing along it
    ux, uy = 40 / math.hypot(40, 50), -50 / math.hypot(40, 50)
    across = -(o["x"] - 50) * uy + (o["y"] - 50) * ux
    along = (o["x"] - 50) * ux + (o["y"] - 50) * uy
    assert abs(across) < 1e-6 and 0 < along < 5
    assert o["yaw"] == pytest.approx(math.atan2(-50, 40))


def test_a_stopped_service_interrupts_what_runs_the_same_way_as_a_restart_finds_it(
    tmp_path: Path, history_backend: dict[str, Any]
) -> None:
    svc = InProcessService(tmp_path, **history_backend)
    svc.http.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": 0}})
    running = post_mission(svc)
    queued = post_mission(svc, waypoints=[{"x": 90, "y": 0, "theta": 0, "duration_s": 100}])
    svc.advance(10.0)
    svc.close()  # a clean stop: both end interrupted now
    again = InProcessService(tmp_path, **history_backend)
    try:
        for m in (running, queued):
            got = again.http.get(f"/missions/{m['id']}").json()
            assert got["status"] == "interrupted"
            assert got["reason"].startswith(
                "The service stopped before the mission ended (noticed at "
            )
            assert got["lateness_s"] is None and got["ended_at"] is not None
        ran = again.http.get(f"/missions/{running['id']}").json()
        assert ran["started_at"] <= ran["ended_at"]
        assert ran["t_s"] == pytest.approx(10.0, abs=0.6)  # its last history sample
    finally:
        again.close()


def test_a_paper_scenario_ends_as_offline_and_streams_its_messages(
    svc: InProcessService,
) -> None:
    spec = paper_mission(3)
    offline = simulate(spec, load_map("paper"), seed=0)
    sub = svc.subscribe()
    body = {
        "robot_id": "r1",
        "waypoints": [
            {"x": w.x, "y": w.y, "theta": w.theta, "duration_s": w.duration_s}
            for w in spec.waypoints
        ],
        "disturbances": [disturbance_json(d) for d in spec.disturbances],
        "policy": spec.policy,
    }
    mid = svc.http.post("/missions", json=body).json()["id"]
    # a slow reader keeps the latest state of each mission: queued, then running already
    assert [m["mission"]["status"] for m in decoded(sub) if m["type"] == "mission"] == ["running"]
    svc.until(lambda: status_of(svc, mid) == "completed", within_s=300, step_s=5.0)
    done = svc.http.get(f"/missions/{mid}").json()
    assert done["lateness_s"] == pytest.approx(offline.final_lateness_s, abs=0.05)
    kinds = [e["kind"] for e in done["events"]]
    assert kinds.count("mission_completed") == 1 and "replanned" in kinds
    seen = decoded(sub)
    assert [m["mission"]["status"] for m in seen if m["type"] == "mission"] == ["completed"]
    assert any(m["type"] == "pose" and m["robot_id"] == "r1" for m in seen)


def test_a_killed_worker_resumes_from_its_checkpoint(
    tmp_path: Path, history_backend: dict[str, Any]
) -> None:
    svc = InProcessService(tmp_path, sim=fake_sim, speed=1.0, **history_backend)
    try:
        svc.http.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": 0}})
        body = {
            "robot_id": "r1",
            "waypoints": [
                {"x": 40, "y": 0, "theta": 0, "duration_s": 40},
                {"x": 80, "y": 0, "theta": 0, "duration_s": 40},
            ],
        }
        mid = svc.http.post("/missions", json=body).json()["id"]
        svc.advance(5.5)
        svc.backend.kill(0)
        svc.until(lambda: status_of(svc, mid) == "completed", within_s=80, step_s=1.0)
        detail = svc.http.get(f"/missions/{mid}").json()
        kinds = [e["kind"] for e in detail["events"]]
        assert kinds.count("worker_failed") == 1
        assert kinds.count("mission_completed") == 1  # repeated steps were not recorded twice
        assert [e["data"]["index"] for e in detail["events"] if e["kind"] == "leg_completed"] == [
            1,
            2,
        ]
        assert svc.http.get("/healthz").json()["workers"][0]["restarts"] == 1
    finally:
        svc.close()


def test_the_apis_statuses_are_the_lifecycles() -> None:
    from typing import get_args

    from service.schemas import MissionStatus as ApiStatus

    assert set(get_args(ApiStatus)) == {s.value for s in MissionStatus}
