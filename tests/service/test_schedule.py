"""The schedule's truth in process: due times, predictions for queued missions, causes."""

from __future__ import annotations

import json
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest

from service.schemas import MissionTrace, TraceSample, mission_to_dict
from service.store import history
from sim.planning import plan_mission
from sim.scenarios import paper_mission
from sim.types import MissionSpec, Pose, Waypoint
from tests.service.inprocess import InProcessService

ONE_LEG = [{"x": 50, "y": 50, "theta": 0, "duration_s": 60}]
BACK = {"x": 110, "y": 1, "theta": 0, "duration_s": 45}  # from where scenario 4 ends


@pytest.fixture
def svc(tmp_path: Path, history_backend: dict[str, Any]) -> Iterator[InProcessService]:
    s = InProcessService(tmp_path, **history_backend)
    assert s.http.post("/robots", json={"id": "r1", "pose": {"x": 0, "y": 0}}).status_code == 201
    yield s
    s.close()


def iso(svc: InProcessService, world_s: float) -> str:
    return svc.clock.iso(world_s)


def unix(text: str) -> float:
    return datetime.fromisoformat(text).timestamp()


def min_duration_s(start: tuple[float, float], waypoints: list[dict[str, float]]) -> float:
    spec = MissionSpec(
        Pose(*start, 0.0),
        tuple(Waypoint(w["x"], w["y"], w["theta"], w["duration_s"]) for w in waypoints),
    )
    return plan_mission(spec).min_duration_s


def test_without_due_at_the_deadline_is_fixed_at_submit_and_never_moves(
    svc: InProcessService,
) -> None:
    first = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": ONE_LEG}).json()
    assert first["due_at"] is None
    assert unix(first["deadline_at"]) == pytest.approx(unix(first["created_at"]) + 60, abs=0.01)
    back = [{"x": 0, "y": 0, "theta": 0, "duration_s": 80}]
    second = svc.http.post("/missions", json={"robot_id": "r1", "waypoints": back}).json()
    assert second["status"] == "queued"
    # queued behind the first: its predicted start is the first's predicted end
    assert second["predicted_start_at"] == first["predicted_end_at"] == first["deadline_at"]
    assert unix(second["deadline_at"]) == pytest.approx(unix(first["deadline_at"]) + 80, abs=0.01)
    assert second["margin_s"] == pytest.approx(80 - min_duration_s((50, 50), back), abs=1e-6)
    svc.advance(20.0)
    svc.http.post(f"/missions/{first['id']}/cancel", json={})  # it ends 40 s early
    svc.advance(5.0)
    started = svc.http.get(f"/missions/{second['id']}").json()
    assert started["status"] == "running"
    assert started["deadline_at"] == second["deadline_at"]  # it did not move with the start
    assert started["margin_s"] > second["margin_s"] + 30  # it started half a minute early


def test_a_due_at_without_an_offset_is_refused(svc: InProcessService) -> None:
    r = svc.http.post(
        "/missions", json={"robot_id": "r1", "waypoints": ONE_LEG, "due_at": "2031-01-02T10:42:00"}
    )
    assert r.status_code == 422
    (err,) = r.json()["detail"]
    assert err["loc"] == ["body", "due_at"] and "UTC offset" in err["msg"]


