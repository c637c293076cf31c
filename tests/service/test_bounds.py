"""Input bounds at the edge: no value a client sends can make a later request fail."""

from __future__ import annotations

import sqlite3
from collections.abc import Callable
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.service.conftest import Server

FAR_FUTURE = "2999-12-31T23:59:59Z"  # the latest year a time may have: past the horizon
ONE_LEG = [{"x": 10, "y": -8, "theta": 0, "duration_s": 60}]


def errors(r: httpx.Response) -> list[dict[str, Any]]:
    detail = r.json()["detail"]
    assert isinstance(detail, list), detail
    return detail


def add_robot(srv: Server, robot_id: str = "b0", x: float = 0, y: float = -8) -> None:
    r = srv.http.post("/robots", json={"id": robot_id, "pose": {"x": x, "y": y}})
    assert r.status_code == 201, r.text


def every_read_answers(srv: Server) -> None:
    for path in ("/missions", "/robots", "/obstacles", "/history/lateness"):
        r = srv.http.get(path)
        assert r.status_code == 200, f"GET {path}: {r.status_code} {r.text}"
    with srv.ws("/ws/telemetry") as ws:
        import json

        assert json.loads(ws.recv(timeout=30))["type"] == "snapshot"


# --- item 1: a far-future start_at -------------------------------------------------


def test_a_far_future_start_at_is_refused_and_breaks_nothing(
    make_server: Callable[..., Server],
) -> None:
    srv = make_server()
    add_robot(srv)
    r = srv.http.post(
        "/missions", json={"robot_id": "b0", "waypoints": ONE_LEG, "start_at": FAR_FUTURE}
    )
    assert r.status_code == 422, r.text
    (err,) = errors(r)
    assert err["loc"] == ["body", "start_at"]
    assert "days" in err["msg"]
    beyond = srv.http.post(
        "/missions",
        json={"robot_id": "b0", "waypoints": ONE_LEG, "start_at": "9999-12-31T23:59:59Z"},
    )
    assert beyond.status_code == 422, beyond.text
    assert errors(beyond)[0]["loc"] == ["body", "start_at"]
    assert "1970 to 2999" in errors(beyond)[0]["msg"]
    assert srv.http.get("/missions").json()["missions"] == []
    every_read_answers(srv)
    assert srv.http.delete("/robots/b0").status_code == 204


def test_a_far_future_start_at_breaks_nothing_after_a_restart(
    make_server: Callable[..., Server],
) -> None:
    srv = make_server()
    add_robot(srv)
    srv.http.post(
        "/missions", json={"robot_id": "b0", "waypoints": ONE_LEG, "start_at": FAR_FUTURE}
    )
    again = make_server()  # the same database file, a new process state
    every_read_answers(again)


def test_a_start_at_within_the_horizon_is_queued(make_server: Callable[..., Server]) -> None:
    srv = make_server()
    add_robot(srv)
    from datetime import UTC, datetime, timedelta

    soon = (datetime.now(UTC) + timedelta(days=30)).isoformat()
    r = srv.http.post("/missions", json={"robot_id": "b0", "waypoints": ONE_LEG, "start_at": soon})
    assert r.status_code == 201, r.text
    assert r.json()["status"] == "queued" and r.json()["deadline_at"].endswith("Z")
    every_read_answers(srv)


def test_a_queue_that_would_end_past_the_horizon_is_refused(
    make_server: Callable[..., Server],
) -> None:
    # Each mission is within bounds on its own; queued behind each other at a slow world
    # clock, their wall times run past what the API shows.
    srv = make_server(speed=0.001)
    add_robot(srv)
    leg = [{"x": 10, "y": -8, "theta": 0, "duration_s": 7000}]
    queued = 0
    for _ in range(12):  # each 7000 s at 1/1000 speed: 81 days of wall time
        r = srv.http.post("/missions", json={"robot_id": "b0", "waypoints": leg})
        if r.status_code != 201:
            break
        queued += 1
        leg[0]["x"] = 0 if leg[0]["x"] == 10 else 10
    assert queued == 9  # 9 x 81 = 729 days fit in the 732-day queue horizon, 10 do not
    assert r.status_code == 422, r.text
    (err,) = errors(r)
    assert err["loc"] == ["body", "waypoints"] and "queue" in err["msg"]
    every_read_answers(srv)


def test_a_mission_longer_than_the_limit_is_refused(srv_b0: Server) -> None:
    legs = [{"x": 10 * (i % 2), "y": -8, "theta": 0, "duration_s": 7000} for i in range(1, 150)]
    r = srv_b0.http.post("/missions", json={"robot_id": "b0", "waypoints": legs})
    assert r.status_code == 422, r.text
    assert [e["loc"] for e in errors(r)] == [["body", "waypoints"]]
    assert "s in all" in errors(r)[0]["msg"]


# --- item 1: a database an older version wrote ------------------------------------


