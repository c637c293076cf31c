"""The forecast in process: dry runs, the obstacle model learned from history, P(late), dispatch."""

from __future__ import annotations

import asyncio
import json
import shutil
import sqlite3
import threading
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from service.fleet.zonehistory import HIDDEN_SHARE, TAIL_M
from service.settings import SettingsError, build_settings
from tests.service.inprocess import InProcessService

# The aisle between the wet benches and the diffusion furnaces (the paper route's second
# leg) is too narrow to pass an obstacle: the navigator waits there. Its upper half and its
# lower half lie in different zones.
UPPER = ((50.0, 50.0), (70.0, 25.0))  # zones z6-4 ... z7-4
LOWER = ((90.0, 0.0), (70.0, 25.0))  # zones z8-2 ... z9-2, the same length
LEG_S = 40.0  # [s] planned for one half (27.4 s at the recommended limits)
# An obstacle that steps in 8 s after the start, 3 m ahead, and stays 40 s: a long wait.
LONG_WAIT = {"at_s": 8, "ahead_m": 3, "width_m": 0.8, "depth_m": 0.8, "lifetime_s": 40}
ACTIVE = ("queued", "running")


def leg_to(x: float, y: float, duration_s: float = LEG_S) -> dict[str, float]:
    return {"x": x, "y": y, "theta": 0.0, "duration_s": duration_s}


def run_to_end(svc: InProcessService, body: dict[str, Any]) -> dict[str, Any]:
    """Post a mission and advance the sim until it has ended; its detail."""
    r = svc.http.post("/missions", json=body)
    assert r.status_code == 201, r.text
    mid = r.json()["id"]
    svc.until(lambda: svc.http.get(f"/missions/{mid}").json()["status"] not in ACTIVE, 400, 1.0)
    detail: dict[str, Any] = svc.http.get(f"/missions/{mid}").json()
    return detail


def shuttle_with_waits(svc: InProcessService, robot_id: str, trips: int) -> list[dict[str, Any]]:
    """`trips` missions to and fro along the aisle's upper half, each meeting an obstacle it
    waits 40 s for: the history the product itself keeps."""
    done = []
    for _ in range(trips):
        pose = svc.http.get(f"/robots/{robot_id}").json()["pose"]
        at_top = abs(pose["x"] - UPPER[0][0]) + abs(pose["y"] - UPPER[0][1]) < 1.0
        x, y = UPPER[1] if at_top else UPPER[0]
        m = run_to_end(
            svc, {"robot_id": robot_id, "waypoints": [leg_to(x, y)], "disturbances": [LONG_WAIT]}
        )
        assert m["status"] == "completed", m
        done.append(m)
    return done


def zones(svc: InProcessService) -> dict[str, dict[str, Any]]:
    r = svc.http.get("/history/obstacles", params={"with_history": "true"})
    assert r.status_code == 200, r.text
    return {z["id"]: z for z in r.json()["zones"]}


