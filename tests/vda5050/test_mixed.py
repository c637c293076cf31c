"""A mixed fleet through `ontime serve` and mosquitto: a simulated robot and one of
vda-5050-lib's virtual vehicles meet head on in the paper map's narrow aisle. The traffic
rules decide for both; the simulated robot, in the aisle when the vehicle's mission begins,
goes first, and the vehicle's base is never released into the stretch the robot holds: it
waits short of the aisle at the end of its base, and an order update releases the rest
once the robot is through. Both missions complete, and no two chassis come inside the
protective field."""

from __future__ import annotations

import itertools
import math
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import pytest

from sim.shared import point_segment_distance
from sim.traffic import TrafficParams
from tests.vda5050.conftest import Broker, Capture, Schemas, add_vehicle, served, until
from tests.vda5050.test_e2e import Poses

pytestmark = pytest.mark.e2e

P, Q = (50.0, 50.0), (90.0, 0.0)  # the paper map's narrow aisle
AISLE_M = math.dist(P, Q)
MOUTH_M = 1.0  # [m] within this of Q, a point is at the aisle's mouth the robot turns at
DONE_BOUND_S = 400.0  # [s] only stops a broken test from hanging


def in_aisle(x: float, y: float) -> bool:
    """Inside the narrow aisle: near its centre line, between its ends."""
    ux, uy = (P[0] - Q[0]) / AISLE_M, (P[1] - Q[1]) / AISLE_M
    along = (x - Q[0]) * ux + (y - Q[1]) * uy
    lateral = abs(-(x - Q[0]) * uy + (y - Q[1]) * ux)
    return lateral < 1.0 and MOUTH_M < along < AISLE_M - MOUTH_M


def unix(iso: str) -> float:
    return datetime.fromisoformat(iso).timestamp()


class Streams(Poses):
    """`Poses`, and the traffic messages (who holds which stretch) with the wall time
    [s] each came."""

    def __init__(self, base: str) -> None:
        self.traffic: list[tuple[float, dict[str, Any]]] = []
        super().__init__(base)

    def take(self, msg: dict[str, Any]) -> None:
        super().take(msg)
        if msg.get("type") == "traffic":
            self.traffic.append((time.time(), msg))


def _crosses(a0: Any, a1: Any, b0: Any, b1: Any) -> bool:
    def side(p: Any, q: Any, r: Any) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    return side(a0, a1, b0) * side(a0, a1, b1) < 0 and side(b0, b1, a0) * side(b0, b1, a1) < 0


def polyline_gap(a: list[Any], b: list[Any]) -> float:
    """[m] the least distance between two polylines (a single point is one)."""
    sa = list(itertools.pairwise(a)) or [(a[0], a[0])]
    sb = list(itertools.pairwise(b)) or [(b[0], b[0])]
    best = math.inf
    for a0, a1 in sa:
        for b0, b1 in sb:
            if _crosses(a0, a1, b0, b1):
                return 0.0
            for p, (q0, q1) in ((a0, (b0, b1)), (a1, (b0, b1)), (b0, (a0, a1)), (b1, (a0, a1))):
                best = min(best, point_segment_distance(p[0], p[1], q0[0], q0[1], q1[0], q1[1]))
    return best


def pose_of(http: httpx.Client, rid: str) -> tuple[float, float]:
    pose = http.get(f"/robots/{rid}").json()["pose"]
    return pose["x"], pose["y"]


def _wp(x: float, y: float, d: float) -> dict[str, float]:
    return {"x": x, "y": y, "theta": 0.0, "duration_s": d}


