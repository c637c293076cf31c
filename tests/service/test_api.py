"""The REST edge: every bad input gets its status code and a message naming the field.

In process (the app over the ASGI transport, the robots on the in-process backend), but
for the bearer token on the WebSocket streams, which needs a real server."""

from __future__ import annotations

import math
from collections.abc import AsyncIterator, Callable, Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.exceptions import InvalidStatus

from tests.service.conftest import Server
from tests.service.inprocess import InProcessService

PAPER_WAYPOINTS = [
    {"x": 50, "y": 50, "theta": 0, "duration_s": 60},
    {"x": 90, "y": 0, "theta": 0, "duration_s": 60},
    {"x": 150, "y": 1, "theta": 0, "duration_s": 60},
]


@pytest.fixture
def srv(tmp_path: Path, history_backend: dict[str, Any]) -> Iterator[InProcessService]:
    server = InProcessService(tmp_path, **history_backend)
    r = server.http.post("/robots", json={"id": "amr-1", "pose": {"x": 0, "y": 0, "theta": 0}})
    assert r.status_code == 201, r.text
    yield server
    server.close()


def errors(r: httpx.Response) -> list[dict[str, Any]]:
    detail = r.json()["detail"]
    assert isinstance(detail, list), detail
    return detail


def locs(r: httpx.Response) -> list[list[Any]]:
    return [e["loc"] for e in errors(r)]


def mission(**extra: Any) -> dict[str, Any]:
    return {"robot_id": "amr-1", "waypoints": PAPER_WAYPOINTS, **extra}


# --- robots -----------------------------------------------------------------------


def test_robots_add_list_get_delete(srv: InProcessService) -> None:
    r = srv.http.get("/robots/amr-1")
    assert r.status_code == 200
    body = r.json()
    assert body["pose"] == {"x": 0, "y": 0, "theta": 0}
    assert body["velocity"] == {"vx": 0, "vy": 0, "omega": 0}
    assert body["mode"] == "idle" and body["mission_id"] is None
    assert [x["id"] for x in srv.http.get("/robots").json()] == ["amr-1"]
    assert srv.http.delete("/robots/amr-1").status_code == 204
    assert srv.http.get("/robots/amr-1").status_code == 404


def test_robot_errors(srv: InProcessService) -> None:
    dup = srv.http.post("/robots", json={"id": "amr-1", "pose": {"x": 0, "y": 0}})
    assert dup.status_code == 409 and "already exists" in dup.json()["detail"]
    missing = srv.http.get("/robots/amr-9")
    assert missing.status_code == 404 and "amr-9" in missing.json()["detail"]
    assert srv.http.delete("/robots/amr-9").status_code == 404
    outside = srv.http.post("/robots", json={"id": "b", "pose": {"x": 5000, "y": 0}})
    assert outside.status_code == 422
    assert locs(outside) == [["body", "pose"]] and "outside the map" in errors(outside)[0]["msg"]
    extra = srv.http.post("/robots", json={"id": "b", "pose": {"x": 1, "y": 1}, "colour": "red"})
    assert extra.status_code == 422 and locs(extra) == [["body", "colour"]]
    nan = srv.http.post(
        "/robots",
        content=b'{"id": "b", "pose": {"x": NaN, "y": 1}}',
        headers={"content-type": "application/json"},
    )
    assert nan.status_code == 422 and locs(nan) == [["body", "pose", "x"]]
    assert errors(nan)[0]["input"] is None  # JSON has no NaN: echoed as null, like every NaN
    bad_id = srv.http.post("/robots", json={"id": "no spaces", "pose": {"x": 1, "y": 1}})
    assert bad_id.status_code == 422 and locs(bad_id) == [["body", "id"]]


# --- missions ---------------------------------------------------------------------


def test_a_feasible_mission_returns_its_legs_and_margin(srv: InProcessService) -> None:
    r = srv.http.post("/missions", json=mission())
    assert r.status_code == 201, r.text
    m = r.json()
    assert m["status"] in ("queued", "running")
    assert m["start"] == {"x": 0, "y": 0, "theta": 0}
    assert [leg["index"] for leg in m["legs"]] == [1, 2, 3]
    assert [round(leg["t_min_s"], 2) for leg in m["legs"]] == [55.88, 50.97, 48.01]
    assert m["legs"][0]["distance_m"] == pytest.approx(70.71, abs=0.01)
    assert m["legs"][2]["planned_end_s"] == 180 and m["deadline_s"] == 180
    assert m["legs"][0]["planned_start_at"].endswith("Z") and m["deadline_at"].endswith("Z")
    assert 0 < m["margin_start_s"] < 180 and m["margin_s"] == m["margin_start_s"]
    robot = srv.http.get("/robots/amr-1").json()
    assert robot["worker"] in (0, 1)


