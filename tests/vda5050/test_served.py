"""`ontime serve --mqtt-url` against the disturbances a real fleet brings: a pause sent by
someone else, a vehicle whose process dies and comes back, malformed and out-of-order
messages; and POST /robots's answers to bad vehicles."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from datetime import datetime
from typing import Any

import httpx
import pytest

from tests.service.conftest import Server
from tests.vda5050.conftest import Broker, Capture, Schemas, add_vehicle, publish, until

pytestmark = pytest.mark.e2e

AGV = {"serialNumber": "agv-1", "x": 0, "y": 0, "theta": 0, "mapId": "open"}
PAUSE_S = 20.0  # [s] the disturbance: how long the test holds the vehicle paused


def mission(http: httpx.Client, x: float, duration_s: float) -> str:
    body = {"robot_id": "agv-1", "waypoints": [{"x": x, "y": 0, "theta": 0, "duration_s": 10}]}
    body["waypoints"][0]["duration_s"] = duration_s
    r = http.post("/missions", json=body)
    assert r.status_code == 201, r.text
    mid: str = r.json()["id"]
    return mid


def instant(broker: Broker, action: str, header_id: int) -> None:
    """An instant action from someone other than ontime (an operator's panel, say)."""
    actions = [{"actionType": action, "actionId": f"test-{header_id}", "blockingType": "HARD"}]
    msg = {
        "headerId": header_id,
        "timestamp": datetime.now().astimezone().isoformat(),
        "version": "2.0.0",
        "manufacturer": "acme",
        "serialNumber": "agv-1",
        "actions": actions,
        "instantActions": actions,  # the name vda-5050-lib 1.4.0 reads
    }
    publish(broker, [("uagv/v2/acme/agv-1/instantActions", json.dumps(msg).encode())])


def alerts_of(http: httpx.Client, kind: str) -> list[dict[str, Any]]:
    found: list[dict[str, Any]] = http.get("/alerts", params={"type": kind}).json()["alerts"]
    return found


@pytest.mark.alone
def test_a_pause_lowers_the_margin_by_its_length_and_raises_margin_negative_in_time(
    make_vehicles: Any, broker: Broker, serve: httpx.Client
) -> None:
    make_vehicles([AGV])
    add_vehicle(serve)
    mid = mission(serve, 30.0, 36.0)  # 30 m at 1.8 m/s: 16.7 s of driving in 36 s
    robot = until(
        "driving 5 m in",
        lambda: (
            (r := serve.get("/robots/agv-1").json())["mode"] == "following"
            and r["pose"]["x"] > 5.0
            and r
        ),
    )
    before = robot["margin_s"]
    assert 5.0 < before < PAUSE_S  # the pause will make it late
    paused_at = time.monotonic()
    instant(broker, "startPause", 1)
    until("paused", lambda: serve.get("/robots/agv-1").json()["mode"] == "waiting")
    time.sleep(max(0.0, paused_at + PAUSE_S - time.monotonic()))  # 20 s after the first
    instant(broker, "stopPause", 2)
    after = until(
        "driving again",
        lambda: (r := serve.get("/robots/agv-1").json())["mode"] == "following" and r,
    )["margin_s"]
    assert after - before == pytest.approx(-PAUSE_S, abs=1.0)
    (negative,) = [a for a in alerts_of(serve, "margin_negative") if a["mission_id"] == mid]
    m = serve.get(f"/missions/{mid}").json()
    assert negative["t_s"] < m["deadline_s"]  # warned before the deadline passed
    until("completed", lambda: serve.get(f"/missions/{mid}").json()["status"] == "completed")


def test_a_killed_vehicle_raises_an_alert_and_comes_back_to_finish(
    make_vehicles: Any, capture: Capture, serve: httpx.Client, schemas: dict[str, Schemas]
) -> None:
    vehicles = make_vehicles([AGV])
    add_vehicle(serve)
    mid = mission(serve, 20.0, 30.0)
    until("driving", lambda: serve.get("/robots/agv-1").json()["mode"] == "following")
    killed = time.time()
    vehicles.kill()  # SIGKILL: the broker sends its last will, CONNECTIONBROKEN
    (alert,) = until("an alert", lambda: alerts_of(serve, "vehicle_offline"))
    assert alert["robot_id"] == "agv-1" and alert["mission_id"] == mid
    assert "CONNECTIONBROKEN" in alert["message"]
    state_interval_s = 1.0
    raised = datetime.fromisoformat(alert["time"]).timestamp()
    assert raised - killed <= 2 * state_interval_s
    robot = serve.get("/robots/agv-1").json()
    assert robot["vehicle"]["connection"] == "CONNECTIONBROKEN"
    assert robot["vehicle"]["stale"] is True
    # standing still as far as ontime knows: the margin keeps falling
    first = serve.get("/robots/agv-1").json()["margin_s"]
    later = until(
        "the margin falls",
        lambda: (m := serve.get("/robots/agv-1").json()["margin_s"]) < first - 0.5 and m,
    )
    assert later < first
    events = serve.get(f"/missions/{mid}").json()["events"]
    assert "vehicle_offline" in [e["kind"] for e in events]

    vehicles.start()  # the same vehicle comes back
    until("resumed", lambda: alerts_of(serve, "vehicle_resumed"))
    until(
        "online again",
        lambda: serve.get("/robots/agv-1").json()["vehicle"]["connection"] == "ONLINE",
    )
    assert serve.get("/robots/agv-1").json()["vehicle"]["stale"] is False
    # it came back without its order (the peer forgets it): the rest of the route again
    resent = until(
        "the order again",
        lambda: [m for _, m in capture.of("order") if m["orderId"] == f"{mid}-2"],
    )
    assert schemas["2.0"].errors("order", resent[0]) == []
    first = resent[0]["nodes"][0]["nodePosition"]
    assert (first["x"], first["y"]) == (0, 0)  # where the restarted peer stands
    assert resent[0]["nodes"][-1]["nodePosition"]["x"] == 20.0
    done = until(
        "completed",
        lambda: (m := serve.get(f"/missions/{mid}").json())["status"] == "completed" and m,
    )
    sent = [e for e in done["events"] if e["kind"] == "order_sent"]
    # each order its start alone, then an update (the traffic rules saw its route) with the
    # rest: the new order's base begins where the peer stands, not where the old one was
    assert [(e["data"]["order_id"], e["data"]["order_update_id"]) for e in sent] == [
        (mid, 0),
        (mid, 1),
        (f"{mid}-2", 0),
        (f"{mid}-2", 1),
    ]


def test_malformed_and_out_of_order_messages_are_counted_and_change_nothing(
    make_vehicles: Any, broker: Broker, serve: httpx.Client
) -> None:
    make_vehicles([AGV])
    add_vehicle(serve)
    mid = mission(serve, 8.0, 12.0)
    until("completed", lambda: serve.get(f"/missions/{mid}").json()["status"] == "completed")
    before_robot = serve.get("/robots/agv-1").json()
    # the history as it settles after the completion (the writer's rows land in batches)
    seen: list[Any] = [None]

    def settled() -> Any:
        now = serve.get("/missions").json()
        same = now == seen[0]
        seen[0] = now
        time.sleep(0.3)
        return same and now

    before_missions = until("the history settled", settled)
    topic = "uagv/v2/acme/agv-1/state"
    old = {
        "headerId": 0,
        "timestamp": "2020-01-01T00:00:00.00Z",
        "version": "2.0.0",
        "manufacturer": "acme",
        "serialNumber": "agv-1",
        "orderId": mid,
        "orderUpdateId": 0,
        "lastNodeId": "x",
        "lastNodeSequenceId": 0,
        "driving": True,
        "agvPosition": {"x": 99.0, "y": 99.0, "theta": 0.0, "mapId": "open"},
        "velocity": {"vx": 1.0, "vy": 0.0, "omega": 0.0},
    }
    bad: list[tuple[str, bytes]] = [
        (topic, b"{not json"),
        (topic, b"\xff\xfe"),
        (topic, json.dumps({**old, "driving": "yes"}).encode()),
        (topic, json.dumps({**old, "version": "3.0.0"}).encode()),
        ("uagv/v1/acme/agv-1/state", json.dumps(old).encode()),
        ("uagv/v2/acme/agv-404/state", json.dumps({**old, "serialNumber": "agv-404"}).encode()),
        (topic, json.dumps(old).encode()),  # an old timestamp: out of order
        ("uagv/v2/acme/agv-1/visualization", json.dumps(old).encode()),
    ]
    rounds = 25
    publish(broker, bad * rounds)
    metrics = until(
        "all counted",
        lambda: (
            (text := serve.get("/metrics").text)
            and refused(text, "out_of_order") >= 2 * rounds
            and refused(text, "malformed") >= 3 * rounds
            and text
        ),
    )
    assert refused(metrics, "wrong_version") >= 2 * rounds
    assert refused(metrics, "unknown_vehicle") >= rounds
    for path in ("/robots", "/missions", "/alerts", "/healthz", f"/missions/{mid}"):
        assert serve.get(path).status_code == 200
    after_robot = serve.get("/robots/agv-1").json()
    assert after_robot["pose"] == before_robot["pose"]
    assert serve.get("/missions").json() == before_missions
    trace = serve.get(f"/missions/{mid}/trace").json()
    assert all(abs(s["x"]) < 20 and abs(s["y"]) < 20 for s in trace["samples"])


def refused(metrics: str, reason: str) -> float:
    for line in metrics.splitlines():
        if line.startswith(f'ontime_vda5050_messages_refused_total{{reason="{reason}"}}'):
            return float(line.split()[-1])
    return 0.0


def test_post_robots_refuses_a_bad_vehicle_with_a_message_and_a_cancel_goes_out(
    make_vehicles: Any,
    capture: Capture,
    serve: httpx.Client,
    schemas: dict[str, Schemas],
    make_server: Callable[..., Server],
) -> None:
    make_vehicles([AGV])
    cases: list[tuple[dict[str, Any], int, str]] = [
        ({"source": "vda5050"}, 422, "needs vehicle"),
        ({"vehicle": {"manufacturer": "acme", "serial_number": "x"}}, 422, "goes with source"),
        ({"source": "vda5050", "vehicle": {"manufacturer": "a/b", "serial_number": "x"}}, 422, ""),
        ({"source": "vda5050", "vehicle": {"manufacturer": "acme", "serial_number": ""}}, 422, ""),
        ({"source": "mqtt", "vehicle": {"manufacturer": "a", "serial_number": "x"}}, 422, ""),
    ]
    for extra, status, words in cases:
        r = serve.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": 0}, **extra})
        assert r.status_code == status, (extra, r.text)
        assert words in r.text
    add_vehicle(serve)
    twin = {
        "id": "agv-twin",
        "pose": {"x": 5, "y": 5},
        "source": "vda5050",
        "vehicle": {"manufacturer": "acme", "serial_number": "agv-1"},
    }
    r = serve.post("/robots", json=twin)
    assert r.status_code == 409 and "already" in r.text
    # a mission cancelled through the API: a cancelOrder goes out
    mid = mission(serve, 20.0, 30.0)
    until("driving", lambda: serve.get("/robots/agv-1").json()["mode"] == "following")
    assert serve.post(f"/missions/{mid}/cancel", json={}).status_code == 200
    cancels = until(
        "a cancelOrder",
        lambda: [
            m
            for _, m in capture.of("instantActions")
            if any(a["actionType"] == "cancelOrder" for a in m["actions"])
        ],
    )
    assert schemas["2.0"].errors("instantActions", cancels[0]) == []
    until("it stops", lambda: serve.get("/robots/agv-1").json()["speed_mps"] == 0.0)
    # a service without a broker says how to get one
    plain = make_server(workers=1, forecast_workers=0)
    r = plain.http.post("/robots", json={**twin, "id": "agv-1"})
    assert r.status_code == 422 and "--mqtt-url" in r.text
