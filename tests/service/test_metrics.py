"""/metrics: the Prometheus scrape after a mission, parsed by prometheus_client's own parser."""

from __future__ import annotations

import itertools
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from prometheus_client.parser import text_string_to_metric_families
from prometheus_client.samples import Sample

from service.messages import PoseMsg
from service.schemas import mission_to_dict
from sim.scenarios import paper_mission
from tests.service.conftest import Server, receive, wait_for
from tests.service.inprocess import InProcessService

ROBOT = {"id": "amr-1", "pose": {"x": 0, "y": 0, "theta": 0}}
MISSION = {"robot_id": "amr-1", "waypoints": [{"x": 5, "y": 0, "theta": 0, "duration_s": 30}]}
BOUND_S = 60  # [s] a bound that stops a broken test, not a measurement
# the alerts the API process raises itself, in the call that publishes them: not timed
RAISED_BY_THE_API = frozenset({"robot_stuck", "worker_failed", "mission_predicted_late"})


@pytest.fixture
def srv(tmp_path: Path) -> Iterator[InProcessService]:
    server = InProcessService(tmp_path)
    yield server
    server.close()


def scrape(srv: InProcessService) -> list[Sample]:
    r = srv.http.get("/metrics")
    assert r.status_code == 200, r.text
    assert r.headers["content-type"].startswith("text/plain; version=0.0.4")
    return [s for family in text_string_to_metric_families(r.text) for s in family.samples]


def value(samples: list[Sample], name: str, **labels: str) -> float:
    found = [s.value for s in samples if s.name == name and s.labels == labels]
    assert len(found) == 1, f"{name}{labels}: {found}"
    return found[0]


def counters(samples: list[Sample]) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
    """Every sample of a counter or a histogram's running totals, by name and labels."""
    grows = ("_total", "_count", "_sum", "_bucket")
    return {
        (s.name, tuple(sorted(s.labels.items()))): s.value
        for s in samples
        if s.name.endswith(grows) and not s.name.startswith("ontime_robot_")
    }


def test_a_mission_shows_in_the_scrape(srv: InProcessService) -> None:
    assert srv.http.post("/robots", json=ROBOT).status_code == 201
    made = srv.http.post("/missions", json=MISSION)
    assert made.status_code == 201, made.text
    mission_id = made.json()["id"]
    srv.advance(1.0)
    srv.until(lambda: srv.http.get("/robots/amr-1").json()["margin_s"] is not None, BOUND_S)

    running = scrape(srv)
    robot = srv.http.get("/robots/amr-1").json()  # no simulated time passes between the two
    assert value(running, "ontime_robot_margin_seconds", robot_id="amr-1") == robot["margin_s"]
    assert (
        value(running, "ontime_robot_predicted_lateness_seconds", robot_id="amr-1")
        == robot["lateness_s"]
    )
    assert value(running, "ontime_robot_queue_length", robot_id="amr-1") == 0
    assert value(running, "ontime_robots") == 1
    assert value(running, "ontime_missions_total", outcome="completed") == 0
    assert value(running, "ontime_worker_control_periods_total", worker="0") > 0
    assert value(running, "ontime_worker_up", worker="0") == 1
    assert value(running, "ontime_forecast_seconds_count") >= 1
    assert value(running, "ontime_traffic_decision_seconds_count") >= 1

    srv.until(
        lambda: srv.http.get(f"/missions/{mission_id}").json()["status"] == "completed", BOUND_S
    )
    done = scrape(srv)
    assert value(done, "ontime_missions_total", outcome="completed") == 1
    assert value(done, "ontime_missions_total", outcome="cancelled") == 0
    assert value(done, "ontime_mission_lateness_seconds_count") == 1
    lateness = srv.http.get(f"/missions/{mission_id}").json()["lateness_s"]
    assert value(done, "ontime_mission_lateness_seconds_sum") == pytest.approx(lateness)
    # an idle robot has no margin: its series is gone, not a stale value
    assert not [s for s in done if s.name == "ontime_robot_margin_seconds"]
    assert value(done, "ontime_store_rows_written_total") > 0
    assert value(done, "ontime_store_queue_depth") >= 0
    # the route's template, never the mission's id, and no label names a mission
    assert (
        value(
            done,
            "ontime_http_requests_total",
            method="GET",
            route="/missions/{mission_id}",
            status="200",
        )
        >= 2
    )
    assert (
        value(done, "ontime_http_requests_total", method="POST", route="/missions", status="201")
        == 1
    )
    assert (
        value(done, "ontime_http_request_duration_seconds_count", method="POST", route="/missions")
        == 1
    )
    assert all("mission_id" not in s.labels for s in done)
    assert all(mission_id not in s.labels.values() for s in done)

    before = counters(running)
    after = counters(done)
    assert before.keys() <= after.keys()
    shrunk = {k: (v, after[k]) for k, v in before.items() if after[k] < v}
    assert not shrunk, shrunk