def test_an_infeasible_leg_is_named_with_its_t_min(srv: InProcessService) -> None:
    wps = [dict(w) for w in PAPER_WAYPOINTS]
    wps[1]["duration_s"] = 45
    r = srv.http.post("/missions", json=mission(waypoints=wps))
    assert r.status_code == 422
    (err,) = errors(r)
    assert err["loc"] == ["body", "waypoints", 1, "duration_s"]
    assert err["msg"] == "leg 2 needs at least 50.97 s at the recommended limits; 45 s was planned"
    assert err["ctx"] == {"leg": 2, "t_min_s": 50.97}


def test_every_infeasible_leg_is_reported_at_once(srv: InProcessService) -> None:
    wps = [dict(w, duration_s=10) for w in PAPER_WAYPOINTS]
    r = srv.http.post("/missions", json=mission(waypoints=wps))
    assert r.status_code == 422
    assert [e["ctx"]["leg"] for e in errors(r)] == [1, 2, 3]


def test_a_zero_length_leg_is_refused(srv: InProcessService) -> None:
    wps = [PAPER_WAYPOINTS[0], dict(PAPER_WAYPOINTS[0])]
    r = srv.http.post("/missions", json=mission(waypoints=wps))
    assert r.status_code == 422
    assert locs(r) == [["body", "waypoints", 1]] and "zero length" in errors(r)[0]["msg"]


@pytest.mark.parametrize(
    ("body", "loc"),
    [
        (mission(waypoints=[]), ["body", "waypoints"]),
        (mission(waypoints=[dict(PAPER_WAYPOINTS[0])] * 1001), ["body", "waypoints"]),
        (mission(priority=3), ["body", "priority"]),
        (mission(policy="fastest"), ["body", "policy"]),
        ({"robot_id": "", "waypoints": PAPER_WAYPOINTS}, ["body", "robot_id"]),
        (
            mission(waypoints=[{"x": 1, "y": 1, "theta": 0, "duration_s": -1}]),
            ["body", "waypoints", 0, "duration_s"],
        ),
        (mission(waypoints=[{"x": 1, "y": 1, "theta": 0}]), ["body", "waypoints", 0, "duration_s"]),
        (
            mission(waypoints=[{"x": 9000, "y": 1, "theta": 0, "duration_s": 60}]),
            ["body", "waypoints", 0],
        ),
        (
            mission(disturbances=[{"at_s": 1, "width_m": 1, "depth_m": 1}]),
            ["body", "disturbances", 0],
        ),
    ],
)
def test_bad_missions_name_the_field(
    srv: InProcessService, body: dict[str, Any], loc: list[Any]
) -> None:
    r = srv.http.post("/missions", json=body)
    assert r.status_code == 422, r.text
    assert loc in locs(r), locs(r)
    assert all(e["msg"] for e in errors(r))