@pytest.mark.parametrize("ahead_s", [-600.0, 30.0])  # in the past; in the future, too near
def test_an_unreachable_due_at_is_refused_or_accepted_and_flagged(
    svc: InProcessService, ahead_s: float
) -> None:
    alerts = svc.subscribe("alerts")
    t_max = min_duration_s((0, 0), ONE_LEG)  # about 42 s: 30 s ahead cannot be met
    due = iso(svc, svc.clock.now() + ahead_s)
    body = {"robot_id": "r1", "waypoints": ONE_LEG, "due_at": due, "if_late": "reject"}
    refused = svc.http.post("/missions", json=body)
    assert refused.status_code == 422
    (err,) = refused.json()["detail"]
    late = t_max - ahead_s
    assert err["type"] == "due_unreachable" and err["loc"] == ["body", "due_at"]
    assert err["ctx"]["predicted_lateness_s"] == pytest.approx(late, abs=0.01)
    assert f"{late:.2f} s late" in err["msg"]
    assert svc.http.get("/missions").json()["missions"] == []  # nothing was queued
    assert alerts.drain() == []

    body["if_late"] = "accept"
    accepted = svc.http.post("/missions", json=body)
    assert accepted.status_code == 201
    m = accepted.json()
    assert m["due_at"] == m["deadline_at"] == due
    assert m["predicted_lateness_s"] == pytest.approx(late, abs=0.01)
    assert m["margin_s"] == pytest.approx(-late, abs=0.01)
    sent = [json.loads(t) for t in alerts.drain()]
    assert sent[0]["type"] == "mission_predicted_late"  # at once, before it starts
    flag = sent[0]
    assert flag["mission_id"] == m["id"] and flag["margin_s"] == pytest.approx(-late, abs=0.01)
    assert {a["type"] for a in sent[1:]} <= {"margin_negative", "mission_late"}  # it runs
    assert "cannot be met" in flag["message"]
    svc.until(lambda: svc.http.get(f"/missions/{m['id']}").json()["status"] == "completed", 200)
    done = svc.http.get(f"/missions/{m['id']}").json()
    assert done["lateness_s"] == pytest.approx(late, abs=0.2)  # ran at the max limits
    assert [c["cause"] for c in done["causes"]] == ["start"]
    assert sum(c["lateness_share_s"] for c in done["causes"]) == pytest.approx(done["lateness_s"])


def test_a_mission_queued_behind_a_late_one_is_predicted_late_before_it_starts(
    svc: InProcessService,
) -> None:
    """The issue's scenario in process: A meets scenario 4's obstacles and ends about 19 s
    late; B, queued behind it, is due 5 s after A's deadline plus its own least time."""
    tel, alerts = svc.subscribe("telemetry"), svc.subscribe("alerts")
    a = svc.http.post("/missions", json={**mission_to_dict(paper_mission(4)), "robot_id": "r1"})
    a_id = a.json()["id"]
    t_max_b = min_duration_s((150, 1), [BACK])
    due = datetime.fromisoformat(a.json()["deadline_at"]) + timedelta(seconds=t_max_b + 5.0)
    b = svc.http.post(
        "/missions",
        json={"robot_id": "r1", "waypoints": [BACK], "due_at": due.astimezone(UTC).isoformat()},
    ).json()
    assert b["status"] == "queued" and b["margin_s"] == pytest.approx(5.0, abs=0.01)
    cleared = 0
    predicted_after_last_clear: float | None = None
    predicted_late: dict[str, Any] | None = None
    done: dict[str, Any] | None = None
    status_b = "queued"
    for _ in range(1000):
        svc.advance(0.5)
        for text in tel.drain():
            msg = json.loads(text)
            if msg["type"] == "event" and msg["mission_id"] == a_id:
                cleared += msg["kind"] == "obstacle_cleared"
            if msg["type"] == "mission" and msg["mission"]["id"] == b["id"]:
                shown = msg["mission"]
                status_b = shown["status"]
                if cleared == 2 and predicted_after_last_clear is None:
                    assert status_b == "queued"
                    predicted_after_last_clear = shown["predicted_lateness_s"]
                if status_b == "completed":
                    done = shown
        for text in alerts.drain():
            alert = json.loads(text)
            if alert["type"] == "mission_predicted_late" and alert["mission_id"] == b["id"]:
                assert predicted_late is None  # once
                assert status_b == "queued"
                predicted_late = alert
        if done is not None:
            break
    assert predicted_late is not None and a_id in predicted_late["message"]
    assert "obstacle" in predicted_late["message"]  # A's cause
    assert predicted_late["margin_s"] < 0 and predicted_late["predicted_lateness_s"] > 0
    assert done is not None and predicted_after_last_clear is not None
    assert done["lateness_s"] > 10
    assert done["lateness_s"] == pytest.approx(predicted_after_last_clear, abs=0.5)
    causes = {c["cause"]: c for c in done["causes"]}
    assert causes[f"queue:{a_id}"]["lateness_share_s"] > 10
    assert sum(c["lateness_share_s"] for c in done["causes"]) == pytest.approx(done["lateness_s"])
    a_done = svc.http.get(f"/missions/{a_id}").json()
    (wait,) = [c for c in a_done["causes"] if c["lateness_share_s"] > 1]
    assert wait["cause"] == f"obstacle:{a_id}-d1" and wait["zone"]
    assert sum(c["lateness_share_s"] for c in a_done["causes"]) == pytest.approx(
        a_done["lateness_s"]
    )