def test_worker_counts_keep_growing_across_a_restart(srv: InProcessService) -> None:
    assert srv.http.post("/robots", json=ROBOT).status_code == 201
    assert srv.http.post("/missions", json=MISSION).status_code == 201  # an idle robot never steps
    srv.advance(2.0)
    first = scrape(srv)
    steps = value(first, "ontime_worker_control_periods_total", worker="0")
    assert steps > 0
    srv.backend.kill(0)  # a fresh worker counts from zero: the slot's count does not
    after = scrape(srv)
    assert value(after, "ontime_worker_restarts_total", worker="0") == 1
    assert value(after, "ontime_worker_control_periods_total", worker="0") >= steps
    srv.advance(1.0)
    later = scrape(srv)
    assert value(later, "ontime_worker_control_periods_total", worker="0") > steps


def test_unrouted_and_refused_requests_are_labelled_by_template(tmp_path: Path) -> None:
    srv = InProcessService(tmp_path, token="s3cret", read_token="look")
    try:
        assert srv.http.get("/missions/m-nope").status_code == 401  # refused at the door
        assert srv.http.get("/no/such/path/42").status_code == 401
        reader = {"Authorization": "Bearer look"}
        assert srv.http.get("/no/such/path/42", headers=reader).status_code == 404
        r = srv.http.get("/metrics", headers=reader)
        assert r.status_code == 200
        samples = [s for f in text_string_to_metric_families(r.text) for s in f.samples]
        total = "ontime_http_requests_total"
        assert value(samples, total, method="GET", route="/missions/{mission_id}",
                     status="401") == 1  # fmt: skip
        assert value(samples, total, method="GET", route="unmatched", status="401") == 1
        assert value(samples, total, method="GET", route="unmatched", status="404") == 1
        assert all("42" not in s.labels.get("route", "") for s in samples)
    finally:
        srv.close()


def test_metrics_are_behind_the_token_rule(tmp_path: Path) -> None:
    srv = InProcessService(tmp_path, token="s3cret", read_token="look")
    try:
        refused = srv.http.get("/metrics")
        assert refused.status_code == 401
        assert refused.headers["www-authenticate"] == "Bearer"
        assert (
            srv.http.get("/metrics", headers={"Authorization": "Bearer wrong"}).status_code == 401
        )
        for token in ("look", "s3cret"):
            r = srv.http.get("/metrics", headers={"Authorization": f"Bearer {token}"})
            assert r.status_code == 200 and "ontime_robots " in r.text
    finally:
        srv.close()


def test_without_a_token_a_foreign_host_gets_421(srv: InProcessService) -> None:
    assert srv.http.get("/metrics").status_code == 200
    r = srv.http.get("/metrics", headers={"Host": "evil.example:8000"})
    assert r.status_code == 421


def test_two_apps_in_one_process_count_apart(tmp_path: Path) -> None:
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = InProcessService(tmp_path / "a")
    b = InProcessService(tmp_path / "b")
    try:
        assert a.http.post("/robots", json=ROBOT).status_code == 201
        assert value(scrape(a), "ontime_robots") == 1
        in_b = scrape(b)
        assert value(in_b, "ontime_robots") == 0
        posted = [s for s in in_b if s.name == "ontime_http_requests_total"
                  and s.labels.get("method") == "POST"]  # fmt: skip
        assert posted == []
    finally:
        a.close()
        b.close()


