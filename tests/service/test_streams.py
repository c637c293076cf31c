"""The WebSocket streams with many viewers: a bounded snapshot, a stalled client let go."""

from __future__ import annotations

import base64
import os
import socket
import time
from collections.abc import Callable
from typing import Any

import pytest

from tests.service.conftest import Server, mission_status, receive, wait_for

FAKE = "tests.service.fakesim:fake_sim"


def out_and_back(robot_id: str, y: float) -> dict[str, Any]:
    return {
        "robot_id": robot_id,
        "waypoints": [
            {"x": 40, "y": y, "theta": 0, "duration_s": 60},
            {"x": 0, "y": y, "theta": 0, "duration_s": 60},
        ],
    }


def lane_y(i: int) -> float:
    return -8.0 + 2.2 * i  # [m] robot i's lane on the stand-in map


def add_robots(srv: Server, n: int) -> list[str]:
    ids = [f"amr-{i}" for i in range(n)]
    for i, rid in enumerate(ids):
        r = srv.http.post("/robots", json={"id": rid, "pose": {"x": 0, "y": lane_y(i)}})
        assert r.status_code == 201, r.text
    return ids


def test_a_snapshot_lists_a_bounded_page_of_a_long_queue_and_says_how_many_are_queued(
    make_server: Callable[..., Server],
) -> None:
    srv = make_server(FAKE)
    a, b = add_robots(srv, 2)
    created: dict[str, list[str]] = {a: [], b: []}
    for _ in range(70):
        for i, rid in enumerate((a, b)):
            r = srv.http.post("/missions", json=out_and_back(rid, lane_y(i)))
            assert r.status_code == 201, r.text
            created[rid].append(r.json()["id"])
    with srv.ws("/ws/telemetry") as ws:
        snap = receive(ws)
    assert snap["type"] == "snapshot"
    queued = [m for m in snap["missions"] if m["status"] == "queued"]
    current = {
        m["robot_id"]: m["id"]
        for m in snap["missions"]
        if m["id"] in (created[a][0], created[b][0])
    }
    assert current == {a: created[a][0], b: created[b][0]}  # each robot's current mission
    assert len(queued) == 100  # of 138 queued
    assert snap["queued_total"] == 138
    # the next mission of every robot comes first, then the one after
    assert {m["id"] for m in queued[:2]} == {created[a][1], created[b][1]}
    # the rest is paged from the REST list
    ids: list[str] = []
    cursor = None
    while True:
        page = srv.http.get(
            "/missions",
            params={"status": "queued", "limit": 50, **({"cursor": cursor} if cursor else {})},
        ).json()
        ids += [m["id"] for m in page["missions"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert len(ids) == 138 and {m["id"] for m in queued} <= set(ids)
    # a robot's own snapshot counts its own queue
    with srv.ws(f"/ws/telemetry?robot_id={b}") as ws:
        own = receive(ws)
    assert own["queued_total"] == 69
    assert {m["robot_id"] for m in own["missions"]} == {b}


def open_without_reading(port: int, path: str) -> socket.socket:
    """A WebSocket client that sends the upgrade request and never reads a byte."""
    sock = socket.socket()
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # before connect: a tiny window
    sock.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    request = (
        f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
        f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    sock.sendall(request.encode())
    return sock


def test_a_client_that_never_reads_is_dropped_and_the_others_keep_receiving(
    make_server: Callable[..., Server],
) -> None:
    # Fast telemetry from many robots fills the buffers of a client that does not read
    # (the kernel's, up to a few MB) within seconds.
    srv = make_server(FAKE, speed=4.0, telemetry_hz=100.0, stream_send_timeout_s=2.0)
    robots = add_robots(srv, 48)
    port = int(srv.base.rsplit(":", 1)[1])
    stalled = open_without_reading(port, "/ws/telemetry")
    try:
        with srv.ws(f"/ws/telemetry?robot_id={robots[0]}") as ws:  # a light reader
            assert receive(ws)["type"] == "snapshot"
            last = ""
            for _ in range(3):  # 30 s of wall time: more than it takes to fill the buffers
                for i, rid in enumerate(robots):
                    r = srv.http.post("/missions", json=out_and_back(rid, lane_y(i)))
                    assert r.status_code == 201, r.text
                    last = r.json()["id"] if i == 0 else last
            # the light reader follows its robot to the end of its last mission
            wait_for(ws, mission_status(last, "completed"))
        # the stalled client, reading at last, finds the end of the connection after what
        # was already sent; a client never dropped would read on and on
        stalled.settimeout(30)  # bounds the test if the client is never dropped
        total = 0
        try:
            while chunk := stalled.recv(2**16):
                total += len(chunk)
        except TimeoutError:
            pytest.fail(f"The stalled client was never dropped ({total} bytes read).")
        # every robot done before the server stops: no records in flight at shutdown
        deadline = time.monotonic() + 120  # a bound, not a measurement
        while any(r["mission_id"] for r in srv.http.get("/robots").json()):
            assert time.monotonic() < deadline, "the robots never finished their missions"
            time.sleep(0.5)
    finally:
        stalled.close()


def test_clients_connecting_together_share_a_snapshot_until_something_but_poses_changes() -> None:
    import asyncio
    from types import SimpleNamespace

    from service.api.streams import snapshot_texts
    from service.hub import Hub
    from service.messages import EventMsg

    class Fleet:
        state_version = 0
        built = 0

        def snapshot(self, robot_id: str | None) -> list[EventMsg]:
            self.built += 1
            data: dict[str, object] = {"n": self.built}
            return [
                EventMsg(
                    robot_id=robot_id or "-",
                    mission_id=None,
                    t_s=None,
                    time="t",
                    kind="x",
                    data=data,
                )
            ]

    async def scenario() -> None:
        fleet = Fleet()
        services = SimpleNamespace(fleet=fleet, hub=Hub(), snapshots={})
        first = snapshot_texts(services, None)
        assert snapshot_texts(services, None) is first  # nothing changed: built once
        assert fleet.built == 1
        assert snapshot_texts(services, "amr-0") != first  # another filter, its own
        fleet.state_version += 1  # a mission, an obstacle, a robot added...
        assert '"n":3' in snapshot_texts(services, None)[0]
        assert '"n":4' in snapshot_texts(services, None, max_age_s=0.0)[0]  # too old

    asyncio.run(scenario())


def test_a_client_that_connects_right_after_a_change_sees_it_in_its_snapshot(
    make_server: Callable[..., Server],
) -> None:
    srv = make_server(FAKE)
    (a,) = add_robots(srv, 1)
    with srv.ws("/ws/telemetry") as ws:
        assert receive(ws)["missions"] == []
    r = srv.http.post("/missions", json=out_and_back(a, lane_y(0)))
    assert r.status_code == 201, r.text
    with srv.ws("/ws/telemetry") as ws:  # well within the reuse age of the first one
        assert [m["id"] for m in receive(ws)["missions"]] == [r.json()["id"]]
    assert srv.http.delete(f"/robots/{a}").status_code == 409  # busy: still there
    r = srv.http.post("/robots", json={"id": "amr-9", "pose": {"x": 0, "y": lane_y(3)}})
    assert r.status_code == 201, r.text
    with srv.ws("/ws/telemetry") as ws:
        assert "amr-9" in [robot["id"] for robot in receive(ws)["robots"]]
