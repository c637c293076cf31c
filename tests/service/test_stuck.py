"""robot_stuck: the watcher's rules, then robots really held by another robot (or by an
obstacle, which raises nothing) in the service, in process on the paper map."""

from __future__ import annotations

import json
import math
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from service import store as db
from service.fleet.stuck import Around, StuckWatch
from service.settings import SettingsError, build_settings
from service.store import history
from tests.service.inprocess import InProcessService

# --- the watcher's rules ----------------------------------------------------------------


def _around(
    yields_to: str | None = None, cause: str = "unknown", on_map: frozenset[str] = frozenset()
) -> Around:
    return Around(
        mode="waiting",
        t_s=None,
        time="t",
        margin_s=-2.0,
        yields_to=yields_to,
        cause=cause,
        on_map=on_map,
    )


def _stand(
    watch: StuckWatch,
    seconds: float,
    around: Around,
    t0: float = 0.0,
    xy: tuple[float, float] = (10.0, 20.0),
    stopped_for: str | None = None,
    mission_id: str = "m1",
) -> list[Any]:
    """Stand at `xy` (with 1 cm of sensing-like jitter) from world time t0 for `seconds`, a
    true state and a check every 0.1 s; the alerts raised."""
    rng = np.random.default_rng(3)
    sent = []
    for k in range(round(seconds * 10) + 1):
        t = t0 + k * 0.1
        dx, dy = rng.uniform(-0.01, 0.01, 2)
        watch.saw("a", mission_id, xy[0] + dx, xy[1] + dy, stopped_for, t)
        alert = watch.check("a", mission_id, t, around)
        if alert is not None:
            sent.append((t, alert))
    return sent


def test_standing_still_past_the_limit_raises_one_alert_naming_nobody() -> None:
    watch = StuckWatch(stuck_after_s=60.0)
    sent = _stand(watch, 200.0, _around())
    assert len(sent) == 1
    t, alert = sent[0]
    assert 60.0 < t <= 60.2  # the first check past 60 s of world time, not before
    assert alert.type == "robot_stuck" and alert.robot_id == "a" and alert.mission_id == "m1"
    assert alert.waiting_for is None and alert.mode == "waiting"
    assert alert.still_s == pytest.approx(60.1, abs=0.11)
    assert alert.x == pytest.approx(10.0, abs=0.02) and alert.y == pytest.approx(20.0, abs=0.02)
    assert alert.margin_s == -2.0 and alert.predicted_lateness_s == 2.0
    assert "no obstacle known" in alert.message


def test_a_real_obstacle_on_the_map_in_the_way_raises_nothing_until_it_is_gone() -> None:
    watch = StuckWatch(stuck_after_s=60.0)
    held = _around(cause="obstacle:o-1", on_map=frozenset({"o-1"}))
    assert _stand(watch, 300.0, held) == []
    # the obstacle left the map; the robot has 60 s to drive on, then it is stuck, waiting
    # for nobody, and the alert counts the whole stand
    gone = _around(cause="obstacle:o-1", on_map=frozenset())
    sent = _stand(watch, 70.0, gone, t0=300.1)
    assert len(sent) == 1
    t, alert = sent[0]
    assert 360.0 < t <= 360.3 and alert.waiting_for is None
    assert alert.still_s == pytest.approx(t, abs=0.11)


def test_moving_emits_nothing_and_re_arms() -> None:
    watch = StuckWatch(stuck_after_s=60.0)
    assert len(_stand(watch, 70.0, _around())) == 1
    # it drives 2 m over 10 s: no alert, and the stand ends
    moved = []
    for k in range(1, 101):
        t = 70.0 + k * 0.1
        watch.saw("a", "m1", 10.0 + 0.02 * k, 20.0, None, t)
        moved.append(watch.check("a", "m1", t, _around()))
    assert moved == [None] * 100
    again = _stand(watch, 70.0, _around(), t0=80.1, xy=(12.0, 20.0))
    assert len(again) == 1
    # the new stand began where it stopped, about t = 80 s: 60 s later, not before
    assert 139.8 < again[0][0] <= 140.3 and 60.0 < again[0][1].still_s <= 60.3
    assert again[0][1].x == pytest.approx(12.0, abs=0.05)


def test_a_creep_below_the_threshold_is_standing_still() -> None:
    """4 cm in all over the stand: under 0.05 m, still one alert."""
    watch = StuckWatch(stuck_after_s=60.0)
    sent = []
    for k in range(700):
        t = k * 0.1
        watch.saw("a", "m1", 10.0 + 0.04 * k / 700, 20.0, None, t)
        alert = watch.check("a", "m1", t, _around())
        if alert is not None:
            sent.append(alert)
    assert len(sent) == 1