def _clients(srv: Server, stream: str) -> float:
    r = srv.http.get("/metrics")
    assert r.status_code == 200
    samples = [s for f in text_string_to_metric_families(r.text) for s in f.samples]
    return value(samples, "ontime_websocket_clients", stream=stream)


def _until(done: Callable[[], bool]) -> None:
    deadline = time.monotonic() + BOUND_S
    while not done():
        assert time.monotonic() < deadline, "never came"
        time.sleep(0.01)  # a server in another thread: there is no clock to drive


def test_websocket_clients_per_stream(make_server: Callable[..., Server]) -> None:
    srv = make_server(workers=1)
    assert _clients(srv, "telemetry") == 0
    ws = srv.ws("/ws/telemetry")
    try:
        assert receive(ws)["type"] == "snapshot"  # accepted and counted by now
        assert _clients(srv, "telemetry") == 1
        assert _clients(srv, "alerts") == 0
        alerts = srv.ws("/ws/alerts")
        _until(lambda: _clients(srv, "alerts") == 1)
        alerts.close()
        _until(lambda: _clients(srv, "alerts") == 0)
    finally:
        ws.close()
    _until(lambda: _clients(srv, "telemetry") == 0)


def test_the_least_gap_between_two_robots_is_scraped_now_and_since_start(
    srv: InProcessService,
) -> None:
    # side by side on the open floor of the paper map: 1.5 m between the centres, 0.80 m
    # chassis along x, so 0.70 m between the chassis
    for rid, x in (("a", 0.0), ("b", 1.5)):
        made = srv.http.post("/robots", json={"id": rid, "pose": {"x": x, "y": 0.0, "theta": 0}})
        assert made.status_code == 201, made.text
    srv.advance(0.5)
    near = scrape(srv)
    assert value(near, "ontime_robot_gap_meters") == pytest.approx(0.70, abs=0.01)
    assert value(near, "ontime_robot_gap_least_meters") == pytest.approx(0.70, abs=0.01)
    assert srv.http.delete("/robots/b").status_code == 204
    srv.advance(0.5)
    alone = scrape(srv)
    assert value(alone, "ontime_robot_gap_meters") == 10.0  # nobody near: the cap
    assert value(alone, "ontime_robot_gap_least_meters") == pytest.approx(0.70, abs=0.01)


def test_the_latency_histograms_count_every_pose_and_alert_the_streams_get(
    srv: InProcessService,
) -> None:
    published: Counter[str] = Counter()  # poses, and alerts by type, handed to the streams
    hub = srv.services.hub
    publish = hub.publish

    def counting(topic: Any, msg: Any) -> None:
        if topic == "alerts":
            published[msg.type] += 1
        elif isinstance(msg, PoseMsg):
            published["pose"] += 1
        publish(topic, msg)

    hub.publish = counting  # type: ignore[method-assign]
    scenario = mission_to_dict(paper_mission(4))  # its margin goes negative, it ends late
    scenario["robot_id"] = "amr-4"
    assert (
        srv.http.post("/robots", json={"id": "amr-4", "pose": {"x": 0, "y": 0}}).status_code == 201
    )
    made = srv.http.post("/missions", json=scenario)
    assert made.status_code == 201, made.text
    mission_id = made.json()["id"]
    srv.advance(5.0)
    early = scrape(srv)
    early_poses = value(early, "ontime_telemetry_latency_seconds_count")
    assert early_poses == published["pose"] > 0
    srv.until(
        lambda: srv.http.get(f"/missions/{mission_id}").json()["status"] == "completed",
        600,
        step_s=2.0,
    )
    done = scrape(srv)
    poses = value(done, "ontime_telemetry_latency_seconds_count")
    assert poses == published["pose"] > early_poses
    assert value(done, "ontime_telemetry_latency_seconds_sum") >= 0
    assert published["margin_negative"] == 1 and published["mission_completed"] == 1
    timed = sum(n for kind, n in published.items() if kind not in RAISED_BY_THE_API | {"pose"})
    assert value(done, "ontime_alert_latency_seconds_count") == timed
    assert value(done, "ontime_alert_latency_seconds_sum") >= 0