def _write_old_far_future_mission(db_path: Path) -> None:
    """The rows the previous version stored for the far-future start_at (its POST failed
    after the insert): expected_start_unix at 9999-12-31, which no ISO time can show."""
    conn = sqlite3.connect(db_path)
    conn.execute(
        "INSERT INTO robots (id, x, y, theta, created_at) VALUES "
        "('b0', 0, -8, 0, '2026-12-13T10:00:00.000Z')"
    )
    conn.execute(
        "INSERT INTO missions (id, robot_id, status, policy, start_json, waypoints_json, "
        "disturbances_json, deadline_s, margin_start_s, speed, margin_s, created_at, "
        "created_unix, start_at, expected_start_unix) VALUES ('m-0123456789ab', 'b0', "
        "'queued', 'asap', '{\"x\":0,\"y\":-8,\"theta\":0}', "
        '\'[{"x":10,"y":-8,"theta":0,"duration_s":60}]\', \'[]\', 60, 45.1, 1.0, 45.1, '
        "'2026-12-13T10:00:00.000Z', 1797156000.0, '9999-12-31T23:59:59.000Z', 253402300799.0)"
    )
    conn.execute(
        'INSERT INTO legs VALUES (\'m-0123456789ab\', 1, \'{"x":0,"y":-8,"theta":0}\', '
        '\'{"x":10,"y":-8,"theta":0}\', 60, 10, 14.9, 10.2, 0, 60, NULL, NULL)'
    )
    conn.commit()
    conn.close()


def test_an_old_unrenderable_mission_is_repaired_on_startup(
    make_server: Callable[..., Server], tmp_path: Path
) -> None:
    from service import store as db

    db.connect(tmp_path / "ontime.db").close()  # the schema, as the old version made it
    _write_old_far_future_mission(tmp_path / "ontime.db")
    srv = make_server()
    every_read_answers(srv)
    (m,) = srv.http.get("/missions").json()["missions"]
    assert m["id"] == "m-0123456789ab" and m["status"] == "failed"
    assert "9999" in m["reason"] and m["deadline_at"] is None
    one = srv.http.get("/missions/m-0123456789ab")
    assert one.status_code == 200 and one.json()["status"] == "failed"
    cancel = srv.http.post("/missions/m-0123456789ab/cancel", json={})
    assert cancel.status_code == 409
    assert srv.http.delete("/robots/b0").status_code == 204


# --- item 5: out-of-range queries --------------------------------------------------


@pytest.fixture
def srv_b0(make_server: Callable[..., Server]) -> Server:
    srv = make_server()
    add_robot(srv)
    return srv


@pytest.mark.parametrize(
    ("path", "loc"),
    [
        ("/missions?cursor=c2VxOjk5OTk5OTk5OTk5OTk5OTk5OTk5OTk5", ["query", "cursor"]),
        ("/missions?cursor=c2VxOi0x", ["query", "cursor"]),  # seq:-1
        ("/history/lateness?until=9999-12-31T23:59:59.999999%2B00:00", ["query", "until"]),
        ("/history/lateness?since=0001-01-01T00:00:00%2B14:00", ["query", "since"]),
        ("/missions?since=0001-01-01T00:00:00%2B14:00", ["query", "since"]),
        ("/missions?since=9999-12-31T23:59:59.999999-14:00", ["query", "since"]),
        ("/history/lateness?causes=-1", ["query", "causes"]),
        ("/history/lateness?causes=1001", ["query", "causes"]),
        ("/history/lateness/causes?limit=0", ["query", "limit"]),
        ("/history/lateness/causes?limit=1001", ["query", "limit"]),
        ("/history/lateness/causes?kind=obstacles", ["query", "kind"]),
        ("/history/lateness/causes?after=not-a-cursor", ["query", "after"]),
        ("/history/lateness/causes?after=WyJ4IiwxXQ", ["query", "after"]),  # ["x",1]
        ("/history/lateness/causes?after=WzEuMCwxXQ", ["query", "after"]),  # [1.0,1]
        ("/history/lateness/causes?after=", ["query", "after"]),
        (
            "/history/lateness/causes?since=2026-01-02T00:00:00Z&until=2026-01-01T00:00:00Z",
            ["query", "until"],
        ),
    ],
)
def test_an_out_of_range_query_is_a_422_naming_it(
    srv_b0: Server, path: str, loc: list[str]
) -> None:
    r = srv_b0.http.get(path)
    assert r.status_code == 422, r.text
    assert [e["loc"] for e in errors(r)] == [loc]
    every_read_answers(srv_b0)


def test_the_causes_of_an_unknown_robot_are_a_404_naming_it(srv_b0: Server) -> None:
    r = srv_b0.http.get("/history/lateness/causes?robot_id=amr-404")
    assert r.status_code == 404, r.text
    assert "amr-404" in r.text and "GET /robots" in r.text


def test_a_window_within_the_bounds_is_echoed(srv_b0: Server) -> None:
    r = srv_b0.http.get("/history/lateness?since=1970-01-01T00:00:00Z&until=2999-12-31T00:00:00Z")
    assert r.status_code == 200, r.text
    assert r.json()["since"] == "1970-01-01T00:00:00.000Z"


