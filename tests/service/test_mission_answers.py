"""The 201 of POST /missions, its replay and a dry run's answer: the mission as GET shows
it, field for field and in the same order, with the forecast and the dispatch after it."""

from __future__ import annotations

from typing import Any

from service.schemas.missions import WHAT_IF_FIELDS
from tests.service.inprocess import InProcessService

LEG = {"x": 70.0, "y": 25.0, "theta": 0.0, "duration_s": 40}  # an int: shown as 40.0
BACK = {"x": 50.0, "y": 50.0, "theta": 0.0, "duration_s": 40.0}
WAIT = {"at_s": 8, "ahead_m": 3, "width_m": 0.8, "depth_m": 0.8, "lifetime_s": 40}


def shown(svc: InProcessService, mission_id: str) -> dict[str, Any]:
    """The mission as GET /missions lists it."""
    r = svc.http.get("/missions")
    assert r.status_code == 200, r.text
    found: dict[str, Any] = next(m for m in r.json()["missions"] if m["id"] == mission_id)
    return found


def assert_is_shown_with(answer: dict[str, Any], mission: dict[str, Any], **extra: Any) -> None:
    assert list(answer) == [*mission, *extra]
    assert answer == {**mission, **extra}


def test_a_201_and_its_replays_are_the_mission_as_shown(svc: InProcessService) -> None:
    assert svc.http.post("/robots", json={"id": "r1", "pose": {"x": 50, "y": 50}}).is_success
    ahead = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": [LEG]})
    assert ahead.status_code == 201, ahead.text
    svc.advance(5.0)  # it runs; the next one waits behind it
    body = {"robot_id": "r1", "waypoints": [BACK, LEG], "disturbances": [WAIT]}
    key = {"Idempotency-Key": "mes-answers-1"}
    first = svc.http.post("/missions", json=body, headers=key)
    assert first.status_code == 201, first.text
    created = first.json()
    assert created["status"] == "queued" and created["disturbances"][0]["at_s"] == 8
    forecast = created["forecast"]
    assert forecast is not None and forecast["samples"] == 1000
    assert_is_shown_with(created, shown(svc, created["id"]), forecast=forecast, dispatch=None)

    live = svc.http.post("/missions", json=body, headers=key)
    assert live.headers["Idempotent-Replayed"] == "true"
    replay = live.json()
    assert replay["forecast"] is not None
    assert_is_shown_with(
        replay, shown(svc, created["id"]), forecast=replay["forecast"], dispatch=None
    )

    svc.until(lambda: shown(svc, created["id"])["status"] == "completed", 400, 1.0)
    stored = svc.http.post("/missions", json=body, headers=key)
    assert stored.status_code == 201 and stored.headers["Idempotent-Replayed"] == "true"
    assert_is_shown_with(stored.json(), shown(svc, created["id"]), forecast=None, dispatch=None)


def test_a_201_with_a_dispatch_is_the_mission_as_shown(svc: InProcessService) -> None:
    for rid, (x, y) in (("r1", (50.0, 50.0)), ("r2", (90.0, 0.0))):
        assert svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": y}}).is_success
        busy = svc.http.post("/missions", json={"robot_id": rid, "waypoints": [LEG]})
        assert busy.status_code == 201, busy.text
    svc.advance(5.0)  # both run: the next one is queued, unchanged until the test moves on
    r = svc.http.post("/missions", json={"waypoints": [BACK]})
    assert r.status_code == 201, r.text
    created = r.json()
    assert created["dispatch"] is not None and created["forecast"] is not None
    assert_is_shown_with(
        created,
        shown(svc, created["id"]),
        forecast=created["forecast"],
        dispatch=created["dispatch"],
    )


def test_a_dry_run_answers_the_fields_of_the_201_that_follows(svc: InProcessService) -> None:
    for rid, (x, y) in (("r1", (50.0, 50.0)), ("r2", (90.0, 0.0))):
        assert svc.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": y}}).is_success
    for body in (
        {"robot_id": "r1", "waypoints": [LEG, BACK], "disturbances": [WAIT]},
        {"waypoints": [LEG]},  # ontime chooses the robot
    ):
        dry = svc.http.post("/missions", params={"dry_run": "true"}, json=body)
        assert dry.status_code == 200, dry.text
        real = svc.http.post("/missions", json=body)
        assert real.status_code == 201, real.text
        created = real.json()
        assert (created["dispatch"] is None) == ("robot_id" in body)
        assert_is_shown_with(
            dry.json(),
            {"dry_run": True, **{k: created[k] for k in WHAT_IF_FIELDS}},
            forecast=created["forecast"],
            dispatch=created["dispatch"],
        )