def test_infinity_is_refused(srv: InProcessService) -> None:
    raw = (
        b'{"robot_id": "amr-1", "waypoints": [{"x": 1, "y": 1, "theta": 0, '
        b'"duration_s": Infinity}]}'
    )
    r = srv.http.post("/missions", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422 and locs(r) == [["body", "waypoints", 0, "duration_s"]]


def test_an_unknown_robot_is_404(srv: InProcessService) -> None:
    r = srv.http.post("/missions", json=mission(robot_id="amr-9"))
    assert r.status_code == 404 and r.json()["detail"] == "There is no robot 'amr-9'."


def test_a_body_over_one_mebibyte_is_413_declared_or_streamed(srv: InProcessService) -> None:
    big = b'{"robot_id": "amr-1", "waypoints": [], "pad": "' + b"x" * (1 << 20) + b'"}'
    r = srv.http.post("/missions", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "1048576 bytes" in r.json()["detail"]

    async def chunks() -> AsyncIterator[bytes]:  # no Content-Length: counted as it comes
        for i in range(0, len(big), 65536):
            yield big[i : i + 65536]

    r = srv.http.post("/missions", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_an_idempotency_key_never_creates_a_duplicate(srv: InProcessService) -> None:
    key = {"Idempotency-Key": "mes-4711"}
    first = srv.http.post("/missions", json=mission(), headers=key)
    again = srv.http.post("/missions", json=mission(), headers=key)
    assert first.status_code == 201 and again.status_code == 201
    assert again.json()["id"] == first.json()["id"]
    assert again.headers["Idempotent-Replayed"] == "true"
    other = srv.http.post("/missions", json=mission(policy="deadline"), headers=key)
    assert other.status_code == 409 and "mes-4711" in other.json()["detail"]
    assert len(srv.http.get("/missions").json()["missions"]) == 1


def test_missions_queue_and_feasibility_counts_from_the_previous_end(srv: InProcessService) -> None:
    first = srv.http.post("/missions", json=mission()).json()
    back = [{"x": 90, "y": 0, "theta": 0, "duration_s": 40}]
    # 60 m from where the first mission ends needs 48 s: 40 s is too short there
    short = srv.http.post("/missions", json=mission(waypoints=back))
    assert short.status_code == 422 and errors(short)[0]["ctx"]["t_min_s"] == 48.01
    # 50 s is enough from (150, 1), although 90 m from the robot's pose would not be
    second = srv.http.post("/missions", json=mission(waypoints=[dict(back[0], duration_s=50)]))
    assert second.status_code == 201, second.text
    s = second.json()
    assert s["status"] == "queued"
    assert s["start"] == {"x": 150, "y": 1, "theta": 0}  # where the first one ends
    assert s["legs"][0]["distance_m"] == pytest.approx(60.01, abs=0.01)
    # it starts when the first ends: once the first has started (the times of both were
    # estimates until then), exactly at its deadline
    srv.until(lambda: srv.fleet.missions.live[first["id"]].running, within_s=1)
    first_now = srv.http.get(f"/missions/{first['id']}").json()
    second_now = srv.http.get(f"/missions/{s['id']}").json()
    gap = datetime.fromisoformat(
        second_now["legs"][0]["planned_start_at"]
    ) - datetime.fromisoformat(first_now["deadline_at"])
    assert abs(gap.total_seconds()) <= 0.002
    cancelled = srv.http.post(f"/missions/{s['id']}/cancel", json={})
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    assert srv.http.post(f"/missions/{s['id']}/cancel", json={}).status_code == 409
    assert srv.http.delete("/robots/amr-1").status_code == 409  # its first mission is on
    listed = srv.http.get("/missions", params={"status": "cancelled"}).json()["missions"]
    assert [m["id"] for m in listed] == [s["id"]]
    assert srv.http.post(f"/missions/{first['id']}/cancel", json={}).json()["status"] == "cancelled"
    assert srv.http.get("/missions/m-000000000000").status_code == 404


def test_mission_pages_follow_the_cursor(srv: InProcessService) -> None:
    ids = []
    for i in range(5):
        x = 0 if i % 2 else 50  # out along the paper's first leg and back
        wp = {"x": x, "y": x, "theta": 0, "duration_s": 60}
        ids.append(srv.http.post("/missions", json=mission(waypoints=[wp])).json()["id"])
    seen: list[str] = []
    cursor = None
    while True:
        params: dict[str, Any] = {"limit": 2, "robot_id": "amr-1"}
        if cursor:
            params["cursor"] = cursor
        page = srv.http.get("/missions", params=params).json()
        seen += [m["id"] for m in page["missions"]]
        cursor = page["next_cursor"]
        if cursor is None:
            break
    assert seen == ids[::-1]
    bad = srv.http.get("/missions", params={"cursor": "garbage!"})
    assert bad.status_code == 422 and locs(bad) == [["query", "cursor"]]
    for bad_cursor in ("5\n", "05", "-1"):
        bad = srv.http.get("/missions", params={"cursor": bad_cursor})
        assert bad.status_code == 422 and locs(bad) == [["query", "cursor"]], bad_cursor
    assert srv.http.get("/missions", params={"status": "lost"}).status_code == 422


# --- obstacles --------------------------------------------------------------------


def test_obstacles_at_a_point_and_ahead_of_a_robot(srv: InProcessService) -> None:
    at = srv.http.post("/obstacles", json={"x": 20, "y": 20, "width_m": 1, "depth_m": 1})
    assert at.status_code == 201, at.text
    ahead = srv.http.post("/obstacles", json={"robot_id": "amr-1", "ahead_m": 3})
    assert ahead.status_code == 201
    a = ahead.json()
    assert a["robot_id"] == "amr-1" and a["x"] == pytest.approx(3.65) and a["y"] == pytest.approx(0)
    assert {o["id"] for o in srv.http.get("/obstacles").json()} == {at.json()["id"], a["id"]}
    assert srv.http.delete(f"/obstacles/{a['id']}").status_code == 204
    assert srv.http.delete(f"/obstacles/{a['id']}").status_code == 404
    assert srv.http.post("/obstacles", json={"robot_id": "amr-9", "ahead_m": 3}).status_code == 404
    half = srv.http.post("/obstacles", json={"x": 20})
    assert half.status_code == 422 and "x and y" in errors(half)[0]["msg"]


# --- history, auth ----------------------------------------------------------------


def test_history_lateness_is_empty_before_anything_ended(srv: InProcessService) -> None:
    r = srv.http.get("/history/lateness", params={"robot_id": "amr-1"})
    assert r.status_code == 200 and r.json()["robots"] == []
    assert srv.http.get("/history/lateness", params={"since": "yesterday"}).status_code == 422


def test_a_token_guards_writes_and_streams(make_server: Callable[..., Server]) -> None:
    srv = make_server(token="s3cret")
    body = {"id": "r", "pose": {"x": 1, "y": 1}}
    assert srv.http.post("/robots", json=body).status_code == 401
    wrong = srv.http.post("/robots", json=body, headers={"Authorization": "Bearer nope"})
    assert wrong.status_code == 401 and wrong.headers["WWW-Authenticate"] == "Bearer"
    ok = srv.http.post("/robots", json=body, headers={"Authorization": "Bearer s3cret"})
    assert ok.status_code == 201
    assert srv.http.get("/robots", headers={"Authorization": "Bearer s3cret"}).status_code == 200
    assert srv.http.delete("/robots/r").status_code == 401
    with pytest.raises(InvalidStatus) as refused:
        srv.ws("/ws/alerts").close()
    assert refused.value.response.status_code == 401
    with srv.ws("/ws/telemetry", {"Authorization": "Bearer s3cret"}) as ws:
        assert '"snapshot"' in str(ws.recv(timeout=10))


# --- disturbances by place ----------------------------------------------------------


def test_a_disturbance_at_m_steps_in_at_that_place_on_the_route(srv: InProcessService) -> None:
    """80 m along the route from (0, 0): 9.29 m into its second leg, the aisle toward
    (90, 0); the robot meets it there, not at the start where at_s alone would put it."""
    at = {"at_s": 0, "at_m": 80, "ahead_m": 3, "width_m": 0.8, "depth_m": 0.8, "lifetime_s": 5}
    r = srv.http.post("/missions", json=mission(waypoints=PAPER_WAYPOINTS[:2], disturbances=[at]))
    assert r.status_code == 201, r.text
    created = r.json()
    assert created["disturbances"] == [{**at, "offset_m": 0.0, "yaw_rad": 0.0}]
    mid = created["id"]
    into_m = 80 - math.hypot(50, 50)  # [m] along the second leg, 64.03 m long
    place = (50 + into_m * 40 / math.hypot(40, 50), 50 - into_m * 50 / math.hypot(40, 50))

    def met() -> list[dict[str, Any]]:
        events = srv.http.get(f"/missions/{mid}").json()["events"]
        return [e for e in events if e["kind"] == "obstacle_detected"]

    srv.until(lambda: bool(met()), within_s=120, step_s=1.0)
    first, *_ = met()
    assert first["data"]["leg"] == 2
    # the robot was where the obstacle stepped in, give or take a laser period's travel
    x, y = first["data"]["x"], first["data"]["y"]
    assert math.hypot(x - place[0], y - place[1]) < 1.0, (first, place)
    shown = srv.http.get(f"/missions/{mid}").json()
    assert shown["disturbances"] == created["disturbances"]


AT_M = {"at_s": 0, "ahead_m": 3, "width_m": 1, "depth_m": 1}


@pytest.mark.parametrize(
    ("disturbance", "loc", "says"),
    [
        ({**AT_M, "at_m": -1}, ["body", "disturbances", 0, "at_m"], "greater than or equal to 0"),
        ({**AT_M, "at_m": "far"}, ["body", "disturbances", 0, "at_m"], "valid number"),
        (
            {"at_s": 0, "at_m": 5, "x": 20, "y": 20, "width_m": 1, "depth_m": 1},
            ["body", "disturbances", 0],
            "at_m goes with ahead_m",
        ),
        # The route from (0, 0) by (50, 50) to (90, 0) is 134.74 m long.
        ({**AT_M, "at_m": 200}, ["body", "disturbances", 0, "at_m"], "give at most 134.74 m"),
    ],
)
@pytest.mark.parametrize("dry_run", [False, True])
def test_a_bad_at_m_is_a_422_saying_what_to_give(
    srv: InProcessService, disturbance: dict[str, Any], loc: list[Any], says: str, dry_run: bool
) -> None:
    body = mission(waypoints=PAPER_WAYPOINTS[:2], disturbances=[disturbance])
    params = {"dry_run": "true"} if dry_run else {}
    r = srv.http.post("/missions", params=params, json=body)
    assert r.status_code == 422, r.text
    (err,) = errors(r)
    assert err["loc"] == loc and says in err["msg"], err


@pytest.mark.parametrize("value", ["NaN", "Infinity", "-Infinity"])
def test_a_non_finite_at_m_is_refused(srv: InProcessService, value: str) -> None:
    raw = (
        '{"robot_id": "amr-1", "waypoints": [{"x": 50, "y": 50, "theta": 0, "duration_s": 60}],'
        f' "disturbances": [{{"at_s": 0, "at_m": {value}, "ahead_m": 3, "width_m": 1,'
        ' "depth_m": 1}]}'
    )
    r = srv.http.post("/missions", content=raw, headers={"content-type": "application/json"})
    assert r.status_code == 422 and locs(r) == [["body", "disturbances", 0, "at_m"]]
    assert "finite number" in errors(r)[0]["msg"], errors(r)


def test_a_simulate_file_carries_at_m_both_ways() -> None:
    from service.schemas import mission_from_dict, mission_to_dict

    at = {"at_s": 0, "at_m": 30.5, "ahead_m": 3, "width_m": 1, "depth_m": 1, "lifetime_s": 4}
    body = {"start": {"x": 0, "y": 0}, "waypoints": PAPER_WAYPOINTS, "disturbances": [at]}
    spec = mission_from_dict(body)
    assert spec.disturbances[0].at_m == 30.5
    assert mission_to_dict(spec)["disturbances"] == [at]


# --- one set of limits ------------------------------------------------------------


def test_the_limits_of_the_sim_are_the_apis(srv: InProcessService) -> None:
    wide = {"at_s": 1, "ahead_m": 3, "width_m": 50, "depth_m": 1}
    r = srv.http.post("/missions", json=mission(disturbances=[wide]))
    assert r.status_code == 422
    (err,) = errors(r)
    assert err["loc"] == ["body", "disturbances", 0, "width_m"]
    assert err["type"] == "less_than_equal" and err["ctx"] == {"le": 20.0}
    long = [dict(PAPER_WAYPOINTS[0], duration_s=8000)]
    r = srv.http.post("/missions", json=mission(waypoints=long))
    assert r.status_code == 422 and errors(r)[0]["ctx"] == {"le": 7000.0}
    far = srv.http.post("/obstacles", json={"robot_id": "amr-1", "ahead_m": 500})
    assert far.status_code == 422 and locs(far) == [["body", "ahead_m"]]


def test_a_simulate_file_is_checked_by_the_same_models() -> None:
    from service.schemas import mission_from_dict
    from sim.planning import PlanError

    body = {
        "start": {"x": 0, "y": 0},
        "waypoints": PAPER_WAYPOINTS,
        "disturbances": [{"at_s": 1, "ahead_m": 3, "width_m": 50, "depth_m": 1}],
    }
    with pytest.raises(PlanError) as bad:
        mission_from_dict(body)
    (problem,) = bad.value.problems
    assert problem.field == "disturbances[0].width_m"
    assert problem.message == ("disturbances[0].width_m: Input should be less than or equal to 20")


# --- what the contract says (openapi.yaml; tests/service/test_contract.py runs it all) ----


def test_text_csv_with_quality_zero_gets_json(srv: InProcessService) -> None:
    assert srv.http.post("/missions", json=mission()).status_code == 201
    for accept in ("text/csv;q=0", "text/csv; q=0.0, application/json", "*/*", "text/*"):
        r = srv.http.get("/missions", headers={"Accept": accept})
        assert r.status_code == 200
        assert r.headers["content-type"].startswith("application/json"), accept
        assert len(r.json()["missions"]) == 1
    for accept in ("text/csv", "application/json;q=0.5, text/csv;q=0.9", "text/csv, */*"):
        r = srv.http.get("/missions", headers={"Accept": accept})
        assert r.headers["content-type"].startswith("text/csv"), accept
    preferred = srv.http.get("/missions", headers={"Accept": "application/json, text/csv;q=0.5"})
    assert preferred.headers["content-type"].startswith("application/json")
    lateness = srv.http.get("/history/lateness", headers={"Accept": "text/csv;q=0"})
    assert lateness.headers["content-type"].startswith("application/json")


@pytest.mark.parametrize(
    "url",
    [
        "/missions?dry_run=true&dry_run=false",
        "/missions?dry_run=false&dry_run=false",
    ],
)
def test_a_repeated_dry_run_is_a_422_and_stores_nothing(srv: InProcessService, url: str) -> None:
    r = srv.http.post(url, json=mission())
    assert r.status_code == 422, r.text
    (err,) = errors(r)
    assert err["loc"] == ["query", "dry_run"] and "2 times" in err["msg"]
    assert srv.http.get("/missions").json()["missions"] == []


@pytest.mark.parametrize(
    ("url", "name"),
    [
        ("/missions?limit=5&limit=6", "limit"),
        ("/missions?status=queued&status=running", "status"),
        ("/alerts?robot_id=amr-1&robot_id=amr-2", "robot_id"),
        ("/history/lateness?since=2025-01-01T00:00:00Z&since=2025-01-02T00:00:00Z", "since"),
        ("/history/obstacles?with_history=true&with_history=false", "with_history"),
    ],
)
def test_every_repeated_query_parameter_is_a_422(
    srv: InProcessService, url: str, name: str
) -> None:
    r = srv.http.get(url)
    assert r.status_code == 422, r.text
    assert locs(r) == [["query", name]]


def test_an_obstacle_inside_equipment_is_refused_like_one_outside_the_map(
    srv: InProcessService,
) -> None:
    # (10, 17.8) lies in the paper map's litho bay A2, a fixture of kind equipment
    inside = srv.http.post("/obstacles", json={"x": 10, "y": 17.8})
    assert inside.status_code == 422, inside.text
    (err,) = errors(inside)
    assert err["loc"] == ["body"] and "litho bay A2" in err["msg"]
    outside = srv.http.post("/obstacles", json={"x": 1000, "y": 17.8})
    assert outside.status_code == 422 and errors(outside)[0]["loc"] == ["body"]
    assert srv.http.get("/obstacles").json() == []
    beside = srv.http.post("/obstacles", json={"x": 20, "y": 20})
    assert beside.status_code == 201, beside.text


def test_an_obstacle_gone_before_a_robot_could_react_is_refused(srv: InProcessService) -> None:
    """A lifetime under a second (schemathesis posted 4.5e-138 s, then found the obstacle
    gone when it removed it) is refused naming the field; a second is accepted."""
    brief = srv.http.post("/obstacles", json={"x": 20, "y": 20, "lifetime_s": 4.5e-138})
    assert brief.status_code == 422, brief.text
    (err,) = errors(brief)
    assert err["loc"] == ["body", "lifetime_s"]
    second = srv.http.post("/obstacles", json={"x": 20, "y": 20, "lifetime_s": 1.0})
    assert second.status_code == 201, second.text


@pytest.mark.parametrize(
    ("method", "url", "allow"),
    [
        ("PUT", "/robots", "GET, POST"),
        ("DELETE", "/missions", "GET, POST"),
        ("PATCH", "/missions/m-1/cancel", "POST"),
        ("OPTIONS", "/robots/amr-1", "DELETE, GET"),
        ("PUT", "/healthz", "GET"),
        ("POST", "/metrics", "GET"),
    ],
)
def test_a_method_the_path_does_not_answer_is_405_with_its_methods(
    srv: InProcessService, method: str, url: str, allow: str
) -> None:
    # a write method with no JSON body: the 405, not the 415 that a write with a body gets
    r = srv.http.request(method, url)
    assert r.status_code == 405, r.text
    assert r.headers["allow"] == allow
    assert allow in r.json()["detail"]
