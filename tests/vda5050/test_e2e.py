"""`ontime serve` supervising two of vda-5050-lib's virtual vehicles through mosquitto:
POST /robots and /missions, the orders on the wire, the vehicles drive them, the missions
complete in the history with their lateness.

The peer is not a real vehicle: it has no acceleration (it drives each edge at a constant
speed, the lesser of its own and the edge's maxSpeed, from the first tick) and stops at
every node. The expected figures account for it: a route of L m takes L / v plus up to a
tick (0.1 s) per edge and the messages' way, whatever ontime's margin (at the factsheet's
0.5 m/s²) expected."""

from __future__ import annotations

import itertools
import math
from typing import Any

import httpx
import pytest

from tests.vda5050.conftest import Capture, Schemas, until

pytestmark = pytest.mark.e2e

TICK_SLACK_S = 0.1  # [s] per edge: the peer starts an edge on its next tick (10 Hz)
WAY_SLACK_S = 1.0  # [s] the messages' way, the service's tick and a loaded machine


def add_vehicle(http: httpx.Client, serial: str, x: float, y: float) -> None:
    body = {
        "id": serial,
        "pose": {"x": x, "y": y},
        "source": "vda5050",
        "vehicle": {"manufacturer": "acme", "serial_number": serial},
    }
    r = http.post("/robots", json=body)
    assert r.status_code == 201, r.text
    assert r.json()["source"] == "vda5050"

    def ready() -> bool:
        v = http.get(f"/robots/{serial}").json()["vehicle"]
        return bool(v["connection"] == "ONLINE" and v["limits_source"] == "factsheet")

    until(f"{serial} online with its factsheet", ready)


def test_two_vehicles_drive_their_orders_and_complete_with_their_lateness(
    make_vehicles: Any, capture: Capture, serve: httpx.Client, schemas: dict[str, Schemas]
) -> None:
    # agv-2 says (and is) slower than its mission needs: it ends late
    make_vehicles(
        [
            {"serialNumber": "agv-1", "x": 0, "y": 0, "theta": 0, "mapId": "open"},
            {"serialNumber": "agv-2", "x": 0, "y": 6, "theta": 0, "mapId": "open", "speedMps": 0.6},
        ]
    )
    add_vehicle(serve, "agv-1", 0, 0)
    add_vehicle(serve, "agv-2", 0, 6)
    assert serve.get("/robots/agv-2").json()["vehicle"]["speed_max_mps"] == 0.6

    routes = {
        "agv-1": [(10.0, 0.0, 12.0), (10.0, 4.0, 8.0)],  # (x, y, duration_s)
        "agv-2": [(10.0, 6.0, 12.0), (10.0, 10.0, 8.0)],
    }
    speeds = {"agv-1": 1.8, "agv-2": 0.6}
    missions = {}
    for rid, route in routes.items():
        body = {
            "robot_id": rid,
            "waypoints": [{"x": x, "y": y, "theta": 0, "duration_s": d} for x, y, d in route],
        }
        r = serve.post("/missions", json=body)
        assert r.status_code == 201, r.text
        missions[rid] = r.json()["id"]

    # the orders on the wire: valid, one node per point and an edge per leg, maxSpeed the
    # vehicle's own speedMax
    orders = until("both orders", lambda: len(capture.of("order")) >= 2 and capture.of("order"))
    for topic, order in orders:
        assert schemas["2.0"].errors("order", order) == []
        rid = topic.split("/")[3]
        assert order["orderId"] == missions[rid]
        assert [n["sequenceId"] for n in order["nodes"]] == [0, 2, 4]
        assert {e["maxSpeed"] for e in order["edges"]} == {speeds[rid]}
    for _, msg in capture.of("instantActions"):
        assert schemas["2.0"].errors("instantActions", msg) == []
    assert capture.of("instantActions"), "the factsheets were requested"

    # the vehicles drive them
    def driving() -> bool:
        robots = {r["id"]: r for r in serve.get("/robots").json()}
        return all(robots[rid]["mode"] == "following" for rid in routes)

    until("both vehicles driving", driving)
    tel = serve.get("/robots/agv-2").json()
    assert tel["margin_s"] is not None and tel["margin_s"] < 0  # at 0.6 m/s it cannot make it

    # ... and complete in the history with their lateness
    done = {}
    for rid, mid in missions.items():
        done[rid] = until(
            f"{mid} completed",
            lambda mid=mid: (
                (m := serve.get(f"/missions/{mid}").json())["status"] == "completed" and m
            ),
        )
    for rid, m in done.items():
        route = [(0.0, 0.0 if rid == "agv-1" else 6.0), *((x, y) for x, y, _ in routes[rid])]
        length = sum(math.dist(a, b) for a, b in itertools.pairwise(route))
        drive_s = length / speeds[rid]
        planned_s = sum(d for _, _, d in routes[rid])
        expected = max(0.0, drive_s - m["deadline_s"])
        assert m["deadline_s"] == pytest.approx(planned_s, abs=0.5)
        slack = 2 * TICK_SLACK_S + WAY_SLACK_S
        assert expected <= m["lateness_s"] <= expected + slack, (rid, m["lateness_s"], expected)
        assert all(leg["actual_end_s"] is not None for leg in m["legs"])
        ends = [leg["actual_end_s"] for leg in m["legs"]]
        assert drive_s <= ends[-1] + 1e-6 <= drive_s + slack + 0.5
    assert done["agv-1"]["lateness_s"] == 0.0
    assert done["agv-2"]["lateness_s"] > 3.0  # 14 m at 0.6 m/s, 20 s planned
    report = serve.get("/history/lateness").json()
    assert report, "the lateness report answers with the vehicles' missions"
    robots = {r["id"]: r for r in serve.get("/robots").json()}
    assert robots["agv-1"]["pose"]["x"] == pytest.approx(10.0, abs=0.01)
    assert robots["agv-1"]["pose"]["y"] == pytest.approx(4.0, abs=0.01)