def parse_csv(response: Any) -> list[dict[str, str]]:
    import csv
    import io

    assert response.status_code == 200, response.text
    assert response.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(response.text)))
    assert rows, "a header and at least one row"
    return rows


def test_history_reads_back_as_json_and_csv_and_retention_deletes_it(
    monkeypatch: pytest.MonkeyPatch,
    svc: InProcessService,
) -> None:
    a = svc.http.post("/missions", json={**mission_to_dict(paper_mission(4)), "robot_id": "r1"})
    a_id = a.json()["id"]
    svc.until(lambda: svc.http.get(f"/missions/{a_id}").json()["status"] == "completed", 400)
    done = svc.http.get(f"/missions/{a_id}").json()
    wait = f"obstacle:{a_id}-d1"

    report = svc.http.get("/history/lateness").json()
    (robot,) = report["robots"]
    assert robot["lateness_by_kind_s"]["obstacle"] == pytest.approx(done["lateness_s"], abs=0.05)
    assert report["by_cause"][0]["cause"] == wait and report["by_cause"][0]["missions"] == 1
    listed = sum(c["lateness_share_s"] for c in report["by_cause"])
    rest = report["other_causes"]
    assert listed + rest["lateness_share_s"] == pytest.approx(done["lateness_s"], abs=0.05)
    one = svc.http.get("/history/lateness", params={"causes": 1}).json()
    assert [c["cause"] for c in one["by_cause"]] == [wait]
    assert one["other_causes"]["causes"] == len(report["by_cause"]) - 1
    page = svc.http.get("/history/lateness/causes", params={"robot_id": "r1", "limit": 1}).json()
    assert page["causes"] == report["by_cause"][:1] and page["total"] == len(report["by_cause"])
    walked = page["causes"]
    while page["next_after"] is not None:
        page = svc.http.get(
            "/history/lateness/causes", params={"limit": 1, "after": page["next_after"]}
        ).json()
        walked += page["causes"]
    assert walked == report["by_cause"]
    (zone,) = [z for z in report["by_zone"] if z["lateness_share_s"] > 1]
    assert zone["zone"] and zone["causes"]["obstacle"] == pytest.approx(
        done["lateness_s"], abs=0.05
    )
    rows = parse_csv(svc.http.get("/history/lateness", headers={"Accept": "text/csv"}))
    assert {r["group"] for r in rows} == {"robot", "cause", "other_causes", "zone"}
    (cause_row,) = [r for r in rows if r["group"] == "cause" and r["key"] == wait]
    assert float(cause_row["lateness_share_s"]) == pytest.approx(done["lateness_s"], abs=0.05)

    listed = parse_csv(svc.http.get("/missions", headers={"accept": "text/csv"}))
    assert [r["id"] for r in listed] == [a_id]
    assert float(listed[0]["lateness_s"]) == pytest.approx(done["lateness_s"])
    assert listed[0]["causes"].startswith(f"{wait}=")

    trace = svc.http.get(f"/missions/{a_id}/trace").json()
    samples = trace["samples"]
    assert len(samples) > 300  # 2 Hz of sim time over about 200 s
    assert [s["t_s"] for s in samples] == sorted(s["t_s"] for s in samples)
    assert max(s["v_ref_mps"] for s in samples) > 1.3  # the recovery at the max limits
    assert min(s["margin_s"] for s in samples) == pytest.approx(-done["lateness_s"], abs=0.5)
    assert {"waiting", "bypassing"} <= {s["mode"] for s in samples}
    as_csv = parse_csv(svc.http.get(f"/missions/{a_id}/trace", headers={"Accept": "text/csv"}))
    assert len(as_csv) == len(samples) and float(as_csv[-1]["t_s"]) == samples[-1]["t_s"]
    # read from the store in pages of 7 samples (and one short last page, or an empty one):
    # the same document, and the same table
    import service.fleet.historyreads

    monkeypatch.setattr(service.fleet.historyreads, "TRACE_PAGE_ROWS", 7)
    assert svc.http.get(f"/missions/{a_id}/trace").json() == trace
    stored = svc.run(svc.fleet.store.call(lambda c: history.trace(c, a_id)))
    fields = list(TraceSample.model_fields)
    model = MissionTrace.model_validate(
        {"mission_id": a_id, "samples": [{f: getattr(t, f) for f in fields} for t in stored]}
    )
    assert model.model_dump(mode="json") == trace  # what the model would have answered
    paged_csv = svc.http.get(f"/missions/{a_id}/trace", headers={"Accept": "text/csv"})
    assert paged_csv.headers["content-type"].startswith("text/csv")
    assert parse_csv(paged_csv) == as_csv
    monkeypatch.setattr(service.fleet.historyreads, "TRACE_PAGE_ROWS", len(samples))
    assert svc.http.get(f"/missions/{a_id}/trace").json() == trace
    assert svc.http.get("/missions/m-000000000000/trace").status_code == 404

    sent = svc.http.get("/alerts", params={"robot_id": "r1"}).json()["alerts"]
    kinds = [s["type"] for s in sent]
    assert kinds.index("margin_negative") < kinds.index("mission_completed")
    assert [s["id"] for s in sent] == sorted(s["id"] for s in sent)
    late = svc.http.get("/alerts", params={"type": "mission_late"}).json()["alerts"]
    assert [s["mission_id"] for s in late] == [a_id]
    after = svc.http.get("/alerts", params={"since": sent[-1]["time"]}).json()["alerts"]
    assert after and all(s["time"] >= sent[-1]["time"] for s in after)
    assert svc.http.get("/alerts", params={"robot_id": "r9"}).json()["alerts"] == []
    assert svc.http.get("/alerts", params={"type": "nope"}).status_code == 422

    queued = svc.http.post(
        "/missions", json={"robot_id": "r1", "waypoints": [BACK], "start_at": iso(svc, 1e5)}
    ).json()
    # a month on: what ended is deleted, the queued mission stays
    deleted = svc.run(svc.fleet.retention.prune(svc.clock.unix_now() + 31 * 86400.0))
    assert deleted > len(samples)
    assert svc.http.get(f"/missions/{a_id}").status_code == 404
    assert svc.http.get(f"/missions/{a_id}/trace").status_code == 404
    assert svc.http.get("/alerts").json()["alerts"] == []
    assert svc.http.get(f"/missions/{queued['id']}").json()["status"] == "queued"
    assert svc.run(svc.fleet.retention.prune()) == 0  # within the window: nothing to delete