def test_it_names_the_robot_it_waits_for() -> None:
    # the yield in force first, over what its lasers stopped it for and the encounter
    watch = StuckWatch(stuck_after_s=60.0)
    sent = _stand(watch, 61.0, _around(yields_to="b", cause="robot:c"), stopped_for="d")
    assert [a.waiting_for for _, a in sent] == ["b"]
    assert "waiting for robot b" in sent[0][1].message
    # then the robot whose footprint its lasers stopped it for
    watch = StuckWatch(stuck_after_s=60.0)
    sent = _stand(
        watch, 61.0, _around(cause="obstacle:o-1", on_map=frozenset({"o-1"})), stopped_for="d"
    )
    assert [a.waiting_for for _, a in sent] == ["d"]
    # then the encounter's cause
    watch = StuckWatch(stuck_after_s=60.0)
    sent = _stand(watch, 61.0, _around(cause="robot:c"))
    assert [a.waiting_for for _, a in sent] == ["c"]


def test_an_obstacle_that_holds_it_through_others_raises_nothing_until_it_is_gone() -> None:
    watch = StuckWatch(stuck_after_s=60.0)
    queued = Around(
        mode="yielding", t_s=None, time="t", margin_s=-2.0, yields_to="b", cause="robot:b",
        on_map=frozenset({"o-1"}), in_way="o-1",
    )  # fmt: skip
    assert _stand(watch, 300.0, queued) == []
    # the obstacle has gone and b still holds it: 60 s later it is stuck, waiting for b
    sent = _stand(watch, 70.0, _around(yields_to="b"), t0=300.1)
    assert [(round(t), a.waiting_for) for t, a in sent] == [(360, "b")]


def test_a_new_mission_starts_a_new_stand_and_no_mission_is_never_stuck() -> None:
    watch = StuckWatch(stuck_after_s=60.0)
    assert _stand(watch, 50.0, _around(), mission_id="m1") == []
    # the next mission begins where the last one ended: its clock starts at zero
    assert _stand(watch, 50.0, _around(), t0=50.1, mission_id="m2") == []
    watch.saw("a", None, 10.0, 20.0, None, 200.0)
    assert watch.check("a", "m2", 200.0, _around()) is None


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf, 1e9])
def test_the_limit_is_validated(bad: float) -> None:
    with pytest.raises(ValueError, match="stuck_after_s"):
        StuckWatch(stuck_after_s=bad)
    with pytest.raises(SettingsError, match="--stuck-after-s"):
        build_settings(stuck_after_s=bad, environ={})
    assert build_settings(environ={}).stuck_after_s == 60.0


# --- in the service ----------------------------------------------------------------------

P, Q = (50.0, 50.0), (90.0, 0.0)  # the paper map's narrow aisle between W1-W5 and D1-D5
AISLE_YAW = math.atan2(Q[1] - P[1], Q[0] - P[0])
MIDDLE = (70.0, 25.0)  # on the aisle's centre line


@pytest.fixture
def svc(tmp_path: Path) -> Iterator[InProcessService]:
    s = InProcessService(tmp_path, workers=2)
    yield s
    s.close()


def _wp(x: float, y: float, d: float) -> dict[str, float]:
    return {"x": x, "y": y, "theta": 0.0, "duration_s": d}


def _robot(svc: InProcessService, rid: str, x: float, y: float, theta: float = 0.0) -> None:
    r = svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": y, "theta": theta}})
    assert r.status_code == 201, r.text


def _mission(svc: InProcessService, rid: str, wps: list[dict[str, float]]) -> str:
    m = svc.http.post("/missions", json={"robot_id": rid, "waypoints": wps})
    assert m.status_code == 201, m.text
    mission_id: str = m.json()["id"]
    return mission_id


