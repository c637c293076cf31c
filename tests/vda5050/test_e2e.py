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
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import paho.mqtt.client as mqtt
import pytest

from tests.service.conftest import free_port
from tests.vda5050.conftest import Broker, Schemas

pytestmark = pytest.mark.e2e

REPO = Path(__file__).resolve().parents[2]
BOUND_S = 90.0  # [s] only stops a broken test from hanging
TICK_SLACK_S = 0.1  # [s] per edge: the peer starts an edge on its next tick (10 Hz)
WAY_SLACK_S = 1.0  # [s] the messages' way, the service's tick and a loaded machine


class Capture:
    """A test's own MQTT subscriber: what ontime publishes to the vehicles."""

    def __init__(self, broker: Broker) -> None:
        self.messages: list[tuple[str, dict[str, Any]]] = []
        self.lock = threading.Lock()
        self.client = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="test-capture")
        self.client.on_message = self._on_message
        self.client.connect(broker.host, broker.port)
        self.client.subscribe([("uagv/+/+/+/order", 1), ("uagv/+/+/+/instantActions", 1)])
        self.client.loop_start()

    def _on_message(self, _c: object, _u: object, msg: mqtt.MQTTMessage) -> None:
        with self.lock:
            self.messages.append((msg.topic, json.loads(msg.payload)))

    def of(self, topic_end: str) -> list[tuple[str, dict[str, Any]]]:
        with self.lock:
            return [(t, m) for t, m in self.messages if t.endswith("/" + topic_end)]

    def close(self) -> None:
        self.client.loop_stop()
        self.client.disconnect()


@pytest.fixture
def capture(broker: Broker) -> Iterator[Capture]:
    c = Capture(broker)
    yield c
    c.close()


@pytest.fixture
def serve(tmp_path: Path, broker: Broker) -> Iterator[httpx.Client]:
    """`ontime serve --mqtt-url` on a free port, on the open map, stopped after."""
    port = free_port()
    log = (tmp_path / "serve.log").open("w")
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "cli.main", "serve", "--port", str(port),
            "--db", str(tmp_path / "ontime.db"), "--no-dashboard", "--workers", "1",
            "--forecast-workers", "0", "--map", "open", "--mqtt-url", broker.url,
            "--log-level", "warning",
        ],
        cwd=REPO,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        stdout=log,
        stderr=subprocess.STDOUT,
    )  # fmt: skip
    http = httpx.Client(base_url=f"http://127.0.0.1:{port}", timeout=30)
    try:
        deadline = time.monotonic() + BOUND_S
        while True:
            assert proc.poll() is None, (tmp_path / "serve.log").read_text()
            try:
                if http.get("/healthz").status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert time.monotonic() < deadline, "ontime serve did not start"
            time.sleep(0.1)
        yield http
    finally:
        http.close()
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def until(what: str, probe: Any) -> Any:
    """Poll `probe` until it returns something true (bounded by BOUND_S)."""
    deadline = time.monotonic() + BOUND_S
    while True:
        got = probe()
        if got:
            return got
        assert time.monotonic() < deadline, f"never: {what}"
        time.sleep(0.1)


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