def test_the_dashboard_reads_the_lateness_history_as_the_rest_route_answers_it(
    svc: InProcessService,
) -> None:
    import asyncio
    import threading

    from service.api.dashboard import DashboardActions, Tickets
    from web.panel import History

    m = svc.http.post("/missions", json={**mission_to_dict(paper_mission(1)), "robot_id": "r1"})
    assert m.status_code == 201, m.text
    svc.until(
        lambda: svc.http.get(f"/missions/{m.json()['id']}").json()["status"] == "completed", 400
    )
    actions = DashboardActions(svc.fleet, svc.settings, Tickets(), svc.loop)
    assert isinstance(actions, History)  # the panel's header reads the history through it
    since = datetime.fromisoformat(svc.clock.iso(0.0)) - timedelta(hours=1)  # the test's clock
    box: dict[str, Any] = {}
    reader = threading.Thread(target=lambda: box.update(report=actions.lateness(since)))
    reader.start()  # from a thread of its own, as the panel reads it
    while reader.is_alive():
        svc.run(asyncio.sleep(0.01))
    rest = svc.http.get("/history/lateness", params={"since": since.isoformat()}).json()
    assert box["report"] == rest
    (robot,) = box["report"]["robots"]
    assert robot["robot_id"] == "r1" and robot["missions"] == 1
