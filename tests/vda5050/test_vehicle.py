"""A vehicle's messages as the workers' records: its margin from its own motion and limits,
extrapolated between messages and standing still once stale, and its mission's end."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import msgspec
import pytest

from service.vda5050.grants import extend
from service.vda5050.ids import VehicleId
from service.vda5050.messages import Factsheet, State
from service.vda5050.vehicle import RunningOrder, Vehicle
from service.workers.protocol import EventRec, StartFailedRec, TelemetryRec
from sim.planning import plan_mission
from sim.types import MissionSpec, Pose, Waypoint

RECORDED: dict[str, dict[str, Any]] = json.loads(
    (Path(__file__).parent / "recorded.json").read_text()
)
PLAN = plan_mission(MissionSpec(Pose(0, 0, 0), (Waypoint(10, 0, 0, 20), Waypoint(10, 5, 0, 12))))
T0 = 100.0  # [s] world time the order goes out
A = 0.5  # [m/s²] the factsheet's acceleration and deceleration
V = 1.8  # [m/s] its speed


def state(**changes: Any) -> State:
    msg = copy.deepcopy(RECORDED["state_driving"])
    msg["orderId"] = "m-1"  # the order of `vehicle()`
    msg.update(changes)
    return msgspec.json.decode(json.dumps(msg), type=State)


def at(x: float, y: float, vx: float, **changes: Any) -> State:
    pos = {"x": x, "y": y, "theta": 0.0, "mapId": "open", "positionInitialized": True}
    return state(agvPosition=pos, velocity={"vx": vx, "vy": 0.0, "omega": 0.0}, **changes)


def vehicle() -> tuple[Vehicle, RunningOrder]:
    v = Vehicle("agv-1", VehicleId("acme", "agv-1"), "open")
    v.on_factsheet(msgspec.json.decode(json.dumps(RECORDED["factsheet"]), type=Factsheet), T0)
    order = RunningOrder.of_plan("m-1", PLAN, T0 + 32.0, T0, V)
    v.started(order, Pose(0, 0, 0))
    assert extend(order, None, (0, 0.0)) == 0  # no traffic in the way: the whole route released
    return v, order


def least_time(dist: float, v0: float) -> float:
    """[s] to rest `dist` [m] ahead from `v0` [m/s] at V, A (a = d), written out."""
    peak2 = A * dist + v0 * v0 / 2  # the peak of a triangle: (vp² - v0²)/2a + vp²/2a = dist
    if peak2 <= V * V:
        vp = math.sqrt(peak2)
        return (vp - v0) / A + vp / A
    cruise = dist - (V * V - v0 * v0) / (2 * A) - V * V / (2 * A)
    return (V - v0) / A + cruise / V + V / A


def margin_of(v: Vehicle, now: float) -> float:
    found = v.margin(now)
    assert found is not None
    return found[0]


def test_the_limits_and_interval_come_from_the_factsheet() -> None:
    v, _ = vehicle()
    lim, source = v.limits
    assert (lim.v_mps, lim.a_mps2, lim.d_mps2, source) == (1.8, 0.5, 0.5, "factsheet")
    assert v.stale_after_s == pytest.approx(0.6)  # three 0.2 s visualizations < 1 s state
    bare = Vehicle("agv-2", VehicleId("acme", "agv-2"), "open")
    assert bare.limits[1] == "default"


def test_the_margin_is_the_deadline_less_the_least_time_from_the_reported_motion() -> None:
    v, _ = vehicle()
    v.on_state(at(4.0, 0.2, 1.0, driving=True), T0 + 3.0)
    expected = 32.0 - (3.0 + least_time(6.0, 1.0) + least_time(5.0, 0.0))
    assert margin_of(v, T0 + 3.0) == pytest.approx(expected, abs=1e-9)
    # between messages the position moves on at the reported speed
    later = 32.0 - (3.1 + least_time(5.9, 1.0) + least_time(5.0, 0.0))
    assert margin_of(v, T0 + 3.1) == pytest.approx(later, abs=1e-9)


def test_a_stale_vehicle_counts_as_standing_still_and_its_margin_falls() -> None:
    v, _ = vehicle()
    v.on_state(at(4.0, 0.0, 1.0, driving=True), T0 + 3.0)
    assert not v.stale(T0 + 3.5)
    assert v.stale(T0 + 3.7)
    standing = least_time(6.0, 0.0) + least_time(5.0, 0.0)
    assert margin_of(v, T0 + 4.0) == pytest.approx(32.0 - (4.0 + standing), abs=1e-9)
    assert margin_of(v, T0 + 9.0) - margin_of(v, T0 + 4.0) == pytest.approx(-5.0)
    (rec,) = v.telemetry(T0 + 9.0)
    assert isinstance(rec, TelemetryRec)
    assert rec.telemetry.speed_mps == 0.0
    assert rec.telemetry.margin_s == pytest.approx(margin_of(v, T0 + 9.0))


def test_a_paused_vehicle_counts_as_standing_still() -> None:
    v, _ = vehicle()
    v.on_state(at(4.0, 0.0, 0.0, driving=False, paused=True), T0 + 3.0)
    standing = least_time(6.0, 0.0) + least_time(5.0, 0.0)
    assert margin_of(v, T0 + 3.2) == pytest.approx(32.0 - (3.2 + standing), abs=1e-9)
    (rec,) = v.telemetry(T0 + 3.2)
    assert isinstance(rec, TelemetryRec) and rec.telemetry.mode == "waiting"


def test_nodes_reached_end_the_legs_and_the_last_one_the_mission() -> None:
    v, _ = vehicle()
    out = v.on_state(at(10.0, 0.0, 0.0, driving=True, lastNodeSequenceId=2), T0 + 6.0)
    events = [r for r in out if isinstance(r, EventRec)]
    assert [(e.kind, e.data["index"]) for e in events] == [("leg_completed", 1)]
    assert events[0].data["actual_end_s"] == pytest.approx(6.0)
    assert events[0].data["lateness_s"] == pytest.approx(6.0 - 20.0)
    late = T0 + 40.0
    out = v.on_state(
        at(10.0, 5.0, 0.0, driving=False, lastNodeSequenceId=4, nodeStates=[], edgeStates=[]),
        late,
    )
    kinds = [r.kind for r in out if isinstance(r, EventRec)]
    assert kinds == ["leg_completed", "mission_completed"]
    done = next(r for r in out if isinstance(r, EventRec) and r.kind == "mission_completed")
    assert done.data["final_lateness_s"] == pytest.approx(40.0 - 32.0)
    assert v.order is None
    tel = [r for r in out if isinstance(r, TelemetryRec)]
    assert tel and tel[-1].telemetry.mission_id is None


def test_the_records_count_up_as_a_workers_steps_do() -> None:
    v, _ = vehicle()
    ks = []
    for i in range(5):
        for rec in v.on_state(at(1.0 + i, 0.0, 1.0, driving=True), T0 + 1.0 + i):
            ks.append(rec.k)  # type: ignore[union-attr]
    assert ks == sorted(ks) and len(set(ks)) == len(ks)


def test_an_order_the_vehicle_refuses_fails_the_mission() -> None:
    v, _ = vehicle()
    refusal = {
        "errorType": "validationError",
        "errorLevel": "WARNING",
        "errorDescription": "invalid order",
    }
    out = v.on_state(state(orderId="", errors=[refusal]), T0 + 0.2)
    failed = [r for r in out if isinstance(r, StartFailedRec)]
    assert len(failed) == 1 and failed[0].mission_id == "m-1"
    assert "validationError" in failed[0].message
    assert v.order is None


def test_a_vehicle_that_lost_its_order_gets_the_rest_of_the_route() -> None:
    v, order = vehicle()
    v.on_state(at(10.0, 0.0, 0.0, driving=True, lastNodeSequenceId=2), T0 + 6.0)
    assert order.legs_done == 1
    # its process restarted: it stands at (2, 1), idle, without the order
    v.on_state(at(2.0, 1.0, 0.0, driving=False, orderId="", lastNodeSequenceId=0), T0 + 8.0)
    assert v.lost_order
    assert v.resend() == "m-1-2"
    assert [p.legs_done for p in order.base] == [1] and extend(order, None, (0, 0.0)) == 0
    assert order.legs[1].length_m == pytest.approx(math.hypot(8.0, 4.0))
    # the new order's first edge is the mission's second leg
    out = v.on_state(
        at(10.0, 5.0, 0.0, driving=False, orderId="m-1-2", lastNodeSequenceId=2, nodeStates=[]),
        T0 + 20.0,
    )
    kinds = [r.kind for r in out if isinstance(r, EventRec)]
    assert kinds == ["leg_completed", "mission_completed"]
