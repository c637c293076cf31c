"""A queued mission after a cancel: checked again from where the robot really stopped."""

from __future__ import annotations

from collections.abc import Callable

from tests.service.conftest import Server, mission_status, wait_for


def test_a_queued_mission_that_no_longer_fits_after_a_cancel_fails_with_its_reason(
    make_server: Callable[..., Server],
) -> None:
    srv = make_server(speed=20.0)
    r = srv.http.post("/robots", json={"id": "amr-1", "pose": {"x": 0, "y": 0, "theta": 0}})
    assert r.status_code == 201, r.text
    out = [{"x": 50, "y": 50, "theta": 0, "duration_s": 60}]
    # from (50, 50), where the first mission ends, the second runs down the aisle to (90, 0);
    # from the robot's start it would cut through the etch and wet bench rows
    down = [{"x": 90, "y": 0, "theta": 0, "duration_s": 120}]
    with srv.ws("/ws/telemetry") as ws:
        assert wait_for(ws, lambda m: True)["type"] == "snapshot"
        first = srv.http.post("/missions", json={"robot_id": "amr-1", "waypoints": out}).json()
        second = srv.http.post("/missions", json={"robot_id": "amr-1", "waypoints": down})
        assert second.status_code == 201, second.text
        second_id = second.json()["id"]
        wait_for(ws, mission_status(first["id"], "running"))
        wait_for(
            ws,
            lambda m: m["type"] == "pose" and (m.get("t_s") or 0.0) > 4.0,
        )
        assert srv.http.post(f"/missions/{first['id']}/cancel", json={}).status_code == 200
        wait_for(ws, mission_status(second_id, "failed"))
    failed = srv.http.get(f"/missions/{second_id}").json()
    assert failed["status"] == "failed"
    assert "runs through equipment" in failed["reason"]
    assert "actual pose" in failed["reason"]
    events = [e for e in failed["events"] if e["kind"] == "mission_failed"]
    assert len(events) == 1
    assert events[0]["data"]["reason"] == failed["reason"]
    assert events[0]["data"]["problems"][0]["field"] == "waypoints[0]"
    robot = srv.http.get("/robots/amr-1").json()
    assert robot["mission_id"] is None  # it stays where the cancel left it
