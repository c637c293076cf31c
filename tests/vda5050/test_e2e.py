"""`ontime serve` supervising two of vda-5050-lib's virtual vehicles through mosquitto:
POST /robots and /missions, the orders on the wire, the vehicles drive them, the missions
complete in the history with their lateness.

The peer is not a real vehicle: it has no acceleration (it drives each edge at a constant
speed, the lesser of its own and the edge's maxSpeed, from the first tick) and stops at
every node. The expected figures account for it: a route of L m takes L / v plus up to a
tick (0.1 s) per edge and the messages' way, whatever ontime's margin (at the factsheet's
0.5 m/s²) expected, from the order update that released the route (the traffic rules
release it once they have seen it)."""

from __future__ import annotations

import itertools
import math
import threading
from datetime import datetime
from typing import Any

import httpx
import pytest
from websockets.sync.client import connect

from tests.service.conftest import receive
from tests.vda5050.conftest import Capture, Schemas, add_vehicle, until

pytestmark = pytest.mark.e2e

TICK_SLACK_S = 0.1  # [s] per edge: the peer starts an edge on its next tick (10 Hz)
WAY_SLACK_S = 1.0  # [s] the messages' way, the service's tick and a loaded machine
DECIDER_START_S = 5.0  # [s] bounds the traffic decider's start, at the service's first robot


V_MPS, A_MPS2 = 1.8, 0.5  # the factsheet's speedMax and accelerationMax (= deceleration)
MARGIN_TOL_S = 0.5  # [s] the bound between ontime's margin and the reference


def least_time(dist: float, v0: float) -> float:
    """[s] to rest `dist` [m] ahead from `v0` [m/s] at V_MPS and A_MPS2 (a = d); too near
    to stop at A_MPS2, braking as hard as it takes (the peer stops dead)."""
    a, vm = A_MPS2, V_MPS
    if v0 * v0 >= 2 * a * dist:
        return 2 * dist / v0 if v0 > 0 else 0.0
    peak2 = a * dist + v0 * v0 / 2
    if peak2 <= vm * vm:
        vp = math.sqrt(peak2)
        return (2 * vp - v0) / a
    return (vm - v0) / a + (dist - (2 * vm * vm - v0 * v0) / (2 * a)) / vm + vm / a


class Poses:
    """The pose messages of /ws/telemetry, collected in a thread."""

    def __init__(self, base: str) -> None:
        self.ws = connect(base.replace("http", "ws", 1) + "/ws/telemetry", open_timeout=10)
        self.poses: list[dict[str, Any]] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                msg = receive(self.ws, 0.5)
            except TimeoutError:
                continue
            except Exception:
                return
            self.take(msg)

    def take(self, msg: dict[str, Any]) -> None:
        """One message of the stream: a pose is kept."""
        if msg.get("type") == "pose":
            self.poses.append(msg)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.ws.close()


def reference_margins(
    poses: list[dict[str, Any]], vis: list[dict[str, Any]], deadline_s: float
) -> list[tuple[float, float]]:
    """(ontime's margin, the margin from the vehicle's own last visualization before it)
    for agv-1's route (0, 0) -> (10, 0) -> (10, 4), at the samples where the vehicle drives
    the same edge at its full speed in the visualizations on both sides (its speed jumps at
    a node: the peer has no acceleration)."""
    stamped = sorted((datetime.fromisoformat(m["timestamp"]).timestamp(), m) for m in vis)
    out = []
    for p in poses:
        if p["robot_id"] != "agv-1" or p["margin_s"] is None or p["t_s"] is None:
            continue
        t = datetime.fromisoformat(p["time"]).timestamp()
        before = [(ts, m) for ts, m in stamped if ts <= t]
        after = [(ts, m) for ts, m in stamped if ts > t]
        if not before or not after:
            continue
        (t0, m0), (_, m1) = before[-1], after[0]
        speeds = [math.hypot(m["velocity"]["vx"], m["velocity"]["vy"]) for m in (m0, m1)]
        x, y = m0["agvPosition"]["x"], m0["agvPosition"]["y"]
        x1, y1 = m1["agvPosition"]["x"], m1["agvPosition"]["y"]
        on_first = y < 1e-6 and y1 < 1e-6 and x1 < 9.5
        on_second = x > 10 - 1e-6 and y > 0.5 and y1 < 3.5
        if not (min(speeds) > V_MPS - 1e-6 and (on_first or on_second)):
            continue
        moved = V_MPS * (t - t0)  # extrapolated along the edge
        t_rem = (
            least_time(10.0 - x - moved, V_MPS) + least_time(4.0, 0.0)
            if on_first
            else least_time(4.0 - y - moved, V_MPS)
        )
        out.append((p["margin_s"], deadline_s - (p["t_s"] + t_rem)))
    return out


@pytest.mark.alone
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
    poses = Poses(str(serve.base_url))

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
    poses.close()
    pairs = reference_margins(
        poses.poses, [m for t, m in capture.of("visualization") if "/agv-1/" in t],
        done["agv-1"]["deadline_s"],
    )  # fmt: skip
    assert len(pairs) >= 10, len(pairs)
    worst = max(abs(ours - ref) for ours, ref in pairs)
    print(f"margin against the reference: {len(pairs)} samples, worst {worst:.3f} s")
    assert worst <= MARGIN_TOL_S, [p for p in pairs if abs(p[0] - p[1]) > MARGIN_TOL_S]
    for rid, m in done.items():
        route = [(0.0, 0.0 if rid == "agv-1" else 6.0), *((x, y) for x, y, _ in routes[rid])]
        length = sum(math.dist(a, b) for a, b in itertools.pairwise(route))
        # no grant, no entry: the vehicle drives once an order update has released its
        # route (the traffic rules saw it), not from the mission's start
        sent = [e for e in m["events"] if e["kind"] == "order_sent"]
        assert [e["data"]["order_update_id"] for e in sent] == [0, 1], sent
        released_s = sent[1]["t_s"]
        print(f"{rid}: its route released {released_s:.2f} s after the mission's start")
        # (here the service's first decisions: they start the decider's process, ~1.5 s)
        assert released_s < DECIDER_START_S
        drive_s = released_s + length / speeds[rid]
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