# --- item 6: positions ------------------------------------------------------------


def test_an_obstacle_far_outside_the_map_is_refused(srv_b0: Server) -> None:
    r = srv_b0.http.post("/obstacles", json={"x": 1e5, "y": 0})
    assert r.status_code == 422, r.text
    (err,) = errors(r)
    assert err["loc"] == ["body"] and "outside the map" in err["msg"] and "bounds" in err["msg"]
    assert srv_b0.http.get("/obstacles").json() == []


def test_an_obstacle_ahead_of_a_robot_beyond_the_map_is_refused(srv_b0: Server) -> None:
    # ahead_m is at most 100 m, the sim's limit: a robot facing the map's near edge
    west = {"id": "w", "pose": {"x": 5, "y": -8, "theta": 3.14159}}
    assert srv_b0.http.post("/robots", json=west).status_code == 201
    r = srv_b0.http.post("/obstacles", json={"robot_id": "w", "ahead_m": 100})
    assert r.status_code == 422, r.text
    (err,) = errors(r)
    assert err["loc"] == ["body", "ahead_m"] and "outside the map" in err["msg"]
    near = srv_b0.http.post("/obstacles", json={"robot_id": "b0", "ahead_m": 3})
    assert near.status_code == 201, near.text


def test_a_disturbance_far_outside_the_map_is_refused(srv_b0: Server) -> None:
    dist = {"at_s": 1, "x": -1e5, "y": 3, "width_m": 1, "depth_m": 1}
    r = srv_b0.http.post(
        "/missions", json={"robot_id": "b0", "waypoints": ONE_LEG, "disturbances": [dist]}
    )
    assert r.status_code == 422, r.text
    (err,) = errors(r)
    assert err["loc"] == ["body", "disturbances", 0] and "outside the map" in err["msg"]


def test_a_robot_on_top_of_another_is_refused(srv_b0: Server) -> None:
    r = srv_b0.http.post("/robots", json={"id": "b1", "pose": {"x": 0.2, "y": -8}})
    assert r.status_code == 409, r.text
    assert "'b0'" in r.json()["detail"]
    beside = srv_b0.http.post("/robots", json={"id": "b1", "pose": {"x": 2, "y": -8}})
    assert beside.status_code == 201, beside.text


def test_a_row_that_cannot_be_shown_is_skipped_and_counted(
    make_server: Callable[..., Server], tmp_path: Path
) -> None:
    from service import store as db

    db.connect(tmp_path / "ontime.db").close()
    _write_old_far_future_mission(tmp_path / "ontime.db")
    conn = sqlite3.connect(tmp_path / "ontime.db")
    conn.execute("UPDATE missions SET start_json = 'not json'")  # beyond any repair
    conn.commit()
    conn.close()
    srv = make_server()
    every_read_answers(srv)
    page = srv.http.get("/missions").json()
    assert page["missions"] == [] and page["skipped"] == 1
    one = srv.http.get("/missions/m-0123456789ab")
    assert one.status_code == 409 and "cannot show" in one.json()["detail"]


def test_the_bench_fleet_stands_apart_on_free_floor_and_plans() -> None:
    import math

    from cli.benchmarks.service import row_fleet
    from service.fleet.onmap import ROBOT_CLEARANCE_M
    from sim.fabmap import load_map
    from sim.planning import check_on_map, plan_mission
    from sim.types import MissionSpec, Pose, Waypoint

    fab_map = load_map("paper")
    fleet = row_fleet(100, legs=3)
    poses = [(p["x"], p["y"]) for p, _ in fleet]
    closest = min(math.dist(a, b) for i, a in enumerate(poses) for b in poses[i + 1 :])
    assert closest > ROBOT_CLEARANCE_M
    for pose, waypoints in fleet:
        spec = MissionSpec(
            start=Pose(pose["x"], pose["y"], 0.0),
            waypoints=tuple(Waypoint(**w) for w in waypoints),
        )
        assert check_on_map(spec, fab_map) == []
        plan_mission(spec)  # raises PlanError on an infeasible leg


# --- found by the stateful fuzz ---------------------------------------------------


@pytest.mark.parametrize("ctype", ["application/json", "application/json; charset=utf-8"])
def test_a_body_that_is_not_utf8_is_a_400_saying_so(srv_b0: Server, ctype: str) -> None:
    r = srv_b0.http.post("/robots", content=b"\xba|\xc4ss", headers={"content-type": ctype})
    assert r.status_code == 400, r.text
    assert r.json()["detail"] == "The body is not JSON text in UTF-8: send a JSON object."


@pytest.mark.parametrize("ctype", ["text/plain", "application/octet-stream"])
def test_a_body_that_is_not_utf8_nor_json_is_a_415(srv_b0: Server, ctype: str) -> None:
    r = srv_b0.http.post("/robots", content=b"\xba|\xc4ss", headers={"content-type": ctype})
    assert r.status_code == 415, r.text
    assert "application/json" in r.json()["detail"]