def test_latency_through_the_worker_processes(make_server: Callable[..., Server]) -> None:
    srv = make_server(workers=1, speed=10.0)
    assert srv.http.post("/robots", json=ROBOT).status_code == 201
    with srv.ws("/ws/alerts") as alerts:
        _until(lambda: _clients(srv, "alerts") == 1)  # subscribed: no alert falls before it
        made = srv.http.post("/missions", json=MISSION)
        assert made.status_code == 201, made.text
        mission_id = made.json()["id"]
        got = [wait_for(alerts, lambda m: m["mission_id"] == mission_id)]
        while got[-1]["type"] != "mission_completed":
            got.append(wait_for(alerts, lambda m: m["mission_id"] == mission_id))
        samples = [s for f in text_string_to_metric_families(srv.http.get("/metrics").text)
                   for s in f.samples]  # fmt: skip
    timed = [a for a in got if a["type"] not in RAISED_BY_THE_API]
    count = value(samples, "ontime_alert_latency_seconds_count")
    assert count == len(timed) >= 1
    # the worker sends its records every 25 ms: a mean over a second is a broken pipeline
    assert 0 <= value(samples, "ontime_alert_latency_seconds_sum") / count < 1.0
    poses = value(samples, "ontime_telemetry_latency_seconds_count")
    assert poses >= 5  # a mission's driving at 10 poses a second, and the stop
    assert 0 <= value(samples, "ontime_telemetry_latency_seconds_sum") / poses < 1.0


def test_the_scrape_of_ontime_serve_demo_agrees_with_its_robots(tmp_path: Path) -> None:
    """A running `ontime serve --demo` (at 10x), scraped five times a second apart: every
    running robot's margin in the scrape is the one `GET /robots` gives right before or
    right after it, within what one telemetry period (0.1 s of wall time, 1 s of world
    time) can change it (a margin also jumps, when an obstacle is seen: the scrape then
    agrees with one side of the jump), and no counter or histogram total ever shrinks from
    one scrape to the next."""
    from tests.service.test_e2e import ServeProcess

    speed = 10.0
    srv = ServeProcess(tmp_path / "ontime.db", speed=speed, extra=("--demo",))
    try:

        def running() -> dict[str, float]:
            robots = srv.http.get("/robots").json()
            return {r["id"]: r["margin_s"] for r in robots if r["margin_s"] is not None}

        deadline = time.monotonic() + BOUND_S
        while not running():
            assert time.monotonic() < deadline, "no demo robot on a mission"
            time.sleep(0.2)  # the demo starts its robots on the wall clock
        scrapes = []
        compared = 0
        for _ in range(5):
            before = running()
            r = srv.http.get("/metrics")
            assert r.status_code == 200, r.text
            samples = [s for f in text_string_to_metric_families(r.text) for s in f.samples]
            after = running()
            scraped = {
                s.labels["robot_id"]: s.value
                for s in samples
                if s.name == "ontime_robot_margin_seconds"
            }
            for rid in scraped.keys() & before.keys() & after.keys():
                # one telemetry period of world time, and as much again for the margin's
                # own change within it (it moves at most about 1 s per second of world)
                off = min(abs(scraped[rid] - before[rid]), abs(scraped[rid] - after[rid]))
                assert off <= 2 * speed / 10.0, (rid, scraped, before, after)
                compared += 1
            scrapes.append(counters(samples))
            time.sleep(1.0)  # a second of wall time between two scrapes, as Prometheus would
        assert compared >= 5
        for before, after in itertools.pairwise(scrapes):
            assert before.keys() <= after.keys()
            shrunk = {k: (v, after[k]) for k, v in before.items() if after[k] < v}
            assert not shrunk, shrunk
    finally:
        srv.stop()