def _run(
    svc: InProcessService, mission_ids: list[str], within_s: float
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Step until the missions end; the alerts and the robot_stuck events streamed."""
    alerts, tel = svc.subscribe("alerts"), svc.subscribe("telemetry")
    sent: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []

    def done() -> bool:
        sent.extend(json.loads(t) for t in alerts.drain())
        for text in tel.drain():
            msg = json.loads(text)
            if msg["type"] == "event" and msg["kind"] == "robot_stuck":
                events.append(msg)
        status = [svc.http.get(f"/missions/{i}").json()["status"] for i in mission_ids]
        return all(s == "completed" for s in status)

    svc.until(done, within_s=within_s, step_s=0.1)
    return sent, events


def test_a_robot_yielding_head_on_for_more_than_a_minute_is_stuck_waiting_for_the_other(
    svc: InProcessService,
) -> None:
    """a yields to b at the aisle's end (b has the smaller margin) and stands there while b
    drives the whole aisle, more than 60 s: one robot_stuck naming b, on the stream, in the
    history and in a's events; once b is through, a drives on and nothing more is sent."""
    _robot(svc, "a", 50, 56)
    _robot(svc, "b", 96, -1)
    a = _mission(svc, "a", [_wp(*P, 15), _wp(*Q, 85), _wp(90, -8, 15)])
    b = _mission(svc, "b", [_wp(*Q, 15), _wp(*P, 70), _wp(44, 56, 15)])
    sent, events = _run(svc, [a, b], within_s=400)
    stuck = [m for m in sent if m["type"] == "robot_stuck"]
    assert len(stuck) == 1, stuck
    alert = stuck[0]
    assert alert["robot_id"] == "a" and alert["mission_id"] == a
    assert alert["waiting_for"] == "b" and alert["mode"] == "yielding"
    assert alert["still_s"] > 60.0 and "waiting for robot b" in alert["message"]
    # held on its way to the aisle's mouth, short of it
    assert abs(alert["x"] - P[0]) < 0.5 and P[1] < alert["y"] < P[1] + 4.0
    stored = svc.http.get("/alerts", params={"type": "robot_stuck"}).json()["alerts"]
    # as it went out, with its id and its webhook deliveries (none configured here) beside
    assert [{k: v for k, v in s.items() if k not in ("id", "deliveries")} for s in stored] == [
        alert
    ]
    assert stored[0]["deliveries"] == []
    assert [(e["robot_id"], e["data"]["waiting_for"]) for e in events] == [("a", "b")]
    kept = [e for e in svc.http.get(f"/missions/{a}").json()["events"]]
    assert [e["data"]["waiting_for"] for e in kept if e["kind"] == "robot_stuck"] == ["b"]
    # the yield let both through: no ring of waits was found, none was broken
    assert svc.fleet.traffic.deadlocks == []


def test_a_robot_stopped_by_a_parked_robot_in_the_aisle_is_stuck_waiting_for_it(
    svc: InProcessService,
) -> None:
    """b stands idle in the middle of the narrow aisle, on a's way; a's lasers stop it behind
    b and the aisle leaves no room to go round: robot_stuck names b."""
    _robot(svc, "a", 50, 56)
    _robot(svc, "b", *MIDDLE, theta=AISLE_YAW)
    a = _mission(svc, "a", [_wp(*P, 15), _wp(*Q, 85), _wp(90, -8, 15)])
    alerts = svc.subscribe("alerts")
    sent: list[dict[str, Any]] = []

    def stuck() -> bool:
        sent.extend(m for m in map(json.loads, alerts.drain()) if m["type"] == "robot_stuck")
        return bool(sent)

    svc.until(stuck, within_s=200, step_s=0.1)
    alert = sent[0]
    assert alert["robot_id"] == "a" and alert["mission_id"] == a
    assert alert["waiting_for"] == "b" and alert["mode"] == "waiting"
    assert math.dist((alert["x"], alert["y"]), MIDDLE) < 4.0  # right behind b
    svc.advance(60.0)  # still standing: the same stand raises nothing more
    assert [m for m in map(json.loads, alerts.drain()) if m["type"] == "robot_stuck"] == []
    assert svc.fleet.traffic.deadlocks == []  # a parked robot is no ring of waits


def test_a_robot_waiting_for_an_obstacle_on_the_map_is_not_stuck(svc: InProcessService) -> None:
    """The aisle is blocked by an obstacle for two minutes: a waits for it well over 60 s
    (it should: the paper's robot waits until the obstacle leaves) and no robot_stuck goes out."""
    _robot(svc, "a", 50, 56)
    o = svc.http.post(
        "/obstacles",
        json={
            "x": MIDDLE[0],
            "y": MIDDLE[1],
            "yaw": AISLE_YAW,
            "width_m": 2.0,
            "depth_m": 0.5,
            "lifetime_s": 150.0,
        },
    )
    assert o.status_code == 201, o.text
    a = _mission(svc, "a", [_wp(*P, 15), _wp(*Q, 85), _wp(90, -8, 15)])
    sent, _ = _run(svc, [a], within_s=400)
    assert [m for m in sent if m["type"] == "robot_stuck"] == []
    detail = svc.http.get(f"/missions/{a}").json()
    waited = [e for e in detail["events"] if e["kind"] == "obstacle_cleared"]
    assert waited and waited[0]["data"]["delay_s"] > 60.0  # it really stood that long
    assert waited[0]["data"]["cause"] == f"obstacle:{o.json()['id']}"


def test_robots_held_behind_a_robot_that_waits_for_an_obstacle_are_not_stuck(
    svc: InProcessService,
) -> None:
    """The obstacle stands in the aisle for two minutes and a waits for it inside the aisle;
    c behind a (same way) and b at the far mouth (the other way) wait for a, not for the
    obstacle they may not even reach: no robot_stuck either while the obstacle stays, and
    all three complete once it has gone."""
    _robot(svc, "a", 50, 56)
    _robot(svc, "c", 50, 59)
    _robot(svc, "b", 96, -1)
    o = svc.http.post(
        "/obstacles",
        json={"x": MIDDLE[0], "y": MIDDLE[1], "yaw": AISLE_YAW, "width_m": 2.0, "depth_m": 0.5,
              "lifetime_s": 150.0},
    )  # fmt: skip
    assert o.status_code == 201, o.text
    a = _mission(svc, "a", [_wp(*P, 15), _wp(*Q, 85), _wp(90, -8, 15)])
    c = _mission(svc, "c", [_wp(*P, 20), _wp(*Q, 85), _wp(87, -6, 15)])
    b = _mission(svc, "b", [_wp(*Q, 15), _wp(*P, 70), _wp(44, 56, 15)])
    sent, _ = _run(svc, [a, b, c], within_s=600)
    assert [m for m in sent if m["type"] == "robot_stuck"] == []
    held = {
        rid: max(
            (e["data"]["delay_s"] for e in svc.http.get(f"/missions/{mid}").json()["events"]
             if e["kind"] in ("obstacle_cleared", "yield_ended")),
            default=0.0,
        )
        for rid, mid in (("a", a), ("b", b), ("c", c))
    }  # fmt: skip
    assert held["a"] > 60.0 and held["b"] > 60.0  # they really stood that long


def test_the_alert_outlives_a_restart_and_the_interrupted_mission_raises_no_other(
    tmp_path: Path, history_backend: dict[str, Any]
) -> None:
    """The stored robot_stuck reads back whole from SQLite after a restart; the mission it
    was raised on ends interrupted, so the robot standing there raises nothing more."""
    first = InProcessService(tmp_path, workers=2, **history_backend)
    try:
        _robot(first, "a", 50, 56)
        _robot(first, "b", *MIDDLE, theta=AISLE_YAW)
        a = _mission(first, "a", [_wp(*P, 15), _wp(*Q, 85), _wp(90, -8, 15)])

        def stuck() -> list[dict[str, Any]]:
            page = first.http.get("/alerts", params={"type": "robot_stuck"}).json()
            found: list[dict[str, Any]] = page["alerts"]
            return found

        first.until(lambda: bool(stuck()), within_s=200, step_s=0.1)
        stored = stuck()
    finally:
        first.close()
    assert [(s["robot_id"], s["mission_id"], s["waiting_for"]) for s in stored] == [("a", a, "b")]
    again = InProcessService(tmp_path, workers=2, **history_backend)
    try:
        assert again.http.get("/alerts", params={"type": "robot_stuck"}).json()["alerts"] == stored
        assert again.http.get(f"/missions/{a}").json()["status"] == "interrupted"
        alerts = again.subscribe("alerts")
        again.advance(90.0)
        assert [m for m in map(json.loads, alerts.drain()) if m["type"] == "robot_stuck"] == []
    finally:
        again.close()


BEFORE_STUCK = 2  # the schema version before robot_stuck's columns


def test_a_history_file_of_the_schema_before_keeps_its_alerts_and_takes_robot_stuck(
    tmp_path: Path,
) -> None:
    """A database file written before robot_stuck (schema version 2) migrates in
    place: its alerts read back with the new fields null, and a robot_stuck is kept whole."""
    path = tmp_path / "old.db"
    raw = sqlite3.connect(path)
    for script in db.MIGRATIONS[:BEFORE_STUCK]:
        raw.executescript(script)
    raw.execute(f"PRAGMA user_version = {BEFORE_STUCK}")
    raw.execute(
        "INSERT INTO alerts (type, robot_id, mission_id, t_s, time, margin_s, "
        "predicted_lateness_s, message) VALUES ('margin_negative', 'amr-1', 'm-1', 3.0, "
        "'2025-01-02T03:04:05.000Z', -1.5, 1.5, 'late')"
    )
    raw.commit()
    raw.close()
    conn = db.connect(path)
    try:
        assert conn.execute("PRAGMA user_version").fetchone()[0] == db.SCHEMA_VERSION
        stuck = StuckWatch(stuck_after_s=60.0)
        alert = _stand(stuck, 61.0, _around(yields_to="amr-4"))[0][1]
        history.insert_alert(conn, alert)
        (old, new) = history.alerts(conn, history.AlertFilter(), limit=10)
    finally:
        conn.close()
    assert old.alert.type == "margin_negative" and old.alert.message == "late"
    assert (old.alert.waiting_for, old.alert.mode, old.alert.still_s) == (None, None, None)
    assert (old.alert.x, old.alert.y) == (None, None)
    assert new.alert == alert and new.alert.waiting_for == "amr-4"