def test_a_vehicle_and_a_simulated_robot_meet_in_the_aisle_and_the_reservation_holds(
    tmp_path: Path,
    broker: Broker,
    make_vehicles: Any,
    capture: Capture,
    schemas: dict[str, Schemas],
) -> None:
    make_vehicles([{"serialNumber": "agv-1", "x": 96, "y": -1, "theta": 3.0, "mapId": "paper"}])
    with served(tmp_path, broker, "paper") as serve:
        add_vehicle(serve, "agv-1", 96, -1)
        r = serve.post("/robots", json={"id": "a", "pose": {"x": 50, "y": 56, "theta": -1.57}})
        assert r.status_code == 201, r.text
        poses = Streams(str(serve.base_url))
        missions = {}
        for rid, wps in (
            ("a", [_wp(*P, 15), _wp(*Q, 70), _wp(90, -8, 15)]),
            ("agv-1", [_wp(*Q, 15), _wp(*P, 85), _wp(44, 56, 15)]),
        ):
            if rid == "agv-1":  # once the robot holds the aisle and is in it
                until("the robot in the aisle", lambda: in_aisle(*pose_of(serve, "a")))
            m = serve.post("/missions", json={"robot_id": rid, "waypoints": wps})
            assert m.status_code == 201, m.text
            missions[rid] = m.json()["id"]
        done = {
            rid: until(
                f"{mid} completed",
                lambda mid=mid: (
                    (m := serve.get(f"/missions/{mid}").json())["status"] == "completed" and m
                ),
                DONE_BOUND_S,
            )
            for rid, mid in missions.items()
        }
        metrics = serve.get("/metrics").text
        poses.close()

    # every order ontime published is valid, and the vehicle's are one order and its updates
    orders = [m for t, m in capture.of("order") if "/agv-1/" in t]
    for msg in orders:
        assert schemas["2.0"].errors("order", msg) == []
    for _, msg in capture.of("instantActions"):
        assert schemas["2.0"].errors("instantActions", msg) == []
    assert {m["orderId"] for m in orders} == {missions["agv-1"]}
    assert [m["orderUpdateId"] for m in orders] == list(range(len(orders)))
    for before, after in itertools.pairwise(orders):
        end = [n for n in before["nodes"] if n["released"]][-1]
        first = after["nodes"][0]
        assert (first["nodeId"], first["sequenceId"]) == (end["nodeId"], end["sequenceId"])

    def released_to(msg: dict[str, Any]) -> dict[str, Any]:
        return [n for n in msg["nodes"] if n["released"]][-1]["nodePosition"]  # type: ignore[no-any-return]

    def enters(msg: dict[str, Any]) -> bool:
        """The base reaches the aisle's mouth, or into it, or beyond."""
        for n in msg["nodes"]:
            x, y = n["nodePosition"]["x"], n["nodePosition"]["y"]
            if n["released"] and (math.dist((x, y), Q) < MOUTH_M or in_aisle(x, y) or x < Q[0]):
                return True
        return False

    entry = next(m for m in orders if enters(m))
    entry_t = unix(entry["timestamp"])
    a_in = [
        unix(p["time"]) for p in poses.poses if p["robot_id"] == "a" and in_aisle(p["x"], p["y"])
    ]
    assert a_in, "the simulated robot drove through the aisle"
    # the reservation held: the vehicle's base reached the aisle only once the robot was out
    assert entry_t > max(a_in), (entry_t - max(a_in), released_to(entry))
    held = [m for m in orders if not enters(m) and unix(m["timestamp"]) <= max(a_in)]
    assert held and any(
        math.dist(Q, (released_to(m)["x"], released_to(m)["y"])) >= MOUTH_M for m in held
    )
    # ... and the vehicle waited: its own states put it in the aisle after the robot only
    vis = [m for t, m in capture.of("visualization") if "/agv-1/" in t]
    v_in = [
        unix(m["timestamp"]) for m in vis if in_aisle(m["agvPosition"]["x"], m["agvPosition"]["y"])
    ]
    assert v_in, "the vehicle drove through the aisle"
    assert min(v_in) > max(a_in)
    waited = [
        m for m in vis
        if unix(m["timestamp"]) < max(a_in) and m["agvPosition"]["x"] > Q[0]
        and math.hypot(m["velocity"]["vx"], m["velocity"]["vy"]) < 1e-6
    ]  # fmt: skip
    assert waited, "it stood short of the aisle while the robot was in it"
    # what each order released lies clear of the stretch the robot held when it was sent
    # (as the streams last showed it), by 0.5 m at least
    gaps = []
    for msg in orders:
        t = unix(msg["timestamp"])
        shown = [m for at, m in poses.traffic if at <= t]
        holds = [
            r["path"] for r in (shown[-1]["reservations"] if shown else []) if r["robot_id"] == "a"
        ]
        released = [
            (n["nodePosition"]["x"], n["nodePosition"]["y"]) for n in msg["nodes"] if n["released"]
        ]
        if holds and len(released) > 1:
            gaps.append(polyline_gap(released, holds[0]))
    assert gaps, "an order went out while the robot held a stretch"
    assert min(gaps) >= 0.5, gaps

    # both missions complete; the robot never waited for the vehicle
    assert {rid: m["status"] for rid, m in done.items()} == {"a": "completed", "agv-1": "completed"}
    a_waits = {e["data"]["for_robot"] for e in done["a"]["events"] if e["kind"] == "yield_started"}
    assert a_waits <= {""}, a_waits
    sent = [e for e in done["agv-1"]["events"] if e["kind"] == "order_sent"]
    assert [e["data"]["order_update_id"] for e in sent] == list(range(len(orders)))
    # the vehicle's wait is a wait for the robot, as a simulated robot's is: its events,
    # and its lateness booked to the robot
    v_events = done["agv-1"]["events"]
    starts = [e["data"] for e in v_events if e["kind"] == "yield_started"]
    ends = [e["data"] for e in v_events if e["kind"] == "yield_ended"]
    assert starts and {d["for_robot"] for d in starts} == {"a"}, starts
    assert len(ends) == len(starts) and all(d["delay_s"] > 0 for d in ends), ends
    causes = {c["cause"]: c["lateness_share_s"] for c in done["agv-1"]["causes"]}
    if done["agv-1"]["lateness_s"] > 0:
        assert causes.get("robot:a", 0) > 0, causes

    # no two chassis came inside the protective field (the service's least gap since start)
    least = next(
        float(line.split()[-1])
        for line in metrics.splitlines()
        if line.startswith("ontime_robot_gap_least_meters ")
    )
    print(f"released clear of the robot's stretch by {min(gaps):.2f} m at least")
    print(f"orders {len(orders)}, vehicle entered {entry_t - max(a_in):.2f} s after the "
          f"robot left the aisle, least gap {least:.3f} m")  # fmt: skip
    assert least >= TrafficParams().field_m, least
