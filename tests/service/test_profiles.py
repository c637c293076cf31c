"""The reference speed profile a robot's navigator sets when it re-plans, on the telemetry
stream and in the snapshot: the sim's own breakpoints, as floats, in the message's order."""

from __future__ import annotations

import json
from typing import Any

from service.messages import encode
from tests.service.inprocess import InProcessService

LEGS = [
    {"x": 70.0, "y": 25.0, "theta": 0.0, "duration_s": 40},
    {"x": 50.0, "y": 50.0, "theta": 0.0, "duration_s": 40},
]
# 3 m ahead 8 s after the start, gone 10 s later: the robot waits, then re-plans
WAIT = {"at_s": 8, "ahead_m": 3, "width_m": 0.8, "depth_m": 0.8, "lifetime_s": 10}


def test_a_replan_streams_its_profile_and_the_snapshot_keeps_it(svc: InProcessService) -> None:
    assert svc.http.post("/robots", json={"id": "r1", "pose": {"x": 50, "y": 50}}).is_success
    tel = svc.subscribe("telemetry")
    r = svc.http.post(
        "/missions", json={"robot_id": "r1", "waypoints": LEGS, "disturbances": [WAIT]}
    )
    assert r.status_code == 201, r.text
    mission = r.json()
    texts: list[str] = []

    def profiled() -> bool:
        texts.extend(t for t in tel.drain() if t.startswith('{"type":"profile"'))
        texts[:] = [t for t in texts if '"reason":"reconfigured"' in t]  # (not the start's)
        return bool(texts)

    svc.until(profiled, 60, 1.0)
    text = texts[0]
    msg: dict[str, Any] = json.loads(text)
    assert list(msg) == ["type", "robot_id", "mission_id", "reason", "t_s", "v_mps"]
    assert msg["type"] == "profile" and msg["reason"] == "reconfigured"
    assert msg["robot_id"] == "r1" and msg["mission_id"] == mission["id"]
    t_s, v_mps = msg["t_s"], msg["v_mps"]
    assert len(t_s) == len(v_mps) >= 4
    assert all(type(v) is float for v in [*t_s, *v_mps])  # 40.0, never 40
    assert text == json.dumps(msg, separators=(",", ":"))
    assert t_s[0] > 8.0 and t_s == sorted(t_s) and v_mps[0] == 0.0 and v_mps[-1] == 0.0
    assert {leg["planned_end_s"] for leg in mission["legs"]} <= set(t_s)  # the legs' ends
    assert all(v == round(v, 4) for v in [*t_s, *v_mps])  # the sim's, to 0.1 ms
    kept = svc.fleet.robots["r1"].profile
    assert kept is not None and encode(kept) == text  # what a new client's snapshot sends


def test_a_mission_streams_its_planned_profile_when_it_starts(svc: InProcessService) -> None:
    """The first leg's planned reference profile goes out on the telemetry stream once the
    robot starts (the dashboard draws it as "planned"; it was made, then dropped)."""
    assert svc.http.post("/robots", json={"id": "r1", "pose": {"x": 50, "y": 50}}).is_success
    tel = svc.subscribe("telemetry")
    r = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": LEGS})
    assert r.status_code == 201, r.text
    mission = r.json()
    texts: list[str] = []

    def profiled() -> bool:
        texts.extend(t for t in tel.drain() if t.startswith('{"type":"profile"'))
        return bool(texts)

    svc.until(profiled, 10, 0.5)
    msg: dict[str, Any] = json.loads(texts[0])
    assert msg["reason"] == "planned" and msg["mission_id"] == mission["id"]
    t_s, v_mps = msg["t_s"], msg["v_mps"]
    assert t_s[0] == 0.0 and v_mps[0] == 0.0 and v_mps[-1] == 0.0
    assert {leg["planned_end_s"] for leg in mission["legs"]} <= set(t_s)