@pytest.fixture(scope="module")
def history_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A database whose history has robot h make 8 trips along the aisle's upper half, each
    with a 40 s wait; h ends where it began, at the upper end."""
    where = tmp_path_factory.mktemp("history")
    s = InProcessService(where)
    try:
        add_robot(s, "h", *UPPER[0])
        shuttle_with_waits(s, "h", 8)
    finally:
        s.close()
    return where / "ontime.db"


@pytest.fixture
def fab(tmp_path: Path, history_db: Path) -> Iterator[InProcessService]:
    """The service started on a copy of that history: the model is learned from SQLite."""
    for suffix in ("", "-wal", "-shm"):
        src = history_db.with_name(history_db.name + suffix)
        if src.exists():
            shutil.copy(src, tmp_path / f"ontime.db{suffix}")
    s = InProcessService(tmp_path)
    yield s
    s.close()


def add_robot(svc: InProcessService, robot_id: str, x: float, y: float) -> None:
    r = svc.http.post("/robots", json={"id": robot_id, "pose": {"x": x, "y": y}})
    assert r.status_code == 201, r.text


def count_rows(db: Path, table: str) -> int:
    with sqlite3.connect(db) as conn:
        n: int = conn.execute(f"SELECT COUNT(*) FROM {table}").fetchone()[0]
    return n


# --- dry run ---------------------------------------------------------------------------


def test_a_dry_run_answers_what_the_201_would_and_leaves_no_trace(svc: InProcessService) -> None:
    add_robot(svc, "r1", *UPPER[0])
    ahead = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": [leg_to(*UPPER[1])]})
    assert ahead.status_code == 201
    svc.advance(5.0)  # it runs
    tel, alerts = svc.subscribe("telemetry"), svc.subscribe("alerts")
    db = svc.settings.db_path
    rows = {t: count_rows(db, t) for t in ("missions", "legs", "events", "alerts")}
    listed = svc.http.get("/missions").json()["missions"]
    queue = list(svc.fleet.robots["r1"].queue)
    # Due too soon to be met behind the mission ahead: a real POST raises an alert at once.
    due = datetime.fromisoformat(ahead.json()["deadline_at"]) + timedelta(seconds=20)
    body = {
        "robot_id": "r1",
        "waypoints": [leg_to(*UPPER[0])],
        "due_at": due.astimezone(UTC).isoformat(),
    }
    key = {"Idempotency-Key": "mes-dry-1"}

    dry = svc.http.post("/missions", params={"dry_run": "true"}, json=body, headers=key)
    assert dry.status_code == 200, dry.text
    what_if = dry.json()
    assert what_if["dry_run"] is True and "id" not in what_if and "status" not in what_if
    assert what_if["predicted_start_at"] == ahead.json()["predicted_end_at"]
    assert what_if["predicted_lateness_s"] > 0 and what_if["margin_s"] < 0
    assert 0.0 <= what_if["forecast"]["p_late"] <= 1.0 and what_if["forecast"]["samples"] == 1000
    assert what_if["dispatch"] is None

    # Nothing stored, queued, streamed or alerted.
    assert {t: count_rows(db, t) for t in rows} == rows
    assert svc.http.get("/missions").json()["missions"] == listed
    assert list(svc.fleet.robots["r1"].queue) == queue
    assert [m for m in map(json.loads, tel.drain()) if m["type"] == "mission"] == []
    assert alerts.drain() == []

    # The key was not used: the real POST with it creates the mission, as the dry run said.
    real = svc.http.post("/missions", json=body, headers=key)
    assert real.status_code == 201 and "Idempotent-Replayed" not in real.headers
    created = real.json()
    for field in (
        "robot_id", "legs", "deadline_s", "deadline_at", "predicted_start_at",
        "predicted_end_at", "margin_start_s", "margin_s", "predicted_lateness_s", "forecast",
    ):  # fmt: skip
        assert created[field] == what_if[field], field
    assert count_rows(db, "missions") == rows["missions"] + 1
    assert list(svc.fleet.robots["r1"].queue) == [*queue, created["id"]]
    sent = [json.loads(a) for a in alerts.drain()]
    assert [a["type"] for a in sent] == ["mission_predicted_late"]  # the real one alerts


def test_a_dry_run_checks_the_body_as_the_post_does(svc: InProcessService) -> None:
    add_robot(svc, "r1", *UPPER[0])
    too_short = {"robot_id": "r1", "waypoints": [leg_to(*UPPER[1], duration_s=10)]}
    for params in ({"dry_run": "true"}, {}):
        r = svc.http.post("/missions", params=params, json=too_short)
        assert r.status_code == 422
        (err,) = r.json()["detail"]
        assert err["type"] == "infeasible_leg" and err["ctx"]["t_min_s"] > 10
    bad = svc.http.post("/missions", params={"dry_run": "maybe"}, json=too_short)
    assert bad.status_code == 422
    assert bad.json()["detail"][0]["loc"] == ["query", "dry_run"]
    nobody = {"robot_id": "r9", "waypoints": [leg_to(1, 1)]}
    missing = svc.http.post("/missions", params={"dry_run": "true"}, json=nobody)
    assert missing.status_code == 404 and "r9" in missing.json()["detail"]
    assert count_rows(svc.settings.db_path, "missions") == 0


def post_unheard(svc: InProcessService, body: dict[str, Any], moved_s: float = 0.0) -> Any:
    """POST a mission with the world clock moving `moved_s` while its record is written (the
    one writer busy, as in a loaded service); no worker hears of it before the answer."""
    store = svc.services.store
    write = store.call

    async def slow_write(job: Any) -> Any:
        svc.clock.advance(moved_s)
        return await write(job)

    store.call = slow_write  # type: ignore[method-assign]
    try:
        return svc.run(svc.client.post("/missions", json=body))
    finally:
        del store.call  # the instance's own attribute: the class's method again


def same_p_late(dry: dict[str, Any], real: dict[str, Any]) -> None:
    """Two forecasts of the same mission agree within 3 standard errors of the difference
    of two binomial shares of n draws each: 3 * sqrt(2 p (1 - p) / n)."""
    p, n = dry["p_late"], dry["samples"]
    tolerance = 3 * (2 * p * (1 - p) / n) ** 0.5
    assert abs(real["p_late"] - p) <= tolerance, (dry, real, tolerance)


@pytest.mark.parametrize("robot", ["idle", "busy"])
def test_a_mission_not_yet_started_is_forecast_from_its_predicted_start(
    svc: InProcessService, robot: str
) -> None:
    """The 201, and a read before its robot started it, say the dry run's P(late) however
    much world time passed since the mission was submitted: its deadline was fixed at its
    predicted start, and it is forecast from there, not from now."""
    add_robot(svc, "r1", *UPPER[0])
    to = UPPER[1]
    if robot == "busy":  # a mission whose start is on its way holds the robot
        ahead = post_unheard(svc, {"robot_id": "r1", "waypoints": [leg_to(*UPPER[1])]})
        assert ahead.status_code == 201, ahead.text
        to = UPPER[0]
    body = {"robot_id": "r1", "waypoints": [leg_to(*to)]}
    asked = svc.client.post("/missions", params={"dry_run": "true"}, json=body)
    dry = svc.run(asked).json()
    # The aisle's wait is the risk, and 20 s is more than its leg can recover: a forecast
    # drawn from now would say late in every draw.
    assert 0.05 < dry["forecast"]["p_late"] < 0.6, dry
    real = post_unheard(svc, body, moved_s=20.0)
    assert real.status_code == 201, real.text
    created = real.json()
    assert created["status"] == "queued"
    assert created["predicted_start_at"] == dry["predicted_start_at"]
    same_p_late(dry["forecast"], created["forecast"])
    svc.clock.advance(20.0)  # more world time, and still no worker has taken the start
    read = svc.run(svc.client.get(f"/missions/{created['id']}")).json()
    same_p_late(dry["forecast"], read["forecast"])


# --- the obstacle model -----------------------------------------------------------------


def test_the_zone_model_moves_toward_observed_data_as_history_accumulates(
    tmp_path: Path,
) -> None:
    svc = InProcessService(tmp_path)
    try:
        add_robot(svc, "h", *UPPER[0])
        full = svc.http.get("/history/obstacles").json()
        assert full["map"] == "paper" and full["zone_m"] == 10.0
        assert full["enough_weight"] == 0.8
        prior = full["prior"]
        assert len(full["zones"]) == 17 * 8  # every zone of the grid, row by row
        assert [z["id"] for z in full["zones"][:2]] == ["z0-0", "z1-0"]
        assert all(z["metres"] == 0 and z["history_weight"] == 0 for z in full["zones"])
        assert zones(svc) == {}
        prior_p50 = full["zones"][0]["blocking_p50_s"]

        (first,) = shuttle_with_waits(svc, "h", 1)  # no restart: the model moves at once
        after_one = zones(svc)
        met = [z for z in after_one.values() if z["obstacles"]]
        assert len(met) == 1 and met[0]["waits"] == 1
        zone_id = met[0]["id"]
        events = {e["kind"]: e for e in first["events"] if e["kind"].startswith("obstacle_")}
        held_s = events["obstacle_cleared"]["t_s"] - events["obstacle_detected"]["t_s"]
        assert held_s > 30  # the robot waited for the 40 s obstacle
        route_m = first["legs"][0]["distance_m"]
        # the exposure: the route but its tail, and half the stretch braked before the wait
        hidden_m = HIDDEN_SHARE * events["obstacle_detected"]["data"]["stop_in_m"]
        exposure_m = route_m - TAIL_M - hidden_m
        assert sum(z["metres"] for z in after_one.values()) == pytest.approx(exposure_m, abs=0.05)
        assert met[0]["rate_per_m"] > prior["rate_per_m"]
        assert prior_p50 < met[0]["blocking_p50_s"] < held_s  # toward what was seen

        shuttle_with_waits(svc, "h", 5)  # 6 trips: 3 waits in each of two zones
        later = zones(svc)
        hot = later[zone_id]
        assert hot["obstacles"] > 1 and hot["waits"] == hot["obstacles"]
        assert hot["history_weight"] > after_one[zone_id]["history_weight"]
        # one wait already pulls the zone most of the way (the fab's blocking time is the
        # waits seen, the paper's log-normal worth 3 of them); more keep it there
        assert abs(hot["blocking_p50_s"] - held_s) < 0.05 * held_s
        assert hot["rate_per_m"] > met[0]["rate_per_m"]
        shown = svc.http.get("/history/obstacles").json()
    finally:
        svc.close()
    # The same model is learned again from SQLite at the next start.
    again = InProcessService(tmp_path)
    try:
        assert again.http.get("/history/obstacles").json() == shown
    finally:
        again.close()


def test_the_dashboard_reads_the_obstacle_model_as_the_rest_route_answers_it(
    fab: InProcessService,
) -> None:
    from service.api.dashboard import DashboardActions, Tickets

    actions = DashboardActions(fab.fleet, fab.settings, Tickets(), fab.loop)
    box: dict[str, Any] = {}
    reader = threading.Thread(target=lambda: box.update(model=actions.obstacles()))
    reader.start()  # from a thread of its own, as the dashboard reads it
    while reader.is_alive():
        fab.run(asyncio.sleep(0.01))
    assert box["model"] == fab.http.get("/history/obstacles").json()
    assert any(z["waits"] for z in box["model"]["zones"])


def test_history_obstacles_takes_with_history_as_a_boolean(svc: InProcessService) -> None:
    r = svc.http.get("/history/obstacles", params={"with_history": "sometimes"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["loc"] == ["query", "with_history"]


# --- P(late) ----------------------------------------------------------------------------


def test_a_route_through_zones_with_long_blockings_is_more_likely_late(
    fab: InProcessService,
) -> None:
    """The same mission, half of the same aisle: the half where history saw 8 long waits,
    and the half where it travelled as far and met nothing. (A half never travelled would
    be like the fab's zones with history, these busy ones: the population level.)"""
    model = zones(fab)
    assert sum(z["waits"] for z in model.values()) == 8
    add_robot(fab, "q", *LOWER[0])
    for k in range(6):  # 6 trips to and fro along the lower half, as the upper one had
        x, y = LOWER[1] if k % 2 == 0 else LOWER[0]
        m = run_to_end(fab, {"robot_id": "q", "waypoints": [leg_to(x, y)]})
        assert m["status"] == "completed", m
    assert sum(z["obstacles"] for z in zones(fab).values()) == 8
    hot = {"robot_id": "h", "waypoints": [leg_to(*UPPER[1])]}
    quiet = {"robot_id": "q", "waypoints": [leg_to(*LOWER[1])]}
    f_hot = fab.http.post("/missions", params={"dry_run": "true"}, json=hot).json()["forecast"]
    f_quiet = fab.http.post("/missions", params={"dry_run": "true"}, json=quiet).json()["forecast"]
    assert f_hot["p_late"] > f_quiet["p_late"] + 0.1, (f_hot, f_quiet)
    assert f_hot["lateness_p90_s"] > f_quiet["lateness_p90_s"]


def test_a_queued_mission_behind_a_risky_one_is_itself_at_risk(fab: InProcessService) -> None:
    # On h: a trip down the risky upper half, then the way back up behind it.
    risky = fab.http.post("/missions", json={"robot_id": "h", "waypoints": [leg_to(*UPPER[1])]})
    assert risky.status_code == 201
    slack_s = 2 * LEG_S  # [s] from its predicted start to its due time
    start = datetime.fromisoformat(risky.json()["predicted_end_at"])
    due = (start + timedelta(seconds=slack_s)).astimezone(UTC).isoformat()
    behind = fab.http.post(
        "/missions", json={"robot_id": "h", "waypoints": [leg_to(*UPPER[0])], "due_at": due}
    ).json()
    assert behind["status"] == "queued" and behind["predicted_lateness_s"] == 0
    assert behind["predicted_start_at"] == risky.json()["predicted_end_at"]
    # The same trip with the same slack on a robot free now, at the aisle's middle.
    add_robot(fab, "q", *UPPER[1])
    due_alone = datetime.fromisoformat(fab.clock.iso(fab.clock.now())) + timedelta(seconds=slack_s)
    alone = fab.http.post(
        "/missions",
        params={"dry_run": "true"},
        json={
            "robot_id": "q",
            "waypoints": [leg_to(*UPPER[0])],
            "due_at": due_alone.astimezone(UTC).isoformat(),
        },
    ).json()
    assert alone["predicted_lateness_s"] == 0
    # Deterministically both on time; but in the draws where the mission ahead meets its
    # risky zones' obstacles, the one behind it starts late.
    assert behind["forecast"]["p_late"] > alone["forecast"]["p_late"] + 0.1, (behind, alone)
    shown = fab.http.get(f"/missions/{behind['id']}").json()
    assert shown["forecast"] == behind["forecast"]  # nothing moved: the same draws
    assert fab.http.get(f"/missions/{behind['id']}").json()["forecast"] == shown["forecast"]
    fab.advance(5.0)  # the one ahead runs: its forecast is of what remains of it
    running = fab.http.get(f"/missions/{risky.json()['id']}").json()
    assert running["status"] == "running" and running["forecast"]["samples"] == 1000
    listed = fab.http.get("/missions").json()["missions"]
    assert listed and all("forecast" not in m for m in listed)  # not on list pages
    fab.http.post(f"/missions/{behind['id']}/cancel", json={})
    assert fab.http.get(f"/missions/{behind['id']}").json()["forecast"] is None  # ended


# --- dispatch ---------------------------------------------------------------------------


def test_dispatch_picks_the_robot_whose_forecast_is_better_and_says_why(
    fab: InProcessService,
) -> None:
    """To the middle of the aisle: h from its upper end (the risky half), q from its lower
    end (the quiet half), the same distance; both idle."""
    add_robot(fab, "q", *LOWER[0])
    body = {"waypoints": [leg_to(*UPPER[1])]}
    key = {"Idempotency-Key": "mes-dispatch-1"}
    dry = fab.http.post("/missions", params={"dry_run": "true"}, json=body, headers=key)
    assert dry.status_code == 200, dry.text
    dispatch = dry.json()["dispatch"]
    assert dispatch["robot_id"] == "q" and dry.json()["robot_id"] == "q"
    by_id = {c["robot_id"]: c for c in dispatch["candidates"]}
    assert set(by_id) == {"h", "q"} and all(c["feasible"] for c in by_id.values())
    assert by_id["h"]["predicted_lateness_s"] == by_id["q"]["predicted_lateness_s"] == 0
    assert by_id["h"]["p_late"] > by_id["q"]["p_late"]
    assert by_id["q"]["note"] == "chosen" and "P(late)" in by_id["h"]["note"]
    assert "P(late)" in dispatch["reason"] and "h" in dispatch["reason"]

    created = fab.http.post("/missions", json=body, headers=key)
    assert created.status_code == 201
    assert created.json()["robot_id"] == "q" and created.json()["dispatch"] == dispatch
    again = fab.http.post("/missions", json=body, headers=key)  # a retry: the same mission
    assert again.status_code == 201 and again.headers["Idempotent-Replayed"] == "true"
    assert again.json()["id"] == created.json()["id"] and again.json()["robot_id"] == "q"
    assert (
        len(fab.http.get("/missions", params={"status": "queued"}).json()["missions"])
        + len(fab.http.get("/missions", params={"status": "running"}).json()["missions"])
        == 1
    )


def test_dispatch_puts_predicted_lateness_first(svc: InProcessService) -> None:
    """A due time that only a robot free now can meet: the busy robot's quiet forecast
    does not win over the lateness its queue makes certain."""
    add_robot(svc, "a", *UPPER[0])
    add_robot(svc, "b", *UPPER[0][:1], UPPER[0][1] + 2.0)
    busy = svc.http.post("/missions", json={"robot_id": "a", "waypoints": [leg_to(*UPPER[1])]})
    assert busy.status_code == 201
    # b, idle, goes there and back; a must first finish its trip down the aisle.
    back = svc.http.post(
        "/missions",
        json={"robot_id": "a", "waypoints": [leg_to(*UPPER[0])]},
    )
    assert back.status_code == 201
    due = datetime.fromisoformat(svc.clock.iso(svc.clock.now())) + timedelta(seconds=60)
    body = {
        "waypoints": [leg_to(UPPER[0][0] + 5, UPPER[0][1] - 6, 20)],
        "due_at": due.astimezone(UTC).isoformat(),
    }
    r = svc.http.post("/missions", params={"dry_run": "true"}, json=body)
    assert r.status_code == 200, r.text
    dispatch = r.json()["dispatch"]
    by_id = {c["robot_id"]: c for c in dispatch["candidates"]}
    assert dispatch["robot_id"] == "b"
    assert by_id["a"]["predicted_lateness_s"] > 0 == by_id["b"]["predicted_lateness_s"]
    assert "late" in by_id["a"]["note"] and "predicted lateness" in dispatch["reason"]

    # Without due_at the deadline is the same on both robots: the earliest start any of
    # them gives (b's, now) plus the legs' durations; a's queue makes it late.
    del body["due_at"]
    r = svc.http.post("/missions", json=body)
    assert r.status_code == 201, r.text
    m = r.json()
    by_id = {c["robot_id"]: c for c in m["dispatch"]["candidates"]}
    assert m["robot_id"] == "b" and by_id["a"]["predicted_lateness_s"] > 30
    assert m["deadline_at"] == svc.clock.iso(svc.clock.now() + 20.0)
    assert m["predicted_lateness_s"] == 0 and m["margin_s"] > 0


def test_no_robot_can_take_it_is_a_422_naming_each_robot(svc: InProcessService) -> None:
    body = {"waypoints": [leg_to(*UPPER[1])]}
    none = svc.http.post("/missions", json=body)
    assert none.status_code == 422
    (err,) = none.json()["detail"]
    assert err["loc"] == ["body", "robot_id"] and "POST /robots" in err["msg"]
    add_robot(svc, "a", *UPPER[0])
    add_robot(svc, "b", *LOWER[0])
    # 10 s is too short from either end: each robot's own minimum time is named.
    short = {"waypoints": [leg_to(*UPPER[1], duration_s=10)]}
    for params in ({}, {"dry_run": "true"}):
        r = svc.http.post("/missions", params=params, json=short)
        assert r.status_code == 422, r.text
        (err,) = r.json()["detail"]
        assert err["type"] == "no_robot_can_take_it" and err["loc"] == ["body", "robot_id"]
        assert set(err["ctx"]["robots"]) == {"a", "b"}
        assert "a: leg 1 needs at least" in err["msg"] and "b: leg 1 needs at least" in err["msg"]
    # A start that only one robot stands at: the other is skipped, with the reason.
    at_b = {"start": {"x": LOWER[0][0], "y": LOWER[0][1]}, "waypoints": [leg_to(*LOWER[1])]}
    r = svc.http.post("/missions", params={"dry_run": "true"}, json=at_b)
    assert r.status_code == 200, r.text
    by_id = {c["robot_id"]: c for c in r.json()["dispatch"]["candidates"]}
    assert r.json()["robot_id"] == "b" and by_id["b"]["feasible"]
    assert not by_id["a"]["feasible"] and "leave start out" in by_id["a"]["note"]
    assert by_id["a"]["p_late"] is None and by_id["a"]["predicted_lateness_s"] is None
    assert count_rows(svc.settings.db_path, "missions") == 0


def test_the_forecast_samples_are_a_setting(tmp_path: Path) -> None:
    assert build_settings(environ={}).forecast_samples == 1000
    with pytest.raises(SettingsError, match="--forecast-samples"):
        build_settings(forecast_samples=0, environ={})
    svc = InProcessService(tmp_path, forecast_samples=200)
    try:
        add_robot(svc, "r1", *UPPER[0])
        body = {"robot_id": "r1", "waypoints": [leg_to(*UPPER[1])]}
        r = svc.http.post("/missions", params={"dry_run": "true"}, json=body)
        assert r.json()["forecast"]["samples"] == 200
    finally:
        svc.close()


def test_a_robot_waiting_at_an_obstacle_is_forecast_to_wait_for_what_remains_of_it(
    svc: InProcessService,
) -> None:
    """30 s into a wait in the aisle, the forecast of the running mission counts the rest of
    that obstacle's blocking time (the fab's law given 30 s already: about 15 s more, on
    the paper's prior), on top of what the margin says if it left now."""
    add_robot(svc, "w", *UPPER[0])
    body = {"robot_id": "w", "waypoints": [leg_to(*UPPER[1])], "disturbances": [LONG_WAIT]}
    r = svc.http.post("/missions", json=body)
    assert r.status_code == 201, r.text
    mid = r.json()["id"]
    svc.until(lambda: svc.http.get("/robots/w").json()["mode"] == "waiting", 60, 0.5)
    svc.advance(30.0)
    robot = svc.http.get("/robots/w").json()
    assert robot["mode"] == "waiting"
    if_it_left_now = robot["lateness_s"]
    forecast = svc.http.get(f"/missions/{mid}").json()["forecast"]
    assert forecast["lateness_p50_s"] > if_it_left_now + 8.0, (forecast, robot)
    assert forecast["lateness_p90_s"] > forecast["lateness_p50_s"] + 10.0  # a long tail yet
