"""Worker pool mechanics (with the stand-in simulation): records flow, a killed worker is
restarted from its checkpoints, its mission goes on, the fault is recorded."""

from __future__ import annotations

import os
import signal
from collections.abc import Callable

from tests.service.conftest import Server, mission_status, wait_for

FAKE = "tests.service.fakesim:fake_sim"


def test_a_killed_worker_is_restarted_and_its_mission_completes(
    make_server: Callable[..., Server],
) -> None:
    srv = make_server(FAKE, speed=20.0)
    assert srv.http.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": 0}}).status_code == 201
    with srv.ws("/ws/telemetry") as ws:
        assert wait_for(ws, lambda m: True)["type"] == "snapshot"
        body = {
            "robot_id": "r1",
            "waypoints": [
                {"x": 40, "y": 0, "theta": 0, "duration_s": 40},
                {"x": 80, "y": 0, "theta": 0, "duration_s": 40},
            ],
        }
        created = srv.http.post("/missions", json=body)
        assert created.status_code == 201, created.text
        mid = created.json()["id"]
        wait_for(ws, mission_status(mid, "running"))
        wait_for(ws, lambda m: m["type"] == "pose" and (m["t_s"] or 0) > 5)
        health = srv.http.get("/healthz").json()
        worker = next(w for w in health["workers"] if "r1" in w["robots"])
        os.kill(worker["pid"], signal.SIGKILL)
        done = wait_for(ws, mission_status(mid, "completed"))["mission"]
    assert done["lateness_s"] == 0.0
    detail = srv.http.get(f"/missions/{mid}").json()
    faults = [e for e in detail["events"] if e["kind"] == "worker_failed"]
    assert len(faults) == 1
    assert faults[0]["data"]["pid"] == worker["pid"]
    completed = [e for e in detail["events"] if e["kind"] == "mission_completed"]
    assert len(completed) == 1  # the steps repeated after the restart were not recorded twice
    legs = [e for e in detail["events"] if e["kind"] == "leg_completed"]
    assert [e["data"]["index"] for e in legs] == [1, 2]
    again = srv.http.get("/healthz").json()["workers"][worker["index"]]
    assert again["alive"] and again["restarts"] == 1 and again["pid"] != worker["pid"]
